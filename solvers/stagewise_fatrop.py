"""The stage-wise transcription of the horizon NLP for fatrop (``StagewiseNLP(solver="fatrop")``).

States x_k = (q_k, q_{k-1}, q_{k-2}, q_{k-3}) (the history rest-padded with q_0), controls
u_k = (q_{k+1} - q_k)/dt, linear dynamics x_{k+1} = (q_k + dt u_k, q_k, q_{k-1}, q_{k-2}).
Stage k = 1..N-1 holds the shared rows of constraint stage k-1 (window q_{k-3}..q_{k+1}, all in
(x_k, u_k)); stage N holds those of stages N-1, N and N+1 (the rest after arrival). Variables
in stage order x_0, u_0, x_1, .., x_N; in each stage the gap-closing constraint
x_{k+1} - F(x_k, u_k) first, then the stage's rows (stage 0: x_0 = its start value). The rows
are those of :meth:`StagewiseNLP.local_functions` (the shared ConstraintSet, same scale).

Because the dynamics are linear, this is a linear re-parametrization of the positional NLP:
Ipopt on it takes the same 24 iterations to the same point on A zeta = 0.3 (measured).
fatrop 1.1.8 (this CasADi wheel) does not converge on it: from the first iterations its
Riccati recursion reports an indefinite stage matrix and the inertia correction (lg(rg) 0..20)
shrinks the steps to crawling, also with ``convexify_strategy="eigen-clip"``, a convex
objective, scaled rows/objective, control scaling or a small ``mu_init``, where Ipopt needs
no correction at all. Kept so the measurement can be repeated (``bench_backends.py
--backends horizon,fatrop``).
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np


class FatropTranscription:
    """The fatrop NLP of a :class:`~ocp_slosh.solvers.stagewise.StagewiseNLP` planner."""

    def __init__(self, planner: Any) -> None:
        self.planner = planner
        prob = planner.problem
        self.n, self.N, self.dt = prob.robot.nq, prob.N, prob.dt
        self.nx, self.nu = 4 * self.n, self.n
        self._build(planner.local_functions()["rows"])

    def _build(self, rows_fun: ca.Function) -> None:
        pl, prob = self.planner, self.planner.problem
        n, N, dt, nx, nu = self.n, self.N, self.dt, self.nx, self.nu
        V = ca.MX.sym("V", (nx + nu) * N + nx)
        XU = ca.reshape(V[: (nx + nu) * N], nx + nu, N)
        X, U, xN = XU[:nx, :], XU[nx:, :], V[(nx + nu) * N :]
        q = [X[i * n : (i + 1) * n, :] for i in range(4)]  # q_k, q_{k-1}, q_{k-2}, q_{k-3}
        F = ca.vertcat(q[0] + dt * U, q[0], q[1], q[2])
        gap = ca.horzcat(X[:, 1:], xN) - F  # x_{k+1} - F(x_k, u_k)
        w1, w2 = pl.constraints.stage_parameters
        win = ca.vertcat(q[3], q[2], q[1], q[0], q[0] + dt * U)[:, 1:]  # q_{k-3}..q_{k+1}
        xf, R0 = np.reshape(prob.xf, (3, 1)), prob.R0
        G_mid = rows_fun.map(N - 1)(
            win, w1[:, : N - 1], w2[:, : N - 1], np.tile(xf, (1, N - 1)), np.tile(R0, (1, N - 1))
        )
        lo, hi = self._row_bounds()
        g, lbg, ubg = (
            [gap[:, 0], V[:nx] - np.tile(prob.q0, 4)],
            [np.zeros(2 * nx)],
            [np.zeros(2 * nx)],
        )
        keep = np.vstack([np.ones((nx, N - 1), bool), pl.keep[:, : N - 1]])
        sel = np.flatnonzero(keep.T.ravel())
        g.append(ca.vec(ca.vertcat(gap[:, 1:], G_mid))[sel.tolist()])
        lo_mid = np.vstack([np.zeros((nx, N - 1)), lo[:, : N - 1]]).T.ravel()[sel]
        hi_mid = np.vstack([np.zeros((nx, N - 1)), hi[:, : N - 1]]).T.ravel()[sel]
        lbg.append(lo_mid)
        ubg.append(hi_mid)
        qN = [xN[i * n : (i + 1) * n] for i in range(4)]
        for j, w in (
            (N - 1, [qN[3], qN[2], qN[1], qN[0], qN[0]]),
            (N, [qN[2], qN[1], qN[0], qN[0], qN[0]]),
            (N + 1, [qN[1], qN[0], qN[0], qN[0], qN[0]]),
        ):
            kj = np.flatnonzero(pl.keep[:, j])
            g.append(rows_fun(ca.vertcat(*w), w1[:, j], w2[:, j], xf, R0)[kj.tolist()])
            lbg.append(lo[kj, j])
            ubg.append(hi[kj, j])
        m = prob.robot.kinematics.manipulability
        w_m, w_u = 1.0 / (N * prob.m_max), prob.options["regularization"] / N
        f = -w_m * (ca.sum2(m.map(N - 1)(q[0][:, 1:])) + m(qN[0])) + w_u * ca.sumsqr(U)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        free = np.full(3 * n, np.inf)
        vmax = prob.robot.velocity_limit
        self._lbx = np.r_[
            np.tile(np.r_[prob.robot.lower, -free, -vmax], N), prob.robot.lower, -free
        ]
        self._ubx = np.r_[np.tile(np.r_[prob.robot.upper, free, vmax], N), prob.robot.upper, free]
        options = {
            "structure_detection": "auto",
            "equality": (self._lbg == self._ubg).tolist(),
            "expand": True,
            "print_time": False,
            "fatrop": {
                "print_level": pl.print_level,
                "tol": pl.tol,
                "mu_init": 1e-2,
                "max_iter": pl.limits["max_iter"],
                **pl.solver_options,
            },
        }
        self.nlp = {"x": V, "f": f, "g": ca.vertcat(*g)}
        self.ng = (
            [2 * nx - nx]
            + [int(c) for c in pl.keep[:, : N - 1].sum(axis=0)]
            + [int(pl.keep[:, N - 1 :].sum())]
        )
        self._solver = ca.nlpsol("stagewise_fatrop", "fatrop", self.nlp, options)
        pl.n_variables, pl.n_constraints = int(V.numel()), len(self._lbg)

    def _row_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (ROWS, K) of the scaled stage rows (NaN where a row is not kept)."""
        pl = self.planner
        lo = np.full(pl.keep.shape, np.nan)
        hi = np.full(pl.keep.shape, np.nan)
        lo.T[pl.keep.T], hi.T[pl.keep.T] = pl.lbg_rows, pl.ubg_rows
        return lo, hi

    def initial(self, q: np.ndarray) -> np.ndarray:
        """Stage-ordered start vector from joint positions q (N+1, n)."""
        qp = np.vstack([q[:1], q[:1], q[:1], q])  # q_{-3} .. q_N
        parts = []
        for k in range(self.N + 1):
            parts.append(np.concatenate([qp[k + 3], qp[k + 2], qp[k + 1], qp[k]]))
            if k < self.N:
                parts.append((q[k + 1] - q[k]) / self.dt)
        return np.concatenate(parts)

    def solve(self, q_init: np.ndarray) -> tuple[np.ndarray, dict[str, Any]]:
        sol = self._solver(
            x0=self.initial(q_init), lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg
        )
        v = np.asarray(sol["x"]).ravel()
        s = self.nx + self.nu
        q = np.array([v[k * s : k * s + self.n] for k in range(self.N + 1)])
        return q, self._solver.stats()


def build_fatrop(planner: Any) -> FatropTranscription:
    return FatropTranscription(planner)
