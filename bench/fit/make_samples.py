#!/usr/bin/python3
"""Writes N samples of the thesis calibration (full sphere, sigma 3 counts) as "x y z" lines,
the input of compare.sh. usage: make_samples.py N FILE"""
import sys

import numpy as np

K = np.array([[4.08e-3, 2.54e-5, 5.36e-4], [0, 4.04e-3, -1.13e-4], [0, 0, 4.77e-3]])
b = np.array([-63.16, -209.61, -38.62])
n = int(sys.argv[1])
rng = np.random.default_rng(1)
u = rng.normal(size=(n, 3))
u /= np.linalg.norm(u, axis=1)[:, None]
m = u @ np.linalg.inv(K).T + b + 3.0 * rng.normal(size=(n, 3))
np.savetxt(sys.argv[2], m, fmt="%.2f")
