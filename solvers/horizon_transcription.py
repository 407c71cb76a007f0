"""What the horizon NLP is: decision variables, constraint rows with their bounds, objective.

Decision: the joint positions q_1..q_N (q_0 is the start; u_k = (q_{k+1} - q_k)/dt) and, with
the liquid model, the equivalent pendulum's states s_0..s_{N+1}. The shared constraint set of
:mod:`ocp_slosh.constraints` is imposed at every step: its stage Function is mapped over the
horizon, forward kinematics too. Objective: the shared objective J, to be maximized
(``manipulability=False``: the paper's reference, minimum-norm joint velocities only).
Nothing here knows the solver: :mod:`ocp_slosh.solvers.horizon` hands the transcription to
Ipopt, :mod:`ocp_slosh.solvers.horizon_hessian` differentiates it.

Equivalent forms (each tested against the exact set in ``tests/test_horizon.py``):

* the tilt and put-down cones are held in their smooth inner form
  (:meth:`~ocp_slosh.constraints.ConstraintSet.tilt_cone_rows`, the online QP's form too),
  which implies the exact cone;
* at zeta = 0 the acceleration rows are left out: with a zero-width velocity corridor they
  are implied by the velocity rows (the minimum-jerk replan reproduces itself step after step,
  so x_{k+2} - 2 x_{k+1} + x_k equals the acceleration corridor's centre), and as redundant
  equalities they would make the constraint Jacobian rank-deficient.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet
from ocp_slosh.liquid import interval_step_function, rotation_rate
from ocp_slosh.problem import Problem

#: scale of the (smooth-form) stage rows inside the NLP: velocity [m/s], acceleration * dt
#: [m/s], tilt (axis x specific force)/g, yaw [rad]
ROW_SCALE = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
FORM = "smooth"
ROWS = len(ROW_SCALE)
#: rows of one interval of the liquid model: 6 pendulum dynamics, 1 surface angle or energy
SLOSH_ROWS = 7


class HorizonTranscription:
    """The horizon NLP as CasADi expressions.

    Attributes: ``x`` (decision variables: vec(Q), then vec(S) with the liquid model),
    ``objective`` (J, to be maximized), ``g`` (constraint rows: the shared stage rows step by
    step, the joint velocities, with a joint-acceleration limit the velocity changes
    u_k - u_{k-1} [rad/s] (k = 0..N, from and to rest), then the liquid model's rows), their
    bounds ``lbx``, ``ubx``, ``lbg``, ``ubg``; ``keep`` and ``scale`` say which stage rows
    are in ``g`` and how they are scaled, ``n_base`` counts the rows before the liquid
    model's.

    ``slosh_bounds_deg``: None, or the liquid model with its bounds (surface angle during the
    motion, residual slosh amplitude after arrival) [deg]. ``frequency_scales``: one pendulum
    per scale of the first mode's frequency, each with its states and the same bounds (a plan
    robust to a wrong frequency); (1.0,): the nominal glass only.
    """

    def __init__(
        self,
        problem: Problem,
        constraints: ConstraintSet,
        manipulability: bool = True,
        slosh_bounds_deg: tuple[float, float] | None = None,
        frequency_scales: tuple[float, ...] = (1.0,),
    ) -> None:
        self.problem, self.constraints = problem, constraints
        self.frequency_scales = tuple(float(f) for f in frequency_scales)
        self.manipulability = manipulability
        self.slosh_model = slosh_bounds_deg is not None
        self.slosh_bounds_deg = slosh_bounds_deg
        n, N, dt = problem.robot.nq, problem.N, problem.dt
        Q = ca.MX.sym("Q", n, N)  # q_1 .. q_N
        q_all = ca.horzcat(ca.DM(problem.q0), Q)
        g_parts, lbg, ubg = self._stage_rows(q_all)
        U = (Q - ca.horzcat(ca.DM(problem.q0), Q[:, : N - 1])) / dt
        vmax = np.tile(problem.robot.velocity_limit, N)
        g_parts.append(ca.vec(U))
        lbg.append(-vmax)
        ubg.append(vmax)
        amax = problem.joint_acceleration_limit  # family 6: from rest and back to rest
        if amax is not None:
            rest = ca.DM.zeros(n, 1)
            dU = ca.horzcat(U, rest) - ca.horzcat(rest, U)  # u_k - u_{k-1}, k = 0..N
            g_parts.append(ca.vec(dU))
            lbg.append(-np.tile(amax * dt, N + 1))
            ubg.append(np.tile(amax * dt, N + 1))
        self.objective = self._objective(Q, U)
        variables = [ca.vec(Q)]
        lbx, ubx = [np.tile(problem.robot.lower, N)], [np.tile(problem.robot.upper, N)]
        self.n_base = int(sum(v.numel() for v in g_parts))
        for scale in self.frequency_scales if self.slosh_model else ():
            S = ca.MX.sym("S", 6, N + 2)  # this pendulum's states at t_0 .. t_{N+1}
            variables.append(ca.vec(S))
            lbx.append(np.full(6 * (N + 2), -np.inf))
            ubx.append(np.full(6 * (N + 2), np.inf))
            s_all = ca.horzcat(ca.DM(rest_state(problem)), S)
            g_sl, lo_sl, hi_sl = self._slosh_rows(q_all, s_all, scale)
            g_parts.append(g_sl)
            lbg.append(lo_sl)
            ubg.append(hi_sl)
        self.x = ca.vertcat(*variables)
        self.g = ca.vertcat(*g_parts)
        self.lbg, self.ubg = np.concatenate(lbg), np.concatenate(ubg)
        self.lbx, self.ubx = np.concatenate(lbx), np.concatenate(ubx)

    def _stage_rows(self, q_all: ca.MX) -> tuple[list[ca.MX], list[np.ndarray], list[np.ndarray]]:
        """The shared constraint set's finite, scaled stage rows (step by step), with bounds;
        sets ``keep`` and ``scale``."""
        prob, cs = self.problem, self.constraints
        N = prob.N
        P, R = prob.robot.kinematics.fk.map(N + 1)(q_all)  # (3, N+1), (3, 3 (N+1))
        K = cs.n_stages  # N+2: the last stage is the rest after arrival
        X = ca.horzcat(P[:, 0], P[:, 0], P, P[:, N], P[:, N], P[:, N])  # rest-padded (3, N+6)
        windows = ConstraintSet.stage_windows(X, K)
        R_stages = ca.horzcat(R, R[:, 3 * N :])
        w1, w2 = cs.stage_parameters
        G = cs.stage_function(FORM).map(K)(windows, R_stages, w1, w2)  # (rows, N+2)
        lo, hi = cs.bounds_for(FORM)
        scale = ROW_SCALE.copy()
        if cs.zeta > 0:  # at zeta = 0 the acceleration rows repeat the velocity rows
            scale[3:6] = prob.dt
        keep = (np.isfinite(lo) | np.isfinite(hi)) & (scale[:, None] > 0)
        rows, cols = np.nonzero(keep.T)  # order: step by step
        idx = (cols + ROWS * rows).tolist()  # column-major index into G
        self.keep, self.scale = keep, scale
        return (
            [ca.vec(G)[idx] * ca.DM(scale[cols])],
            [lo.T[keep.T] * scale[cols]],
            [hi.T[keep.T] * scale[cols]],
        )

    def _objective(self, Q: ca.MX, U: ca.MX) -> ca.MX:
        """J: mean normalized manipulability (if included) minus the weighted mean ||u||^2."""
        prob, N = self.problem, self.problem.N
        m = prob.robot.kinematics.manipulability.map(N)(Q)
        J = -self.velocity_weight * ca.sumsqr(U) / N
        if self.manipulability:
            J = J + ca.sum2(m) / (N * prob.m_max)
        return J

    @property
    def velocity_weight(self) -> float:
        """Weight of mean ||u||^2 in the NLP's objective: the shared regularization, or 1 for
        the minimum-norm reference (``manipulability=False``)."""
        return self.problem.options["regularization"] if self.manipulability else 1.0

    # ------------------------------------------------------------------ liquid model
    def _slosh_rows(
        self, q_all: ca.MX, s_all: ca.MX, scale: float = 1.0
    ) -> tuple[ca.MX, np.ndarray, np.ndarray]:
        """Pendulum dynamics (equalities), surface-angle bound, residual-energy bound."""
        N = self.problem.N
        y, flag, z_of_y, z, rows_of_z = slosh_pieces(self.problem, scale)
        f = ca.Function("slosh_rows", [y, flag], [ca.substitute(rows_of_z, z, z_of_y)])
        Y, flags = slosh_inputs(N, q_all, s_all)
        G = f.map(N + 2)(Y, flags)
        lo, hi = slosh_bounds(N, *self.slosh_bounds_deg)  # (N+2, rows): interval by interval
        return ca.vec(G), lo.ravel(), hi.ravel()


def rest_state(problem: Problem) -> np.ndarray:
    """Pendulum at rest in the upright start container: r = -z_0, rdot = 0."""
    return np.concatenate([-problem.R0[:, 2], np.zeros(3)])


def slosh_slots(N: int) -> np.ndarray:
    """Per interval j = 0..N+1 (the state at t_j from the one at t_{j-1}): the indices of
    q_{j-2}..q_{j+1} in q_all (clipped to the motion) and of the states in s_all."""
    return np.array(
        [[min(max(j + i - 2, 0), N) for i in range(4)] + [j, j + 1] for j in range(N + 2)]
    )


def pendulum_params(problem: Problem, scale: float = 1.0) -> np.ndarray:
    """(l, zeta, omega) of the problem's glass with its first mode's frequency times ``scale``
    (gravity unchanged: l = g / omega^2)."""
    c = problem.container
    omega = scale * c.natural_frequency
    return np.array([c.g / omega**2, c.damping, omega])


def slosh_pieces(
    problem: Problem,
    scale: float = 1.0,
    params: ca.SX | None = None,
    pivot_offset: ca.SX | None = None,
) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
    """Local rows of one interval j of the liquid model, through an intermediate z (the
    pendulum's frequency times ``scale``).

    The rows are an SX function of (y = [q_{j-2}, q_{j-1}, q_j, q_{j+1}, s_{j-1}, s_j], flag):
    s_j - Phi(s_{j-1}, a_{j-1}, a_j, w) (6), then, for j <= N (flag 1), 1 + r_j . z_j (the
    surface angle relative to the container, as 1 - cos) or, for j = N+1 (flag 0), the
    residual energy of the liquid E/(g l) = |rdot|^2/(2 w1^2) + 1 + r_z plus the container's
    final tilt 1 - z_z (see :func:`slosh_bounds`: together they bound the surface angle
    relative to the glass at rest, which is what ``evaluate`` reports as residual). Returned as
    (y, flag, z_of_y, z, rows): the rows are a function of z = (s_{j-1}, s_j, a_{j-1}, a_j, w,
    axis_j) (24) only, and z of y only. ``params`` (l, zeta, omega) and ``pivot_offset`` [m]:
    symbols to leave the glass as inputs (default: the problem's, omega times ``scale``).
    """
    kin = problem.robot.kinematics
    n, dt = problem.robot.nq, problem.dt
    y = ca.SX.sym("y", 4 * n + 12)
    flag = ca.SX.sym("flag")
    qs = [y[i * n : (i + 1) * n] for i in range(4)]
    d = problem.container.pivot_offset if pivot_offset is None else pivot_offset  # on the axis
    pos = [kin.fk(qi)[0] + d * kin.fk(qi)[1][:, 2] for qi in qs]  # pivot positions
    R_prev, R_new = kin.fk(qs[1])[1], kin.fk(qs[2])[1]
    z_of_y = ca.vertcat(
        y[4 * n :],  # s_{j-1}, s_j
        (pos[2] - 2 * pos[1] + pos[0]) / dt**2,  # a_{j-1}
        (pos[3] - 2 * pos[2] + pos[1]) / dt**2,  # a_j
        rotation_rate(R_prev, R_new, dt),
        R_new[:, 2],
    )
    z = ca.SX.sym("z", 24)
    params = ca.DM(pendulum_params(problem, scale)) if params is None else params
    phi = interval_step_function(dt)(z[0:6], z[12:15], z[15:18], z[18:21], params)
    rows = ca.vertcat(z[6:12] - phi, slosh_row(z[6:9], z[9:12], z[21:24], flag, params[2]))
    return y, flag, z_of_y, z, rows


def slosh_row(r: Any, rdot: Any, axis: Any, flag: Any, omega: Any) -> Any:
    """The liquid's bound row of one interval, for the pendulum's unit vector ``r`` and its
    rate ``rdot`` (world) and the glass axis ``axis``: with ``flag`` 1, 1 + r . axis (1 - cos
    of the surface angle relative to the glass); with ``flag`` 0, the residual energy
    |rdot|^2 / (2 omega^2) + 1 + r_z plus the glass's tilt 1 - axis_z (bounded as in
    :func:`slosh_bounds`). Shared by the horizon NLP and the MPC's window."""
    surface = 1 + ca.dot(r, axis)
    energy = ca.sumsqr(rdot) / (2 * omega**2) + 1 + r[2]
    final_tilt = 1 - axis[2]  # the glass at rest: 1 - cos(its axis from the vertical)
    return flag * surface + (1 - flag) * (energy + final_tilt)


def slosh_bounds(N: int, motion_deg: float, residual_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (N+2, 7) of one pendulum's rows, interval by interval: dynamics = 0,
    1 - cos(surface angle) <= the motion bound (j <= N), and after arrival (j = N+1)
    E + T <= 2 (1 - cos(b / 2)) for the residual bound b, with E = 1 - cos(A) the residual
    energy as the liquid's amplitude A about the vertical and T = 1 - cos(d) the glass's
    final tilt d. The surface angle relative to the glass at rest is at most A + d, and since
    1 - cos is convex, E + T >= 2 (1 - cos((A + d) / 2)): the row implies A + d <= b.

    (Before: E <= 1 - cos(b), which ignores the tilt. A's slosh-aware plan at b = 0.15 deg
    kept its glass 0.41 deg from upright, and ``evaluate`` measured 0.56 deg after arrival.)"""
    lo = np.zeros((N + 2, SLOSH_ROWS))
    hi = np.zeros((N + 2, SLOSH_ROWS))
    lo[:, 6] = -np.inf
    hi[: N + 1, 6], hi[N + 1, 6] = slosh_row_limits(motion_deg, residual_deg)
    return lo, hi


def slosh_row_limits(motion_deg: float, residual_deg: float) -> tuple[float, float]:
    """Upper bounds of the surface-angle row (1 - cos of the bound) and of the residual row
    (2 (1 - cos(b / 2)), see :func:`slosh_bounds`) for bounds in degrees."""
    return 1 - np.cos(np.radians(motion_deg)), 2 * (1 - np.cos(np.radians(residual_deg) / 2))


def slosh_flags(N: int) -> np.ndarray:
    """(1, N+2): 1 where an interval's bound is the surface angle, 0 for the residual energy."""
    return np.array([[1.0] * (N + 1) + [0.0]])


def slosh_inputs(N: int, q_all: ca.MX, s_all: ca.MX) -> tuple[ca.MX, np.ndarray]:
    """The inputs y of every interval's local rows (side by side) and their flags."""
    Y = ca.horzcat(
        *[
            ca.vertcat(*[q_all[:, i] for i in sl[:4]], s_all[:, sl[4]], s_all[:, sl[5]])
            for sl in slosh_slots(N)
        ]
    )
    return Y, slosh_flags(N)
