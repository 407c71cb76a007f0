"""The MPC's window: the shared objective and constraint set over the next H control steps,
as one SX Function that returns the QP of a real-time iteration (issue 14).

Decision: the joint velocities u_k .. u_{k+H-1} on a node basis (``schedule``): one node per
step for the first ``fine`` steps, then one node every ``block`` steps, u linear between
nodes (joint accelerations piecewise constant, so the acceleration and tilt rows stay
meaningful, unlike a held u). q_{k+h} = q_k + dt (u_k + .. + u_{k+h-1}) from the measured q_k.

Rows: the shared stage rows (:meth:`~ocp_slosh.constraints.ConstraintSet.stage_function`,
smooth form, the offline NLP's) of stages j = k-1 .. k+H on the window of positions
[x_{j-2} .. x_{j+2}]: the history x_{k-3} .. x_k fixed (what was commanded), x_{k+1} ..
x_{k+H} from the planned joints, padded with x_{k+H} beyond the window (exact once the
window reaches t_f: the steps after t_f are frozen at u = 0, so the padded stages are the
rest after arrival, the put-down stage). Every row of the first ``fine`` + 2 stages, then one
stage every ``block`` steps. Rows whose positions lie beyond the window are switched off by
their bounds (:class:`WindowNumbers`). Joint limits on the objective's samples. With the
problem's joint-acceleration limit (family 6), the window's velocity changes from the
previous command and back to rest after t_f, as rows of their own (a fifth slack family).

With ``slosh_model`` (:func:`liquid_expressions`): the liquid's equivalent pendulum, from
the observer's state s_{k-2} stepped to s_{k-1} along the measured (estimated) motion, then
through the window's planned pivot motion, with the slosh-aware NLP's rows (surface angle
relative to the glass while moving, the residual bound after arrival) as one more slack
family.

QP of one iteration at the guess v_bar (variables dv and one slack per row family, the
family's L-infinity violation, with a large penalty): the rows and the manipulability
linearized at v_bar (exact AD), the Hessian 2 w_u B'B + 2 rho I (the regularization of u
and a proximal term that keeps the step where the linearization holds).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet
from ocp_slosh.problem import Problem

#: rows of the smooth stage function: velocity 0:3, acceleration 3:6, tilt 6:10, yaw 10
N_ROWS = 11
#: the slack of each family covers these rows
FAMILIES = {
    "velocity": range(0, 3),
    "acceleration": range(3, 6),
    "tilt": range(6, 10),
    "yaw": (10,),
}
SLACK_QUADRATIC, SLACK_LINEAR = 1e6, 1e3
#: the liquid family's slack weights (rows in units of a 1 deg cone, see SLOSH_ROW_SCALE).
#: Measured on A zeta=0.3 with noise 1e-3 rad and one step of latency (the real-time
#: configuration, gain 0.01, seeds 0-5), peak / residual slosh at worst: with the other
#: families' 1e6 / 1e3, 0.52 / 0.59 deg on one seed (the windows force the residual row at
#: the end with 0.7 rad/s command jumps); 1e4 / 1e2, 0.32 / 0.39 deg; 1e3 / 3e1, 0.36 /
#: 0.35 deg; without the liquid in the window, 0.45 / 0.47 deg
LIQUID_SLACK_QUADRATIC, LIQUID_SLACK_LINEAR = 1e4, 1e2
#: the liquid rows (1 - cos of an angle) are divided by 1 - cos(1 deg), so that their slack
#: is in units of a 1 deg cone, as large as the other families' slacks in their SI units
SLOSH_ROW_SCALE = 1.0 - np.cos(np.radians(1.0))
#: liquid input of the window: s_{k-2} (6), pivots p_{k-3}..p_k (3 x 4), R_{k-2}, R_{k-1} (9 x 2)
LIQUID_SIZE = 6 + 12 + 18
#: RK4 steps per second of the window's pendulum model for the QP's derivatives (one per
#: 10 ms step; the values are simulate_slosh's integration, see liquid_expressions)
MODEL_RATE = 100.0


@dataclass(frozen=True)
class Schedule:
    """Where the window has decisions (nodes), rows (stages) and objective samples.

    ``nodes``: step offsets h of u's nodes (0 = the command); ``stages``: offsets i of the
    stages j = k - 1 + i with rows; ``samples``: offsets h >= 1 of the q_{k+h} in the
    objective and the joint limits; ``basis``: (H, nodes) linear interpolation."""

    horizon: int
    fine: int
    block: int
    nodes: tuple[int, ...]
    stages: tuple[int, ...]
    samples: tuple[int, ...]
    basis: np.ndarray

    @classmethod
    def make(cls, horizon: int, fine: int, block: int) -> Schedule:
        H, f, M = int(horizon), min(int(fine), int(horizon)), max(int(block), 1)
        nodes = list(range(f))
        while nodes[-1] < H - 1:
            nodes.append(min(nodes[-1] + M, H - 1))
        stages = sorted(set(range(min(f + 2, H + 2))) | set(range(f + 1, H + 2, M)) | {H, H + 1})
        samples = sorted(set(range(1, f + 1)) | set(range(f, H + 1, M)[1:]) | {H})
        basis = np.zeros((H, len(nodes)))
        for h in range(H):
            b = np.searchsorted(nodes, h, side="right") - 1
            if b == len(nodes) - 1:
                basis[h, b] = 1.0
            else:
                s = (h - nodes[b]) / (nodes[b + 1] - nodes[b])
                basis[h, b], basis[h, b + 1] = 1 - s, s
        return cls(H, f, M, tuple(nodes), tuple(stages), tuple(samples), basis)

    def sample_weights(self, steps_left: int) -> np.ndarray:
        """Fine steps each sample stands for, counting only q_{k+h} with h <= steps_left."""
        prev, out = 0, []
        for h in self.samples:
            out.append(sum(1 for s in range(prev + 1, h + 1) if s <= steps_left))
            prev = h
        return np.array(out, dtype=float)


@dataclass
class WindowSymbols:
    """The symbols of the window Function's inputs."""

    q: Any  #: measured joints at t_k
    history: Any  #: x_{k-3}, x_{k-2}, x_{k-1}, x_k (3 x 4)
    W1: Any  #: replan weights of the selected stages (4 x S)
    W2: Any
    weights: Any  #: objective weight of each sample (fine steps it stands for)
    mask: Any  #: 1 for the steps before t_f, 0 after (H)
    u_prev: Any  #: the previous command u_{k-1} [rad/s] (n)
    v: Any  #: node values (n x nodes)
    liquid: Any = None  #: slosh_model: the observer's inputs (LIQUID_SIZE)
    slosh_flags: Any = None  #: slosh_model: per liquid row, 1 surface angle, 0 residual (H+1)

    def inputs(self) -> list[Any]:
        extra = [] if self.liquid is None else [self.liquid, self.slosh_flags]
        return [self.q, self.history, self.W1, self.W2, self.weights, self.mask, self.u_prev,
                *extra, self.v]  # fmt: skip

    def names(self) -> list[str]:
        extra = [] if self.liquid is None else ["liquid", "slosh_flags"]
        return ["q", "history", "W1", "W2", "weights", "mask", "u_prev", *extra, "v"]


def window_expressions(
    problem: Problem, cs: ConstraintSet, sch: Schedule, slosh_model: bool = False
) -> dict[str, Any]:
    """Rows (11 x S, then family 6's), the liquid's (``slosh_model``), objective and planned
    positions of the window in terms of the nodes."""
    kin, n, dt, H = problem.robot.kinematics, problem.robot.nq, problem.dt, sch.horizon
    nS, nb = len(sch.stages), len(sch.nodes)
    s = WindowSymbols(
        q=ca.SX.sym("q", n),
        history=ca.SX.sym("history", 3, 4),
        W1=ca.SX.sym("W1", 4, nS),
        W2=ca.SX.sym("W2", 4, nS),
        weights=ca.SX.sym("weights", len(sch.samples)),
        mask=ca.SX.sym("mask", H),
        u_prev=ca.SX.sym("u_prev", n),
        v=ca.SX.sym("v", n, nb),
        liquid=ca.SX.sym("liquid", LIQUID_SIZE) if slosh_model else None,
        slosh_flags=ca.SX.sym("slosh_flags", H + 1) if slosh_model else None,
    )
    U = planned_velocities(s.v, sch.basis, s.mask)
    Q = [s.q]
    for h in range(H):
        Q.append(Q[-1] + dt * U[:, h])
    need = {min(i + j - 3, H) for i in sch.stages for j in range(5) if i + j - 3 >= 1}
    need |= {i - 1 for i in sch.stages if i >= 2} | {H}
    if slosh_model:  # the pendulum needs every planned pose
        need |= set(range(1, H + 1))
    fk = {h: kin.fk(Q[h]) for h in sorted(need)}
    R_k = kin.fk(s.q)[1]

    def position(idx: int) -> Any:  # index into [x_{k-3}, .., x_k, x_{k+1}, .., pad]
        return s.history[:, idx] if idx < 4 else fk[min(idx - 3, H)][0]

    stage = cs.stage_function("smooth")
    rows = []
    for c, i in enumerate(sch.stages):
        X = ca.horzcat(*[position(i + j) for j in range(5)])
        R = R_k if i <= 1 else fk[i - 1][1]
        rows.append(stage(X, R, s.W1[:, c], s.W2[:, c]))
    all_rows = ca.vec(ca.horzcat(*rows))
    if cs.joint_acceleration_limit is not None:  # family 6: u_k - u_{k-1}, .., 0 - u_{k+H-1}
        rates = ca.horzcat(U, ca.SX.zeros(n, 1)) - ca.horzcat(s.u_prev, U)
        all_rows = ca.vertcat(all_rows, ca.vec(rates))
    liquid = None
    if slosh_model:  # its rows come after all_rows (qp_function stacks them)
        liquid = liquid_expressions(problem, s, [R_k] + [fk[h] for h in range(1, H + 1)])
    m = ca.vertcat(*[kin.manipulability(Q[h]) for h in sch.samples])
    w_u = problem.options["regularization"]
    objective = ca.dot(s.weights, m) / problem.m_max - w_u * ca.sumsqr(U)
    return {
        "symbols": s,
        "rows": all_rows,
        "objective": objective,
        "Q": ca.horzcat(*[Q[h] for h in sch.samples]),
        "U": U,
        "liquid": liquid,
        "R_k": R_k,
    }


def planned_velocities(v: Any, basis: np.ndarray, mask: Any) -> Any:
    """The window's joint velocities u_k .. u_{k+H-1} (n x H) [rad/s] from the node values
    ``v`` (n x nodes) on the (H, nodes) interpolation ``basis``, frozen at 0 where ``mask``
    (H) is 0 (the steps after t_f); SX or MX."""
    return (v @ ca.DM(basis.T)) * ca.repmat(mask.T, v.shape[0], 1)


def liquid_expressions(problem: Problem, s: WindowSymbols, poses: list[Any]) -> dict[str, Any]:
    """The liquid in the window: the observer's step and the window's pendulum rows.

    ``s.liquid`` = (s_{k-2}, p_{k-3}, p_{k-2}, p_{k-1}, p_k, R_{k-2}, R_{k-1}): the pendulum
    state at t_{k-2} (unit vector r and its rate, world) and the pivot positions [m] and
    rotations of the motion so far; ``poses``: (R_k, then (x, R) of q_{k+1} .. q_{k+H}).
    Each interval j maps s_{j-1} to s_j as :func:`~ocp_slosh.liquid.simulate_slosh` does
    (``interval_step_function``: the pivot accelerations a_{j-1}, a_j by second differences,
    the rotation rate of R_{j-1} -> R_j). The observer's interval k-1 uses only the past
    (so s_{k-1} comes from the measured motion), the window's intervals j = k .. k+H the
    planned poses (the pivot after q_{k+H} held there). Rows, one per interval j: with flag
    1, 1 + r_j . z_j (1 - cos of the surface angle relative to the glass); with flag 0, the
    residual energy plus the glass's tilt (the slosh-aware NLP's row after arrival, see
    :func:`~ocp_slosh.solvers.horizon_transcription.slosh_bounds`); each divided by
    :data:`SLOSH_ROW_SCALE`.

    ``rows`` are the exact values (simulate_slosh's integration: ceil(dt x 1000) RK4 steps
    per interval); ``rows_model`` the same rows through :data:`MODEL_RATE` RK4 steps per
    second, for their derivatives only (the QP's Jacobian): exact derivatives through ten
    RK4 steps per interval and seventy AD directions took 3.4-4.7 ms of a compiled step on
    A, one step per interval a tenth of that. On A's slosh-aware plan one RK4 step per 10 ms
    moves r by at most 2.5e-4 (0.015 deg) from the exact integration. Also the observer's
    s_{k-1} (exact).
    """
    from ocp_slosh.liquid import interval_step_function, rotation_rate  # noqa: PLC0415

    from .horizon_transcription import pendulum_params, slosh_row  # noqa: PLC0415

    dt, d = problem.dt, problem.container.pivot_offset
    L = s.liquid
    P = [L[6 + 3 * i : 9 + 3 * i] for i in range(4)]  # p_{k-3} .. p_k
    Rs = [ca.reshape(L[18:27], 3, 3), ca.reshape(L[27:36], 3, 3), poses[0]]  # R_{k-2}..R_k
    for x, R in poses[1:]:
        P.append(x + d * R[:, 2])
        Rs.append(R)
    P.append(P[-1])  # beyond the window: held (exact once the window reaches t_f)

    def acc(i: int) -> Any:  # pivot acceleration at the i-th entry of P (p_{k-3} is entry 0)
        return (P[i + 1] - 2 * P[i] + P[i - 1]) / dt**2

    params = ca.DM(pendulum_params(problem))
    omega = float(params[2])
    inputs = [  # interval j = k + h: a_{j-1}, a_j, the rotation rate, the glass axis z_j
        (acc(h + 2), acc(h + 3), rotation_rate(Rs[h + 1], Rs[h + 2], dt), Rs[h + 2][:, 2])
        for h in range(s.slosh_flags.numel())
    ]
    flags = ca.vertsplit(s.slosh_flags)
    exact = interval_step_function(dt)
    # the observer: interval k-1 (s_{k-2} -> s_{k-1}): a_{k-2}, a_{k-1}, R_{k-2} -> R_{k-1}
    observer = exact(L[0:6], acc(1), acc(2), rotation_rate(Rs[0], Rs[1], dt), params)

    def rows_through(step: Any) -> Any:
        state, rows = observer, []
        for (a0, a1, w, z), flag in zip(inputs, flags, strict=True):
            state = step(state, a0, a1, w, params)
            rows.append(slosh_row(state[:3], state[3:], z, flag, omega) / SLOSH_ROW_SCALE)
        return ca.vertcat(*rows)

    # called, not inlined: one copy of each RK4 chain (and of its derivatives) in the code
    ins = [ca.SX.sym(nm, 6 if nm == "s" else 3) for nm in ("s", "a0", "a1", "w", "p")]
    model = interval_step_function(dt, MODEL_RATE)
    called = {
        name: ca.Function(name, ins, [f(*ins)], {"never_inline": True})
        for name, f in (("mpc_pendulum_interval", exact), ("mpc_pendulum_model", model))
    }
    return {
        "rows": rows_through(called["mpc_pendulum_interval"]),
        "rows_model": rows_through(called["mpc_pendulum_model"]),
        "observer": observer,
    }


def qp_function(
    problem: Problem, cs: ConstraintSet, sch: Schedule, rho: float, slosh_model: bool = False
) -> ca.Function:
    """``window_qp(q, history, W1, W2, weights, mask, u_prev, [liquid, slosh_flags,] v_bar)
    -> (H, g, A_rows, r, A_q, q_samples, U[, observer])``: the QP data of one iteration at
    ``v_bar`` (dense; the caller adds the slacks and bounds). The rows r: the stage rows (11
    per selected stage, column-major), then with a joint-acceleration limit the velocity
    changes of the window, n (H + 1): u_k - u_{k-1}, ..., u_{k+H-1} - u_{k+H-2}, 0 -
    u_{k+H-1} (the stop after the window), then with ``slosh_model`` the liquid's H + 1 rows
    (:func:`liquid_expressions`)."""
    e = window_expressions(problem, cs, sch, slosh_model)
    s = e["symbols"]
    v = ca.vec(s.v)
    rows = e["rows"]
    A = ca.jacobian(rows, v)
    if slosh_model:  # exact values, the model's derivatives (see liquid_expressions)
        rows = ca.vertcat(rows, e["liquid"]["rows"])
        A = ca.vertcat(A, ca.jacobian(e["liquid"]["rows_model"], v))
    grad = ca.gradient(-e["objective"], v)
    Bt = np.kron(sch.basis.T @ sch.basis, np.eye(problem.robot.nq))
    Hq = 2 * problem.options["regularization"] * ca.DM(Bt) + 2 * rho * ca.DM.eye(v.numel())
    Qs = ca.vec(e["Q"])
    outs = {"H": Hq, "g": grad, "A": A, "r": rows, "Aq": ca.jacobian(Qs, v), "Qs": Qs, "U": e["U"]}
    if slosh_model:  # the observer's s_{k-1} and R_k: for the next step's liquid input
        outs["observer"] = e["liquid"]["observer"]
        outs["R_k"] = ca.vec(e["R_k"])
    return ca.Function(
        "window_qp", s.inputs(), list(outs.values()), s.names(), list(outs), {"cse": True}
    )


def liquid_rows(qp_data: ca.Function, sch: Schedule) -> int:
    """How many of the window's rows are the liquid's (0 without ``slosh_model``)."""
    return sch.horizon + 1 if "liquid" in qp_data.name_in() else 0


def family_matrix(n_stages: int, rate_rows: int = 0, slosh_rows: int = 0) -> np.ndarray:
    """(11 S + rate_rows + slosh_rows, families): 1 where a row (column-major over stages)
    belongs to a family; the joint-acceleration rows and the liquid's rows, if any, are one
    more family each (a fifth and a sixth slack)."""
    E = np.zeros((N_ROWS, len(FAMILIES)))
    for f, rows in enumerate(FAMILIES.values()):
        E[list(rows), f] = 1.0
    E = np.tile(E, (n_stages, 1))
    for extra in (rate_rows, slosh_rows):
        if extra:
            E = np.block([[E, np.zeros((len(E), 1))],
                          [np.zeros((extra, E.shape[1])), np.ones((extra, 1))]])  # fmt: skip
    return E


def _step_inputs(problem: Problem, qp_data: ca.Function, sch: Schedule) -> dict[str, Any]:
    """The MX inputs of the fused step (QP-data inputs as vectors, then the bounds and the
    command's joint box), by name."""
    n, nsm = problem.robot.nq, len(sch.samples)
    nr, nv = qp_data.size_out("r")[0], n * len(sch.nodes)
    flat = {nm: ca.MX.sym(nm, qp_data.nnz_in(i)) for i, nm in enumerate(qp_data.name_in())}
    sizes = {"lo": nr, "hi": nr, "qlo": n * nsm, "qhi": n * nsm, "vlb": nv, "vub": nv, "box": 2 * n}
    return flat | {nm: ca.MX.sym(nm, size) for nm, size in sizes.items()}


def _qp_data_at(qp_data: ca.Function, x: dict[str, Any], v: Any) -> dict[str, Any]:
    """The QP data (outputs by name) at the nodes ``v``, the other inputs from the step's."""
    n, nb = qp_data.size_in("v")
    fixed = qp_data.name_in()[:-1]  # all but the nodes v
    ins = [ca.reshape(x[nm], qp_data.size_in(i)) for i, nm in enumerate(fixed)]
    return dict(zip(qp_data.name_out(), qp_data(*ins, ca.reshape(v, n, nb)), strict=True))


def _window_qp(
    qp_data: ca.Function, sch: Schedule, x: dict[str, Any], v: Any, d: dict[str, Any]
) -> dict[str, Any]:
    """The QP of one real-time iteration linearized at the nodes ``v``, from ``d``, the QP
    data there (:func:`_qp_data_at`; variables: the node steps dv and one slack per row
    family): conic inputs h, g, a, lba, uba, lbx, ubx."""
    n = qp_data.size_in("v")[0]
    nr = qp_data.size_out("r")[0]
    slosh_rows = liquid_rows(qp_data, sch)
    rate_rows = nr - N_ROWS * len(sch.stages) - slosh_rows  # family 6's rows (0 without)
    E = ca.DM(family_matrix(len(sch.stages), rate_rows, slosh_rows))
    nf = E.shape[1]
    quadratic, linear = np.full(nf, SLACK_QUADRATIC), np.full(nf, SLACK_LINEAR)
    if slosh_rows:  # the liquid's family is the last
        quadratic[-1], linear[-1] = LIQUID_SLACK_QUADRATIC, LIQUID_SLACK_LINEAR
    A = ca.vertcat(
        ca.horzcat(d["A"], -E),
        ca.horzcat(d["A"], E),
        ca.horzcat(d["Aq"], ca.MX(n * len(sch.samples), nf)),
    )
    inf = ca.inf * ca.DM.ones(nr)
    return {
        "h": ca.diagcat(d["H"], 2 * ca.diag(ca.DM(quadratic))),
        "g": ca.vertcat(d["g"], ca.DM(linear)),
        "a": A,
        "lba": ca.vertcat(-inf, x["lo"] - d["r"], x["qlo"] - d["Qs"]),
        "uba": ca.vertcat(x["hi"] - d["r"], inf, x["qhi"] - d["Qs"]),
        "lbx": ca.vertcat(x["vlb"] - v, ca.DM.zeros(nf)),
        "ubx": ca.vertcat(x["vub"] - v, ca.inf * ca.DM.ones(nf)),
    }


def window_qp_function(problem: Problem, qp_data: ca.Function, sch: Schedule) -> ca.Function:
    """``window_qp(<the fused step's inputs>) -> (h, g, a, lba, uba, lbx, ubx)``: the QP that
    the step's first iteration solves, for measuring QP solvers on it (benchmarks)."""
    x = _step_inputs(problem, qp_data, sch)
    qp = _window_qp(qp_data, sch, x, x["v"], _qp_data_at(qp_data, x, x["v"]))
    names = list(qp)
    return ca.Function("window_qp", list(x.values()), [qp[k] for k in names], list(x), names)


def fused_function(
    problem: Problem,
    qp_data: ca.Function,
    sch: Schedule,
    plugin: str,
    plugin_options: dict[str, Any],
    iterations: int = 1,
) -> ca.Function:
    """``mpc_step(p..., lo, hi, qlo, qhi, vlb, vub, v_bar, box) -> (v, u, x_next, U,
    slack)``: ``iterations`` QPs (each linearized at the previous one's solution), the
    command u = v[:, 0] clipped to ``box`` (2 n: the joint box of the command) and the
    planned position after it; one MX Function, so a control step is one call."""
    n, dt = problem.robot.nq, problem.dt
    nv = n * len(sch.nodes)
    x = _step_inputs(problem, qp_data, sch)
    conic, first = None, None
    v = x["v"]
    for _ in range(iterations):
        d = _qp_data_at(qp_data, x, v)
        if first is None:  # what does not depend on the nodes: the observer, R_k
            first = d
        qp = _window_qp(qp_data, sch, x, v, d)
        if conic is None:
            sp = {"h": qp["h"].sparsity(), "a": qp["a"].sparsity()}
            conic = ca.conic("mpc_qp", plugin, sp, plugin_options)
        sol = conic(**qp)
        v = v + sol["x"][:nv]
        slack = sol["x"][nv:]
    u = ca.fmin(ca.fmax(v[:n], x["box"][:n]), x["box"][n:])
    # the plan at the new nodes by the basis directly, not by evaluating the QP data there
    # again (Jacobians and all, the liquid's included) for it: B zeta 0.3 compiled, two
    # interleaved pairs, p50 0.66-0.71 -> 0.55-0.59 ms with the liquid, 0.58-0.63 -> 0.54-0.57
    # ms without; the rollouts are bit-identical
    U = planned_velocities(ca.reshape(v, n, len(sch.nodes)), sch.basis, x["mask"])
    x_next, R_next = problem.robot.kinematics.fk(x["q"] + dt * u)
    outs = {"v_new": v, "u": u, "x_next": x_next, "U": U, "slack": slack}
    if "observer" in first:  # the liquid: s_{k-1}, the pivot after the command, R_k
        outs["observer"] = first["observer"]
        outs["pivot_next"] = x_next + problem.container.pivot_offset * R_next[:, 2]
        outs["R_k"] = first["R_k"]
    return ca.Function("mpc_step", list(x.values()), list(outs.values()), list(x), list(outs))
