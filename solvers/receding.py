"""Online receding QP (the paper's method, §3.2 and §4.1): one small QP per control step.

Step k decides the joint velocity u_k held over [t_k, t_k + dt]. Forward kinematics are
linearized at the predicted configuration q_bar = q_k + dt u_{k-1} (``linearize="predicted"``,
the default) or at q_k itself (``"measured"``, the paper's reading):

    x_{k+1}(u) = p(q_bar) + dt J_v(q_bar) (u - u_lin),
    R_{k+1}(u) = (I + dt [J_w(q_bar) (u - u_lin)]x) R(q_bar),    u_lin = u_{k-1} or 0,

and the shared constraints of :mod:`ocp_slosh.constraints` are imposed on that model: the
step's velocity corridor, the previous step's acceleration corridor (it involves x_{k+1}),
the tilt cone at t_{k+1}, the yaw band and, at the last step, the put-down cone (the glass at
rest after arrival). Each row has a slack with a large quadratic penalty, so the QP is always
feasible; the slack used is reported, and the rollout is judged by the exact set.

Equivalent forms (tested against the exact set in ``tests/test_receding.py``): the tilt cone
and the put-down cone are held in their smooth inner form
(:meth:`~ocp_slosh.constraints.ConstraintSet.tilt_cone_rows`, the offline NLP's form too),
linearized in u; the yaw band is held on the linearized twist angle. The tilt target at
t_{k+1} needs the acceleration a_{k+1}, which depends on the next step's decision:
``tilt_acceleration="predicted"`` (default) takes the centre of step k's acceleration
corridor, ``"commanded"`` the acceleration a_k that this step itself commands (one step of
lag). The objective is the step term of the shared objective with m linearized by its exact
(AD) or finite-difference gradient: maximize m(q_{k+1})/m_max - w_u ||u||^2.

``variant="paper"`` gives the paper's method as written: forward-difference gradient (eq. 9),
linearization at q_k, the corridor state from the measured positions (eq. 11), no added
acceleration smoothing.

FK, Jacobian, gradient, corridor bounds, tilt target and the QP solve are one CasADi
Function built once per planner: a control step is one call.

Safety: whatever the measurement, the command is finite and within the velocity limits. The
joint box of the command returns a joint that is past its limit towards the box at no more
than the velocity limit; a non-finite QP solution gives the previous command clipped to the
box, status ``fallback``, and the history is advanced with the measured position.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet, check_zeta, tilt_mode
from ocp_slosh.liquid import interval_step_function, rotation_rate
from ocp_slosh.options import check_options, options_named_on_build_error
from ocp_slosh.problem import Problem
from ocp_slosh.quiet import quiet_stdout
from ocp_slosh.trajectory import Trajectory
from ocp_slosh.validation import positive

#: QP plugins known to work here, with the options that make them exact enough
QP_PLUGINS: dict[str, dict[str, Any]] = {
    "qpoases": {"printLevel": "none", "sparse": False, "schur": False},
    "daqp": {},
    "osqp": {
        "osqp": {
            "eps_abs": 1e-10,
            "eps_rel": 1e-10,
            "max_iter": 20000,
            "polish": True,
            "verbose": False,
        },
        "warm_start_primal": True,
        "warm_start_dual": True,
    },
    "proxqp": {"proxqp": {"eps_abs": 1e-10, "max_iter": 2000, "verbose": False}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
}

SLACK_WEIGHT = 1e6  # penalty on the squared slack of each row (rows in m/s, m/s^2, rad)
#: half-width of a row that is switched off (rows are O(1) at most)
_INACTIVE = 1e3

#: the options of ``variant="paper"``: the paper's QP as written
PAPER_VARIANT: dict[str, Any] = {
    "gradient": "fd",
    "linearize": "measured",
    "history": "measured",
    "acceleration_smoothing": 0.0,
}
#: the options of ``variant="default"``
DEFAULT_VARIANT: dict[str, Any] = {
    "gradient": "ad",
    "linearize": "predicted",
    "history": "commanded",
    "acceleration_smoothing": 1.5e-2,
}
VARIANTS = ("default", "paper")


def _choice(name: str, value: object, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}")


class RecedingQP:
    """Per-step receding QP controller.

    Args:
        problem: the transport problem.
        zeta: corridor width parameter [m] (>= 0).
        solver: CasADi conic plugin name (``"qpoases"``, ``"daqp"``, ``"osqp"``, ...).
        variant: ``"default"`` or ``"paper"`` (the paper's QP as written: the options in
            ``PAPER_VARIANT``); an option given explicitly overrides the variant's.
        gradient: ``"ad"`` (exact) or ``"fd"`` (forward differences, the paper's eq. 9).
        linearize: ``"predicted"`` (at q_k + dt u_{k-1}, where the step ends when the command
            does not change) or ``"measured"`` (at q_k, the paper's reading).
        manipulability: include the manipulability gain (False: minimum-norm tracking).
        tilt: True/"quasi-static" (eq. 1), False/"none" (stay upright), "dynamic".
        tilt_acceleration: the acceleration that sets the tilt target at t_{k+1}:
            ``"predicted"`` (the centre of step k's acceleration corridor) or ``"commanded"``
            (a_k, commanded by this step).
        free_yaw: leave the rotation about the container axis free (default: problem option).
        acceleration_bounds: family 3 on/off (default: problem option).
        solver_options: extra options merged into the plugin's options.
        history: where the corridor's state comes from. ``"commanded"`` (default): the
            container positions this controller commanded (its model's x_{k+1}), so the
            minimum-jerk replan is smooth and a measurement error is corrected in one step;
            ``"measured"``: forward kinematics of the measured joint positions (the literal
            reading of eq. 11; the three-point estimator amplifies measurement errors).
        cone_fraction: the fraction (0..1) of the tilt, put-down and yaw tolerances that the
            step's rows may use. 1: the offline NLP's rows; 0 (default): the rows aim at the
            cones' axes, leaving the tolerance to absorb the step model's errors (the
            linearization and the predicted a_{k+1}); measured in the README.
        acceleration_smoothing: weight [1/(m/s^2)^2] on the departure of the acceleration
            from the centre of its corridor. The step cannot see that an acceleration on the
            corridor's edge costs tilt at the next step; this term stands in for that cost
            (0: the paper's plain QP).
        compiled: generate C code for the fused step and compile it (needs a C compiler and a
            plugin with code generation, see ``ocp_slosh.solvers.codegen``; the library is
            cached). Falls back to the CasADi VM with a warning when that is not possible.

    Use ``run()`` for a rollout, or ``reset()`` then ``step(q, t)`` inside a control loop.
    """

    def __init__(
        self,
        problem: Problem,
        zeta: float = 0.0,
        solver: str = "daqp",
        variant: str = "default",
        gradient: str | None = None,
        linearize: str | None = None,
        manipulability: bool = True,
        tilt: bool | str = True,
        tilt_acceleration: str = "predicted",
        free_yaw: bool | None = None,
        acceleration_bounds: bool | None = None,
        solver_options: dict[str, Any] | None = None,
        history: str | None = None,
        acceleration_smoothing: float | None = None,
        cone_fraction: float = 0.0,
        compiled: bool = False,
    ) -> None:
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp_slosh.Problem, got {type(problem).__name__}")
        self.problem = problem
        self.zeta = check_zeta(zeta)
        if solver not in QP_PLUGINS or not ca.has_conic(solver):
            available = [p for p in QP_PLUGINS if ca.has_conic(p)]
            raise ValueError(f"unknown QP solver {solver!r}; expected one of {available}")
        if variant not in VARIANTS:
            raise ValueError(f"variant must be one of {VARIANTS}, got {variant!r}")
        base = PAPER_VARIANT if variant == "paper" else DEFAULT_VARIANT
        self.variant = variant
        gradient = base["gradient"] if gradient is None else gradient
        linearize = base["linearize"] if linearize is None else linearize
        history = base["history"] if history is None else history
        if acceleration_smoothing is None:
            acceleration_smoothing = base["acceleration_smoothing"]
        _choice("gradient", gradient, ("ad", "fd"))
        _choice("linearize", linearize, ("predicted", "measured"))
        _choice("history", history, ("commanded", "measured"))
        _choice("tilt_acceleration", tilt_acceleration, ("predicted", "commanded"))
        self.history = history
        self.linearize = linearize
        self.tilt_acceleration = tilt_acceleration
        self.acceleration_smoothing = positive(
            acceleration_smoothing, "acceleration_smoothing", allow_zero=True
        )
        self.cone_fraction = positive(cone_fraction, "cone_fraction", allow_zero=True)
        if self.cone_fraction > 1:
            raise ValueError(f"cone_fraction must lie in [0, 1], got {cone_fraction!r}")
        if solver_options is not None and not isinstance(solver_options, dict):
            raise ValueError(
                f"solver_options must be a dict of {solver!r} options, got {solver_options!r}"
            )
        self._measured = 1.0 if history == "measured" else 0.0
        self.solver = solver
        self.gradient = gradient
        self.manipulability = bool(manipulability)
        self.tilt = tilt_mode(tilt)
        self.constraints = ConstraintSet(
            problem,
            self.zeta,
            tilt=self.tilt,
            free_yaw=free_yaw,
            acceleration_bounds=acceleration_bounds,
        )
        self.free_yaw = self.constraints.free_yaw
        self.acceleration_bounds = self.constraints.acceleration_bounds
        self._plugin_options = {
            **QP_PLUGINS[solver],
            **(solver_options or {}),
            "error_on_fail": False,
        }
        self._vmax = problem.robot.velocity_limit
        self._lower, self._upper = problem.robot.lower, problem.robot.upper
        # qpOASES prints its licence banner when its QP is created and first called
        self._quiet = quiet_stdout if solver == "qpoases" else contextlib.nullcontext
        with (
            self._quiet(),
            options_named_on_build_error(f"{solver!r} QP", "solver_options", solver_options),
        ):
            self._build()
        self.compiled = False
        if compiled:
            self._compile()
        self._step_params = self._all_step_parameters()
        self._bind()
        self.reset()

    # ------------------------------------------------------------------ build once
    def _build(self) -> None:
        prob, cs = self.problem, self.constraints
        kin = prob.robot.kinematics
        n, dt = prob.robot.nq, prob.dt
        # rows: velocity (3), acceleration (3), tilt cone (2), put-down cone (2), yaw (0/1)
        self.n_rows = 3 + 3 + 2 + 2 + (0 if self.free_yaw else 1)
        nr = self.n_rows
        nz = n + nr  # decision: u and one slack per row
        pendulum = interval_step_function(dt)  # the liquid model, as simulate_slosh steps it
        liquid = ca.DM(prob.container.pendulum_params)

        q = ca.SX.sym("q", n)
        u_prev = ca.SX.sym("u_prev", n)
        hist = ca.SX.sym("hist", 3, 4)  # x_{k-3}, x_{k-2}, x_{k-1}, x_k (controller history)
        measured = ca.SX.sym("measured")  # 1: x_k from fk(q); 0: x_k from the history
        w1 = ca.SX.sym("w1", 4)  # step k replan weights
        w1_prev = ca.SX.sym("w1_prev", 4)  # step k-1
        w2_prev = ca.SX.sym("w2_prev", 4)
        w2 = ca.SX.sym("w2", 4)  # step k, two steps ahead (tilt prediction)
        # half-widths: velocity (k), acceleration (k-1); 1 when step k-1's acceleration
        # corridor is active; 1 at the last step (the put-down cone applies)
        bounds = ca.SX.sym("bounds", 4)
        obs = ca.SX.sym("obs", 6)  # pendulum observer state at t_{k-1} (tilt="dynamic")
        R_prev = ca.SX.sym("R_prev", 3, 3)  # container rotation at t_{k-1}
        u = ca.SX.sym("u", n)

        x_meas, R_k = kin.fk(q)  # measured container pose at t_k
        u_lin = u_prev if self.linearize == "predicted" else ca.DM.zeros(n)
        q_bar = q + dt * u_lin
        p_bar, R_bar = kin.fk(q_bar)
        J = kin.jacobian(q_bar)
        du = u - u_lin
        x_next = p_bar + dt * (J[0:3, :] @ du)
        R_next = R_bar + dt * (ca.skew(J[3:6, :] @ du) @ R_bar)
        x_km3, x_km2, x_km1 = hist[:, 0], hist[:, 1], hist[:, 2]
        x_k = measured * x_meas + (1 - measured) * hist[:, 3]

        # acceleration rows are scaled by dt (to m/s) to weigh like the velocity rows
        rows = [
            cs.velocity_residual(w1, [x_km2, x_km1, x_k], x_next),
            dt * cs.acceleration_residual(w1_prev, w2_prev, [x_km3, x_km2, x_km1], x_k, x_next),
        ]
        hist_k = [x_km2, x_km1, x_k]
        a_next = cs.acceleration_centre(w1, w2, hist_k)  # predicted a_{k+1}, independent of u
        a_prev = (x_k - 2 * x_km1 + x_km2) / dt**2  # a_{k-1}
        w_prev = rotation_rate(R_prev, R_k, dt)  # container rate over [t_{k-1}, t_k]
        if self.tilt == "dynamic":
            # the equivalent pendulum runs as an observer: from t_{k-1} over two intervals,
            # driven by the corridor's centre, it predicts the surface normal at t_{k+1}
            a_k_centre = (cs.velocity_centre(w1, hist_k) - 2 * x_k + x_km1) / dt**2
            s_k = pendulum(obs, a_prev, a_k_centre, w_prev, liquid)
            s_next = pendulum(s_k, a_k_centre, a_next, w_prev, liquid)
            force = -cs.g * s_next[0:3]  # along the surface normal -r
        elif self.tilt_acceleration == "commanded":
            force = cs.specific_force((x_next - 2 * x_k + x_km1) / dt**2)  # a_k(u)
        else:
            force = cs.specific_force(a_next)
        tilt_rows, tilt_half = cs.tilt_cone_rows(R_next[:, 2], force)
        put_down_rows, put_down_half = cs.tilt_cone_rows(R_next[:, 2], cs.rest_force())
        rows += [tilt_rows, put_down_rows]
        if not self.free_yaw:
            rows.append(cs.yaw_residual(R_next))
        r = ca.vertcat(*rows)
        # rows are affine in u except tilt/yaw: linearize at u = u_prev
        A_u = ca.substitute(ca.jacobian(r, u), u, u_prev)
        r0 = ca.substitute(r, u, u_prev)
        b = r0 - A_u @ u_prev  # r(u) ~ A_u u + b
        half_v, half_a, put_down = bounds[0], bounds[1], bounds[3]
        f = self.cone_fraction  # of the cones' half-widths that the step may use
        half_tilt = f * ca.substitute(tilt_half, u, u_prev)
        if self.tilt == "dynamic":
            # the axis follows the liquid, which still moves at arrival: putting the glass
            # down upright in one greedy step would excite it (measured: 0.74 deg at t_f
            # instead of 0.3), so this mode leaves the put-down to the status (put_down)
            put_down = 0.0
        half_put_down = put_down * f * put_down_half + (1 - put_down) * _INACTIVE
        half = ca.vertcat(
            half_v * ca.DM.ones(3),
            dt * half_a * ca.DM.ones(3),
            half_tilt * ca.DM.ones(2),
            half_put_down * ca.DM.ones(2),
            f * cs.yaw_tolerance * ca.DM.ones(nr - 10),
        )
        lba = -half - b
        uba = half - b
        A = ca.horzcat(A_u, ca.DM.eye(nr))

        # objective: maximize m(q_bar)/m_max + grad.(dt (u - u_lin))/m_max - w_u ||u||^2
        w_u = prob.options["regularization"]
        if self.manipulability:
            grad = kin.gradient(self.gradient)(q_bar)
            g_u = -dt * grad / prob.m_max
            h_u = 2 * w_u
        else:
            g_u = ca.DM.zeros(n)
            h_u = 2.0  # minimum-norm tracking
        # departure of a_k from the centre of step k-1's acceleration corridor, which is the
        # error of step k-1's tilt prediction: penalized so that the greedy step does not ride
        # the corridor's edge (the horizon NLP pays for it through the tilt constraint)
        A_acc, b_acc = A_u[3:6, :] / dt, b[3:6] / dt  # [m/s^2]
        w_s = self.acceleration_smoothing * bounds[2]
        H_u = h_u * ca.DM.eye(n) + 2 * w_s * (A_acc.T @ A_acc)
        g_u = g_u + 2 * w_s * (A_acc.T @ b_acc)
        g = ca.vertcat(g_u, ca.DM.zeros(nr))
        H = ca.diagcat(H_u, 2 * SLACK_WEIGHT * ca.DM.eye(nr))

        # joint box of the command: inside the velocity limits whatever q is; a joint past
        # its limit returns towards the box at no more than its velocity limit
        vmax = prob.robot.velocity_limit
        ubu = ca.fmin(vmax, ca.fmax(-vmax, (prob.robot.upper - q) / dt))
        lbu = ca.fmin(ca.fmax(-vmax, ca.fmin(vmax, (prob.robot.lower - q) / dt)), ubu)
        lbx = ca.vertcat(lbu, -ca.inf * ca.DM.ones(nr))
        ubx = ca.vertcat(ubu, ca.inf * ca.DM.ones(nr))

        inputs = [q, u_prev, hist, measured, w1, w1_prev, w2_prev, w2, bounds, obs, R_prev]
        self._qp_data = ca.Function(
            "qp_data",
            inputs,
            [
                H,
                g,
                A,
                lba,
                uba,
                lbx,
                ubx,
                x_meas,
                R_k,
                p_bar,
                J[0:3, :],
                x_k,
                x_km1,
                a_prev,
                w_prev,
            ],
            {"cse": True},  # common subexpressions: ~15 % fewer VM instructions
        )

        qp = ca.conic(
            "step_qp", self.solver, {"h": H.sparsity(), "a": A.sparsity()}, self._plugin_options
        )
        self._qp = qp
        # fused step: one MX Function calling the SX data function and the QP
        p_in = ca.MX.sym("p", sum(v.numel() for v in inputs))
        parts = ca.vertsplit(p_in, np.cumsum([0] + [v.numel() for v in inputs]).tolist())
        args = [ca.reshape(pt, v.size1(), v.size2()) for pt, v in zip(parts, inputs, strict=True)]
        z0 = ca.MX.sym("z0", nz)
        lam_x0 = ca.MX.sym("lam_x0", nz)
        lam_a0 = ca.MX.sym("lam_a0", nr)
        (
            H_,
            g_,
            A_,
            lba_,
            uba_,
            lbx_,
            ubx_,
            x_k_,
            R_k_,
            p_bar_,
            Jv_,
            xk_used,
            xkm1_used,
            a_prev_,
            w_prev_,
        ) = self._qp_data(*args)
        sol = qp(
            h=H_,
            g=g_,
            a=A_,
            lba=lba_,
            uba=uba_,
            lbx=lbx_,
            ubx=ubx_,
            x0=z0,
            lam_x0=lam_x0,
            lam_a0=lam_a0,
        )
        z = sol["x"]
        u_lin_ = args[1] if self.linearize == "predicted" else ca.MX.zeros(n)
        x_model = p_bar_ + dt * (Jv_ @ (z[:n] - u_lin_))  # predicted x_{k+1}
        # observer update over [t_{k-1}, t_k] with the acceleration a_k now commanded
        a_k = (x_model - 2 * xk_used + xkm1_used) / dt**2
        if self.tilt == "dynamic":
            obs_next = pendulum(args[-2], a_prev_, a_k, w_prev_, liquid)
        else:  # no observer needed: pass its state through (saves ~9 us per step)
            obs_next = args[-2]
        self.fused_step = ca.Function(
            "receding_step",
            [p_in, z0, lam_x0, lam_a0],
            [
                z,
                sol["lam_x"],
                sol["lam_a"],
                x_k_,
                ca.reshape(R_k_, 9, 1),
                x_model,
                obs_next,
                ca.fmin(ca.fmax(z[:n], lbx_[:n]), ubx_[:n]),
            ],
            ["p", "z0", "lam_x0", "lam_a0"],
            ["z", "lam_x", "lam_a", "x_k", "R_k", "x_next", "observer", "u"],
        )
        self._nz, self._nr, self._n = nz, nr, n
        self._p_sizes = [v.numel() for v in inputs]
        self._vm_step = self.fused_step

    def _compile(self) -> None:
        """Swap the fused step for its compiled C version when possible."""
        from .codegen import codegen_supported, compile_function

        if not codegen_supported(self.solver):
            warnings.warn(
                f"RecedingQP(compiled=True): plugin {self.solver!r} has no code "
                "generation; using the CasADi VM",
                stacklevel=3,
            )
            return
        fc = compile_function(self.fused_step)
        if fc is None:
            warnings.warn(
                "RecedingQP(compiled=True): compiling failed (see the log); using the CasADi VM",
                stacklevel=3,
            )
            return
        self.fused_step, self.compiled = fc, True

    def _bind(self) -> None:
        """Evaluate ``fused_step`` through ``Function.buffer`` on numpy arrays owned here:
        no argument conversion, no output allocation. ``p`` holds the controller's state
        (q, u_prev, history, measured flag, step numbers, observer, R_prev) in place."""
        f = self.fused_step
        self._bound = f
        self._buf, self._eval = f.buffer()
        self._p = np.zeros(f.nnz_in(0))
        self._z0 = np.zeros(self._nz)
        self._lam_x0 = np.zeros(self._nz)
        self._lam_a0 = np.zeros(self._nr)
        for i, a in enumerate((self._p, self._z0, self._lam_x0, self._lam_a0)):
            self._buf.set_arg(i, memoryview(a))
        self._out = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
        for i, a in enumerate(self._out):
            self._buf.set_res(i, memoryview(a))
        # views into p, in the order of the data Function's inputs
        ends = np.cumsum(self._p_sizes).tolist()
        sl = [slice(a, b) for a, b in zip([0, *ends[:-1]], ends, strict=True)]
        self._p_q, self._p_u, self._p_hist, self._p_meas = sl[0], sl[1], sl[2], sl[3]
        self._p_step = slice(sl[4].start, sl[8].stop)
        self._p_obs, self._p_Rprev = sl[9], sl[10]
        self._external = f.class_name() == "External" or self.compiled

    def _all_step_parameters(self) -> np.ndarray:
        """Time-dependent numbers of every step, (N, 4+4+4+4+4)."""
        rows = [
            np.concatenate([a if np.ndim(a) else [a] for a in step_numbers(self.constraints, k)])
            for k in range(self.problem.N)
        ]
        return np.array(rows)

    # ------------------------------------------------------------------ control loop
    def reset(self) -> None:
        """Start a new motion: container at rest at the problem's start pose."""
        if self.fused_step is not getattr(self, "_bound", None):
            self._bind()  # fused_step was replaced
        p = self._p
        p[:] = 0.0
        p[self._p_hist] = np.tile(self.problem.x0, 4)  # x_{k-3} .. x_k
        p[self._p_meas] = self._measured
        p[self._p_obs] = np.concatenate([-self.problem.R0[:, 2], np.zeros(3)])  # at rest
        p[self._p_Rprev] = self.problem.R0.ravel(order="F")
        self.observer_states = [p[self._p_obs].copy()]  # pendulum state at t_{k-1}, k = 0..
        self._u_prev = np.zeros(self._n)
        self._z0[:] = 0.0
        self._lam_x0[:] = 0.0
        self._lam_a0[:] = 0.0
        self._next_k = 0
        self.last: dict[str, Any] = {}

    def step(self, q: np.ndarray, t: float) -> np.ndarray:
        """Joint velocity command [rad/s] for the measured joint positions ``q`` at time ``t``.

        ``t`` must lie on the problem's grid (t = k dt). After t_f the command is zero. The
        result is always finite: when the QP has to relax constraints it uses its slacks
        (``self.last["slack"]``) and when its solver fails it falls back to the previous
        command (``self.last["status"]``).
        """
        q = self.problem.robot.check_q(q)
        k = self._step_index(t)
        if k >= self.problem.N:
            self.last = {"k": k, "status": "done", "slack": 0.0}
            return np.zeros(self._n)
        if k != self._next_k:
            raise ValueError(
                f"step(t={t}) out of sequence: expected t = {self._next_k * self.problem.dt}"
                " (call reset() to start again)"
            )
        if self.fused_step is not self._bound:
            self._bind()  # fused_step was replaced (e.g. by a compiled Function)
        n, p = self._n, self._p
        z, lam_x, lam_a, x_k, R_k, x_next, observer, u_cmd = self._out
        p[self._p_q] = q
        p[self._p_step] = self._step_params[k]
        tic = time.perf_counter()
        if k == 0:  # first step: re-linearize once at the first solution (u_prev is unknown)
            with self._quiet():
                self._evaluate()
                p[self._p_u] = z[:n]
                self._z0[:] = z
                self._lam_x0[:] = lam_x
                self._lam_a0[:] = lam_a
                success, status = self._evaluate()
        else:
            success, status = self._evaluate()
        elapsed = time.perf_counter() - tic
        slack = z[n:].copy()
        # u_cmd is clipped inside the fused step, which would turn a NaN into a bound: judge
        # the QP's own solution
        if np.isfinite(z).all() and np.isfinite(x_next).all():
            # u_cmd is the QP's solution clipped to its joint box inside the fused step
            # (solvers meet bounds only to their tolerance)
            u = u_cmd.copy()
            ok = success
            self._z0[:] = z
            self._lam_x0[:] = lam_x
            self._lam_a0[:] = lam_a
        else:
            u = self.safe_command(q, self._u_prev)
            ok = False
            status = f"fallback: previous command clipped to the joint box ({status})"
            slack = np.zeros(self._nr)
        if not np.isfinite(x_k).all():  # cannot happen for a finite q; guard the history
            x_k[:] = p[self._p_hist][9:]
        hist = p[self._p_hist]
        if self.history == "measured" or not ok:
            # measured history; and after a fallback the model's x_{k+1} is not trusted
            hist[:6] = hist[3:9].copy()
            hist[6:9] = x_k
            hist[9:] = x_k
        else:
            hist[:9] = hist[3:].copy()
            hist[9:] = x_next
        if np.isfinite(observer).all():
            p[self._p_obs] = observer
        p[self._p_Rprev] = R_k
        self.observer_states.append(p[self._p_obs].copy())
        p[self._p_u] = u
        self._u_prev = u
        self._next_k = k + 1
        self.last = {
            "k": k,
            "status": status,
            "success": ok,
            "fallback": not ok and status.startswith("fallback"),
            "slack": float(np.abs(slack).max()),
            "slack_rows": slack,
            "solve_time": elapsed,
            "x": x_k.copy(),
            "x_next": x_next.copy(),
            "R": R_k.reshape(3, 3, order="F").copy(),
        }
        return u

    def safe_command(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``u`` (non-finite entries as 0) clipped to the command's joint box at ``q``: inside
        the velocity limits, and towards the box at no more than them for a joint outside."""
        dt, vmax = self.problem.dt, self._vmax
        hi = np.clip((self._upper - q) / dt, -vmax, vmax)
        lo = np.minimum(np.clip((self._lower - q) / dt, -vmax, vmax), hi)
        return np.clip(np.where(np.isfinite(u), u, 0.0), lo, hi)

    def _evaluate(self) -> tuple[bool, str]:
        """One evaluation of the bound fused step: (success, solver status)."""
        self._eval()
        code = self._buf.ret()
        if not self._external:
            stats = self._buf.stats()
            ok = bool(stats.get("success", True)) and code == 0
            return ok, str(stats.get("return_status", "unknown"))
        if code == 0:
            return True, "success (compiled)"
        # a compiled QP that fails returns early, without its outputs: redo the step on the VM
        res = self._vm_step(self._p, self._z0, self._lam_x0, self._lam_a0)
        for a, v in zip(self._out, res, strict=True):
            a[:] = np.asarray(v).ravel()
        stats = self._vm_step.stats()
        return bool(stats.get("success", False)), str(stats.get("return_status", f"code {code}"))

    def _step_index(self, t: float) -> int:
        try:
            t = float(t)
        except (TypeError, ValueError) as err:
            raise ValueError(f"t must be a time in seconds, got {t!r}") from err
        k = round(t / self.problem.dt) if np.isfinite(t) else -1
        if k < 0 or t < -1e-9 or abs(k * self.problem.dt - t) > 1e-6:
            raise ValueError(f"t={t} is not on the control grid t = k*{self.problem.dt} s, k >= 0")
        return k

    # ------------------------------------------------------------------ rollout
    def describe(self) -> dict[str, Any]:
        """The options this controller solves with (recorded in ``traj.info``)."""
        return {
            "method": "receding_qp",
            "solver": self.solver,
            "variant": self.variant,
            "zeta": self.zeta,
            "tilt": self.tilt,
            "tilt_acceleration": self.tilt_acceleration,
            "free_yaw": self.free_yaw,
            "acceleration_bounds": self.acceleration_bounds,
            "manipulability": self.manipulability,
            "gradient": self.gradient,
            "linearize": self.linearize,
            "history": self.history,
            "acceleration_smoothing": self.acceleration_smoothing,
            "cone_fraction": self.cone_fraction,
            "compiled": self.compiled,
        }

    def run(self, q0: np.ndarray | None = None, **closed_loop: Any) -> Trajectory:
        """Roll out the whole motion through :func:`ocp_slosh.simulate.simulate` (default:
        the ideal plant, q_{k+1} = q_k + dt u_k; ``closed_loop``: its noise, latency, ...)."""
        from ocp_slosh.simulate import simulate  # noqa: PLC0415 - core service

        return simulate(self.problem, self, q0=q0, **closed_loop)


def step_numbers(cs: ConstraintSet, k: int) -> tuple:
    """The numbers step k of the receding QP needs from the shared constraint set:
    (w1_k, w1_{k-1}, w2_{k-1}, w2_k, velocity half-width_k, acceleration half-width_{k-1},
    1 if step k-1's acceleration corridor is active else 0, 1 at the last step else 0)."""
    steps = cs.steps
    prev = steps[k - 1] if k >= 1 else None
    if prev is not None and prev.acceleration_active:
        w1p, w2p, half_a, active = prev.w1, prev.w2, prev.half_acceleration, 1.0
    else:
        w1p, w2p, half_a, active = np.zeros(4), np.zeros(4), 1e9, 0.0
    put_down = 1.0 if k == cs.grid.N - 1 else 0.0  # the last step ends at rest
    return steps[k].w1, w1p, w2p, steps[k].w2, steps[k].half_velocity, half_a, active, put_down


def run_receding(problem: Problem, zeta: float = 0.0, **options: Any) -> Trajectory:
    """Roll out the receding QP on ``problem`` (see :class:`RecedingQP` for options)."""
    check_options(RecedingQP, options, "run_receding")
    return RecedingQP(problem, zeta, **options).run()
