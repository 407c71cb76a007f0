"""Exact Hessian of the horizon NLP's Lagrangian lam_f f + lam_g' g, for Ipopt's ``hess_lag``.

Each step's rows (and its objective term) depend on a few neighbouring variables only
(q_{k-2}..q_{k+2}; with the liquid model also two pendulum states), so each local Hessian is
built symbolically once, mapped over the horizon and scattered into the banded global Hessian
by constant sparse selections: no per-solve graph building.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from .horizon_transcription import (
    FORM,
    ROWS,
    SLOSH_ROWS,
    HorizonTranscription,
    rest_state,
    slosh_inputs,
    slosh_pieces,
    slosh_slots,
)

#: local Hessian blocks side by side, per block the global offset of each slot (-1: constants),
#: and the sizes of the slots
_Blocks = tuple[ca.MX, list[list[int]], list[int]]


def hessian_of_lagrangian(tr: HorizonTranscription, slosh_hessian: str = "exact") -> ca.Function:
    """The Hessian Function (x, p, lam_f, lam_g) -> upper triangle, as nlpsol's ``hess_lag``.

    ``slosh_hessian="gauss-newton"`` leaves out the curvature of the pendulum's interval map.
    """
    prob = tr.problem
    n, N = prob.robot.nq, prob.N
    nq_var = n * N
    n_pend = len(tr.frequency_scales) if tr.slosh_model else 0
    n_x = nq_var + 6 * (N + 2) * n_pend
    x = ca.MX.sym("x", n_x)
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", int(tr.g.numel()))
    q_all = ca.horzcat(ca.DM(prob.q0), ca.reshape(x[:nq_var], n, N))  # q_0 .. q_N
    q_offset = [-1] + [(j - 1) * n for j in range(1, N + 1)]  # q_0 is not a variable
    terms = [_stage_blocks(tr, q_all, q_offset, lam_f, lam_g)]
    for i, scale in enumerate(tr.frequency_scales[:n_pend]):
        start = nq_var + 6 * (N + 2) * i  # this pendulum's states in x
        states = ca.reshape(x[start : start + 6 * (N + 2)], 6, N + 2)
        s_all = ca.horzcat(ca.DM(rest_state(prob)), states)
        rows = tr.n_base + SLOSH_ROWS * (N + 2) * i  # its rows in g
        terms.append(
            _slosh_blocks(tr, q_all, s_all, q_offset, lam_g, slosh_hessian, scale, start, rows)
        )
    H = ca.MX(n_x, n_x)
    for blocks, offsets, sizes in terms:
        H = H + _scatter(blocks, offsets, sizes, n_x)
    H = H + lam_f * _regularization_hessian(tr, n_x)
    return ca.Function(
        "hess_lag",
        [x, ca.MX.sym("p", 0), lam_f, lam_g],
        [ca.triu(H)],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x"],
    )


def _step_hessian(tr: HorizonTranscription) -> ca.Function:
    """Hessian in y = vec(q_{k-2} .. q_{k+2}) of one step's weighted stage rows and, with
    weight w_obj, its manipulability term: (y, lam, w_obj, w1, w2) -> (5n, 5n)."""
    prob, cs = tr.problem, tr.constraints
    kin = prob.robot.kinematics
    n, N = prob.robot.nq, prob.N
    Y = ca.SX.sym("Y", n, 5)  # q_{k-2} .. q_{k+2}
    lam = ca.SX.sym("lam", ROWS)
    w_obj = ca.SX.sym("w_obj")  # lam_f, or 0 at k = 0 (q_0 is fixed)
    w1s, w2s = ca.SX.sym("w1", 4), ca.SX.sym("w2", 4)
    pos = [kin.fk(Y[:, i])[0] for i in range(5)]
    g_k = cs.stage_function(FORM)(ca.horzcat(*pos), kin.fk(Y[:, 2])[1], w1s, w2s)
    ell = ca.dot(lam, g_k * ca.DM(tr.scale))
    if tr.manipulability:
        ell = ell - w_obj * kin.manipulability(Y[:, 2]) / (N * prob.m_max)
    y = ca.vec(Y)
    return ca.Function("step_hessian", [y, lam, w_obj, w1s, w2s], [ca.hessian(ell, y)[0]])


def _stage_blocks(
    tr: HorizonTranscription, q_all: ca.MX, q_offset: list[int], lam_f: ca.MX, lam_g: ca.MX
) -> _Blocks:
    """The shared constraint rows and the objective's manipulability term, per step k."""
    cs = tr.constraints
    n, N = tr.problem.robot.nq, tr.problem.N
    H_step = _step_hessian(tr)
    K = cs.n_stages
    slots = np.array([[min(max(k + j - 2, 0), N) for j in range(5)] for k in range(K)])
    Ys = ca.horzcat(*[ca.vec(q_all[:, slots[k]]) for k in range(K)])
    rows, cols = np.nonzero(tr.keep.T)
    n_g = int(lam_g.numel())
    E = ca.DM(
        ca.Sparsity.triplet(ROWS * K, n_g, (cols + ROWS * rows).tolist(), list(range(len(rows)))),
        1.0,
    )
    lam_stage = ca.reshape(E @ lam_g, ROWS, K)
    w1, w2 = cs.stage_parameters
    w_obj = ca.horzcat(0, ca.repmat(lam_f, 1, N), 0)  # m(q_k) enters J for k = 1..N
    blocks = H_step.map(K)(Ys, lam_stage, w_obj, w1, w2)
    offsets = [[q_offset[j] for j in sl] for sl in slots]
    return blocks, offsets, [n] * 5


def _slosh_blocks(
    tr: HorizonTranscription,
    q_all: ca.MX,
    s_all: ca.MX,
    q_offset: list[int],
    lam_g: ca.MX,
    slosh_hessian: str,
    scale: float,
    first_state: int,
    first_row: int,
) -> _Blocks:
    """One pendulum's rows (frequency times ``scale``; its states from ``first_state`` in x,
    its rows from ``first_row`` in g), per interval."""
    n, N = tr.problem.robot.nq, tr.problem.N
    H_sl = _slosh_interval_hessian(tr, slosh_hessian, scale)
    Y_sl, flags = slosh_inputs(N, q_all, s_all)
    lam_sl = ca.reshape(lam_g[first_row : first_row + SLOSH_ROWS * (N + 2)], SLOSH_ROWS, N + 2)
    blocks_sl = H_sl.map(N + 2)(Y_sl, lam_sl, flags)
    s_offset = [-1] + [first_state + 6 * (j - 1) for j in range(1, N + 3)]
    offsets_sl = [
        [q_offset[i] for i in sl[:4]] + [s_offset[sl[4]], s_offset[sl[5]]] for sl in slosh_slots(N)
    ]
    return blocks_sl, offsets_sl, [n] * 4 + [6, 6]


def _slosh_interval_hessian(
    tr: HorizonTranscription, slosh_hessian: str, scale: float = 1.0
) -> ca.Function:
    """Hessian of lam' rows(y) by the chain rule through z: J_z' H_z J_z + sum_i g_i
    hess(z_i): the pendulum's curvature is taken in 24 variables instead of 40."""
    y, flag, z_of_y, z, rows = slosh_pieces(tr.problem, scale)
    lam = ca.SX.sym("lam", SLOSH_ROWS)
    H_z, g_z = ca.hessian(ca.dot(lam, rows), z)
    if slosh_hessian == "gauss-newton":  # curvature of the surface/energy row only
        H_z = ca.hessian(lam[6] * rows[6], z)[0]
    outer = ca.Function("outer", [z, lam, flag], [H_z, g_z])
    g_sym = ca.SX.sym("g", 24)
    inner = ca.Function(
        "inner", [y, g_sym], [ca.hessian(ca.dot(g_sym, z_of_y), y)[0], ca.jacobian(z_of_y, y)]
    )
    Hz_y, gz_y = outer(z_of_y, lam, flag)
    hess_z, J_z = inner(y, gz_y)
    return ca.Function("slosh_hessian", [y, lam, flag], [J_z.T @ Hz_y @ J_z + hess_z])


def _regularization_hessian(tr: HorizonTranscription, n_x: int) -> ca.DM:
    """The regularization w_u ||U||^2 / N with U = D q + const: a constant Hessian."""
    n, N, dt = tr.problem.robot.nq, tr.problem.N, tr.problem.dt
    nq_var = n * N
    D = (
        ca.DM.eye(nq_var) / dt
        - ca.DM(
            ca.Sparsity.triplet(nq_var, nq_var, list(range(n, nq_var)), list(range(nq_var - n))),
            1.0,
        )
        / dt
    )
    reg = ca.DM(n_x, n_x)
    reg[:nq_var, :nq_var] = (2 * tr.velocity_weight / N) * (D.T @ D)
    return reg


def _scatter(blocks: ca.MX, offsets: list[list[int]], sizes: list[int], n_x: int) -> ca.MX:
    """Sum of S_k' H_k S_k: local Hessians H_k (side by side in ``blocks``) whose slot i holds
    the ``sizes[i]`` variables starting at global index ``offsets[k][i]`` (-1: constants)."""
    ny = sum(sizes)
    starts = np.cumsum([0, *sizes[:-1]])
    r, c = [], []
    for k, offs in enumerate(offsets):
        for start, size, off in zip(starts, sizes, offs, strict=True):
            if off >= 0:
                r.extend(k * ny + start + i for i in range(size))
                c.extend(off + i for i in range(size))
    S = ca.DM(ca.Sparsity.triplet(ny * len(offsets), n_x, r, c), 1.0)
    return S.T @ ca.diagcat(*ca.horzsplit(blocks, ny)) @ S
