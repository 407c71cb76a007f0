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


class LocalFamily:
    """Rows that repeat block by block, each block a function of a small window of z (the
    constants, then the decision variables x, at offset ``off``).

    ``funs`` (compiled when possible) and ``plain`` (the CasADi VM) hold ``"rows"``,
    ``"jac"`` (rows and the nonzeros of their Jacobian), ``"hess"`` (the nonzeros of the upper
    triangle of lam' rows's Hessian) and ``"_sparsity"`` (Jacobian, Hessian); ``inputs``
    (blocks, window) are the z indices of each block's window; ``row_table`` (blocks, local
    rows) the global row of each local row (-1: left out); ``params`` the Functions' constant
    inputs after the window, one column per block.
    """

    def __init__(self, name, funs, plain, inputs, row_table, params) -> None:
        self.name, self.funs, self.plain = name, funs, plain
        self.inputs, self.row_table = np.asarray(inputs), np.asarray(row_table)
        self.params = tuple(params)
        self.n_blocks = self.inputs.shape[0]
        self.threads: int | None = None  # threads of its mapped Functions (None: the planner's)
        self.jac_sparsity, self.hess_sparsity = (
            plain["_sparsity"].sparsity_out(i) for i in range(2)
        )

    def windows(self, z: ca.MX) -> ca.MX:
        """(window, blocks): column b is block b's window."""
        return ca.reshape(z[self.inputs.ravel().tolist()], self.inputs.shape[1], self.n_blocks)

    def selected_rows(self) -> list[int]:
        """Column-major indices into the (local rows, blocks) output of the kept rows, in
        global row order."""
        kept = self.row_table.ravel() >= 0  # block by block
        order = np.argsort(self.row_table.ravel()[kept], kind="stable")
        return np.flatnonzero(kept)[order].tolist()

    def multipliers(self, lam_g: ca.MX) -> ca.MX:
        """(local rows, blocks): each block's multipliers (0 for rows left out)."""
        idx = (self.row_table + 1).ravel().tolist()
        return ca.reshape(ca.vertcat(0, lam_g)[idx], self.row_table.shape[1], self.n_blocks)

    def variables(self, off: int) -> np.ndarray:
        """(blocks, window): the variable index of each window entry (-1: a constant)."""
        v = self.inputs - off
        v[v < 0] = -1
        return v


def jacobian_assembly(families, off: int, n_g: int, n_x: int, const):
    """Global constraint Jacobian from the families' stacked local Jacobian nonzeros (in
    family order) plus constant triplets ``const``."""
    rows, cols, src, start = [], [], [], 0
    for fam in families:
        lr, lc = (np.array(a, dtype=np.int64) for a in fam.jac_sparsity.get_triplet())
        r, c = fam.row_table[:, lr], fam.variables(off)[:, lc]
        s = start + np.arange(fam.n_blocks * len(lr)).reshape(fam.n_blocks, len(lr))
        ok = (r >= 0) & (c >= 0)
        rows.append(r[ok]), cols.append(c[ok]), src.append(s[ok])
        start += fam.n_blocks * len(lr)
    return assemble(
        n_g, n_x, np.concatenate(rows), np.concatenate(cols), np.concatenate(src), start, const
    )


def hessian_assembly(families, off: int, n_x: int, const):
    """Upper triangle of the global Hessian from the families' stacked local upper-triangle
    nonzeros (in family order) plus constant triplets ``const``."""
    rows, cols, src, start = [], [], [], 0
    for fam in families:
        la, lb = (np.array(a, dtype=np.int64) for a in fam.hess_sparsity.get_triplet())
        var = fam.variables(off)
        r, c = var[:, la], var[:, lb]
        r, c = np.minimum(r, c), np.maximum(r, c)  # local triu -> global triu
        s = start + np.arange(fam.n_blocks * len(la)).reshape(fam.n_blocks, len(la))
        # a local off-diagonal entry whose two slots are the same variable counts twice
        twice = (la != lb)[None, :] & (r == c)
        ok = (r >= 0) & (c >= 0)
        rows += [r[ok], r[ok & twice]]
        cols += [c[ok], c[ok & twice]]
        src += [s[ok], s[ok & twice]]
        start += fam.n_blocks * len(la)
    return assemble(
        n_x, n_x, np.concatenate(rows), np.concatenate(cols), np.concatenate(src), start, const
    )
