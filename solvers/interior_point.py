"""A primal-dual interior-point method for the horizon NLP's form (issue 13).

The NLP: minimize f(x) subject to gl <= g(x) <= gu and xl <= x <= xu, every row bounded on at
least one side and none an equality (the horizon NLP's form). With slacks s = g(x), the
Newton step of the barrier problem solves the augmented system

    [ H + Sigma_x + delta I   J'              ] [dx]   [a]
    [ J                       -Sigma_s^-1     ] [dy] = [b]

(Ipopt's, with the slacks eliminated) or, eliminating dy as well, the condensed one

    (H + Sigma_x + delta I + J' Sigma_s J) dx = a + J' Sigma_s b.

On the horizon NLP every row and every curvature term touches five consecutive joint slots, so
the condensed matrix is a band 5 x 7 wide (1400 x 1400 at N = 200). Each step factors it by a
sparse Cholesky (CasADi's CSparse, ~1 ms at N = 200 and 5 ms at N = 1000 here, where Ipopt's
MUMPS takes 10-14 ms per iteration at N = 200 on the 5000 x 5000 augmented system); its
success proves the inertia Ipopt requires (the condensed matrix positive definite). Near the
solution the active rows' barrier weights reach 1e10-1e18, the condensed matrix's condition
number passes 1/eps and Cholesky breaks down on a matrix that is positive definite; the rows'
block is therefore regularized, Sigma_s^-1 + delta_d (a proximal term on the multipliers:
the fixed point, the KKT point, is unchanged), with delta_d grown on a breakdown before any
inertia correction. The price: the active rows' feasibility converges by ~1 / (delta_d
Sigma) per iteration at the end, and on stiff rows (fine grids) the multipliers stay inexact
until the line search finds no step (measured: benchmarks/results/backends.md).
CasADi's LDL' on the augmented system was tried for those steps: without pivoting it reported
zeros in D and wrong inertia.

With ``stiff_rows=True`` (session 17) the stiff rows (barrier weight above STIFF_WEIGHT) stay
out of the condensed matrix, in the augmented system [K_I, J_A'; J_A, -1/Sigma_A] ordered stage
by stage so that it is a band (half-width 67-79 on the horizon NLP at N = 1000, against 33 for
K), factored by a compiled LDL' without pivoting (:mod:`.band_ldl`) whose inertia is checked
(Ipopt's condition); the rows' block is then not regularized (delta_d = 0; Ipopt's delta_c
when the band is numerically singular), and a stiff row's slack step is computed from its
multiplier's step, dS = (dy + y) / Sigma, instead of J dx + c, whose rounding Sigma would
multiply. ``corrector=True`` adds Mehrotra's corrector (Ipopt's ``corrector_type=affine``) on
the same factorization. Measured (A, N = 1000, from the coarse start, with the corrector):
15 iterations, each 20 ms of linear algebra (assembly in numpy, factorization, solves) and
16 ms of Newton data; at N = 2000 57 and 36 ms. Off by default: at N = 2000 its end game
still fails on some tasks (docs/performance_history.md, "what session 17 measured").

The algorithm is Ipopt's (Waechter & Biegler 2006) where it sets the iterates: the start
(bounds relaxed by min(1e-8 max(1, |bound|), relax_tol) in the original units, the start
pushed 1e-2 inside, gradient-based row scaling to 100,
bound multipliers 1, least-squares row multipliers, mu_0 = 0.1), Mehrotra's probing rule for
mu (``mu_oracle="probing"``), the fraction to the boundary max(0.99, 1 - mu), primal and dual
step lengths apart, the filter line search with its switching rule and Armijo condition, the
inertia correction (delta from 1e-4, x100 the first time, x8 later, /3 at the next
iteration), the bound multipliers kept within 1e10 of mu / slack, and the termination test
(scaled optimality error <= tol, violation of the original bounds <= constr_viol_tol;
StagewiseNLP passes tol for it where Ipopt gets tol/100, see above), and Ipopt's soft
restoration: when the line search finds no step, the step to the boundary fraction is taken
and kept if it reduces the primal-dual error |grad L|_1 + |g - s|_1 + sum |s z - mu| by a
factor 0.9999 (at most 10 in a row; measured: it finishes the solves that ended in a failed
line search on A and B at N = 200-400 and on generated tasks, see the README). Left out:
the full restoration phase (a soft step that does not reduce the error is undone and ends
the solve with ``Restoration_Failed``), second-order corrections, and Ipopt's fallback to
monotone mu.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from . import band_ldl
from .buffered import BufferedCall

#: Ipopt's defaults where this method has the same option
BOUND_PUSH = 1e-2
BOUND_RELAX = 1e-8
MU_INIT = 0.1
MU_MIN = 1e-11
KAPPA_SIGMA = 1e10
S_MAX = 100.0
MULT_INIT_MAX = 1e3
#: filter line search (Ipopt's gamma_theta, gamma_phi, delta, s_theta, s_phi, eta_phi)
GAMMA_THETA, GAMMA_PHI, DELTA, S_THETA, S_PHI, ETA_PHI = 1e-5, 1e-8, 1.0, 1.1, 2.3, 1e-8
ALPHA_MIN = 1e-12
#: soft restoration (Ipopt's soft_resto_pderror_reduction_factor, max_soft_resto_iters)
SOFT_RESTO_FACTOR, SOFT_RESTO_MAX = 0.9999, 10
#: regularization of the rows' block of the Newton system, Sigma_s^-1 + delta_d (a proximal
#: term on the row multipliers: the iteration's fixed point, the KKT point, is unchanged): it
#: starts at DELTA_DUAL; when Cholesky breaks down it grows x100 up to DELTA_DUAL_MAX (before
#: any inertia correction), and the next iteration starts DELTA_DUAL_DECAY below the value
#: that worked. Measured on A and B, N = 200..1000 (benchmarks/results/backends.md): a fixed
#: 1e-8 slows the end game (the active rows' feasibility converges by 1 / (delta_d Sigma) per
#: iteration), a fixed 1e-10 breaks Cholesky down at N = 1000
DELTA_DUAL, DELTA_DUAL_GROW, DELTA_DUAL_MAX, DELTA_DUAL_DECAY = 1e-10, 100.0, 1e-6, 10.0
#: the stiff rows: a row whose barrier weight Sigma_s exceeds STIFF_WEIGHT (scaled rows: their
#: gradients are at most 100, so a condensed row adds at most 1e8 to K) is kept out of the
#: condensed matrix, in the augmented band [K, J_A'; J_A, -1/Sigma_A] (:mod:`.band_ldl`); the
#: rows' block is then not regularized (delta_d = 0). Measured at N = 1000 (session 17, A, B and
#: twelve generated tasks from the coarse start, benchmarks/results/stiff_rows_session17_*.md):
#: all fourteen end Solve_Succeeded, within 1e-6 of Ipopt's objective (with every row condensed
#: seven end Restoration_Failed); 4,100-5,800 of the 18,007 rows are stiff at the end and up to
#: 10,000 on the way, the band's half-width is 67-79
STIFF_WEIGHT = 1e4
#: Ipopt's corrector_compl_avrg_red_fact (the corrector step's acceptance)
CORRECTOR_FACTOR = 1.0
#: Ipopt's jacobian_regularization_value (its exponent: 1/4)
JAC_REGULARIZATION = 1e-8
#: the smallest slack relative to max(1, |bound|) (Ipopt's slack_move)
SLACK_MOVE = np.finfo(float).eps ** 0.75
#: Ipopt's nlp_scaling_max_gradient
SCALING_MAX_GRADIENT = 100.0
#: a step below this relative size is taken whole (Ipopt's tiny_step_tol)
TINY_STEP = 10 * np.finfo(float).eps
#: inertia correction: first delta, its growth (first time, then), its decrease, its limit
DELTA_FIRST, DELTA_GROW_FIRST, DELTA_GROW, DELTA_SHRINK, DELTA_MAX = 1e-4, 100.0, 8.0, 3.0, 1e40


@dataclass
class IterationLog:
    """One row per iteration: objective, primal and dual infeasibility, mu, max |dw|, the
    inertia correction delta (0: none), the dual and primal step lengths and the number of
    backtracking steps (Ipopt's columns)."""

    rows: list[tuple[Any, ...]] = field(default_factory=list)

    def add(self, *row: Any) -> None:
        self.rows.append(row)

    def line(self, row: tuple[Any, ...]) -> str:
        k, f, pr, du, mu, d, rg, ad, ap, ls = row
        rgs = "   - " if not rg else f"{math.log10(rg):5.1f}"
        return (
            f"{k:4d} {f:15.8e} {pr:8.2e} {du:8.2e} {math.log10(mu):6.1f} {d:8.2e} {rgs} "
            f"{ad:8.2e} {ap:8.2e} {ls:2d}"
        )

    def text(self) -> str:
        head = "iter    objective      inf_pr   inf_du  lg(mu)  ||d||  lg(rg) alpha_du alpha_pr ls"
        return "\n".join([head, *(self.line(r) for r in self.rows)])


class CondensedInteriorPoint:
    """Interior-point solver for min f(x), gl <= g(x) <= gu, xl <= x <= xu (no equalities).

    Args:
        newton_data: Function (x, y, sigma_x, S) -> (f, grad f, g, J_nz, K): J_nz the
            nonzeros of the Jacobian dg/dx (a dense column, in the order of
            ``jac_sparsity``), K the upper triangle of H(x, y) + diag(sigma_x) + J' diag(S) J,
            H the Hessian of f + y' g; :meth:`from_derivatives` builds it from Ipopt-style
            callbacks.
        fg: Function x -> (f, g): the objective and the rows (line search).
        jac_sparsity: the sparsity of dg/dx.
        tol, constr_viol_tol, max_iter, max_wall_time, print_level: as Ipopt's
            (``constr_viol_tol``: on the original bounds).
        relax_tol: the bound relaxation's cap (Ipopt uses its constr_viol_tol).
        stiff_rows: keep the rows whose barrier weight exceeds STIFF_WEIGHT out of the
            condensed matrix, in an augmented band factored by LDL' (:mod:`.band_ldl`; needs a C
            compiler, else every row stays condensed), with no regularization of the rows'
            block. Off by default: measured in docs/performance_history.md
            ("what session 17 measured").
        corrector: Mehrotra's corrector step (Ipopt's ``corrector_type=affine``).
        mu_max: the largest barrier parameter (Ipopt's option; a solve may lower it).
        cache_dir: where the band LDL' is compiled (default: the code cache).
    """

    def __init__(
        self,
        newton_data: ca.Function,
        fg: ca.Function,
        jac_sparsity: ca.Sparsity,
        tol: float = 1e-8,
        constr_viol_tol: float = 1e-10,
        relax_tol: float = 1e-10,
        max_iter: int = 500,
        max_wall_time: float = 120.0,
        print_level: int = 0,
        stiff_rows: bool = False,
        corrector: bool = False,
        mu_max: float = math.inf,
        cache_dir: Any = None,
    ) -> None:
        self.newton_data, self.fg = newton_data, fg
        n = self.n = newton_data.size1_in(0)
        m = self.m = newton_data.size1_out(2)
        self.tol, self.constr_viol_tol = float(tol), float(constr_viol_tol)
        self.relax_tol = float(relax_tol)
        self.max_iter, self.max_wall_time = int(max_iter), float(max_wall_time)
        self.print_level = int(print_level)
        self.mu_max = float(mu_max)
        self._obj_scale = 1.0  # the objective's factor in the current solve
        self.corrector = bool(corrector)
        # the stiff rows' band (None: every row condensed, as without a C compiler)
        self.band = band_ldl.load(cache_dir) if stiff_rows else None
        self._layout = None  # (stiff mask, the band's layout for it): see _band_layout
        sp_J, sp_K = jac_sparsity, newton_data.sparsity_out(4)
        self.jac_sparsity = sp_J
        self.J_rows, self.J_cols = (np.array(a) for a in sp_J.get_triplet())
        self.row_last_slot = np.zeros(m, dtype=np.int64)  # each row's last variable
        np.maximum.at(self.row_last_slot, self.J_rows, self.J_cols)
        K_s, B_s = ca.MX.sym("K", sp_K), ca.MX.sym("B", n, 2)
        self.cholesky = ca.Function(
            "ip_cholesky", [K_s, B_s], [ca.solve(K_s, B_s, "csparsecholesky")]
        )
        self.K_rows, self.K_cols = (np.array(a) for a in sp_K.get_triplet())
        self.K_diagonal = np.flatnonzero(self.K_rows == self.K_cols)
        if len(self.K_diagonal) != n:
            raise ValueError("newton_data: K must hold its whole diagonal (diag(sigma_x))")
        # evaluated in place on numpy arrays (no conversions: a step is ~1 ms of numpy)
        self._newton = BufferedCall(newton_data)
        self._fg_call = BufferedCall(fg)
        self._chol = BufferedCall(self.cholesky)
        J_s = ca.MX.sym("J", sp_J)
        gram = ca.DM.eye(n) + ca.triu(ca.mtimes(J_s.T, J_s))
        self.gram = ca.Function("ip_gram", [J_s], [ca.project(gram, sp_K)])
        if m != newton_data.size1_in(1) or m != newton_data.size1_in(3):
            raise ValueError(f"newton_data: y and S need {m} entries (the rows of g)")

    @classmethod
    def from_derivatives(
        cls,
        x: ca.MX,
        fg: ca.Function,
        grad_f: ca.Function,
        jac_g: ca.Function,
        hess_lag: ca.Function,
        **options: Any,
    ) -> CondensedInteriorPoint:
        """The solver from Ipopt-style callbacks: ``grad_f`` (x, p) -> (f, grad f), ``jac_g``
        (x, p) -> (g, dg/dx), ``hess_lag`` (x, p, lam_f, lam_g) -> the upper triangle of the
        Hessian of lam_f f + lam_g' g (p empty); K is formed in the CasADi graph."""
        p = ca.MX.sym("p", 0)
        f, grad = grad_f(x, p)
        g, J = jac_g(x, p)
        y = ca.MX.sym("y", g.numel())
        sig_x, S = ca.MX.sym("sig_x", x.numel()), ca.MX.sym("S", g.numel())
        K = hess_lag(x, p, 1.0, y) + ca.diag(sig_x)
        K = K + ca.triu(ca.mtimes(J.T, ca.mtimes(ca.diag(S), J)))
        J_nz = ca.sparsity_cast(J, ca.Sparsity.dense(J.nnz(), 1))
        newton = ca.Function("ip_newton_data", [x, y, sig_x, S], [f, grad, g, J_nz, K])
        return cls(newton, fg, J.sparsity(), **options)

    def _relaxation(self, bound: np.ndarray) -> np.ndarray:
        """Ipopt's bound relaxation min(1e-8 max(1, |bound|), relax_tol)."""
        big = BOUND_RELAX * np.maximum(1.0, np.abs(np.nan_to_num(bound, posinf=0, neginf=0)))
        return np.minimum(big, self.relax_tol)

    # ------------------------------------------------------------------ sparse products
    def _Jt(self, J_nz: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.bincount(self.J_cols, weights=J_nz * v[self.J_rows], minlength=self.n)

    def _J(self, J_nz: np.ndarray, v: np.ndarray) -> np.ndarray:
        return np.bincount(self.J_rows, weights=J_nz * v[self.J_cols], minlength=self.m)

    def _Jt_cols(self, J_nz: np.ndarray, V: np.ndarray) -> np.ndarray:
        """J' V column by column (V: m x k)."""
        return np.column_stack([self._Jt(J_nz, V[:, j]) for j in range(V.shape[1])])

    def _J_cols(self, J_nz: np.ndarray, V: np.ndarray) -> np.ndarray:
        """J V column by column (V: n x k)."""
        return np.column_stack([self._J(J_nz, V[:, j]) for j in range(V.shape[1])])

    @staticmethod
    def _slack_steps(Jdx, dy, shift, mult, sig_s, stiff, d_dual):
        """The rows' slack steps (m x k) of the regularized system, J dx - ds - delta_d dy =
        -shift; a stiff row's from its multiplier's step, ds = (dy + mult) / Sigma (``mult``:
        the right-hand side's y / bar terms times Sigma): the same in exact arithmetic, but
        J dx carries J's rounding, which Sigma would multiply."""
        dS = Jdx + shift - d_dual * dy
        if stiff is not None:
            dS[stiff] = (dy[stiff] + mult[stiff]) / sig_s[stiff, None]
        return dS

    def _fg(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """f and the scaled rows d * g at x."""
        call = self._fg_call
        call.args[0][:] = x
        call.raw_evaluate()
        return self._obj_scale * float(call.out[0][0]), self.row_scale * call.out[1]

    def _newton_data(self, x, y, sig_x, S):
        """(f, grad f, d g, d J (nonzeros), K) at x for the scaled rows d g and the objective
        scaled by a = obj_scale (y and S: their multipliers and barrier weights); K is a view of
        the call's buffer (a = 1), valid until the next call. With a != 1, K = a K(x, y / a,
        sigma_x / a, S / a): the Hessian of a f + y' g plus the barrier terms, from the same
        Function."""
        call = self._newton
        d, a_f = self.row_scale, self._obj_scale
        inputs = (x, y * d, sig_x, S * d * d)
        if a_f != 1.0:
            inputs = (x, *(v / a_f for v in inputs[1:]))
        for arg, v in zip(call.args, inputs, strict=True):
            arg[:] = v
        call.raw_evaluate()
        f, grad, g, J_nz, K = call.out
        if a_f != 1.0:
            return a_f * float(f[0]), a_f * grad, d * g, self.row_scale_nz * J_nz, a_f * K
        return float(f[0]), grad.copy(), d * g, self.row_scale_nz * J_nz, K

    def _scale_rows(self, x: np.ndarray) -> None:
        """Ipopt's gradient-based scaling: row i scaled by min(1, 100 / max_j |dg_i/dx_j|)
        at x (the start), so that no row's gradient exceeds 100 (e.g. the velocity rows'
        1/dt at N = 1000); the objective is not scaled (its gradient is ~1/N)."""
        self.row_scale = np.ones(self.m)
        self.row_scale_nz = np.ones(len(self.J_rows))
        _, _, _, J_nz, _ = self._newton_data(x, np.zeros(self.m), np.ones(self.n), np.zeros(self.m))
        biggest = np.zeros(self.m)
        np.maximum.at(biggest, self.J_rows, np.abs(J_nz))
        self.row_scale = np.minimum(1.0, SCALING_MAX_GRADIENT / np.maximum(biggest, 1e-300))
        self.row_scale_nz = self.row_scale[self.J_rows]

    def _cholesky(self, K_nz: np.ndarray, rhs: np.ndarray) -> np.ndarray | None:
        """(K)^-1 rhs (rhs: n x 1 or n x 2) by the sparse Cholesky factorization of K (its upper
        triangle's nonzeros); None when K is not positive definite (CSparse breaks down)."""
        call = self._chol
        k = rhs.shape[1]  # 1 or 2: the Function takes two columns
        call.args[0][:] = K_nz
        call.args[1][:] = np.pad(rhs, ((0, 0), (0, 2 - k))).ravel(order="F")
        try:
            call.raw_evaluate()
        except RuntimeError:
            return None
        dx = call.out[0].reshape(self.n, 2, order="F")[:, :k].copy()
        return dx if np.all(np.isfinite(dx)) else None

    # ------------------------------------------------------------------ the solve
    def solve(
        self,
        x0: np.ndarray,
        lbx: np.ndarray,
        ubx: np.ndarray,
        lbg: np.ndarray,
        ubg: np.ndarray,
        mu_max: float | None = None,
        obj_scale: float = 1.0,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Solve from x0; returns x and Ipopt-like statistics (``iter_count``,
        ``return_status``, ``success``) with the iteration log and timings. ``mu_max``: the
        largest barrier parameter of this solve (Ipopt's option; default the solver's).
        ``obj_scale``: the objective's factor (Ipopt's ``obj_scaling_factor``): the solve and
        its termination test are on obj_scale * f; the returned multipliers are f's."""
        mu_cap = self.mu_max if mu_max is None else float(mu_max)
        if not (np.isfinite(obj_scale) and obj_scale > 0):
            raise ValueError(f"obj_scale must be a positive number, got {obj_scale!r}")
        self._obj_scale = float(obj_scale)
        tic = time.perf_counter()
        n, m = self.n, self.m
        lbx, ubx = np.asarray(lbx, float), np.asarray(ubx, float)
        lbg, ubg = np.asarray(lbg, float), np.asarray(ubg, float)
        x = np.asarray(x0, float)
        self._scale_rows(np.clip(x, lbx, ubx))
        wl = np.r_[lbx, self.row_scale * lbg]
        wu = np.r_[ubx, self.row_scale * ubg]
        hl, hu = np.isfinite(wl), np.isfinite(wu)
        bad = (hl & hu & (wl >= wu)) | np.r_[np.zeros(n, bool), ~hl[n:] & ~hu[n:]]
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            what = f"x[{i}]" if i < n else f"row {i - n}"
            lo, hi = np.r_[lbx, lbg][i], np.r_[ubx, ubg][i]
            raise ValueError(
                f"CondensedInteriorPoint needs lower < upper for every bound pair and a finite "
                f"bound on every row (no equality rows); {what} has [{lo}, {hi}]"
            )
        # the relaxation in the original units (a row scaled by d relaxes by d times it)
        scale = np.r_[np.ones(n), self.row_scale]
        wl0 = np.where(hl, wl - scale * self._relaxation(np.r_[lbx, lbg]), 0.0)
        wu0 = np.where(hu, wu + scale * self._relaxation(np.r_[ubx, ubg]), 0.0)
        x = _pushed(x, wl0[:n], wu0[:n], hl[:n], hu[:n])
        _, g = self._fg(x)
        w = np.r_[x, _pushed(g, wl0[n:], wu0[n:], hl[n:], hu[n:])]
        zl, zu = hl.astype(float), hu.astype(float)
        y = self._least_squares_multipliers(x, zl, zu)
        if y is None or not np.all(np.isfinite(g)):  # Ipopt's verdict on such a start
            stats = _statistics("Invalid_Number_Detected", 0, tic, 0.0, 0.0, IterationLog())
            return x.copy(), {**stats, "lam_g": np.zeros(m), "soft_restoration_steps": 0}
        n_compl = max(int(hl.sum() + hu.sum()), 1)
        mu, mu_filter, delta_last = MU_INIT, -1.0, 0.0
        soft_ref, soft_back, soft_steps, soft_total = None, None, 0, 0
        delta_dual = DELTA_DUAL
        filt: list[tuple[float, float]] = []
        log = IterationLog()
        status, k = "Maximum_Iterations_Exceeded", 0
        t_eval = t_lin = 0.0
        stiff_max = 0  # the most rows kept in the augmented band at one iteration
        self.jacobian_regularized = 0  # steps whose stiff rows' block needed delta_c
        n_corrected = 0  # steps that took the corrector
        dl, du = np.where(hl, w - wl0, 1.0), np.where(hu, wu0 - w, 1.0)  # the slacks
        while True:
            x, s = w[:n], w[n:]
            sig = zl / dl + zu / du
            if self.band is not None:  # the stiff rows stay out of K, unregularized
                s_eff = sig[n:]
                stiff = s_eff > STIFF_WEIGHT
                stiff_max = max(stiff_max, int(stiff.sum()))
                S_K = np.where(stiff, 0.0, s_eff)
            else:
                # primal-dual regularization of the rows (Altman & Gondzio): Sigma_s^-1 + delta_d
                s_eff = S_K = sig[n:] / (1.0 + delta_dual * sig[n:])
                stiff = None
            te = time.perf_counter()
            f, grad, g, J_nz, K = self._newton_data(x, y, sig[:n], S_K)
            t_eval += time.perf_counter() - te
            Jty = self._Jt(J_nz, y)
            # Ipopt's termination test: the scaled optimality error, the original bounds
            c = g - s
            compl = max(float(np.max(dl * zl)), float(np.max(du * zu)))
            z1 = float(zl.sum() + zu.sum())
            s_d = max(S_MAX, (np.abs(y).sum() + z1) / (m + n)) / S_MAX
            s_c = max(S_MAX, z1 / n_compl) / S_MAX
            dual = np.abs(np.r_[grad + Jty, -y] - zl + zu)
            inf_du = float(np.max(dual))
            inf_pr = float(np.max(np.abs(c), initial=0.0))
            viol = _violation(g / self.row_scale, lbg, ubg)  # the original rows and bounds
            if soft_ref is not None:  # the last step was a soft-restoration step, at this mu
                if _pd_error(dual, c, dl, du, zl, zu, hl, hu, mu) > SOFT_RESTO_FACTOR * soft_ref:
                    w, y, zl, zu = soft_back  # it did not reduce the error: undone
                    status = "Restoration_Failed"
                    break
                soft_ref = None
            if max(inf_du / s_d, inf_pr, compl / s_c) <= self.tol and viol <= self.constr_viol_tol:
                status = "Solve_Succeeded"
                break
            if k >= self.max_iter:
                break
            if time.perf_counter() - tic > self.max_wall_time:
                status = "Maximum_WallTime_Exceeded"
                break
            # the step is affine in mu: one solve gives the mu = 0 step and its d/dmu
            sig_s = sig[n:]
            bar = np.where(hl, 1.0 / dl, 0.0) - np.where(hu, 1.0 / du, 0.0)  # barrier grad / mu
            a = np.column_stack([-(grad + Jty), bar[:n]])
            b = np.column_stack([-(c - y / sig_s), bar[n:] / sig_s])
            tl = time.perf_counter()
            delta, dX = 0.0, self._step(K, J_nz, s_eff, a, b, 0.0, stiff, mu)
            d_dual = 0.0 if stiff is not None else delta_dual
            while dX is None and stiff is None and d_dual < DELTA_DUAL_MAX:
                # first a breakdown of precision (huge barrier weights): more regularization
                d_dual = d_dual * DELTA_DUAL_GROW
                s_eff = sig[n:] / (1.0 + d_dual * sig[n:])
                _, _, _, _, K = self._newton_data(x, y, sig[:n], s_eff)
                dX = self._step(K, J_nz, s_eff, a, b, 0.0)
            # the next iteration starts one level below the regularization that worked
            delta_dual = max(DELTA_DUAL, d_dual / DELTA_DUAL_DECAY)
            if dX is None:
                delta = DELTA_FIRST if delta_last == 0 else max(1e-20, delta_last / DELTA_SHRINK)
                grow = DELTA_GROW_FIRST if delta_last == 0 else DELTA_GROW
                while delta <= DELTA_MAX:
                    dX = self._step(K, J_nz, s_eff, a, b, delta, stiff, mu)
                    if dX is not None:
                        break
                    delta *= grow
                if dX is None:
                    status = "Error_In_Step_Computation"
                    break
                delta_last = delta
            t_lin += time.perf_counter() - tl
            dx, dy, Jdx = dX
            shift, mult = np.column_stack([c, np.zeros(m)]), np.column_stack([y, bar[n:]])
            dS = self._slack_steps(Jdx, dy, shift, mult, sig_s, stiff, d_dual)
            dW = np.vstack([dx, dS])

            def direction(mu_: float, dW=dW, dy=dy, dl=dl, du=du, zl=zl, zu=zu):
                dw = dW[:, 0] + mu_ * dW[:, 1]
                dzl = np.where(hl, mu_ / dl - zl - zl / dl * dw, 0.0)
                dzu = np.where(hu, mu_ / du - zu + zu / du * dw, 0.0)
                return dw, dy[:, 0] + mu_ * dy[:, 1], dzl, dzu

            # Mehrotra's probing: the affine step's complementarity sets the centering
            mu_avg = (np.dot(dl[hl], zl[hl]) + np.dot(du[hu], zu[hu])) / n_compl
            dw, _, dzl, dzu = direction(0.0)
            ap = _to_boundary(dl, du, dw, hl, hu, 1.0)
            ad = _to_boundary_dual(zl, zu, dzl, dzu, 1.0)
            dl_a, du_a = dl + ap * dw, du - ap * dw
            mu_aff = (
                np.dot(dl_a[hl], (zl + ad * dzl)[hl]) + np.dot(du_a[hu], (zu + ad * dzu)[hu])
            ) / n_compl
            mu = min(mu_cap, max(MU_MIN, min(1.0, (mu_aff / mu_avg) ** 3) * mu_avg))
            affine = (dw, dzl, dzu)
            dw, dy_mu, dzl, dzu = direction(mu)
            tau = max(0.99, 1.0 - mu)
            if self.corrector:
                resolve = (K, J_nz, s_eff, delta, stiff)
                point = (zl, zu, dl, du, hl, hu, sig[n:])
                corrected = self._corrected(
                    resolve, affine, (dW, dy), point, mu, mu_avg, n_compl, tau, d_dual
                )
                if corrected is not None:
                    dw, dy_mu, dzl, dzu = corrected
                    n_corrected += 1
            a_max = _to_boundary(dl, du, dw, hl, hu, tau)
            a_dual = _to_boundary_dual(zl, zu, dzl, dzu, tau)
            # Ipopt's filter line search on (theta, phi) = (|g - s|_1, barrier objective)
            theta = float(np.abs(c).sum())
            if k == 0:
                theta_max, theta_min = 1e4 * max(1.0, theta), 1e-4 * max(1.0, theta)
            phi = _barrier(f, dl, du, hl, hu, mu)
            dphi = float(grad @ dw[:n] - mu * (bar @ dw))
            if mu != mu_filter:  # a new barrier objective: a new filter
                filt, mu_filter = [], mu
            alpha, ls = a_max, 0
            tiny = float(np.max(np.abs(dw) / (1.0 + np.abs(w)))) < TINY_STEP
            while True:
                w_t = w + alpha * dw
                f_t, g_t = self._fg(w_t[:n])
                dl_t, du_t = np.where(hl, w_t - wl0, 1.0), np.where(hu, wu0 - w_t, 1.0)
                theta_t = float(np.abs(g_t - w_t[n:]).sum())
                phi_t = _barrier(f_t, dl_t, du_t, hl, hu, mu)
                accepted = theta_t <= theta_max and all(
                    theta_t <= (1 - GAMMA_THETA) * th or phi_t <= ph - GAMMA_PHI * th
                    for th, ph in filt
                )
                switching = dphi < 0 and alpha * (-dphi) ** S_PHI > DELTA * theta**S_THETA
                armijo = theta <= theta_min and switching
                if accepted and armijo:
                    accepted = phi_t <= phi + ETA_PHI * alpha * dphi
                elif accepted:
                    accepted = (
                        theta_t <= (1 - GAMMA_THETA) * theta or phi_t <= phi - GAMMA_PHI * theta
                    )
                if accepted or tiny or alpha < ALPHA_MIN:
                    break
                alpha *= 0.5
                ls += 1
            soft = not (accepted or tiny)
            if soft:
                # Ipopt's soft restoration: the step to the boundary fraction, kept if it
                # reduces the primal-dual error (tested at the next iterate)
                if soft_steps >= SOFT_RESTO_MAX:
                    status = "Restoration_Failed"
                    break
                soft_steps += 1
                soft_total += 1
                soft_ref = _pd_error(dual, c, dl, du, zl, zu, hl, hu, mu)
                soft_back = (w.copy(), y.copy(), zl.copy(), zu.copy())
                alpha = a_max
                w_t = w + alpha * dw
            else:
                soft_steps = 0
            if not armijo and not soft:
                filt.append(((1 - GAMMA_THETA) * theta, phi - GAMMA_PHI * theta))
            w, y = w_t, y + alpha * dy_mu
            zl, zu = zl + a_dual * dzl, zu + a_dual * dzu
            # the new slacks; one below eps^(3/4) (relative) moves its bound by that much
            # (Ipopt's slack_move): in floating point a step to 1 - tau of a tiny slack can
            # round to 0
            dl, du = np.where(hl, w - wl0, 1.0), np.where(hu, wu0 - w, 1.0)
            floor_l = SLACK_MOVE * np.maximum(1.0, np.abs(wl0))
            floor_u = SLACK_MOVE * np.maximum(1.0, np.abs(wu0))
            low_l, low_u = hl & (dl < floor_l), hu & (du < floor_u)
            if low_l.any() or low_u.any():
                wl0 = np.where(low_l, w - floor_l, wl0)
                wu0 = np.where(low_u, w + floor_u, wu0)
                dl, du = np.where(hl, w - wl0, 1.0), np.where(hu, wu0 - w, 1.0)
            # keep the bound multipliers within kappa_sigma of mu / slack (Ipopt's safeguard)
            zl = np.where(hl, np.clip(zl, mu / (KAPPA_SIGMA * dl), KAPPA_SIGMA * mu / dl), 0.0)
            zu = np.where(hu, np.clip(zu, mu / (KAPPA_SIGMA * du), KAPPA_SIGMA * mu / du), 0.0)
            log.add(k, f, inf_pr, inf_du, mu, float(np.max(np.abs(dw))), delta, a_dual, alpha, ls)
            if self.print_level:
                print(log.line(log.rows[-1]))
            k += 1
        stats = _statistics(status, k, tic, t_eval, t_lin, log)
        stats.update(
            lam_g=self.row_scale * y / self._obj_scale,
            soft_restoration_steps=soft_total,
            stiff_rows_max=stiff_max,
            jacobian_regularized=self.jacobian_regularized,
            corrector_steps=n_corrected,
        )
        return w[:n].copy(), stats

    # ------------------------------------------------------------------ the linear algebra
    def _step(self, K, J_nz, s_eff, a, b, delta, stiff=None, mu=0.0):
        """(dx, dy, J dx) of the regularized Newton system with K + delta I (K = H + Sigma_x +
        J' S J, S = s_eff), or None when K + delta I is not positive definite (the Cholesky
        factorization breaks down). With ``stiff`` (a mask of rows), K holds only the other
        rows and the stiff ones are solved augmented (:meth:`_augmented_step`)."""
        if stiff is not None:
            return self._augmented_step(K, J_nz, s_eff, a, b, delta, stiff, mu)
        rhs = a + self._Jt_cols(J_nz, s_eff[:, None] * b)
        if delta:
            K = K.copy()
            K[self.K_diagonal] += delta
        dx = self._cholesky(K, rhs)
        if dx is None:
            return None
        Jdx = self._J_cols(J_nz, dx)
        return dx, s_eff[:, None] * (Jdx - b), Jdx

    def _augmented_step(self, K, J_nz, s_eff, a, b, delta, stiff, mu):
        """The Newton step with the stiff rows A augmented:

            [ K_I + delta I   J_A'              ] [dx  ]   [a + J_I' S_I b_I]
            [ J_A             -1/S_A - delta_c  ] [dy_A] = [b_A             ]

        (K_I: K without the stiff rows, as passed), ordered stage by stage (each stiff row right
        after its last variable), so that the matrix is a band, and factored by LDL' without
        pivoting (:mod:`.band_ldl`). Its inertia is right (exactly |A| negative pivots) when
        K_I + J_A' S_A J_A + delta I is positive definite, as Ipopt requires; None when there are
        more (the caller corrects delta). Fewer, or a zero pivot, is a numerically singular
        matrix (stiff rows with nearly dependent gradients: a pivot of about -1/S_A then takes
        the sign of its rounding), and as Ipopt does the rows' block is perturbed by
        delta_c = JAC_REGULARIZATION mu^(1/4) (``jacobian_regularization_value``, exponent
        1/4); the stiff rows' slack step from dy stays consistent with it (see solve)."""
        n = self.n
        rows, pos, in_a, kd, where = self._band_layout(stiff)
        n_a = len(rows)
        values = np.r_[K, J_nz[in_a], -1.0 / s_eff[rows]]
        values[self.K_diagonal] += delta
        size = n + n_a
        for delta_c in (0.0, JAC_REGULARIZATION * max(mu, MU_MIN) ** 0.25):
            ab = np.zeros(size * (kd + 1))
            ab[where] = values
            ab[pos[n:] * (kd + 1)] -= delta_c
            negative = self.band.factor(ab, size, kd)
            if negative > n_a:
                return None
            if negative == n_a:
                break
        else:
            return None
        self.jacobian_regularized += delta_c > 0
        self._band_factor = (ab, kd, pos, rows)
        return self._augmented_solve(J_nz, s_eff, a, b, stiff)

    def _band_layout(self, stiff):
        """Where the augmented band's entries go for this mask of stiff rows: (rows, pos, in_a,
        kd, where) with the stiff rows, each variable's and row's position in the band, the
        Jacobian nonzeros in stiff rows, the half-bandwidth and the entries' flat indices in
        the band (in the order K, J_A, the rows' diagonal). It depends on the mask only, so the
        last one is kept for the inertia corrections' retries and the next iterations."""
        if self._layout is not None and np.array_equal(self._layout[0], stiff):
            return self._layout[1]
        n = self.n
        rows = np.flatnonzero(stiff)
        n_a = len(rows)
        # positions in the band: variable j at key 2 j, stiff row i at 2 last(i) + 1
        order = np.argsort(np.r_[2 * np.arange(n), 2 * self.row_last_slot[rows] + 1], kind="stable")
        pos = np.empty(n + n_a, dtype=np.int64)
        pos[order] = np.arange(n + n_a)
        row_pos = np.full(self.m, -1)
        row_pos[rows] = pos[n:]
        in_a = stiff[self.J_rows]
        pr, pc = pos[self.K_rows], pos[self.K_cols]
        hi = np.r_[np.maximum(pr, pc), row_pos[self.J_rows[in_a]], pos[n:]]
        lo = np.r_[np.minimum(pr, pc), pos[self.J_cols[in_a]], pos[n:]]
        kd = int((hi - lo).max())
        where = (hi - lo) + lo * (kd + 1)  # the entries are distinct
        layout = (rows, pos, in_a, kd, where)
        self._layout = (stiff.copy(), layout)
        return layout

    def _augmented_solve(self, J_nz, s_eff, a, b, stiff):
        """(dx, dy, J dx) of the augmented system last factored by :meth:`_augmented_step`
        for right-hand sides a (n x k) and b (m x k); None when dx is not finite."""
        ab, kd, pos, rows = self._band_factor
        n, k = self.n, a.shape[1]
        rhs = a + self._Jt_cols(J_nz, np.where(stiff, 0.0, s_eff)[:, None] * b)
        v = np.zeros((len(pos), k))
        v[pos[:n]] = rhs
        v[pos[n:]] = b[rows]
        v = self.band.solve(ab, len(pos), kd, v)
        dx = v[pos[:n]]
        if not np.all(np.isfinite(dx)):
            return None
        Jdx = self._J_cols(J_nz, dx)
        dy = s_eff[:, None] * (Jdx - b)
        dy[rows] = v[pos[n:]]
        return dx, dy, Jdx

    def _corrected(self, resolve, affine, step, point, mu, mu_avg, n_compl, tau, d_dual):
        """Mehrotra's corrector of the step at ``mu`` (Ipopt's ``corrector_type=affine``): the
        complementarity rows get the affine step's second-order term -dS_aff dZ_aff, solved with
        the same matrix (``resolve``: the step's K, J_nz, S, delta and stiff rows; ``step``: its
        two columns (dW, dy); ``point``: the bound multipliers, slacks and Sigma_s); kept when
        the average complementarity after the step to the boundary is at most CORRECTOR_FACTOR
        times the current one (Ipopt's ``corrector_compl_avrg_red_fact``). Returns (dw, dy,
        dzl, dzu) or None."""
        n = self.n
        K, J_nz, s_eff, delta, stiff = resolve
        dW, dy = step
        zl, zu, dl, du, hl, hu, sig_s = point
        dw_a, dzl_a, dzu_a = affine
        cl = np.where(hl, -dw_a * dzl_a, 0.0)  # lower: d(slack) = dw
        cu = np.where(hu, dw_a * dzu_a, 0.0)  # upper: d(slack) = -dw
        corr = np.where(hl, cl / dl, 0.0) - np.where(hu, cu / du, 0.0)
        a_c, b_c = corr[:n, None], (corr[n:] / sig_s)[:, None]
        if stiff is not None:  # the band factored for this step
            dX = self._augmented_solve(J_nz, s_eff, a_c, b_c, stiff)
        else:
            dX = self._step(K, J_nz, s_eff, a_c, b_c, delta)
        if dX is None:
            return None
        dx_c, dy_c, Jdx_c = dX
        dS_c = self._slack_steps(Jdx_c, dy_c, 0.0, corr[n:, None], sig_s, stiff, d_dual)
        dw = dW[:, 0] + mu * dW[:, 1] + np.r_[dx_c[:, 0], dS_c[:, 0]]
        dzl = np.where(hl, (mu + cl) / dl - zl - zl / dl * dw, 0.0)
        dzu = np.where(hu, (mu + cu) / du - zu + zu / du * dw, 0.0)
        ap = _to_boundary(dl, du, dw, hl, hu, tau)
        ad = _to_boundary_dual(zl, zu, dzl, dzu, tau)
        dl_t, du_t = dl + ap * dw, du - ap * dw
        compl = (
            np.dot(dl_t[hl], (zl + ad * dzl)[hl]) + np.dot(du_t[hu], (zu + ad * dzu)[hu])
        ) / n_compl
        if not np.isfinite(compl) or compl > CORRECTOR_FACTOR * mu_avg:
            return None
        return dw, dy[:, 0] + mu * dy[:, 1] + dy_c[:, 0], dzl, dzu

    def _least_squares_multipliers(self, x, zl, zu):
        """Ipopt's start for the row multipliers: y minimizing the dual infeasibility
        |grad f + J'y - z_x|^2 + |-y - z_s|^2 (by Woodbury on the n x n matrix I + J'J); zero
        when it exceeds MULT_INIT_MAX or I + J'J cannot be factored; None when the gradient or
        the Jacobian at x is not finite (e.g. sqrt(det J J') at an exactly singular pose)."""
        n, m = self.n, self.m
        _, grad, _, J_nz, _ = self._newton_data(x, np.zeros(m), np.ones(n), np.ones(m))
        if not (np.all(np.isfinite(grad)) and np.all(np.isfinite(J_nz))):
            return None
        J = ca.DM(self.jac_sparsity, J_nz)
        r = (zu[n:] - zl[n:]) - self._J(J_nz, grad - zl[:n] + zu[:n])
        t = self._cholesky(
            np.array(self.gram(J).nonzeros()), np.column_stack([self._Jt(J_nz, r)] * 2)
        )
        if t is None:
            return np.zeros(m)
        y = r - self._J(J_nz, t[:, 0])
        return y if np.max(np.abs(y), initial=0.0) <= MULT_INIT_MAX else np.zeros(m)


def _statistics(
    status: str, iterations: int, tic: float, t_eval: float, t_lin: float, log: IterationLog
) -> dict[str, Any]:
    """Ipopt-like statistics of a solve that started at perf_counter() = ``tic`` [s]."""
    return {
        "iter_count": iterations,
        "return_status": status,
        "success": status == "Solve_Succeeded",
        "t_wall_total": time.perf_counter() - tic,
        "t_wall_newton_data": t_eval,
        "t_wall_linear_solves": t_lin,
        "log": log,
    }


def _pushed(v, lo, hi, hl, hu):
    """v moved into the bounds by Ipopt's bound_push and bound_frac (both 1e-2)."""
    width = np.where(hl & hu, hi - lo, np.inf)
    pl = np.minimum(BOUND_PUSH * np.maximum(1.0, np.abs(lo)), BOUND_PUSH * width)
    pu = np.minimum(BOUND_PUSH * np.maximum(1.0, np.abs(hi)), BOUND_PUSH * width)
    v = np.where(hl, np.maximum(v, lo + pl), v)
    return np.where(hu, np.minimum(v, hi - pu), v)


def _violation(g, lo, hi):
    """The largest violation of lo <= g <= hi (infinite bounds never violated)."""
    with np.errstate(invalid="ignore"):
        over = np.r_[np.where(np.isfinite(lo), lo - g, 0.0), np.where(np.isfinite(hi), g - hi, 0.0)]
    return float(np.max(over, initial=0.0))


def _to_boundary(dl, du, dw, hl, hu, tau):
    """The largest step in (0, 1] that keeps a fraction tau of every slack."""
    a = 1.0
    neg = hl & (dw < 0)
    if neg.any():
        a = min(a, float(np.min(-tau * dl[neg] / dw[neg])))
    pos = hu & (dw > 0)
    if pos.any():
        a = min(a, float(np.min(tau * du[pos] / dw[pos])))
    return a


def _to_boundary_dual(zl, zu, dzl, dzu, tau):
    a = 1.0
    for z, dz in ((zl, dzl), (zu, dzu)):
        neg = dz < 0
        if neg.any():
            a = min(a, float(np.min(-tau * z[neg] / dz[neg])))
    return a


def _pd_error(dual, c, dl, du, zl, zu, hl, hu, mu):
    """Ipopt's primal-dual error, soft restoration's measure: |grad L|_1 (``dual``: its
    absolute entries) + |g - s|_1 + sum |slack z - mu| over the bounds."""
    compl = np.abs(dl * zl - mu)[hl].sum() + np.abs(du * zu - mu)[hu].sum()
    return float(dual.sum() + np.abs(c).sum() + compl)


def _barrier(f, dl, du, hl, hu, mu):
    """f - mu sum log(slacks); +inf outside the bounds."""
    if np.any(dl[hl] <= 0) or np.any(du[hu] <= 0):
        return np.inf
    return f - mu * (np.log(dl[hl]).sum() + np.log(du[hu]).sum())
