#!/usr/bin/python3
"""The peer magcal is compared with: a numpy ellipsoid fit by Li & Griffiths, "Least squares
ellipsoid specific fitting" (GMP 2004) -- the constrained algebraic fit with 4J - I^2 > 0 (k = 4)
-- reading the samples the way such scripts do (numpy.loadtxt). Prints b and K (K^T K = A
scaled to the unit sphere, principal square root) so the work cannot be skipped.

usage: li_griffiths.py FILE   (three comma- or space-separated numbers per line)
"""
import sys

import numpy as np


def fit(m):
    x, y, z = m[:, 0], m[:, 1], m[:, 2]
    D = np.array([x * x, y * y, z * z, 2 * y * z, 2 * x * z, 2 * x * y,
                  2 * x, 2 * y, 2 * z, np.ones_like(x)])
    S = D @ D.T
    S11, S12, S22 = S[:6, :6], S[:6, 6:], S[6:, 6:]
    # The constraint 4J - I^2 = 1 for k = 4 on the quadratic part.
    C = np.zeros((6, 6))
    C[:3, :3] = np.array([[-1, 1, 1], [1, -1, 1], [1, 1, -1]]) / 2.0
    C[3:, 3:] = -np.eye(3) / 4.0
    T = np.linalg.solve(S22, S12.T)
    M = np.linalg.solve(C, S11 - S12 @ T)
    w, v = np.linalg.eig(M)
    v1 = np.real(v[:, np.argmax(np.real(w))])
    if v1[0] < 0:
        v1 = -v1
    v2 = -T @ v1
    a, b_, c, f, g, h = v1
    A = np.array([[a, h, g], [h, b_, f], [g, f, c]])
    beta = v2[:3]
    d = v2[3]
    center = -np.linalg.solve(A, beta)
    level = center @ A @ center - d
    A = A / level
    w, V = np.linalg.eigh(A)
    K = V @ np.diag(np.sqrt(w)) @ V.T
    return center, K


def main():
    m = np.loadtxt(sys.argv[1], delimiter=None if len(sys.argv) < 3 else sys.argv[2],
                   ndmin=2)[:, :3]
    center, K = fit(m)
    print("b", " ".join("%.6f" % v for v in center))
    print("K", " ".join("%.9g" % v for v in K.ravel()))


if __name__ == "__main__":
    main()
