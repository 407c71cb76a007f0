"""LDL' of a symmetric band matrix without pivoting, compiled once (issue 13).

The condensed interior point (:mod:`.interior_point`) keeps its stiff rows (barrier weights
far above the curvature) in an augmented system ``[K, J_A'; J_A, -1/S_A]`` ordered stage by
stage: each stiff row right after the last joint slot it touches. That matrix is a band
(half-bandwidth 60-80 on the horizon NLP) and quasi-definite once K is positive definite, so
LDL' without pivoting exists in any order; its inertia (the signs of D) tells whether K is.

Storage: LAPACK's lower band layout, ``ab[(i - j) + j * (kd + 1)] = A[i, j]`` for
``j <= i <= j + kd``, a flat float64 array, factored in place.

The C source below is compiled with the system compiler into the code cache on first use
(:func:`solvers.codegen.compile_library`) and called through ctypes: about 2 ms for a
7,000-row band of half-width 33 here, 4 ms for 14,000 rows (linear in the rows). Without a C
compiler :func:`load` returns None and the caller keeps its condensed factorization.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from .codegen import compile_library

SOURCE = r"""
#include <math.h>
/* Lower band LDL' in place (unit L below the diagonal, D on it); returns the number of
   negative pivots, or -(j+1) for a zero or non-finite pivot at j. work: kd + 1 doubles. */
int band_ldl(int n, int kd, double *ab, double *work) {
  int ld = kd + 1, neg = 0;
  for (int j = 0; j < n; ++j) {
    double *col = ab + (long)j * ld;
    double d = col[0];
    if (d == 0.0 || d != d || isinf(d)) return -(j + 1);
    if (d < 0) neg++;
    int m = kd < n - 1 - j ? kd : n - 1 - j;
    double inv = 1.0 / d;
    for (int i = 1; i <= m; ++i) { work[i] = col[i]; col[i] *= inv; }
    for (int k = 1; k <= m; ++k) {
      double wk = work[k];
      if (wk == 0.0) continue;
      double *ck = ab + (long)(j + k) * ld;
      for (int i = k; i <= m; ++i) ck[i - k] -= col[i] * wk;
    }
  }
  return neg;
}
/* x <- (L D L')^-1 x for nrhs columns of x (n each, one after the other) */
void band_ldl_solve(int n, int kd, const double *ab, int nrhs, double *b) {
  int ld = kd + 1;
  for (int r = 0; r < nrhs; ++r) {
    double *x = b + (long)r * n;
    for (int j = 0; j < n; ++j) {
      const double *col = ab + (long)j * ld;
      int m = kd < n - 1 - j ? kd : n - 1 - j;
      double xj = x[j];
      for (int i = 1; i <= m; ++i) x[j + i] -= col[i] * xj;
    }
    for (int j = 0; j < n; ++j) x[j] /= ab[(long)j * ld];
    for (int j = n - 1; j >= 0; --j) {
      const double *col = ab + (long)j * ld;
      int m = kd < n - 1 - j ? kd : n - 1 - j;
      double s = x[j];
      for (int i = 1; i <= m; ++i) s -= col[i] * x[j + i];
      x[j] = s;
    }
  }
}
"""

_loaded: dict[str, BandLDL | None] = {}


class BandLDL:
    """The compiled band LDL' (see the module docstring)."""

    def __init__(self, path: Path) -> None:
        lib = ctypes.CDLL(str(path))
        vec = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
        lib.band_ldl.argtypes = [ctypes.c_int, ctypes.c_int, vec, vec]
        lib.band_ldl.restype = ctypes.c_int
        lib.band_ldl_solve.argtypes = [ctypes.c_int, ctypes.c_int, vec, ctypes.c_int, vec]
        lib.band_ldl_solve.restype = None
        self._lib = lib

    def factor(self, ab: np.ndarray, n: int, kd: int) -> int:
        """Factor the band ``ab`` (n rows, half-bandwidth kd) in place; returns the number of
        negative pivots, or -1 - j for a zero or non-finite pivot at row j."""
        if ab.dtype != np.float64 or not ab.flags.c_contiguous or ab.size != n * (kd + 1):
            raise ValueError(f"ab must be a contiguous float64 array of {n * (kd + 1)} entries")
        return int(self._lib.band_ldl(n, kd, ab, np.zeros(kd + 1)))

    def solve(self, ab: np.ndarray, n: int, kd: int, rhs: np.ndarray) -> np.ndarray:
        """(L D L')^-1 rhs for rhs of shape (n,) or (n, k), from a factored ``ab``."""
        rhs = np.asarray(rhs, dtype=np.float64)
        cols = np.array(rhs.reshape(n, -1).T, order="C")  # a copy, solved in place
        self._lib.band_ldl_solve(n, kd, ab, cols.shape[0], cols)
        return cols.T.reshape(rhs.shape)


def load(cache_dir: Path | str | None = None) -> BandLDL | None:
    """The compiled band LDL' (built on first use, then from the cache), or None without a C
    compiler."""
    key = str(cache_dir)
    if key not in _loaded:
        path = compile_library(
            "ocp_slosh_band_ldl",
            SOURCE,
            "the condensed solver keeps every row condensed",
            cache_dir=cache_dir,
        )
        _loaded[key] = BandLDL(path) if path is not None else None
    return _loaded[key]
