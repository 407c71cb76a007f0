"""Fast whole-horizon planner: the horizon NLP from compiled per-step functions (issue 13).

Same decision, constraints and objective as :class:`~ocp_slosh.solvers.HorizonNLP` (joint
positions q_1..q_N; the shared stage rows of :mod:`ocp_slosh.constraints` in their smooth
form, the joint limits, |u| within the velocity limits; the shared objective maximized), so
Ipopt converges to the same KKT point. What differs is how the derivatives are computed:

* every step k = 0..N+1 depends on the window q_{k-2}..q_{k+2} only (clipped to the motion;
  q_0 is a constant). One SX Function per step gives its rows, their Jacobian in the window,
  the Hessian of its Lagrangian term, and the manipulability with its gradient. These four
  small Functions are independent of N; they are compiled to C once
  (:func:`~ocp_slosh.solvers.codegen.compile_function`, cached on disk: later builds load
  them in milliseconds) and mapped over the horizon (optionally in threads);
* the global Jacobian and Hessian are assembled from the mapped local blocks by one constant
  sparse matrix product (``A @ blocks``) reinterpreted with the global sparsity
  (``sparsity_cast``), so the CasADi graph has a handful of nodes for any N and nothing is
  code-generated per N.

Ipopt gets these as ``grad_f``, ``jac_g`` and ``hess_lag``; its options are HorizonNLP's
(adaptive barrier with the probing oracle, tol 1e-8, constraint tolerance tol/100), so it
takes the same (or nearly the same) iterations to the same point (A zeta=0.3 and B
zeta=0.1, N=100..2000, warm and cold: see benchmarks/results/backends.md).
Measured on this 2-core machine (issue 13):

* the derivatives cost ~1/15 of HorizonNLP's (A, N=200, one solve of 24 iterations: Hessian
  0.87 s -> 0.05 s, constraint Jacobian 0.35 s -> 0.02 s); what is left is
  Ipopt with MUMPS on the KKT system (65-75 % of a solve), which grows faster than N (fronts
  of the 5-step window), so the speed-up is ~3x at N=100..1000 and ~2x at N=2000;
* first build of a (problem, dt): ~13 s, mostly compiling the local Hessian (650 kB of C);
  later builds load the cached libraries (0.3-0.9 s);
* ``threads=2`` (mapped Functions in threads): no gain, MUMPS already runs 2 OpenMP threads;
* ``hessian="convex-objective"`` (no curvature of the manipulability, the rows' curvature
  kept): does not converge in 500 iterations on A zeta=0.3 N=200 (J within 9e-9 but
  Ipopt's tolerance is not reached): kept only to measure it;
* MUMPS without scaling (``mumps_permuting_scaling=0, mumps_scaling=0``): 20-35 % less time
  at N=200 but 45 instead of 28 iterations at N=1000: not used.

``solver="fatrop"`` builds the stage-wise transcription of :mod:`.stagewise_fatrop` (states
(q_k, q_{k-1}, q_{k-2}, q_{k-3}), controls u_k, linear dynamics) for fatrop; it does not
converge on the benchmark tasks (see that module).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from ocp_slosh.constraints import ConstraintSet, check_zeta, tilt_mode
from ocp_slosh.contract import warn_unless_success
from ocp_slosh.metrics import verdict
from ocp_slosh.objective import shared_objective
from ocp_slosh.problem import Problem
from ocp_slosh.trajectory import Trajectory
from ocp_slosh.validation import one_of, positive

from . import horizon_start
from .sparse_assembly import assemble, nonzeros

#: scale of the smooth stage rows: velocity [m/s], acceleration * dt [m/s] (0: left out at
#: zeta = 0, where the velocity rows imply them), tilt (axis x specific force)/g, yaw [rad]
ROW_SCALE = np.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0])
ROWS = len(ROW_SCALE)
HESSIANS = ("exact", "convex-objective")
SOLVERS = ("ipopt", "fatrop")
_FORM = "smooth"


class StagewiseNLP:
    """Whole-horizon planner with compiled per-step derivatives.

    Args:
        problem: the transport problem.
        zeta: corridor width parameter [m] (>= 0).
        solver: ``"ipopt"`` (default) or ``"fatrop"`` (stage-wise transcription, experimental).
        hessian: ``"exact"`` or ``"convex-objective"`` (no curvature of the manipulability).
        tilt, free_yaw, acceleration_bounds: as for :class:`~ocp_slosh.constraints.ConstraintSet`.
        compiled: compile the per-step Functions to C (cached); False: the CasADi VM.
        threads: threads for the mapped per-step Functions (1: serial).
        max_iter, max_wall_time, tol, print_level: Ipopt's (fatrop's) limits and output.
        solver_options: extra options for the solver (Ipopt names without prefix).
        cache_dir: folder of the compiled Functions (default: the codegen cache).
    """

    def __init__(
        self,
        problem: Problem,
        zeta: float = 0.0,
        solver: str = "ipopt",
        hessian: str = "exact",
        tilt: bool | str = True,
        free_yaw: bool | None = None,
        acceleration_bounds: bool | None = None,
        compiled: bool = True,
        threads: int = 1,
        max_iter: int = 500,
        max_wall_time: float = 120.0,
        tol: float = 1e-8,
        print_level: int = 0,
        solver_options: dict[str, Any] | None = None,
        cache_dir: str | Path | None = None,
    ) -> None:
        if not isinstance(problem, Problem):
            raise ValueError(f"problem must be an ocp_slosh.Problem, got {type(problem).__name__}")
        one_of("solver", solver, SOLVERS)
        one_of("hessian", hessian, HESSIANS)
        if not isinstance(threads, int) or threads < 1:
            raise ValueError(f"threads must be a whole number >= 1, got {threads!r}")
        self.problem, self.solver, self.hessian = problem, solver, hessian
        self.zeta = check_zeta(zeta)
        self.tilt = tilt_mode(tilt)
        if self.tilt == "dynamic":
            raise NotImplementedError("tilt='dynamic' is an online option")
        self.constraints = ConstraintSet.for_solver(
            problem,
            self.zeta,
            self.tilt,
            free_yaw=free_yaw,
            acceleration_bounds=acceleration_bounds,
            solver="StagewiseNLP",  # it does not impose family 6: refused
        )
        self.free_yaw = self.constraints.free_yaw
        self.manipulability, self.slosh_model = True, False  # the shared objective, no liquid
        self.compiled, self.threads, self.cache_dir = bool(compiled), threads, cache_dir
        self.tol = positive(tol, "tol")
        self.limits = {
            "max_iter": int(max_iter),
            "max_wall_time": positive(max_wall_time, "max_wall_time"),
        }
        self.print_level = int(print_level)
        self.solver_options = dict(solver_options or {})
        tic = time.perf_counter()
        self._layout()
        if solver == "ipopt":
            self._build_ipopt()
        else:
            from .stagewise_fatrop import build_fatrop  # noqa: PLC0415 - optional backend

            self._fatrop = build_fatrop(self)
        self.build_time = time.perf_counter() - tic

    # ------------------------------------------------------------------ layout
    def _layout(self) -> None:
        """Row scales, kept rows, and each step's window of joint slots (clipped to 0..N)."""
        prob, cs = self.problem, self.constraints
        N, dt = prob.N, prob.dt
        lo, hi = cs.bounds_for(_FORM)
        scale = ROW_SCALE.copy()
        if self.zeta > 0:
            scale[3:6] = dt
        self.scale = scale
        self.keep = (np.isfinite(lo) | np.isfinite(hi)) & (scale[:, None] > 0)  # (ROWS, K)
        self.K = cs.n_stages
        self.slots = np.array(
            [[min(max(k + j - 2, 0), N) for j in range(5)] for k in range(self.K)]
        )
        ks, rs = np.nonzero(self.keep.T)  # stage by stage
        self.row_of = np.full((self.K, ROWS), -1)
        self.row_of[ks, rs] = np.arange(len(ks))
        self.n_rows = len(ks)
        self.lbg_rows = lo.T[self.keep.T] * scale[rs]
        self.ubg_rows = hi.T[self.keep.T] * scale[rs]

    # ------------------------------------------------------------------ local functions
    def local_functions(self) -> dict[str, ca.Function]:
        """The per-step SX Functions (inputs: the window y = vec(q_{k-2}..q_{k+2}), w1, w2):
        rows, rows and their Jacobian, the Hessian of lam' rows - w_obj m(q_k), and m(q) with
        its gradient."""
        prob, cs = self.problem, self.constraints
        kin, n = prob.robot.kinematics, prob.robot.nq
        Y = ca.SX.sym("Y", n, 5)
        y = ca.vec(Y)
        w1, w2 = ca.SX.sym("w1", 4), ca.SX.sym("w2", 4)
        pos = [kin.fk(Y[:, i])[0] for i in range(5)]
        g = cs.stage_function(_FORM)(ca.horzcat(*pos), kin.fk(Y[:, 2])[1], w1, w2) * ca.DM(
            self.scale
        )
        lam, w_obj = ca.SX.sym("lam", ROWS), ca.SX.sym("w_obj")
        ell = ca.dot(lam, g) - w_obj * kin.manipulability(Y[:, 2])
        H = ca.triu(ca.hessian(ell, y)[0])
        Jg = ca.jacobian(g, y)
        q = ca.SX.sym("q", n)
        m = kin.manipulability(q)
        return {
            "rows": ca.Function("sw_rows", [y, w1, w2], [g]),
            "jac": ca.Function("sw_jac", [y, w1, w2], [g, nonzeros(Jg)]),
            "hess": ca.Function("sw_hess", [y, lam, w_obj, w1, w2], [nonzeros(H)]),
            "manip": ca.Function("sw_manip", [q], [m, ca.gradient(m, q)]),
            "_sparsity": ca.Function("sw_sp", [y, lam, w_obj, w1, w2], [Jg, H]),
        }

    def _compiled(self, funs: dict[str, ca.Function]) -> dict[str, ca.Function]:
        out = dict(funs)
        self.compile_time = 0.0
        if not self.compiled:
            return out
        from .codegen import compile_function  # noqa: PLC0415 - optional fast path

        for key in ("rows", "jac", "hess", "manip"):
            tic = time.perf_counter()
            f = compile_function(
                funs[key], f"{funs[key].name()}_{self.problem.robot.nq}", self.cache_dir
            )
            self.compile_time += time.perf_counter() - tic
            if f is not None:
                out[key] = f
        return out

    def _mapped(self, f: ca.Function, n: int) -> ca.Function:
        return f.map(n, "thread", self.threads) if self.threads > 1 else f.map(n)

    # ------------------------------------------------------------------ the NLP for Ipopt
    def _build_ipopt(self) -> None:
        prob = self.problem
        n, N, K = prob.robot.nq, prob.N, self.K
        plain = self.local_functions()  # the VM versions: nlp f and g (differentiable)
        funs = self._compiled(plain)
        Jsp, Hsp = (funs["_sparsity"].sparsity_out(i) for i in range(2))
        n_x = n * N
        x = ca.MX.sym("x", n_x)
        p = ca.MX.sym("p", 0)
        Yall = self._windows(x)
        w1, w2 = self.constraints.stage_parameters
        # rows: the stage rows (kept, stage by stage), then u_k = (q_{k+1} - q_k)/dt
        D, c = self._velocity_map()
        G, Jnz = self._mapped(funs["jac"], K)(Yall, w1, w2)
        sel = (np.flatnonzero(self.keep.T.ravel())).tolist()  # column-major over (ROWS, K)
        g = ca.vertcat(ca.vec(G)[sel], D @ x - c)
        g_rows = ca.vec(plain["rows"].map(K)(Yall, w1, w2))[sel]
        self._lbg = np.concatenate([self.lbg_rows, -np.tile(prob.robot.velocity_limit, N)])
        self._ubg = np.concatenate([self.ubg_rows, np.tile(prob.robot.velocity_limit, N)])
        n_g = self.n_rows + n_x
        jac_sp, A_j, b_j = self._jacobian_assembly(Jsp, D, n_g, n_x)
        jac = ca.sparsity_cast(ca.DM(A_j) @ ca.vec(Jnz) + ca.DM(b_j), jac_sp)
        # objective: mean m(q_k)/m_max - w_u mean ||u||^2, maximized: f = -J
        w_m, w_u = 1.0 / (N * prob.m_max), prob.options["regularization"] / N
        m, dm = self._mapped(funs["manip"], N)(ca.reshape(x, n, N))
        U = D @ x - c
        f = -w_m * ca.sum2(m) + w_u * ca.sumsqr(U)
        grad = -w_m * ca.vec(dm) + 2 * w_u * (D.T @ U)
        # Hessian of lam_f f + lam_g' g
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", n_g)
        lam_idx = (self.row_of + 1).ravel().tolist()  # (K, ROWS) row-major -> reshape (ROWS, K)
        lam_st = ca.reshape(ca.vertcat(0, lam_g)[lam_idx], ROWS, K)
        obj_mask = np.r_[0.0, np.ones(N), 0.0][None, :]
        w_obj = (0.0 if self.hessian == "convex-objective" else 1.0) * lam_f * w_m * ca.DM(obj_mask)
        Hnz = self._mapped(funs["hess"], K)(Yall, lam_st, w_obj, w1, w2)
        hess_sp, A_h, b_h = self._hessian_assembly(Hsp, D, n_x, 2 * w_u)
        hess = ca.sparsity_cast(ca.DM(A_h) @ ca.vec(Hnz) + lam_f * ca.DM(b_h), hess_sp)
        options = self._ipopt_options()
        options["grad_f"] = ca.Function("grad_f", [x, p], [f, grad], ["x", "p"], ["f", "grad_f_x"])
        options["jac_g"] = ca.Function("jac_g", [x, p], [g, jac], ["x", "p"], ["g", "jac_g_x"])
        options["hess_lag"] = ca.Function(
            "hess_lag",
            [x, p, lam_f, lam_g],
            [hess],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        )
        f_vm = -w_m * ca.sum2(plain["manip"].map(N)(ca.reshape(x, n, N))[0]) + w_u * ca.sumsqr(U)
        nlp = {"x": x, "f": f_vm, "g": ca.vertcat(g_rows, U)}
        self._nlp = nlp
        self._solver = ca.nlpsol("stagewise_nlp", "ipopt", nlp, options)
        self._lbx, self._ubx = np.tile(prob.robot.lower, N), np.tile(prob.robot.upper, N)
        self.n_variables, self.n_constraints = n_x, n_g

    def _ipopt_options(self) -> dict[str, Any]:
        ipopt = {
            "print_level": self.print_level,
            "sb": "yes",
            "max_iter": self.limits["max_iter"],
            "max_wall_time": self.limits["max_wall_time"],
            "tol": self.tol,
            "constr_viol_tol": self.tol / 100,
            "mu_strategy": "adaptive",
            "mu_oracle": "probing",
            **self.solver_options,
        }
        return {"print_time": False, "error_on_fail": False, "ipopt": ipopt}

    def _windows(self, x: ca.MX) -> ca.MX:
        """(5 n, K): column k is vec(q_{k-2}..q_{k+2}) of the clipped slots (q_0 constant)."""
        n = self.problem.robot.nq
        xa = ca.vertcat(ca.DM(self.problem.q0), x)  # slot s, joint i at s n + i
        idx = (self.slots[:, :, None] * n + np.arange(n)).reshape(self.K, 5 * n)
        return ca.reshape(xa[idx.ravel().tolist()], 5 * n, self.K)

    def _velocity_map(self) -> tuple[ca.DM, np.ndarray]:
        """u = D x - c for x = vec(q_1..q_N): u_k = (q_{k+1} - q_k)/dt, q_0 constant."""
        prob = self.problem
        n, N, dt = prob.robot.nq, prob.N, prob.dt
        r = np.r_[np.arange(n * N), np.arange(n, n * N)]
        cc = np.r_[np.arange(n * N), np.arange(n * N - n)]
        v = np.r_[np.full(n * N, 1 / dt), np.full(n * N - n, -1 / dt)]
        D = ca.DM.triplet(r.tolist(), cc.tolist(), ca.DM(v), n * N, n * N)
        c = np.r_[prob.q0 / dt, np.zeros(n * N - n)]
        return D, c

    def _var_of(self) -> np.ndarray:
        """(K, 5 n): the variable index of each window entry (-1: the constant q_0)."""
        n = self.problem.robot.nq
        v = (self.slots[:, :, None] - 1) * n + np.arange(n)
        v[np.broadcast_to(self.slots[:, :, None] == 0, v.shape)] = -1
        return v.reshape(self.K, 5 * n)

    def _jacobian_assembly(self, Jsp: ca.Sparsity, D: ca.DM, n_g: int, n_x: int):
        lr, lc = (np.array(a) for a in Jsp.get_triplet())
        var = self._var_of()
        rows = self.row_of[:, lr]  # (K, nnz)
        cols = var[:, lc]
        src = np.arange(self.K * len(lr)).reshape(self.K, len(lr))
        ok = (rows >= 0) & (cols >= 0)
        Dr, Dc = (np.array(a) for a in D.sparsity().get_triplet())
        const = (self.n_rows + Dr, Dc, np.array(D.nonzeros()))
        return assemble(n_g, n_x, rows[ok], cols[ok], src[ok], self.K * len(lr), const)

    def _hessian_assembly(self, Hsp: ca.Sparsity, D: ca.DM, n_x: int, w: float):
        la, lb = (np.array(a) for a in Hsp.get_triplet())
        var = self._var_of()
        r, c = var[:, la], var[:, lb]
        r, c = np.minimum(r, c), np.maximum(r, c)  # local triu -> global triu
        src = np.arange(self.K * len(la)).reshape(self.K, len(la))
        # a local off-diagonal entry whose two slots are the same variable counts twice
        twice = (la != lb)[None, :] & (r == c)
        ok = (r >= 0) & (c >= 0)
        rr = np.r_[r[ok], r[ok & twice]]
        cc = np.r_[c[ok], c[ok & twice]]
        ss = np.r_[src[ok], src[ok & twice]]
        reg = ca.triu(w * (D.T @ D))
        reg_r, reg_c = (np.array(a) for a in reg.sparsity().get_triplet())
        const = (reg_r, reg_c, np.array(reg.nonzeros()))
        return assemble(n_x, n_x, rr, cc, ss, self.K * len(la), const)

    # ------------------------------------------------------------------ solve
    def initial_guess(self, warm_start: Trajectory | str | None) -> tuple[np.ndarray, str, Any]:
        """Joint positions (N+1, n) to start from, a label and the start's trajectory: None /
        "online" (the receding QP's rollout), "reference" (the paper's reference rollout: a
        cold start) or a Trajectory; as for :class:`~ocp_slosh.solvers.HorizonNLP`."""
        return horizon_start.initial_guess(self, warm_start)

    def solve(self, warm_start: Trajectory | str | None = None, warn: bool = True) -> Trajectory:
        """Solve from ``warm_start`` (see :meth:`initial_guess`); the status is the verdict of
        :mod:`ocp_slosh.contract` on the exact set, the solver's own in ``solver_status``."""
        prob = self.problem
        q_init, label, _ = self.initial_guess(warm_start)
        q_init = np.vstack([prob.q0, np.clip(q_init[1:], prob.robot.lower, prob.robot.upper)])
        tic = time.perf_counter()
        if self.solver == "ipopt":
            sol = self._solver(
                x0=q_init[1:].ravel(), lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg
            )
            stats = self._solver.stats()
            q = np.vstack([prob.q0, np.asarray(sol["x"]).reshape(prob.N, prob.robot.nq)])
        else:
            q, stats = self._fatrop.solve(q_init)
        elapsed = time.perf_counter() - tic
        traj = Trajectory.from_joints(prob.robot, prob.grid.t, q)
        traj.info = {
            "method": "stagewise_nlp",
            "solver": self.solver,
            "hessian": self.hessian,
            "compiled": self.compiled,
            "threads": self.threads,
            "zeta": self.zeta,
            "tilt": self.tilt,
            "free_yaw": self.free_yaw,
            "acceleration_bounds": self.constraints.acceleration_bounds,
            "solver_status": str(stats.get("return_status", "unknown")),
            "solver_success": bool(stats.get("success", False)),
            "iterations": int(stats.get("iter_count", -1)),
            "solve_time": elapsed,
            "build_time": self.build_time,
            "compile_time": getattr(self, "compile_time", 0.0),
            "objective": shared_objective(prob, traj.q, traj.u),
            "warm_start": label,
            "n_variables": self.n_variables,
            "n_constraints": self.n_constraints,
        }
        traj.info.update(verdict(traj, prob).as_info())
        if warn:
            warn_unless_success(verdict(traj, prob), "StagewiseNLP")
        return traj
