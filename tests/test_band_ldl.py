"""The compiled band LDL' against numpy's dense solve and eigenvalues."""

from __future__ import annotations

import numpy as np
import pytest

from ocp_slosh.solvers import band_ldl


def _band(A: np.ndarray, kd: int) -> np.ndarray:
    n = len(A)
    ab = np.zeros(n * (kd + 1))
    for j in range(n):
        for i in range(j, min(n, j + kd + 1)):
            ab[(i - j) + j * (kd + 1)] = A[i, j]
    return ab


@pytest.mark.parametrize("n, kd", [(1, 0), (9, 3), (80, 7)])
def test_quasi_definite_band_solves_and_counts_its_negative_eigenvalues(n: int, kd: int) -> None:
    """A symmetric band matrix with a positive and a negative diagonal block interleaved (the
    layout of the stiff rows' system): the solve matches numpy's to rounding, and the
    number of negative pivots is the number of negative eigenvalues (Sylvester)."""
    lib = band_ldl.load()
    assert lib is not None, "no C compiler: the band LDL' cannot be built"
    rng = np.random.default_rng(n)
    A = np.zeros((n, n))
    for i in range(n):
        for j in range(max(0, i - kd), i):
            A[i, j] = A[j, i] = rng.normal()
    A += np.diag(np.where(np.arange(n) % 3 == 2, -(kd + 2.0), kd + 2.0))
    ab = _band(A, kd)
    assert lib.factor(ab, n, kd) == int(np.sum(np.linalg.eigvalsh(A) < 0))
    rhs = rng.normal(size=(n, 2))
    assert np.allclose(lib.solve(ab, n, kd, rhs), np.linalg.solve(A, rhs), rtol=1e-10, atol=1e-12)


def test_a_zero_pivot_is_reported_with_its_row() -> None:
    lib = band_ldl.load()
    assert lib is not None
    A = np.array([[1.0, 1.0, 0.0], [1.0, 1.0, 2.0], [0.0, 2.0, 3.0]])  # pivot 2 is 1 - 1 = 0
    assert lib.factor(_band(A, 1), 3, 1) == -2
    with pytest.raises(ValueError, match="contiguous float64 array of 6 entries"):
        lib.factor(np.zeros(5), 3, 1)
