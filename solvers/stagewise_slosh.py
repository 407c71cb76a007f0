"""The liquid model as a local family of :class:`~ocp_slosh.solvers.stagewise.StagewiseNLP`.

The same rows as the slosh-aware horizon NLP (:mod:`ocp_slosh.solvers.horizon_transcription`,
``slosh_pieces``): per interval j = 0..N+1 and per pendulum (one per frequency scale), the
pendulum's dynamics s_j - Phi(s_{j-1}, a_{j-1}, a_j, w) = 0 (6 equalities, the exact
discretization of :func:`~ocp_slosh.liquid.simulate_slosh`) and one bound: the surface angle
relative to the container during the motion (j <= N), the residual energy as an equivalent
amplitude after arrival (j = N+1). Each interval depends on the window
y = (q_{j-2}, q_{j-1}, q_j, q_{j+1}, s_{j-1}, s_j) only, so its rows, their Jacobian and the
Hessian of their Lagrangian term are small Functions of y, compiled once and mapped over the
horizon like the stage rows.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from ocp_slosh.problem import Problem

from .horizon_transcription import (
    SLOSH_ROWS,
    pendulum_params,
    slosh_flags,
    slosh_pieces,
    slosh_slots,
)
from .sparse_assembly import nonzeros


def slosh_local_functions(problem: Problem) -> dict[str, ca.Function]:
    """Rows, rows with their Jacobian in y, and the Hessian of lam' rows (upper triangle) of
    one interval of the liquid's pendulum. Inputs after the window y (and lam): the flag
    (surface angle or residual energy), the pendulum's (l, zeta, omega) and the pivot offset
    [m], so that one compiled library serves every glass and frequency scale at a dt.

    The derivatives go through the intermediate z (the pendulum's states, the pivot's
    accelerations, the angular velocity, the axis; see ``slosh_pieces``): J_y = J_z(rows) J_y(z)
    and H_y = J_y(z)' H_z(lam' rows) J_y(z) + H_y(mu' z), mu = J_z(rows)' lam. Differentiating
    the composition directly gives an 11 MB C file for the Hessian (the RK4 interval map's
    curvature crossed with four forward kinematics); split, it is 5 MB.
    """
    pend, d = ca.SX.sym("pendulum", 3), ca.SX.sym("pivot_offset")
    y, flag, z_of_y, z, rows_of_z = slosh_pieces(problem, params=pend, pivot_offset=d)
    lam = ca.SX.sym("lam", SLOSH_ROWS)
    mu = ca.SX.sym("mu", z.numel())
    in_z = ca.Function(
        "sl_z",
        [z, flag, lam, pend],
        [
            rows_of_z,
            ca.jacobian(rows_of_z, z),
            ca.hessian(ca.dot(lam, rows_of_z), z)[0],
        ],
    )
    in_y = ca.Function(
        "sl_y",
        [y, mu, d],
        [z_of_y, ca.jacobian(z_of_y, y), ca.hessian(ca.dot(mu, z_of_y), y)[0]],
    )
    zv, Jzy, _ = in_y(y, ca.DM.zeros(z.numel()), d)
    rows, Jrz, _ = in_z(zv, flag, ca.DM.zeros(SLOSH_ROWS), pend)
    J = Jrz @ Jzy
    _, Jrz_l, Hz = in_z(zv, flag, lam, pend)
    _, _, Hmu = in_y(y, Jrz_l.T @ lam, d)
    H = ca.triu(Jzy.T @ Hz @ Jzy + Hmu)
    glass = [flag, pend, d]
    return {
        "rows": ca.Function("sl_rows", [y, *glass], [rows]),
        "jac": ca.Function("sl_jac", [y, *glass], [rows, nonzeros(J)]),
        "hess": ca.Function("sl_hess", [y, lam, *glass], [nonzeros(H)]),
        "_sparsity": ca.Function("sl_sp", [y, lam, *glass], [J, H]),
    }


def slosh_parameters(problem: Problem, scale: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pendulum family's inputs after the window, one column per interval: the flags, the
    pendulum (l, zeta, omega) with its frequency times ``scale``, the pivot offset [m]."""
    N = problem.N
    pend = np.tile(pendulum_params(problem, scale)[:, None], (1, N + 2))
    return slosh_flags(N), pend, np.full((1, N + 2), problem.container.pivot_offset)


def slosh_input_table(N: int, n: int, q_index, s_index) -> np.ndarray:
    """(N+2, 4 n + 12): for interval j, the index of every entry of its window y in the
    planner's vector z of constants and variables; ``q_index(slot)`` and ``s_index(column)``
    give the first index of joint slot ``slot`` (0..N) and of the state column of s_all =
    [rest, s_0 .. s_{N+1}]."""
    table = []
    for sl in slosh_slots(N):
        q_part = [q_index(s) + np.arange(n) for s in sl[:4]]
        s_part = [s_index(c) + np.arange(6) for c in sl[4:]]
        table.append(np.concatenate(q_part + s_part))
    return np.array(table)
