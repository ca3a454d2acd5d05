/* The "plain C least-squares program" magcal fit is compared with in bench/fit/paired.sh: an
 * ellipsoid fit as a hand-written C tool does it, C11, stdio and libm only.
 *
 * Method: the ordinary algebraic (unconstrained) quadric fit, e.g. Li & Griffiths, "Least
 * squares ellipsoid specific fitting" (GMP 2004), section 2, with the constant fixed to -1:
 *   a x^2 + b y^2 + c z^2 + 2d xy + 2e xz + 2f yz + 2g x + 2h y + 2i z = 1,
 * i.e. m^T A m + 2 v^T m = 1 with A = [a d e; d b f; e f c], v = (g, h, i). The nine parameters
 * minimise sum (D p - 1)^2 over the samples' rows D = (x^2, y^2, z^2, 2xy, 2xz, 2yz, 2x, 2y, 2z):
 * the normal equations (D^T D) p = D^T 1 are summed in one pass over the file and solved by
 * Cholesky. The centre is b = -A^-1 v; then (m - b)^T A (m - b) = 1 + b^T A b, so
 * A' = A / (1 + b^T A b) maps the ellipsoid to the unit sphere and K is its symmetric square
 * root, K = V diag(sqrt(w)) V^T from a cyclic Jacobi eigen-decomposition of A' (K^T K = A').
 *
 * usage: plain_lsq FILE   (three space-, tab- or comma-separated numbers per line; lines that do
 * not start with three numbers are skipped). Prints b and K (row-major) like li_griffiths.py.
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#define NP 9

/* Reads the first three numbers of a line; 0 if there are not three. */
static int parse_xyz(const char* s, double out[3]) {
  for (int k = 0; k < 3; k++) {
    char* end;
    while (*s == ' ' || *s == '\t' || *s == ',') s++;
    out[k] = strtod(s, &end);
    if (end == s) return 0;
    s = end;
  }
  return 1;
}

/* Solves n x = r for a symmetric positive definite n (upper triangle read) by Cholesky,
 * n = L L^T. Returns 0 if n is not positive definite. */
static int cholesky_solve(double n[NP][NP], const double r[NP], double x[NP]) {
  double l[NP][NP] = {{0}};
  for (int i = 0; i < NP; i++) {
    for (int j = 0; j <= i; j++) {
      double s = n[j][i];
      for (int k = 0; k < j; k++) s -= l[i][k] * l[j][k];
      if (i == j) {
        if (s <= 0.0) return 0;
        l[i][i] = sqrt(s);
      } else {
        l[i][j] = s / l[j][j];
      }
    }
  }
  double y[NP];
  for (int i = 0; i < NP; i++) { /* L y = r */
    double s = r[i];
    for (int k = 0; k < i; k++) s -= l[i][k] * y[k];
    y[i] = s / l[i][i];
  }
  for (int i = NP - 1; i >= 0; i--) { /* L^T x = y */
    double s = y[i];
    for (int k = i + 1; k < NP; k++) s -= l[k][i] * x[k];
    x[i] = s / l[i][i];
  }
  return 1;
}

/* Eigenvalues w and eigenvectors (columns of v) of a symmetric 3x3 by cyclic Jacobi rotations;
 * a is destroyed. */
static void jacobi3(double a[3][3], double w[3], double v[3][3]) {
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) v[i][j] = (i == j) ? 1.0 : 0.0;
  for (int sweep = 0; sweep < 50; sweep++) {
    double off = fabs(a[0][1]) + fabs(a[0][2]) + fabs(a[1][2]);
    double diag = fabs(a[0][0]) + fabs(a[1][1]) + fabs(a[2][2]);
    if (off <= 1e-15 * diag) break;
    for (int p = 0; p < 2; p++) {
      for (int q = p + 1; q < 3; q++) {
        if (a[p][q] == 0.0) continue;
        /* The rotation in the (p, q) plane that zeroes a[p][q]: t = tan(phi), the smaller root
         * of t^2 + 2 theta t - 1 = 0. */
        double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
        double t = (theta >= 0.0 ? 1.0 : -1.0) / (fabs(theta) + sqrt(theta * theta + 1.0));
        double c = 1.0 / sqrt(t * t + 1.0);
        double s = t * c;
        for (int k = 0; k < 3; k++) { /* a = a J */
          double akp = a[k][p], akq = a[k][q];
          a[k][p] = c * akp - s * akq;
          a[k][q] = s * akp + c * akq;
        }
        for (int k = 0; k < 3; k++) { /* a = J^T a */
          double apk = a[p][k], aqk = a[q][k];
          a[p][k] = c * apk - s * aqk;
          a[q][k] = s * apk + c * aqk;
        }
        for (int k = 0; k < 3; k++) { /* v = v J */
          double vkp = v[k][p], vkq = v[k][q];
          v[k][p] = c * vkp - s * vkq;
          v[k][q] = s * vkp + c * vkq;
        }
      }
    }
  }
  for (int i = 0; i < 3; i++) w[i] = a[i][i];
}

int main(int argc, char** argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: %s FILE\n", argv[0]);
    return 2;
  }
  FILE* f = fopen(argv[1], "r");
  if (!f) {
    perror(argv[1]);
    return 2;
  }

  /* One pass: the upper triangle of D^T D and D^T 1. */
  double n[NP][NP] = {{0}};
  double r[NP] = {0};
  long count = 0;
  char line[512];
  while (fgets(line, sizeof line, f)) {
    double m[3];
    if (!parse_xyz(line, m)) continue;
    double x = m[0], y = m[1], z = m[2];
    double d[NP] = {x * x, y * y, z * z, 2 * x * y, 2 * x * z, 2 * y * z, 2 * x, 2 * y, 2 * z};
    for (int i = 0; i < NP; i++) {
      r[i] += d[i];
      for (int j = i; j < NP; j++) n[i][j] += d[i] * d[j];
    }
    count++;
  }
  if (ferror(f)) {
    perror(argv[1]);
    return 2;
  }
  fclose(f);
  if (count < NP) {
    fprintf(stderr, "%s: %ld samples, need at least %d\n", argv[1], count, NP);
    return 1;
  }

  double p[NP];
  if (!cholesky_solve(n, r, p)) {
    fprintf(stderr, "%s: normal equations singular (samples on a plane or a line?)\n", argv[1]);
    return 1;
  }
  double a[3][3] = {{p[0], p[3], p[4]}, {p[3], p[1], p[5]}, {p[4], p[5], p[2]}};
  double v[3] = {p[6], p[7], p[8]};

  /* b = -A^-1 v by the adjugate (A is symmetric, so is its adjugate). */
  double adj[3][3];
  adj[0][0] = a[1][1] * a[2][2] - a[1][2] * a[2][1];
  adj[0][1] = a[0][2] * a[2][1] - a[0][1] * a[2][2];
  adj[0][2] = a[0][1] * a[1][2] - a[0][2] * a[1][1];
  adj[1][0] = a[1][2] * a[2][0] - a[1][0] * a[2][2];
  adj[1][1] = a[0][0] * a[2][2] - a[0][2] * a[2][0];
  adj[1][2] = a[0][2] * a[1][0] - a[0][0] * a[1][2];
  adj[2][0] = a[1][0] * a[2][1] - a[1][1] * a[2][0];
  adj[2][1] = a[0][1] * a[2][0] - a[0][0] * a[2][1];
  adj[2][2] = a[0][0] * a[1][1] - a[0][1] * a[1][0];
  double det = a[0][0] * adj[0][0] + a[0][1] * adj[1][0] + a[0][2] * adj[2][0];
  if (det == 0.0) {
    fprintf(stderr, "%s: quadric has no centre\n", argv[1]);
    return 1;
  }
  double b[3];
  for (int i = 0; i < 3; i++)
    b[i] = -(adj[i][0] * v[0] + adj[i][1] * v[1] + adj[i][2] * v[2]) / det;

  /* Scale A to the unit sphere: (m - b)^T A (m - b) = 1 + b^T A b. */
  double level = 1.0;
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) level += b[i] * a[i][j] * b[j];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) a[i][j] /= level;

  double w[3], e[3][3];
  jacobi3(a, w, e);
  for (int i = 0; i < 3; i++) {
    if (!(w[i] > 0.0)) {
      fprintf(stderr, "%s: the fitted quadric is not an ellipsoid\n", argv[1]);
      return 1;
    }
  }
  double k[3][3];
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) {
      k[i][j] = 0.0;
      for (int l = 0; l < 3; l++) k[i][j] += e[i][l] * sqrt(w[l]) * e[j][l];
    }

  printf("b %.6f %.6f %.6f\n", b[0], b[1], b[2]);
  printf("K");
  for (int i = 0; i < 3; i++)
    for (int j = 0; j < 3; j++) printf(" %.9g", k[i][j]);
  printf("\n");
  return 0;
}
