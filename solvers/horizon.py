"""Offline whole-horizon NLP on the same constraints and objective (Ipopt via CasADi).

Decision: the joint positions q_1..q_N (q_0 is the start; u_k = (q_{k+1} - q_k)/dt). The
shared constraint set of :mod:`ocp_slosh.constraints` is imposed at every step: its stage
Function is mapped over the horizon, forward kinematics too, and the NLP is built once per
planner and reused for every solve. Objective: the shared objective, maximized
(``manipulability=False``: the paper's reference, minimum-norm joint velocities only).

Equivalent forms (each tested against the exact set in ``tests/test_horizon.py``):

* the tilt and put-down cones are held in their smooth inner form
  (:meth:`~ocp_slosh.constraints.ConstraintSet.tilt_cone_rows`, the online QP's form too),
  which implies the exact cone;
* at zeta = 0 the acceleration rows are left out: with a zero-width velocity corridor they
  are implied by the velocity rows (the minimum-jerk replan reproduces itself step after step,
  so x_{k+2} - 2 x_{k+1} + x_k equals the acceleration corridor's centre), and as redundant
  equalities they would make the constraint Jacobian rank-deficient.

The run's status is the verdict of :mod:`ocp_slosh.contract` on the exact set; Ipopt's own
status is kept in ``info["solver_status"]``.
"""

from __future__ import annotations

import time
from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet, check_zeta, tilt_mode
from ocp_slosh.contract import Verdict, warn_unless_success
from ocp_slosh.liquid import interval_step_function, rotation_rate
from ocp_slosh.metrics import verdict
from ocp_slosh.objective import shared_objective
from ocp_slosh.options import check_options, options_named_on_build_error
from ocp_slosh.problem import Problem
from ocp_slosh.trajectory import Trajectory
from ocp_slosh.validation import positive

#: scale of the (smooth-form) stage rows inside the NLP: velocity [m/s], acceleration * dt
#: [m/s], tilt (axis x specific force)/g, yaw [rad]
_ROW_SCALE = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
_FORM = "smooth"
#: nlpsol options that are CasADi's own, not Ipopt's (other keys get the "ipopt." prefix)
_CASADI_NLPSOL_KEYS = {
    "print_time",
    "error_on_fail",
    "expand",
    "hess_lag",
    "jac_g",
    "grad_f",
    "record_time",
    "verbose",
    "jit",
    "jit_options",
    "compiler",
}
_ROWS = len(_ROW_SCALE)


class SolverError(RuntimeError):
    """The NLP solver did not succeed; ``status`` is its return status, ``info`` the details."""

    def __init__(self, message: str, status: str, info: dict[str, Any]) -> None:
        super().__init__(message)
        self.status = status
        self.info = info


class HorizonNLP:
    """Whole-horizon planner.

    Args:
        problem: the transport problem.
        zeta: corridor width parameter [m] (>= 0).
        tilt: True/"quasi-static" (eq. 1) or False/"none" (stay upright).
        manipulability: include the manipulability term of the shared objective (False: the
            paper's reference, only the regularization of u).
        free_yaw, acceleration_bounds: as for :class:`~ocp_slosh.constraints.ConstraintSet`.
        hessian: ``"exact"`` (default) or ``"limited-memory"`` (L-BFGS).
        max_iter: Ipopt iteration limit; max_wall_time: wall-time limit [s].
        print_level: Ipopt print level (0 silent .. 12).
        tol: Ipopt tolerance (also used, divided by 100, as the constraint tolerance).
        on_failure: ``"raise"`` (SolverError with Ipopt's status) or ``"return"`` (the
            trajectory with ``info["status"]``).
        ipopt_options: extra Ipopt options.
        slosh_model: add the equivalent pendulum of the liquid (states at every sample,
            discretized exactly as :func:`~ocp_slosh.liquid.simulate_slosh`) with a bound on
            the surface angle relative to the container during the motion and on the
            liquid's residual energy at arrival (as an equivalent amplitude).
        slosh_bound_deg: surface angle bound during the motion [deg].
        residual_bound_deg: residual slosh amplitude bound after arrival [deg].
        slosh_hessian: ``"exact"`` (default) or ``"gauss-newton"`` (leaves out the curvature
            of the pendulum's interval map: 3x cheaper iterations, slower convergence).
        compiled: generate C code for the exact Hessian and compile it (when a C compiler is
            present; the CasADi VM otherwise). The first build compiles for several
            seconds, later builds load it from the cache.
    """

    def __init__(
        self,
        problem: Problem,
        zeta: float = 0.0,
        tilt: bool | str = True,
        manipulability: bool = True,
        free_yaw: bool | None = None,
        acceleration_bounds: bool | None = None,
        hessian: str = "exact",
        max_iter: int = 500,
        max_wall_time: float = 120.0,
        print_level: int = 0,
        tol: float = 1e-8,
        on_failure: str = "raise",
        ipopt_options: dict[str, Any] | None = None,
        slosh_model: bool = False,
        slosh_bound_deg: float = 0.3,
        residual_bound_deg: float = 0.15,
        slosh_hessian: str = "exact",
        compiled: bool = False,
    ) -> None:
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp_slosh.Problem, got {type(problem).__name__}")
        if hessian not in ("exact", "limited-memory"):
            raise ValueError(f"hessian must be 'exact' or 'limited-memory', got {hessian!r}")
        if on_failure not in ("raise", "return"):
            raise ValueError(f"on_failure must be 'raise' or 'return', got {on_failure!r}")
        if (
            not isinstance(max_iter, (int, np.integer))
            or isinstance(max_iter, bool)
            or max_iter < 0
        ):
            raise ValueError(f"max_iter must be a whole number >= 0, got {max_iter!r}")
        max_wall_time = positive(max_wall_time, "max_wall_time")
        tol = positive(tol, "tol")
        if not isinstance(print_level, (int, np.integer)) or not 0 <= print_level <= 12:
            raise ValueError(f"print_level must be a whole number in 0..12, got {print_level!r}")
        if ipopt_options is not None and not isinstance(ipopt_options, dict):
            raise ValueError(
                f"ipopt_options must be a dict of Ipopt options, got {ipopt_options!r}"
            )
        self.problem = problem
        self.zeta = check_zeta(zeta)
        self.tilt = tilt_mode(tilt)
        self.manipulability = bool(manipulability)
        if self.tilt == "dynamic":
            raise NotImplementedError(
                "tilt='dynamic' is an online option; offline use slosh_model=True"
            )
        self.constraints = ConstraintSet(
            problem,
            self.zeta,
            tilt=self.tilt,
            free_yaw=free_yaw,
            acceleration_bounds=acceleration_bounds,
        )
        self.free_yaw = self.constraints.free_yaw
        self.hessian = hessian
        self.slosh_model = bool(slosh_model)
        self.compiled = bool(compiled)
        self.hessian_compiled = False
        if slosh_hessian not in ("exact", "gauss-newton"):
            raise ValueError(
                f"slosh_hessian must be 'exact' or 'gauss-newton', got {slosh_hessian!r}"
            )
        self.slosh_hessian = slosh_hessian
        self.slosh_bound_deg = positive(slosh_bound_deg, "slosh_bound_deg")
        self.residual_bound_deg = positive(residual_bound_deg, "residual_bound_deg")
        self.on_failure = on_failure
        self._options = {
            "ipopt.print_level": int(print_level),
            "print_time": False,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(max_iter),
            "ipopt.max_wall_time": float(max_wall_time),
            "ipopt.tol": float(tol),
            "ipopt.constr_viol_tol": float(tol) / 100,
            "ipopt.hessian_approximation": hessian,
            "error_on_fail": False,
            # the adaptive barrier with the probing oracle: from a nearly feasible warm start
            # the default oracle drops mu at once and crawls (86 vs 24 iterations on A)
            **(
                {"ipopt.mu_strategy": "adaptive", "ipopt.mu_oracle": "probing"}
                if hessian == "exact"
                else {}
            ),
            **{
                (k if k.startswith("ipopt.") or k in _CASADI_NLPSOL_KEYS else f"ipopt.{k}"): v
                for k, v in (ipopt_options or {}).items()
            },
        }
        with options_named_on_build_error("horizon NLP", "ipopt_options", ipopt_options):
            self._build()

    # ------------------------------------------------------------------ build once
    def _build(self) -> None:
        prob, cs = self.problem, self.constraints
        kin = prob.robot.kinematics
        n, N, dt = prob.robot.nq, prob.N, prob.dt
        Q = ca.MX.sym("Q", n, N)  # q_1 .. q_N
        q_all = ca.horzcat(ca.DM(prob.q0), Q)
        P, R = kin.fk.map(N + 1)(q_all)  # (3, N+1), (3, 3 (N+1))
        K = cs.n_stages  # N+2: the last stage is the rest after arrival
        X = ca.horzcat(P[:, 0], P[:, 0], P, P[:, N], P[:, N], P[:, N])  # rest-padded (3, N+6)
        windows = ConstraintSet.stage_windows(X, K)
        R_stages = ca.horzcat(R, R[:, 3 * N :])
        w1, w2 = cs.stage_parameters
        G = cs.stage_function(_FORM).map(K)(windows, R_stages, w1, w2)  # (rows, N+2)
        lo, hi = cs.bounds_for(_FORM)
        scale = _ROW_SCALE.copy()
        if self.zeta > 0:  # at zeta = 0 the acceleration rows repeat the velocity rows
            scale[3:6] = dt
        keep = (np.isfinite(lo) | np.isfinite(hi)) & (scale[:, None] > 0)
        rows, cols = np.nonzero(keep.T)  # order: step by step
        idx = (cols + _ROWS * rows).tolist()  # column-major index into G
        g_parts = [ca.vec(G)[idx] * ca.DM(scale[cols])]
        lbg = [lo.T[keep.T] * scale[cols]]
        ubg = [hi.T[keep.T] * scale[cols]]
        U = (Q - ca.horzcat(ca.DM(prob.q0), Q[:, : N - 1])) / dt
        vmax = np.tile(prob.robot.velocity_limit, N)
        g_parts.append(ca.vec(U))
        lbg.append(-vmax)
        ubg.append(vmax)
        m = kin.manipulability.map(N)(Q)
        J = -self._velocity_weight * ca.sumsqr(U) / N
        if self.manipulability:
            J = J + ca.sum2(m) / (N * prob.m_max)
        variables = [ca.vec(Q)]
        self._lbx = [np.tile(prob.robot.lower, N)]
        self._ubx = [np.tile(prob.robot.upper, N)]
        n_base = int(sum(v.numel() for v in g_parts))
        if self.slosh_model:
            S = ca.MX.sym("S", 6, N + 2)  # pendulum states at t_0 .. t_{N+1}
            variables.append(ca.vec(S))
            self._lbx.append(np.full(6 * (N + 2), -np.inf))
            self._ubx.append(np.full(6 * (N + 2), np.inf))
            s_all = ca.horzcat(ca.DM(self._rest_state), S)
            g_sl, lo_sl, hi_sl = self._slosh_rows(q_all, s_all)
            g_parts.append(g_sl)
            lbg.append(lo_sl)
            ubg.append(hi_sl)
        x = ca.vertcat(*variables)
        g = ca.vertcat(*g_parts)
        self._lbg, self._ubg = np.concatenate(lbg), np.concatenate(ubg)
        self._lbx, self._ubx = np.concatenate(self._lbx), np.concatenate(self._ubx)
        options = dict(self._options)
        if self.hessian == "exact":
            hess = self._hessian_of_lagrangian(keep, scale, n_base, int(g.numel()))
            if self.compiled:  # C code for the Hessian (56 % of a solve on the VM)
                from .codegen import compile_function  # noqa: PLC0415 - optional path

                hess = compile_function(hess, "horizon_hess_lag") or hess
            self.hessian_compiled = hess.class_name() == "External"
            options["hess_lag"] = hess
        self._solver = ca.nlpsol("horizon_nlp", "ipopt", {"x": x, "f": -J, "g": g}, options)
        self.n_variables, self.n_constraints = int(x.numel()), int(g.numel())

    @property
    def _velocity_weight(self) -> float:
        """Weight of mean ||u||^2 in the NLP's objective: the shared regularization, or 1 for
        the minimum-norm reference (``manipulability=False``)."""
        return self.problem.options["regularization"] if self.manipulability else 1.0

    # ------------------------------------------------------------------ liquid model
    @property
    def _rest_state(self) -> np.ndarray:
        """Pendulum at rest in the upright start container: r = -z_0, rdot = 0."""
        return np.concatenate([-self.problem.R0[:, 2], np.zeros(3)])

    def _slosh_slots(self) -> np.ndarray:
        """Per interval j = 0..N+1 (the state at t_j from the one at t_{j-1}): the indices of
        q_{j-2}..q_{j+1} in q_all (clipped to the motion) and of the states in s_all."""
        N = self.problem.N
        return np.array(
            [[min(max(j + i - 2, 0), N) for i in range(4)] + [j, j + 1] for j in range(N + 2)]
        )

    def _slosh_local(self) -> tuple[ca.Function, int]:
        """Local rows of one interval j as an SX Function of
        (y = [q_{j-2}, q_{j-1}, q_j, q_{j+1}, s_{j-1}, s_j], flag) -> 7 rows:
        s_j - Phi(s_{j-1}, a_{j-1}, a_j, w) (6), then, for j <= N (flag 1), 1 + r_j . z_j (the
        surface angle relative to the container, as 1 - cos) or, for j = N+1 (flag 0), the
        residual energy of the liquid E/(g l) = |rdot|^2/(2 w1^2) + 1 + r_z."""
        y, flag, z_of_y, z, rows_of_z = self._slosh_pieces()
        rows = ca.substitute(rows_of_z, z, z_of_y)
        return ca.Function("slosh_rows", [y, flag], [rows]), 7

    def _slosh_pieces(self) -> tuple[ca.SX, ca.SX, ca.SX, ca.SX, ca.SX]:
        """The interval's rows through the intermediate z = (s_{j-1}, s_j, a_{j-1}, a_j, w,
        axis_j) (24): the rows are a function of z only, and z of y only."""
        prob = self.problem
        kin = prob.robot.kinematics
        n, dt = prob.robot.nq, prob.dt
        y = ca.SX.sym("y", 4 * n + 12)
        flag = ca.SX.sym("flag")
        qs = [y[i * n : (i + 1) * n] for i in range(4)]
        pos = [kin.fk(qi)[0] for qi in qs]
        R_prev, R_new = kin.fk(qs[1])[1], kin.fk(qs[2])[1]
        z_of_y = ca.vertcat(
            y[4 * n :],  # s_{j-1}, s_j
            (pos[2] - 2 * pos[1] + pos[0]) / dt**2,  # a_{j-1}
            (pos[3] - 2 * pos[2] + pos[1]) / dt**2,  # a_j
            rotation_rate(R_prev, R_new, dt),
            R_new[:, 2],
        )
        z = ca.SX.sym("z", 24)
        liquid = prob.container
        phi = interval_step_function(dt)(
            z[0:6], z[12:15], z[15:18], z[18:21], ca.DM(liquid.pendulum_params)
        )
        r, rdot = z[6:9], z[9:12]
        surface = 1 + ca.dot(r, z[21:24])
        energy = ca.sumsqr(rdot) / (2 * liquid.natural_frequency**2) + 1 + r[2]
        rows = ca.vertcat(z[6:12] - phi, flag * surface + (1 - flag) * energy)
        return y, flag, z_of_y, z, rows

    def _slosh_hessian(self) -> ca.Function:
        """Hessian of lam' rows(y) by the chain rule through z: J_z' H_z J_z + sum_i g_i
        hess(z_i): the pendulum's curvature is taken in 24 variables instead of 40."""
        y, flag, z_of_y, z, rows = self._slosh_pieces()
        lam = ca.SX.sym("lam", 7)
        H_z, g_z = ca.hessian(ca.dot(lam, rows), z)
        if self.slosh_hessian == "gauss-newton":  # curvature of the surface/energy row only
            H_z = ca.hessian(lam[6] * rows[6], z)[0]
        outer = ca.Function("outer", [z, lam, flag], [H_z, g_z])
        g_sym = ca.SX.sym("g", 24)
        inner = ca.Function(
            "inner", [y, g_sym], [ca.hessian(ca.dot(g_sym, z_of_y), y)[0], ca.jacobian(z_of_y, y)]
        )
        Hz_y, gz_y = outer(z_of_y, lam, flag)
        hess_z, J_z = inner(y, gz_y)
        return ca.Function("slosh_hessian", [y, lam, flag], [J_z.T @ Hz_y @ J_z + hess_z])

    def _slosh_inputs(self, q_all: ca.MX, s_all: ca.MX) -> tuple[ca.MX, np.ndarray]:
        slots = self._slosh_slots()
        Y = ca.horzcat(
            *[
                ca.vertcat(*[q_all[:, i] for i in sl[:4]], s_all[:, sl[4]], s_all[:, sl[5]])
                for sl in slots
            ]
        )
        flags = np.array([[1.0] * (self.problem.N + 1) + [0.0]])
        return Y, flags

    def _slosh_rows(self, q_all: ca.MX, s_all: ca.MX) -> tuple[ca.MX, np.ndarray, np.ndarray]:
        """Pendulum dynamics (equalities), surface-angle bound, residual-energy bound."""
        N = self.problem.N
        f, nrows = self._slosh_local()
        Y, flags = self._slosh_inputs(q_all, s_all)
        G = f.map(N + 2)(Y, flags)
        lo = np.zeros((nrows, N + 2))
        hi = np.zeros((nrows, N + 2))
        lo[6, :] = -np.inf
        hi[6, : N + 1] = 1 - np.cos(np.radians(self.slosh_bound_deg))
        hi[6, N + 1] = 1 - np.cos(np.radians(self.residual_bound_deg))
        return ca.vec(G), lo.T.ravel(), hi.T.ravel()

    # ------------------------------------------------------------------ Hessian
    def _hessian_of_lagrangian(
        self, keep: np.ndarray, scale: np.ndarray, n_base: int, n_g: int
    ) -> ca.Function:
        """Exact Hessian of lam_f f + lam_g' g, assembled from small per-step Hessians.

        Each step's rows (and its objective term) depend on a few neighbouring variables
        only (q_{k-2}..q_{k+2}; with the liquid model also two pendulum states), so each
        local Hessian is built symbolically once, mapped over the horizon and scattered into
        the banded global Hessian by constant sparse selections: no per-solve graph building.
        """
        prob, cs = self.problem, self.constraints
        kin = prob.robot.kinematics
        n, N, dt = prob.robot.nq, prob.N, prob.dt
        nq_var = n * N
        n_x = nq_var + (6 * (N + 2) if self.slosh_model else 0)
        x = ca.MX.sym("x", n_x)
        lam_f = ca.MX.sym("lam_f")
        lam_g = ca.MX.sym("lam_g", n_g)
        q_all = ca.horzcat(ca.DM(prob.q0), ca.reshape(x[:nq_var], n, N))  # q_0 .. q_N
        q_offset = [-1] + [(j - 1) * n for j in range(1, N + 1)]  # q_0 is not a variable

        terms = []  # (mapped local Hessian blocks, offsets (K, ny))
        # --- shared constraint rows and the objective's manipulability term, per step k
        Y = ca.SX.sym("Y", n, 5)  # q_{k-2} .. q_{k+2}
        lam = ca.SX.sym("lam", _ROWS)
        w_obj = ca.SX.sym("w_obj")  # lam_f, or 0 at k = 0 (q_0 is fixed)
        w1s, w2s = ca.SX.sym("w1", 4), ca.SX.sym("w2", 4)
        pos = [kin.fk(Y[:, i])[0] for i in range(5)]
        g_k = cs.stage_function(_FORM)(ca.horzcat(*pos), kin.fk(Y[:, 2])[1], w1s, w2s)
        ell = ca.dot(lam, g_k * ca.DM(scale))
        if self.manipulability:
            ell = ell - w_obj * kin.manipulability(Y[:, 2]) / (N * prob.m_max)
        y = ca.vec(Y)
        H_step = ca.Function("step_hessian", [y, lam, w_obj, w1s, w2s], [ca.hessian(ell, y)[0]])
        K = cs.n_stages
        slots = np.array([[min(max(k + j - 2, 0), N) for j in range(5)] for k in range(K)])
        Ys = ca.horzcat(*[ca.vec(q_all[:, slots[k]]) for k in range(K)])
        rows, cols = np.nonzero(keep.T)
        E = ca.DM(
            ca.Sparsity.triplet(
                _ROWS * K, n_g, (cols + _ROWS * rows).tolist(), list(range(len(rows)))
            ),
            1.0,
        )
        lam_stage = ca.reshape(E @ lam_g, _ROWS, K)
        w1, w2 = cs.stage_parameters
        w_obj = ca.horzcat(0, ca.repmat(lam_f, 1, N), 0)  # m(q_k) enters J for k = 1..N
        blocks = H_step.map(K)(Ys, lam_stage, w_obj, w1, w2)
        offsets = [[q_offset[j] for j in sl] for sl in slots]
        terms.append((blocks, offsets, [n] * 5))

        # --- liquid model rows, per interval
        if self.slosh_model:
            s_all = ca.horzcat(ca.DM(self._rest_state), ca.reshape(x[nq_var:], 6, N + 2))
            nrows = 7
            H_sl = self._slosh_hessian()
            Y_sl, flags = self._slosh_inputs(q_all, s_all)
            lam_sl = ca.reshape(lam_g[n_base:], nrows, N + 2)
            blocks_sl = H_sl.map(N + 2)(Y_sl, lam_sl, flags)
            s_offset = [-1] + [nq_var + 6 * (j - 1) for j in range(1, N + 3)]
            offsets_sl = [
                [q_offset[i] for i in sl[:4]] + [s_offset[sl[4]], s_offset[sl[5]]]
                for sl in self._slosh_slots()
            ]
            terms.append((blocks_sl, offsets_sl, [n] * 4 + [6, 6]))

        H = ca.MX(n_x, n_x)
        for blocks, offsets, sizes in terms:
            H = H + _scatter(blocks, offsets, sizes, n_x)
        # the regularization w_u ||U||^2 / N with U = D q + const: constant Hessian
        D = (
            ca.DM.eye(nq_var) / dt
            - ca.DM(
                ca.Sparsity.triplet(
                    nq_var, nq_var, list(range(n, nq_var)), list(range(nq_var - n))
                ),
                1.0,
            )
            / dt
        )
        reg = ca.DM(n_x, n_x)
        reg[:nq_var, :nq_var] = (2 * self._velocity_weight / N) * (D.T @ D)
        H = H + lam_f * reg
        return ca.Function(
            "hess_lag",
            [x, ca.MX.sym("p", 0), lam_f, lam_g],
            [ca.triu(H)],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )

    # ------------------------------------------------------------------ solve
    def initial_guess(self, warm_start: Trajectory | str | None) -> tuple[np.ndarray, str, Any]:
        """Joint positions (N+1, n) to start from, a label and the online trajectory if any."""
        from .receding import RecedingQP  # noqa: PLC0415 - sibling solver

        if self.slosh_model and warm_start is None:
            # refine the quasi-static plan: from the online rollout Ipopt struggles to find
            # the slosh-free region, from the quasi-static optimum it gets there directly
            plain = HorizonNLP(
                self.problem,
                self.zeta,
                tilt=self.tilt,
                manipulability=self.manipulability,
                free_yaw=self.free_yaw,
                acceleration_bounds=self.constraints.acceleration_bounds,
                on_failure="raise",
            ).solve(None)
            return plain.q, "quasi-static offline", plain
        same_set = {
            "tilt": self.tilt,
            "free_yaw": self.free_yaw,
            "acceleration_bounds": self.constraints.acceleration_bounds,
        }
        if warm_start is None or warm_start == "online":
            online = RecedingQP(
                self.problem, self.zeta, manipulability=self.manipulability, **same_set
            ).run(warn=False)
            return online.q, "online", online
        if isinstance(warm_start, str):
            if warm_start != "reference":
                raise ValueError(
                    f"warm_start must be None, 'online', 'reference' or a "
                    f"Trajectory, got {warm_start!r}"
                )
            ref = RecedingQP(self.problem, 0.0, manipulability=False, **same_set).run(warn=False)
            return ref.q, "reference", None
        if isinstance(warm_start, Trajectory):
            if warm_start.q.shape != (self.problem.N + 1, self.problem.robot.nq):
                raise ValueError(
                    f"warm_start.q must have shape "
                    f"{(self.problem.N + 1, self.problem.robot.nq)}, got "
                    f"{warm_start.q.shape}"
                )
            if not np.all(np.isfinite(warm_start.q)):
                raise ValueError("warm_start.q has non-finite entries")
            return warm_start.q, "trajectory", warm_start
        raise ValueError(
            f"warm_start must be None, 'online', 'reference' or a Trajectory, got "
            f"{type(warm_start).__name__}"
        )

    def pendulum_states(self, q: np.ndarray) -> np.ndarray:
        """Pendulum states (N+2, 6) at t_0..t_{N+1} along joint positions ``q`` (N+1, n),
        with the discretization of the NLP (and of simulate_slosh)."""
        prob = self.problem
        traj = Trajectory.from_joints(prob.robot, prob.grid.t, q)
        x = np.vstack([traj.x[:1], traj.x[:1], traj.x, traj.x[-1:], traj.x[-1:]])
        a = (x[2:] - 2 * x[1:-1] + x[:-2]) / prob.dt**2  # a_{-1} .. a_{N+1}
        R = np.concatenate([traj.R, traj.R[-1:]])
        step = interval_step_function(prob.dt)
        params = prob.container.pendulum_params
        state = self._rest_state
        out = []
        for j in range(prob.N + 2):
            w = rotation_rate(R[j - 1], R[j], prob.dt) if 1 <= j <= prob.N else np.zeros(3)
            state = np.asarray(step(state, a[j], a[j + 1], w, params)).ravel()
            out.append(state)
        return np.array(out)

    def solve(self, warm_start: Trajectory | str | None = None, warn: bool = True) -> Trajectory:
        """Solve the NLP from ``warm_start``: None / "online" (run the receding QP first, the
        default), "reference" (the paper's reference rollout: a cold start), or a Trajectory.
        With ``slosh_model``, None starts from the quasi-static offline plan (itself started
        from the online rollout).
        """
        prob = self.problem
        q_init, label, start_traj = self.initial_guess(warm_start)
        q_init = np.vstack([prob.q0, np.clip(q_init[1:], prob.robot.lower, prob.robot.upper)])
        x0 = [q_init[1:].ravel()]
        if self.slosh_model:
            x0.append(self.pendulum_states(q_init).ravel())  # vec(S): s_0, s_1, ..
        tic = time.perf_counter()
        sol = self._solver(
            x0=np.concatenate(x0), lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg
        )
        elapsed = time.perf_counter() - tic
        stats = self._solver.stats()
        x_opt = np.asarray(sol["x"]).ravel()
        n_q = prob.N * prob.robot.nq
        q = np.vstack([prob.q0, x_opt[:n_q].reshape(prob.N, prob.robot.nq)])
        traj = Trajectory.from_joints(prob.robot, prob.grid.t, q)
        solver_status = str(stats.get("return_status", "unknown"))
        info = {
            "method": "horizon_nlp",
            "solver": "ipopt",
            "zeta": self.zeta,
            "tilt": self.tilt,
            "manipulability": self.manipulability,
            "free_yaw": self.free_yaw,
            "acceleration_bounds": self.constraints.acceleration_bounds,
            "hessian": self.hessian,
            "solver_status": solver_status,
            "solver_success": bool(stats.get("success", False)),
            "iterations": int(stats.get("iter_count", -1)),
            "solve_time": elapsed,
            "objective": shared_objective(prob, traj.q, traj.u),
            "warm_start": label,
            "start_objective": shared_objective(prob, q_init, np.diff(q_init, axis=0) / prob.dt),
            "arrival_error": float(np.linalg.norm(traj.x[-1] - prob.xf)),
            "n_variables": self.n_variables,
            "n_constraints": self.n_constraints,
        }
        if self.slosh_model:
            info["slosh_model"] = True
            info["pendulum_states"] = x_opt[n_q:].reshape(prob.N + 2, 6)
        if start_traj is not None and start_traj.info.get("method") == "receding_qp":
            info["online_objective"] = start_traj.info["objective"]
            info["online_step_times"] = start_traj.info.get("step_times")
        elif start_traj is not None and "online_objective" in start_traj.info:
            info["online_objective"] = start_traj.info["online_objective"]
            info["quasi_static_objective"] = start_traj.info["objective"]
        traj.info = info
        if np.all(np.isfinite(q)):
            judged = verdict(traj, prob)
        else:  # never seen; the verdict cannot measure a non-finite plan
            judged = Verdict("solver_failed", "the solver returned a non-finite plan", None, 0.0)
        info.update(judged.as_info())
        if not info["solver_success"] and self.on_failure == "raise":
            raise SolverError(
                f"Ipopt did not solve the horizon NLP ({prob.name}, zeta={self.zeta}): "
                f"status {solver_status!r} after {info['iterations']} iterations, "
                f"{elapsed:.1f} s; {info['status_message']}",
                solver_status,
                info,
            )
        if warn:
            warn_unless_success(judged, "HorizonNLP")
        return traj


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


def plan_offline(
    problem: Problem, zeta: float = 0.0, warm_start: Trajectory | str | None = None, **options: Any
) -> Trajectory:
    """Plan the whole motion with the horizon NLP (see :class:`HorizonNLP` for options)."""
    check_options(HorizonNLP, options, "plan_offline")
    return HorizonNLP(problem, zeta, **options).solve(warm_start)
