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

    def inputs(self) -> list[Any]:
        return [self.q, self.history, self.W1, self.W2, self.weights, self.mask, self.u_prev,
                self.v]  # fmt: skip


def window_expressions(problem: Problem, cs: ConstraintSet, sch: Schedule) -> dict[str, Any]:
    """Rows (11 x S), objective and planned positions of the window in terms of the nodes."""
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
    )
    U = (s.v @ ca.DM(sch.basis.T)) * ca.repmat(s.mask.T, n, 1)  # n x H
    Q = [s.q]
    for h in range(H):
        Q.append(Q[-1] + dt * U[:, h])
    need = {min(i + j - 3, H) for i in sch.stages for j in range(5) if i + j - 3 >= 1}
    need |= {i - 1 for i in sch.stages if i >= 2} | {H}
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
    m = ca.vertcat(*[kin.manipulability(Q[h]) for h in sch.samples])
    w_u = problem.options["regularization"]
    objective = ca.dot(s.weights, m) / problem.m_max - w_u * ca.sumsqr(U)
    return {
        "symbols": s,
        "rows": all_rows,
        "objective": objective,
        "Q": ca.horzcat(*[Q[h] for h in sch.samples]),
        "U": U,
    }


def qp_function(problem: Problem, cs: ConstraintSet, sch: Schedule, rho: float) -> ca.Function:
    """``window_qp(q, history, W1, W2, weights, mask, u_prev, v_bar) -> (H, g, A_rows, r,
    A_q, q_samples)``: the QP data of one iteration at ``v_bar`` (dense; the caller adds the
    slacks and bounds). The rows r: the stage rows (11 per selected stage, column-major),
    then with a joint-acceleration limit the velocity changes of the window, n (H + 1):
    u_k - u_{k-1}, ..., u_{k+H-1} - u_{k+H-2}, 0 - u_{k+H-1} (the stop after the window)."""
    e = window_expressions(problem, cs, sch)
    s = e["symbols"]
    v = ca.vec(s.v)
    rows = e["rows"]
    A = ca.jacobian(rows, v)
    grad = ca.gradient(-e["objective"], v)
    Bt = np.kron(sch.basis.T @ sch.basis, np.eye(problem.robot.nq))
    Hq = 2 * problem.options["regularization"] * ca.DM(Bt) + 2 * rho * ca.DM.eye(v.numel())
    Qs = ca.vec(e["Q"])
    return ca.Function(
        "window_qp",
        s.inputs(),
        [Hq, grad, A, rows, ca.jacobian(Qs, v), Qs, e["U"]],
        ["q", "history", "W1", "W2", "weights", "mask", "u_prev", "v"],
        ["H", "g", "A", "r", "Aq", "Qs", "U"],
        {"cse": True},
    )


def family_matrix(n_stages: int, rate_rows: int = 0) -> np.ndarray:
    """(11 S + rate_rows, families): 1 where a row (column-major over stages) belongs to a
    family; the joint-acceleration rows, if any, are one more family (a fifth slack)."""
    E = np.zeros((N_ROWS, len(FAMILIES)))
    for f, rows in enumerate(FAMILIES.values()):
        E[list(rows), f] = 1.0
    E = np.tile(E, (n_stages, 1))
    if rate_rows:
        E = np.block([[E, np.zeros((len(E), 1))],
                      [np.zeros((rate_rows, E.shape[1])), np.ones((rate_rows, 1))]])  # fmt: skip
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


def _window_qp(qp_data: ca.Function, sch: Schedule, x: dict[str, Any], v: Any) -> dict[str, Any]:
    """The QP of one real-time iteration linearized at the nodes ``v`` (variables: the node
    steps dv and one slack per row family): conic inputs h, g, a, lba, uba, lbx, ubx."""
    n = qp_data.size_in("v")[0]
    nr = qp_data.size_out("r")[0]
    rate_rows = nr - N_ROWS * len(sch.stages)  # the joint-acceleration rows (0 without)
    E = ca.DM(family_matrix(len(sch.stages), rate_rows))
    nf = E.shape[1]
    d = _qp_data_at(qp_data, x, v)
    A = ca.vertcat(
        ca.horzcat(d["A"], -E),
        ca.horzcat(d["A"], E),
        ca.horzcat(d["Aq"], ca.MX(n * len(sch.samples), nf)),
    )
    inf = ca.inf * ca.DM.ones(nr)
    return {
        "h": ca.diagcat(d["H"], 2 * SLACK_QUADRATIC * ca.MX.eye(nf)),
        "g": ca.vertcat(d["g"], SLACK_LINEAR * ca.DM.ones(nf)),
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
    qp = _window_qp(qp_data, sch, x, x["v"])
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
    conic = None
    v = x["v"]
    for _ in range(iterations):
        qp = _window_qp(qp_data, sch, x, v)
        if conic is None:
            sp = {"h": qp["h"].sparsity(), "a": qp["a"].sparsity()}
            conic = ca.conic("mpc_qp", plugin, sp, plugin_options)
        sol = conic(**qp)
        v = v + sol["x"][:nv]
        slack = sol["x"][nv:]
    u = ca.fmin(ca.fmax(v[:n], x["box"][:n]), x["box"][n:])
    U = _qp_data_at(qp_data, x, v)["U"]
    x_next = problem.robot.kinematics.fk(x["q"] + dt * u)[0]
    return ca.Function(
        "mpc_step", list(x.values()), [v, u, x_next, U, slack], list(x),
        ["v_new", "u", "x_next", "U", "slack"],
    )  # fmt: skip
