"""Constant sparse assembly of global derivative matrices from mapped local blocks: the
selection matrices that scatter the stacked nonzeros of per-step Jacobians and Hessians into
the global sparsity, computed once (numpy) and applied as one sparse product per evaluation."""

from __future__ import annotations

import casadi as ca
import numpy as np


def nonzeros(M: ca.SX) -> ca.SX:
    """The structural nonzeros of ``M`` (column-major) as a dense column."""
    return ca.vertcat(*M.nonzeros()) if M.nnz() else ca.SX(0, 1)


def assemble(nr: int, nc: int, rows, cols, src, n_src: int, const):
    """Global sparsity (CasADi column-major nonzero order), the 0/1 matrix A mapping the
    stacked local nonzeros (length ``n_src``) to the global nonzeros, and the constant part
    b (triplets ``const`` = (rows, cols, values)) on the same nonzeros."""
    cr, cc, cv = (np.asarray(a) for a in const)
    allr, allc = np.r_[rows, cr].astype(np.int64), np.r_[cols, cc].astype(np.int64)
    key = allc * nr + allr  # column-major position
    uniq, inv = np.unique(key, return_inverse=True)
    sp = ca.Sparsity.triplet(nr, nc, (uniq % nr).tolist(), (uniq // nr).tolist())
    m = len(rows)
    b = np.zeros(len(uniq))
    np.add.at(b, inv[m:], cv)
    return sp, selection(inv[:m], np.asarray(src, dtype=np.int64), len(uniq), n_src), b


def selection(target: np.ndarray, src: np.ndarray, nr: int, nc: int) -> ca.DM:
    """The sparse (nr, nc) DM with A[target_i, src_i] += 1."""
    key, counts = np.unique(src * nr + target, return_counts=True)  # sorted column-major
    col, row = key // nr, key % nr
    colind = np.searchsorted(col, np.arange(nc + 1))
    return ca.DM(ca.Sparsity(nr, nc, colind.tolist(), row.tolist()), counts.astype(float))
