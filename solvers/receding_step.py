"""The receding QP's step, built once as CasADi expressions in named parts.

1. :mod:`ocp_slosh.solvers.step_layout`: the step's parameter vector ``p`` by name.
2. :func:`linearized_step_model`: the container pose at t_{k+1} linear in the command u.
3. :func:`step_rows`: the rows the step takes from the shared constraint set
   (:class:`~ocp_slosh.constraints.ConstraintSet`) and their half-widths.
4. :func:`assemble_qp`: the QP (objective, rows with slacks, the command's joint box).
5. :func:`fused_step_function`: one MX Function calling the QP data and the QP solver and
   updating the state, so a control step is one CasADi call.

Units: SI (m, s, rad); world frame, z up. See :mod:`ocp_slosh.solvers.receding` for the
method and its options.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

import casadi as ca

from ocp_slosh.constraints import ConstraintSet
from ocp_slosh.liquid import rotation_rate
from ocp_slosh.problem import Problem

from .step_layout import StepLayout, StepParameters

SLACK_WEIGHT = 1e6  # penalty on the squared slack of each row (rows in m/s, m/s^2, rad)
#: half-width of a row that is switched off (rows are O(1) at most)
INACTIVE = 1e3


@dataclass(frozen=True)
class StepOptions:
    """The options that shape the step's expressions (see ``RecedingQP``)."""

    gradient: str
    linearize: str
    manipulability: bool
    tilt: str
    tilt_acceleration: str
    free_yaw: bool
    cone_fraction: float
    acceleration_smoothing: float

    @property
    def n_rows(self) -> int:
        """Rows: velocity (3), acceleration (3), tilt cone (2), put-down cone (2), yaw (0/1)."""
        return 3 + 3 + 2 + 2 + (0 if self.free_yaw else 1)


@dataclass
class StepModel:
    """Container pose at t_{k+1} as a function of the command u (linearized at q_bar)."""

    x_meas: Any  #: fk(q) position at t_k [m]
    R_k: Any  #: fk(q) rotation at t_k
    u_lin: Any  #: the command the model is linearized at (u_{k-1} or 0) [rad/s]
    q_bar: Any  #: q + dt u_lin [rad]
    p_bar: Any  #: fk(q_bar) position [m]
    J: Any  #: Jacobian at q_bar (6 x n, linear rows first)
    x_next: Any  #: x_{k+1}(u) [m]
    R_next: Any  #: R_{k+1}(u)
    history: list[Any]  #: [x_{k-3}, x_{k-2}, x_{k-1}, x_k] used by the corridor [m]


def linearized_step_model(problem: Problem, s: StepParameters, u: Any, linearize: str) -> StepModel:
    """x_{k+1}(u) = p(q_bar) + dt J_v (u - u_lin), R_{k+1}(u) = (I + dt [J_w (u - u_lin)]x)
    R(q_bar), with q_bar = q + dt u_lin and u_lin = u_{k-1} ("predicted") or 0 ("measured")."""
    kin, dt, n = problem.robot.kinematics, problem.dt, problem.robot.nq
    x_meas, R_k = kin.fk(s.q)
    u_lin = s.u_prev if linearize == "predicted" else ca.DM.zeros(n)
    q_bar = s.q + dt * u_lin
    p_bar, R_bar = kin.fk(q_bar)
    J = kin.jacobian(q_bar)
    du = u - u_lin
    hist = s.history
    x_k = s.measured * x_meas + (1 - s.measured) * hist[:, 3]
    return StepModel(
        x_meas=x_meas,
        R_k=R_k,
        u_lin=u_lin,
        q_bar=q_bar,
        p_bar=p_bar,
        J=J,
        x_next=p_bar + dt * (J[0:3, :] @ du),
        R_next=R_bar + dt * (ca.skew(J[3:6, :] @ du) @ R_bar),
        history=[hist[:, 0], hist[:, 1], hist[:, 2], x_k],
    )


@dataclass
class StepRows:
    """The step's rows r(u) (exact in u) with their half-widths: held as |r| <= half."""

    rows: Any
    tilt_half: Any  #: the tilt cone's half-width (depends on u through the target)
    put_down_half: Any
    a_prev: Any  #: a_{k-1} [m/s^2] (drives the observer)
    w_prev: Any  #: container rate over [t_{k-1}, t_k] [rad/s]


def tilt_force(
    cs: ConstraintSet, s: StepParameters, m: StepModel, opts: StepOptions, pendulum: Any
) -> tuple[Any, Any, Any]:
    """The specific force the container axis must follow at t_{k+1} [m/s^2], with a_{k-1}
    and the container's rate over [t_{k-1}, t_k] (the observer's inputs)."""
    dt = cs.grid.dt
    x_km2, x_km1, x_k = m.history[1:]
    hist_k = [x_km2, x_km1, x_k]
    a_next = cs.acceleration_centre(s.w1, s.w2, hist_k)  # predicted a_{k+1}, independent of u
    a_prev = (x_k - 2 * x_km1 + x_km2) / dt**2
    w_prev = rotation_rate(s.R_prev, m.R_k, dt)
    if opts.tilt == "dynamic":
        # the equivalent pendulum runs as an observer: from t_{k-1} over two intervals,
        # driven by the corridor's centre, it predicts the surface normal at t_{k+1}; it is
        # pivoted at the surface centre (the history holds container origins, not pivots),
        # so it does not see the slosh that tilting itself excites (Container.pivot_offset)
        liquid = ca.DM(cs.problem.container.pendulum_params)
        a_k_centre = (cs.velocity_centre(s.w1, hist_k) - 2 * x_k + x_km1) / dt**2
        s_k = pendulum(s.observer, a_prev, a_k_centre, w_prev, liquid)
        s_next = pendulum(s_k, a_k_centre, a_next, w_prev, liquid)
        return -cs.g * s_next[0:3], a_prev, w_prev  # along the surface normal -r
    if opts.tilt_acceleration == "commanded":
        return cs.specific_force((m.x_next - 2 * x_k + x_km1) / dt**2), a_prev, w_prev
    return cs.specific_force(a_next), a_prev, w_prev


def step_rows(
    cs: ConstraintSet, s: StepParameters, m: StepModel, opts: StepOptions, pendulum: Any
) -> StepRows:
    """Velocity corridor (step k), acceleration corridor (step k-1, it involves x_{k+1}),
    tilt cone at t_{k+1}, put-down cone, yaw band; acceleration rows scaled by dt (to m/s)
    to weigh like the velocity rows."""
    dt = cs.grid.dt
    x_km3, x_km2, x_km1, x_k = m.history
    rows = [
        cs.velocity_residual(s.w1, [x_km2, x_km1, x_k], m.x_next),
        dt * cs.acceleration_residual(s.w1_prev, s.w2_prev, [x_km3, x_km2, x_km1], x_k, m.x_next),
    ]
    force, a_prev, w_prev = tilt_force(cs, s, m, opts, pendulum)
    tilt_rows, tilt_half = cs.tilt_cone_rows(m.R_next[:, 2], force)
    put_down_rows, put_down_half = cs.tilt_cone_rows(m.R_next[:, 2], cs.rest_force())
    rows += [tilt_rows, put_down_rows]
    if not opts.free_yaw:
        rows.append(cs.yaw_residual(m.R_next))
    return StepRows(ca.vertcat(*rows), tilt_half, put_down_half, a_prev, w_prev)


@dataclass
class StepQP:
    """min 1/2 z'Hz + g'z s.t. lba <= A z <= uba, lbx <= z <= ubx; z = (u, slacks)."""

    H: Any
    g: Any
    A: Any
    lba: Any
    uba: Any
    lbx: Any
    ubx: Any


def _half_widths(
    cs: ConstraintSet, s: StepParameters, r: StepRows, opts: StepOptions, tilt_half: Any
) -> Any:
    dt, nr = cs.grid.dt, opts.n_rows
    half_v, half_a, put_down = s.bounds[0], s.bounds[1], s.bounds[3]
    f = opts.cone_fraction  # of the cones' half-widths that the step may use
    if opts.tilt == "dynamic":
        # the axis follows the liquid, which still moves at arrival: putting the glass
        # down upright in one greedy step would excite it (measured: 0.74 deg at t_f
        # instead of 0.3), so this mode leaves the put-down to the status (put_down)
        put_down = 0.0
    half_put_down = put_down * f * r.put_down_half + (1 - put_down) * INACTIVE
    return ca.vertcat(
        half_v * ca.DM.ones(3),
        dt * half_a * ca.DM.ones(3),
        f * tilt_half * ca.DM.ones(2),
        half_put_down * ca.DM.ones(2),
        f * cs.yaw_tolerance * ca.DM.ones(nr - 10),
    )


def assemble_qp(
    problem: Problem,
    cs: ConstraintSet,
    s: StepParameters,
    m: StepModel,
    r: StepRows,
    u: Any,
    opts: StepOptions,
) -> StepQP:
    """The step's QP: rows linearized at u = u_{k-1} (affine in u except tilt and yaw), one
    slack per row with weight ``SLACK_WEIGHT``; objective: maximize m(q_bar)/m_max +
    grad.(dt (u - u_lin))/m_max - w_u ||u||^2 (or minimum norm without manipulability),
    plus the acceleration smoothing term; the command's joint box inside the velocity limits
    (a joint past its limit returns towards the box at no more than its velocity limit)."""
    robot, dt, n, nr = problem.robot, problem.dt, problem.robot.nq, opts.n_rows
    A_u = ca.substitute(ca.jacobian(r.rows, u), u, s.u_prev)
    b = ca.substitute(r.rows, u, s.u_prev) - A_u @ s.u_prev  # r(u) ~ A_u u + b
    half = _half_widths(cs, s, r, opts, ca.substitute(r.tilt_half, u, s.u_prev))
    w_u = problem.options["regularization"]
    if opts.manipulability:
        grad = robot.kinematics.gradient(opts.gradient)(m.q_bar)
        g_u, h_u = -dt * grad / problem.m_max, 2 * w_u
    else:
        g_u, h_u = ca.DM.zeros(n), 2.0  # minimum-norm tracking
    # departure of a_k from the centre of step k-1's acceleration corridor, which is the
    # error of step k-1's tilt prediction: penalized so that the greedy step does not ride
    # the corridor's edge (the horizon NLP pays for it through the tilt constraint)
    A_acc, b_acc = A_u[3:6, :] / dt, b[3:6] / dt  # [m/s^2]
    w_s = opts.acceleration_smoothing * s.bounds[2]
    H_u = h_u * ca.DM.eye(n) + 2 * w_s * (A_acc.T @ A_acc)
    g_u = g_u + 2 * w_s * (A_acc.T @ b_acc)
    vmax = robot.velocity_limit
    ubu = ca.fmin(vmax, ca.fmax(-vmax, (robot.upper - s.q) / dt))
    lbu = ca.fmin(ca.fmax(-vmax, ca.fmin(vmax, (robot.lower - s.q) / dt)), ubu)
    free = ca.inf * ca.DM.ones(nr)
    return StepQP(
        H=ca.diagcat(H_u, 2 * SLACK_WEIGHT * ca.DM.eye(nr)),
        g=ca.vertcat(g_u, ca.DM.zeros(nr)),
        A=ca.horzcat(A_u, ca.DM.eye(nr)),
        lba=-half - b,
        uba=half - b,
        lbx=ca.vertcat(lbu, -free),
        ubx=ca.vertcat(ubu, free),
    )


#: outputs of the QP data Function beyond the QP itself, used by the fused step
DATA_EXTRAS = ("x_meas", "R_k", "p_bar", "Jv", "x_k", "x_km1", "a_prev", "w_prev")


def qp_data_function(
    problem: Problem, cs: ConstraintSet, layout: StepLayout, opts: StepOptions, pendulum: Any
) -> ca.Function:
    """SX Function ``qp_data(q, u_prev, history, ..., R_prev) -> (H, g, A, lba, uba, lbx,
    ubx, x_meas, R_k, p_bar, Jv, x_k, x_km1, a_prev, w_prev)``: the step's QP for the state."""
    s = layout.symbols()
    u = ca.SX.sym("u", problem.robot.nq)
    m = linearized_step_model(problem, s, u, opts.linearize)
    r = step_rows(cs, s, m, opts, pendulum)
    qp = assemble_qp(problem, cs, s, m, r, u, opts)
    extras = [m.x_meas, m.R_k, m.p_bar, m.J[0:3, :], m.history[3], m.history[2]]
    outputs = [getattr(qp, f.name) for f in fields(qp)] + extras + [r.a_prev, r.w_prev]
    names = [f.name for f in fields(qp)] + list(DATA_EXTRAS)
    return ca.Function(
        "qp_data",
        s.parts(),
        outputs,
        list(layout.shapes),
        names,
        {"cse": True},  # common subexpressions: ~15 % fewer VM instructions
    )


def fused_step_function(
    problem: Problem,
    layout: StepLayout,
    qp_data: ca.Function,
    qp: ca.Function,
    opts: StepOptions,
    pendulum: Any,
) -> ca.Function:
    """``receding_step(p, z0, lam_x0, lam_a0) -> (z, lam_x, lam_a, x_k, R_k, x_next,
    observer, u)``: QP data, the QP solve (warm-started) and the state update in one MX
    Function; ``u`` is the solution clipped to its joint box (solvers meet bounds only to
    their tolerance), ``x_k`` the measured fk(q) position, ``x_next`` the model's x_{k+1},
    ``observer`` the pendulum at t_k."""
    n, nr, dt = problem.robot.nq, opts.n_rows, problem.dt
    nz = n + nr
    p = ca.MX.sym("p", layout.size)
    s = layout.split(p)
    z0, lam_x0, lam_a0 = ca.MX.sym("z0", nz), ca.MX.sym("lam_x0", nz), ca.MX.sym("lam_a0", nr)
    d = dict(zip(qp_data.name_out(), qp_data(*s.parts()), strict=True))
    sol = qp(
        **{k: d[k] for k in ("lba", "uba", "lbx", "ubx")},
        h=d["H"],
        g=d["g"],
        a=d["A"],
        x0=z0,
        lam_x0=lam_x0,
        lam_a0=lam_a0,
    )
    z = sol["x"]
    u_lin = s.u_prev if opts.linearize == "predicted" else ca.MX.zeros(n)
    x_model = d["p_bar"] + dt * (d["Jv"] @ (z[:n] - u_lin))  # predicted x_{k+1}
    if opts.tilt == "dynamic":  # observer over [t_{k-1}, t_k] with the commanded a_k
        a_k = (x_model - 2 * d["x_k"] + d["x_km1"]) / dt**2
        liquid = ca.DM(problem.container.pendulum_params)
        observer = pendulum(s.observer, d["a_prev"], a_k, d["w_prev"], liquid)
    else:  # no observer needed: pass its state through (saves ~9 us per step)
        observer = s.observer
    u = ca.fmin(ca.fmax(z[:n], d["lbx"][:n]), d["ubx"][:n])
    return ca.Function(
        "receding_step",
        [p, z0, lam_x0, lam_a0],
        [
            z,
            sol["lam_x"],
            sol["lam_a"],
            d["x_meas"],
            ca.reshape(d["R_k"], 9, 1),
            x_model,
            observer,
            u,
        ],
        ["p", "z0", "lam_x0", "lam_a0"],
        ["z", "lam_x", "lam_a", "x_k", "R_k", "x_next", "observer", "u"],
    )
