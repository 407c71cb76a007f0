#!/usr/bin/env python
"""Per-step timing of the online receding QP, a plain (unfused) baseline and the compiled step.

Everything is measured in one run, so that ratios hold on a noisy, shared machine:

1. ``RecedingQP`` on the CasADi VM: scenarios x zeta x QP plugin x gradient. Per control step,
   the whole ``step()`` call (what a user's loop pays, Python included) and the bare
   ``fused_step`` call (replayed on the inputs ``step()`` gave it in the same rollout);
2. a profile of one configuration per plugin: where a step's time goes;
3. a plain baseline written the way a user would without fusing: Pinocchio forward kinematics
   and Jacobian, numpy for the manipulability gradient (forward differences of
   sqrt(det(J J^T)), the paper's eq. 9) and the constraint rows, one CasADi ``conic`` call with
   the same plugin, numerically, per step. Same QP as ``RecedingQP`` (rows, slacks, objective);
4. the fused step compiled to C (``ocp_slosh.solvers.codegen``) for the plugins CasADi can
   generate: swapped into ``RecedingQP`` (``ctl.fused_step = compiled``) and timed as above,
   plus the bare compiled call, plain and through ``Function.buffer``.

Times are ``time.perf_counter_ns`` samples pooled over ``--reps`` rollouts after one warm-up
rollout, in microseconds. Usage::

    python benchmarks/bench_receding.py [--quick] [--out results.json]
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import gc
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
import pinocchio as pin
from common import loadavg, machine_info, write_results  # noqa: I001 - sibling module of the script

from ocp_slosh import problems
from ocp_slosh.constraints import ConstraintSet
from ocp_slosh.problem import Problem
from ocp_slosh.solvers import RecedingQP, codegen
from ocp_slosh.solvers.receding import QP_PLUGINS, step_numbers
from ocp_slosh.tilt import twist_angle

try:
    from ocp_slosh.solvers.receding import SLACK_WEIGHT
except ImportError:  # pragma: no cover - receding.py renamed it
    SLACK_WEIGHT = 1e6

CANDIDATE_PLUGINS = ("qpoases", "daqp", "osqp", "proxqp", "qrqp")
ZETAS = (0.0, 0.1, 0.3, 0.5)
GRADIENTS = ("ad", "fd")


# ----------------------------------------------------------------------------- helpers
@contextlib.contextmanager
def quiet_c_stdout() -> Iterator[None]:
    """Silence C-level stdout (qpOASES prints its banner when a solver is built)."""
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover - no libc handle: do nothing
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def summary(samples_ns: list[int] | np.ndarray) -> dict[str, float]:
    """Median, p99, max and mean of nanosecond samples, in microseconds."""
    s = np.asarray(samples_ns, dtype=float) / 1e3
    if s.size == 0:
        return {
            "n": 0,
            "median": float("nan"),
            "p99": float("nan"),
            "max": float("nan"),
            "mean": float("nan"),
        }
    return {
        "n": int(s.size),
        "median": float(np.median(s)),
        "p99": float(np.percentile(s, 99)),
        "max": float(s.max()),
        "mean": float(s.mean()),
    }


def available_plugins(wanted: tuple[str, ...]) -> list[str]:
    return [p for p in wanted if p in QP_PLUGINS and ca.has_conic(p)]


def build_receding(problem: Problem, zeta: float, solver: str, gradient: str) -> RecedingQP:
    with quiet_c_stdout():
        return RecedingQP(problem, zeta, solver=solver, gradient=gradient)


class Recorder:
    """Stands in for ``ctl.fused_step`` and records the inputs of every evaluation.

    Works with a ``step()`` that calls the Function (``f(p, z0, lam_x0, lam_a0)``) and with
    one that evaluates it through ``Function.buffer()``; anything else is delegated to it."""

    def __init__(self, f: Any) -> None:
        self.f = f
        self.calls: list[tuple[np.ndarray, ...]] = []

    def __call__(self, *args: Any) -> Any:
        self.calls.append(tuple(np.array(a, dtype=float).ravel() for a in args))
        return self.f(*args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.f, name)

    def stats(self) -> dict[str, Any]:
        return self.f.stats()

    def buffer(self) -> tuple[Any, Callable[[], None]]:
        buf, evaluate = self.f.buffer()
        args: dict[int, np.ndarray] = {}
        recorder = self

        class RecordingBuffer:
            def set_arg(self, i: int, view: memoryview) -> None:
                args[i] = np.frombuffer(view, dtype=float)
                buf.set_arg(i, view)

            def set_res(self, i: int, view: memoryview) -> None:
                buf.set_res(i, view)

            def ret(self) -> int:
                return buf.ret()

            def stats(self) -> dict[str, Any]:
                return buf.stats()

        def recording_evaluate() -> None:
            recorder.calls.append(tuple(args[i].copy() for i in sorted(args)))
            evaluate()

        return RecordingBuffer(), recording_evaluate


def rollout(ctl: Any, problem: Problem, timer: list[int] | None = None) -> dict[str, Any]:
    """Roll out with ideal velocity tracking, timing each ``step()`` into ``timer``."""
    ctl.reset()
    n, dt = problem.robot.nq, problem.dt
    qs = np.zeros((problem.N + 1, n))
    qs[0] = problem.q0
    statuses, slack, error = [], 0.0, None
    clock = time.perf_counter_ns
    for k in range(problem.N):
        q, t = qs[k], k * dt
        try:
            t0 = clock()
            u = ctl.step(q, t)
            t1 = clock()
        except RuntimeError as err:  # a compiled step whose QP failed raises
            error = f"step {k}: {str(err).splitlines()[-1]}"
            qs = qs[: k + 1]
            break
        if timer is not None:
            timer.append(t1 - t0)
        qs[k + 1] = q + dt * u
        last = getattr(ctl, "last", {}) or {}
        statuses.append(str(last.get("status", "")))
        slack = max(slack, float(last.get("slack", 0.0)))
    return {"q": qs, "statuses": statuses, "slack_max": slack, "error": error}


def is_success(status: str) -> bool:
    s = status.lower()
    return ("success" in s or "solved" in s or s in ("optimal", "1")) and "fallback" not in s


def replay(f: Callable[..., Any], calls: list[tuple[np.ndarray, ...]], reps: int) -> list[int]:
    """Time ``f(*inputs)`` on recorded inputs, ``reps`` passes."""
    out, clock = [], time.perf_counter_ns
    for _ in range(reps):
        for args in calls:
            t0 = clock()
            f(*args)
            out.append(clock() - t0)
    return out


def bind_buffer(
    f: ca.Function,
) -> tuple[Any, Callable[[], None], list[np.ndarray], list[np.ndarray]]:
    """A ``Function.buffer`` with numpy input and output arrays bound to it."""
    buf, evaluate = f.buffer()
    ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
    outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))
    return buf, evaluate, ins, outs


def replay_buffer(
    f: ca.Function, calls: list[tuple[np.ndarray, ...]], reps: int
) -> tuple[list[int], int]:
    """Time a buffer evaluation of ``f`` on recorded inputs (copying inputs is not timed)."""
    buf, evaluate, ins, _ = bind_buffer(f)
    out, clock, failures = [], time.perf_counter_ns, 0
    for _ in range(reps):
        for args in calls:
            for a, v in zip(ins, args, strict=True):
                a[:] = v
            t0 = clock()
            evaluate()
            out.append(clock() - t0)
            failures += buf.ret() != 0
    return out, failures


def time_call(f: Callable[[], Any], n: int = 2000) -> list[int]:
    for _ in range(min(200, n)):
        f()
    out, clock = [], time.perf_counter_ns
    for _ in range(n):
        t0 = clock()
        f()
        out.append(clock() - t0)
    return out


# ----------------------------------------------------------------------------- baseline
def _skew(w: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def manipulability(J: np.ndarray) -> float:
    """Yoshikawa's index sqrt(det(J J^T))."""
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


class PlainReceding:
    """The receding QP step written without fusing: numerics per step, one QP call.

    Same model and QP as ``RecedingQP`` (defaults: tilt quasi-static, commanded history,
    manipulability gain, acceleration smoothing 1e-2): forward kinematics at q and at the
    predicted q_bar = q + dt u_prev, the LOCAL_WORLD_ALIGNED Jacobian at q_bar, the
    manipulability gradient by forward differences (step ``fd_step``: 7 more Jacobians),
    the velocity, acceleration, tilt and yaw rows linearized at u = u_prev (the yaw row's
    derivative by forward differences in the angular velocity), one slack per row, and a
    CasADi ``conic`` with the same plugin and options called with numpy arrays.
    """

    def __init__(
        self,
        problem: Problem,
        zeta: float,
        solver: str,
        fd_step: float = 1e-6,
        acceleration_smoothing: float = 1e-2,
        free_yaw: bool | None = None,
    ) -> None:
        self.problem = problem
        self.cs = cs = ConstraintSet(problem, zeta, free_yaw=free_yaw)
        robot = problem.robot
        self.model = robot.model
        self.data = self.model.createData()
        self.fid = robot.frame_id
        self.n = n = robot.nq
        self.nr = nr = 3 + 3 + 2 + (0 if cs.free_yaw else 1)
        self.dt, self.N = problem.dt, problem.N
        self.xf, self.R0 = np.asarray(cs.xf, float), np.asarray(cs.R0, float)
        self.g_vec = np.array([0.0, 0.0, cs.g])
        self.vmax, self.lower, self.upper = robot.velocity_limit, robot.lower, robot.upper
        self.m_max = problem.m_max
        self.w_u = problem.options["regularization"]
        self.fd_step = fd_step
        self.acc_smooth = acceleration_smoothing
        sp_h = ca.diagcat(ca.DM.ones(n, n), ca.DM.eye(nr)).sparsity()
        sp_a = ca.horzcat(ca.DM.ones(nr, n), ca.DM.eye(nr)).sparsity()
        with quiet_c_stdout():
            self.qp = ca.conic(
                "plain_qp",
                solver,
                {"h": sp_h, "a": sp_a},
                {**QP_PLUGINS[solver], "error_on_fail": False},
            )
        self.params = [step_numbers(cs, k) for k in range(self.N)]
        self.qp_times: list[int] = []
        self.reset()

    @classmethod
    def like(cls, ctl: RecedingQP) -> PlainReceding:
        """The baseline with the settings of ``ctl`` (which must use the defaults it mirrors)."""
        if ctl.tilt != "quasi-static" or not ctl.manipulability or ctl.history != "commanded":
            raise ValueError(
                "the baseline mirrors tilt='quasi-static', manipulability=True, history='commanded'"
            )
        return cls(
            ctl.problem,
            ctl.zeta,
            ctl.solver,
            fd_step=getattr(ctl.problem.robot.kinematics, "fd_step", 1e-6),
            acceleration_smoothing=ctl.acceleration_smoothing,
            free_yaw=ctl.free_yaw,
        )

    def reset(self) -> None:
        x0 = self.problem.x0
        self.hist = np.tile(x0, (4, 1))  # rows x_{k-3}, x_{k-2}, x_{k-1}, x_k
        self.u_prev = np.zeros(self.n)
        self.z0 = np.zeros(self.n + self.nr)
        self.lam_x0 = np.zeros(self.n + self.nr)
        self.lam_a0 = np.zeros(self.nr)
        self.next_k = 0
        self.last: dict[str, Any] = {}

    def _qp_data(self, q: np.ndarray, u_prev: np.ndarray, k: int) -> tuple:
        model, data, fid, dt, n, nr = self.model, self.data, self.fid, self.dt, self.n, self.nr
        w1, w1p, w2p, w2, half_v, half_a, active, _put_down = self.params[k]
        pin.framesForwardKinematics(model, data, q)
        x_meas = data.oMf[fid].translation.copy()
        R_k = data.oMf[fid].rotation.copy()
        q_bar = q + dt * u_prev
        pin.framesForwardKinematics(model, data, q_bar)
        p_bar = data.oMf[fid].translation.copy()
        R_bar = data.oMf[fid].rotation.copy()
        J = pin.computeFrameJacobian(model, data, q_bar, fid, pin.LOCAL_WORLD_ALIGNED)
        # manipulability gradient, forward differences (paper eq. 9)
        m0 = manipulability(J)
        grad = np.empty(n)
        for i in range(n):
            qi = q_bar.copy()
            qi[i] += self.fd_step
            Ji = pin.computeFrameJacobian(model, data, qi, fid, pin.LOCAL_WORLD_ALIGNED)
            grad[i] = (manipulability(Ji) - m0) / self.fd_step
        Jv, Jw = J[:3], J[3:]
        x_km3, x_km2, x_km1, x_k = self.hist
        xf = self.xf
        # velocity corridor: (x_{k+1} - centre)/dt, x_{k+1} = p_bar + dt Jv (u - u_prev)
        c_v = w1[0] * x_km2 + w1[1] * x_km1 + w1[2] * x_k + w1[3] * xf
        r_v = (p_bar - c_v) / dt
        # acceleration corridor of step k-1 (scaled by dt)
        X = (x_km3, x_km2, x_km1, xf)
        lin_1p = w1p[0] * X[0] + w1p[1] * X[1] + w1p[2] * X[2] + w1p[3] * X[3]
        lin_2p = w2p[0] * X[0] + w2p[1] * X[1] + w2p[2] * X[2] + w2p[3] * X[3]
        c_a = (lin_2p - 2 * lin_1p + x_km1) / dt**2
        r_a = dt * ((p_bar - 2 * x_k + x_km1) / dt**2 - c_a)
        # tilt: axis of R_{k+1} onto the specific force of the centre acceleration at t_{k+1}
        lin_1 = w1[0] * x_km2 + w1[1] * x_km1 + w1[2] * x_k + w1[3] * xf
        lin_2 = w2[0] * x_km2 + w2[1] * x_km1 + w2[2] * x_k + w2[3] * xf
        a_next = (lin_2 - 2 * lin_1 + x_k) / dt**2
        nvec = a_next + self.g_vec
        target = nvec / max(np.linalg.norm(nvec), 1e-9)
        z_bar = R_bar[:, 2]
        r_t = (z_bar - target)[:2]
        A_t = (-dt * _skew(z_bar) @ Jw)[:2]
        rows_A = [Jv, Jv, A_t]
        rows_r = [r_v, r_a, r_t]
        if nr == 9:  # yaw, derivative in the angular velocity by forward differences
            y0 = twist_angle(R_bar, self.R0)
            dy = np.empty(3)
            h = 1e-7
            for j in range(3):
                e = np.zeros(3)
                e[j] = h
                dy[j] = (twist_angle(R_bar + dt * _skew(e) @ R_bar, self.R0) - y0) / h
            rows_A.append((dy @ Jw)[None, :])
            rows_r.append([y0])
        A_u = np.vstack(rows_A)
        b = np.concatenate(rows_r) - A_u @ u_prev
        target_lo = np.concatenate(
            [-half_v * np.ones(3), -dt * half_a * np.ones(3), np.zeros(nr - 6)]
        )
        lba, uba = target_lo - b, -target_lo - b
        A = np.hstack([A_u, np.eye(nr)])
        g_u = -dt * grad / self.m_max
        A_acc, b_acc = A_u[3:6] / dt, b[3:6] / dt
        w_s = self.acc_smooth * active
        H_u = 2 * self.w_u * np.eye(n) + 2 * w_s * (A_acc.T @ A_acc)
        g_u = g_u + 2 * w_s * (A_acc.T @ b_acc)
        H = np.zeros((n + nr, n + nr))
        H[:n, :n] = H_u
        H[n:, n:] = 2 * SLACK_WEIGHT * np.eye(nr)
        g = np.concatenate([g_u, np.zeros(nr)])
        lbu = np.maximum(-self.vmax, (self.lower - q) / dt)
        ubu = np.minimum(self.vmax, (self.upper - q) / dt)
        lbu = np.minimum(lbu, ubu)
        lbx = np.concatenate([lbu, np.full(nr, -np.inf)])
        ubx = np.concatenate([ubu, np.full(nr, np.inf)])
        return H, g, A, lba, uba, lbx, ubx, x_meas, R_k, p_bar, Jv

    def _solve(
        self, data: tuple, z0: np.ndarray, lam_x0: np.ndarray, lam_a0: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        H, g, A, lba, uba, lbx, ubx = data[:7]
        t0 = time.perf_counter_ns()
        sol = self.qp(
            h=H, g=g, a=A, lba=lba, uba=uba, lbx=lbx, ubx=ubx, x0=z0, lam_x0=lam_x0, lam_a0=lam_a0
        )
        self.qp_times.append(time.perf_counter_ns() - t0)
        return (
            np.asarray(sol["x"]).ravel(),
            np.asarray(sol["lam_x"]).ravel(),
            np.asarray(sol["lam_a"]).ravel(),
        )

    def step(self, q: np.ndarray, t: float) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        k = round(t / self.dt)
        n = self.n
        if k >= self.N:
            self.last = {"k": k, "status": "done", "slack": 0.0}
            return np.zeros(n)
        if k != self.next_k:
            raise ValueError(f"step(t={t}) out of sequence")
        lin_u, z0, lam_x0, lam_a0 = self.u_prev, self.z0, self.lam_x0, self.lam_a0
        data = self._qp_data(q, lin_u, k)
        z, lam_x, lam_a = self._solve(data, z0, lam_x0, lam_a0)
        if k == 0:  # re-linearize once at the first solution, as RecedingQP does
            lin_u = z[:n].copy()
            data = self._qp_data(q, lin_u, k)
            z, lam_x, lam_a = self._solve(data, z, lam_x, lam_a)
        x_k, R_k, p_bar, Jv = data[7:]
        stats = self.qp.stats()
        u, slack = z[:n], z[n:]
        status = str(stats.get("return_status", "unknown"))
        if not np.all(np.isfinite(u)):
            u = np.clip(self.u_prev, -self.vmax, self.vmax)
            status = f"fallback to previous command ({status})"
            slack = np.zeros(self.nr)
        else:
            self.z0, self.lam_x0, self.lam_a0 = z, lam_x, lam_a
        x_next = p_bar + self.dt * (Jv @ (z[:n] - lin_u))
        self.hist = np.vstack([self.hist[1:], x_next])
        self.u_prev = u
        self.next_k = k + 1
        self.last = {
            "k": k,
            "status": status,
            "slack": float(np.max(np.abs(slack))),
            "x": x_k,
            "R": R_k,
        }
        return u.copy()


# ----------------------------------------------------------------------------- sections
def bench_vm(
    problem: Problem, zeta: float, solver: str, gradient: str, reps: int, keep: dict[str, Any]
) -> dict[str, Any]:
    """RecedingQP on the VM: step() and the bare fused call."""
    t0 = time.perf_counter()
    ctl = build_receding(problem, zeta, solver, gradient)
    build_s = time.perf_counter() - t0
    fused = ctl.fused_step
    rec = Recorder(fused)
    ctl.fused_step = rec
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = rollout(ctl, problem)  # warm-up and the inputs of every fused call
    ctl.fused_step = fused
    gc.collect()
    step_ns: list[int] = []
    for _ in range(reps):
        rollout(ctl, problem, step_ns)
    fused_ns = replay(fused, rec.calls, reps)
    failures = sum(not is_success(s) for s in ref["statuses"])
    keep.update(ctl=ctl, calls=rec.calls, q=ref["q"])
    return {
        "scenario": problem.name,
        "zeta": zeta,
        "solver": solver,
        "gradient": gradient,
        "build_s": build_s,
        "step": summary(step_ns),
        "fused": summary(fused_ns),
        "qp_failures": failures,
        "slack_max": ref["slack_max"],
        "status_last": ref["statuses"][-1] if ref["statuses"] else "",
    }


def bench_profile(
    ctl: RecedingQP, calls: list[tuple[np.ndarray, ...]], reps: int, vm_row: dict[str, Any]
) -> dict[str, Any]:
    """Where one step's time goes (VM)."""
    fused = ctl.fused_step
    fused_buf, _ = replay_buffer(fused, calls, reps)
    out: dict[str, Any] = {
        "scenario": vm_row["scenario"],
        "zeta": vm_row["zeta"],
        "solver": vm_row["solver"],
        "gradient": vm_row["gradient"],
        "step": vm_row["step"]["median"],
        "fused_call": vm_row["fused"]["median"],
        "fused_buffer": summary(fused_buf)["median"],
    }
    qp_data = getattr(ctl, "_qp_data", None)
    qp = getattr(ctl, "_qp", None)
    if isinstance(qp_data, ca.Function) and isinstance(qp, ca.Function):
        sizes = [qp_data.numel_in(i) for i in range(qp_data.n_in())]
        off = np.cumsum([0, *sizes])
        data_calls = [tuple(c[0][off[i] : off[i + 1]] for i in range(len(sizes))) for c in calls]
        data_ns, _ = replay_buffer(qp_data, data_calls, reps)
        out["qp_data_buffer"] = summary(data_ns)["median"]
        out["qp_data_instructions"] = int(qp_data.n_instructions())
        # the QP alone, on the data of each recorded call
        buf, evaluate, ins, outs = bind_buffer(qp_data)
        names = ["h", "g", "a", "lba", "uba", "lbx", "ubx", "x0", "lam_x0", "lam_a0"]
        qp_calls = []
        for c, d in zip(calls, data_calls, strict=True):
            for a, v in zip(ins, d, strict=True):
                a[:] = v
            evaluate()
            qp_calls.append((*[o.copy() for o in outs[:7]], c[1], c[2], c[3]))
        order = [qp.index_in(nm) for nm in names]
        qbuf, qeval = qp.buffer()
        qins = [np.zeros(qp.nnz_in(i)) for i in range(qp.n_in())]
        qouts = [np.zeros(qp.nnz_out(i)) for i in range(qp.n_out())]
        for i, a in enumerate(qins):
            qbuf.set_arg(i, memoryview(a))
        for i, a in enumerate(qouts):
            qbuf.set_res(i, memoryview(a))
        qp_ns, clock = [], time.perf_counter_ns
        for _ in range(reps):
            for qc in qp_calls:
                for j, v in zip(order, qc, strict=True):
                    qins[j][:] = v
                t0 = clock()
                qeval()
                qp_ns.append(clock() - t0)
        out["qp_buffer"] = summary(qp_ns)["median"]
    out["stats_call"] = summary(time_call(fused.stats))["median"]
    p, z0, lx, la = calls[len(calls) // 2]
    out["dm_from_numpy_46"] = summary(time_call(lambda: ca.DM(p)))["median"]
    res = fused(p, z0, lx, la)
    out["numpy_from_dm_16"] = summary(time_call(lambda: np.asarray(res[0])))["median"]
    out["python_in_step"] = out["step"] - out["fused_call"]
    out["conversions_in_call"] = out["fused_call"] - out["fused_buffer"]
    return out


def bench_baseline(ctl: RecedingQP, vm_q: np.ndarray, reps: int) -> dict[str, Any]:
    problem = ctl.problem
    plain = PlainReceding.like(ctl)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = rollout(plain, problem)
    plain.qp_times.clear()
    gc.collect()
    step_ns: list[int] = []
    for _ in range(reps):
        rollout(plain, problem, step_ns)
    return {
        "step": summary(step_ns),
        "qp_call": summary(plain.qp_times),
        "max_dq_vs_receding": float(np.max(np.abs(ref["q"] - vm_q))),
        "qp_failures": sum(not is_success(s) for s in ref["statuses"]),
    }


def bench_compiled(
    ctl: RecedingQP,
    calls: list[tuple[np.ndarray, ...]],
    vm_q: np.ndarray,
    reps: int,
    cache_dir: Path | None,
    flags: tuple[str, ...],
) -> dict[str, Any]:
    problem = ctl.problem
    fused = ctl.fused_step
    t0 = time.perf_counter()
    try:
        compiled = codegen.compile_function(fused, cache_dir=cache_dir, flags=flags)
    except codegen.CodegenUnsupportedError as err:
        return {"error": str(err)}
    compile_s = time.perf_counter() - t0
    if compiled is None:
        return {"error": "not compiled (no C compiler, or it failed: see the log)"}
    # outputs of the compiled and VM functions on the recorded inputs
    out_diff, call_errors = 0.0, 0
    for args in calls:
        ref = fused(*args)
        try:
            got = compiled(*args)
        except RuntimeError:
            call_errors += 1
            continue
        out_diff = max(
            out_diff,
            max(
                float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                for a, b in zip(ref, got, strict=True)
            ),
        )
    stats = compiled.stats()
    ctl.fused_step = compiled
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            first = rollout(ctl, problem)
        gc.collect()
        step_ns: list[int] = []
        for _ in range(reps):
            rollout(ctl, problem, step_ns)
    finally:
        ctl.fused_step = fused
    n_ok = len(first["q"]) - 1
    max_dq = float(np.max(np.abs(first["q"] - vm_q[: n_ok + 1])))
    call_ns = replay(compiled, calls, reps) if call_errors == 0 else []
    buf_ns, buf_fail = replay_buffer(compiled, calls, reps)
    statuses = sorted(set(first["statuses"]))
    return {
        "compile_s": compile_s,
        "step": summary(step_ns),
        "fused_call": summary(call_ns),
        "fused_buffer": summary(buf_ns),
        "buffer_nonzero_returns": int(buf_fail),
        "call_errors": call_errors,
        "max_output_diff_vs_vm": out_diff,
        "max_dq_vs_vm": max_dq,
        "rollout_error": first["error"],
        "stats_of_external": stats,
        "step_statuses": statuses,
        "steps_counted_failed_by_run": sum(not is_success(s) for s in first["statuses"]),
    }


# ----------------------------------------------------------------------------- output
def fmt(x: float, digits: int = 1) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _notes(c: dict[str, Any]) -> str:
    notes = []
    if c.get("rollout_error"):
        notes.append(f"step() raised at {c['rollout_error'].split(':')[0]} (QP failed)")
    if c.get("call_errors"):
        notes.append(f"{c['call_errors']} bare calls raised")
    if c.get("buffer_nonzero_returns"):
        notes.append(f"{c['buffer_nonzero_returns']} buffer evaluations returned nonzero")
    return "; ".join(notes)


def _load(x: Any) -> str:
    return "-" if not x else "/".join(f"{v:.2f}" for v in x)


def report(res: dict[str, Any]) -> str:
    m = res["machine"]
    parts = [
        "## Machine",
        f"{m['cpu']}; {m['logical_cores']} logical cores ({m['usable_cores']} usable), "
        f"load average at start {_load(m.get('loadavg_at_start'))}, at end "
        f"{_load(m.get('loadavg_at_end'))} (p99 and max include preemption by other "
        f"processes); Python {m['python']}, CasADi {m['casadi']}, "
        f"Pinocchio {m['pinocchio']}, numpy {m['numpy']}; C compiler {m['c_compiler']}.",
        f"Mode: {res['config']['mode']}, {res['config']['reps']} timed rollouts of "
        f"{res['config']['steps_per_rollout']} steps per configuration (after one warm-up).",
        "",
        "## RecedingQP on the CasADi VM (us per control step)",
        "step(): the whole call a user's loop makes; fused: the bare `fused_step` call.",
        "",
    ]
    rows = []
    for r in res["vm"]:
        rows.append(
            [
                r["scenario"],
                fmt(r["zeta"]),
                r["solver"],
                r["gradient"],
                fmt(r["step"]["median"]),
                fmt(r["step"]["p99"]),
                fmt(r["step"]["max"]),
                fmt(r["fused"]["median"]),
                fmt(r["fused"]["p99"]),
                fmt(r["fused"]["max"]),
                str(r["qp_failures"]),
                f"{r['slack_max']:.1e}",
            ]
        )
    parts.append(
        table(
            [
                "scen",
                "zeta",
                "plugin",
                "grad",
                "step med",
                "step p99",
                "step max",
                "fused med",
                "fused p99",
                "fused max",
                "QP fails",
                "max slack",
            ],
            rows,
        )
    )
    if res["profile"]:
        parts += [
            "",
            "## Profile of one step (medians, us)",
            "fused buffer: the same Function evaluated through `Function.buffer` (no "
            "argument conversion); qp_data: the SX data Function alone; QP: the conic "
            "alone (buffer); Python in step(): step() minus the fused call (negative when "
            "step() does not make the plain call); conversions: "
            "fused call minus fused buffer.",
            "",
        ]
        rows = []
        for p in res["profile"]:
            rows.append(
                [
                    p["scenario"],
                    fmt(p["zeta"]),
                    p["solver"],
                    p["gradient"],
                    fmt(p["step"]),
                    fmt(p["fused_call"]),
                    fmt(p["fused_buffer"]),
                    fmt(p.get("qp_data_buffer")),
                    str(p.get("qp_data_instructions", "-")),
                    fmt(p.get("qp_buffer")),
                    fmt(p["stats_call"]),
                    fmt(p["python_in_step"]),
                    fmt(p["conversions_in_call"]),
                ]
            )
        parts.append(
            table(
                [
                    "scen",
                    "zeta",
                    "plugin",
                    "grad",
                    "step()",
                    "fused call",
                    "fused buffer",
                    "qp_data",
                    "SX instr",
                    "QP",
                    "stats()",
                    "Python in step()",
                    "conversions",
                ],
                rows,
            )
        )
        p = res["profile"][0]
        parts.append(
            f"\nOne numpy->DM conversion (46 numbers): {fmt(p['dm_from_numpy_46'])} us; "
            f"one DM->numpy (16): {fmt(p['numpy_from_dm_16'])} us."
        )
    if res["baseline"]:
        parts += [
            "",
            "## Plain baseline (Pinocchio + numpy + one numeric conic call per step)",
            "ratio = baseline step() / RecedingQP step() (medians), same plugin; the "
            "baseline's gradient is finite differences, so the fair ratio is the fd one.",
            "",
        ]
        rows = []
        for b in res["baseline"]:
            rows.append(
                [
                    b["scenario"],
                    fmt(b["zeta"]),
                    b["solver"],
                    fmt(b["step"]["median"]),
                    fmt(b["step"]["p99"]),
                    fmt(b["qp_call"]["median"]),
                    fmt(b.get("ratio_fd"), 2),
                    fmt(b.get("ratio_ad"), 2),
                    f"{b['max_dq_vs_receding']:.1e}",
                ]
            )
        parts.append(
            table(
                [
                    "scen",
                    "zeta",
                    "plugin",
                    "step med",
                    "step p99",
                    "of which QP call",
                    "ratio vs fd",
                    "ratio vs ad",
                    "max |dq| vs RecedingQP fd",
                ],
                rows,
            )
        )
    if res["compiled"]:
        parts += [
            "",
            "## Fused step compiled to C (`ctl.fused_step = compile_function(...)`)",
            "step(): `RecedingQP.step()` calling the compiled Function; call: the bare "
            "compiled call; buffer: the compiled Function through `Function.buffer`. "
            "compile/load: `compile_function` wall time (about 0.02 s when the library is "
            "cached). max |dq|: joint positions of the rollout vs the VM rollout; max |out|: "
            "outputs on the recorded inputs.",
            "",
        ]
        rows = []
        for c in res["compiled"]:
            if "error" in c:
                rows.append(
                    [
                        c["scenario"],
                        fmt(c["zeta"]),
                        c["solver"],
                        c["gradient"],
                        c["error"][:90],
                        *["-"] * 9,
                    ]
                )
                continue
            rows.append(
                [
                    c["scenario"],
                    fmt(c["zeta"]),
                    c["solver"],
                    c["gradient"],
                    fmt(c["compile_s"], 2),
                    fmt(c["step"]["median"]),
                    fmt(c["step"]["p99"]),
                    fmt(c["step"]["max"]),
                    fmt(c["fused_call"]["median"]),
                    fmt(c["fused_buffer"]["median"]),
                    fmt(c["fused_buffer"]["p99"]),
                    f"{c['max_dq_vs_vm']:.1e}",
                    f"{c['max_output_diff_vs_vm']:.1e}",
                    _notes(c),
                ]
            )
        parts.append(
            table(
                [
                    "scen",
                    "zeta",
                    "plugin",
                    "grad",
                    "compile/load s",
                    "step med",
                    "step p99",
                    "step max",
                    "call med",
                    "buffer med",
                    "buffer p99",
                    "max |dq| vs VM",
                    "max |out| diff",
                    "notes",
                ],
                rows,
            )
        )
        c0 = next((c for c in res["compiled"] if "error" not in c), None)
        if c0 is not None:
            parts.append(
                f"\n`stats()` of the compiled (external) Function: "
                f"`{c0['stats_of_external']}`; step() then reports statuses "
                f"{c0['step_statuses']} and `run()` would count "
                f"{c0['steps_counted_failed_by_run']} of "
                f"{res['config']['steps_per_rollout']} steps as QP failures."
            )
    summ = res.get("target") or []
    if summ:
        parts += [
            "",
            f"## Against the target (median <= {TARGET['median']:g} us, p99 <= "
            f"{TARGET['p99']:g} us, >= {TARGET['speedup']:g}x faster than the baseline)",
            "speedup = baseline step() median / this path's median, same scenario, zeta "
            "and plugin (all gradients).",
            "",
        ]
        rows = [
            [
                t["path"],
                str(t["configs"]),
                f"{fmt(t['median_min'])}-{fmt(t['median_max'])}",
                fmt(t["p99_max"]),
                f"{fmt(t['speedup_min'])}-{fmt(t['speedup_max'])}",
                f"{t['meets']}/{t['configs']}",
            ]
            for t in summ
        ]
        parts.append(
            table(["path", "configs", "median range", "worst p99", "speedup", "meet target"], rows)
        )
    return "\n".join(parts)


TARGET = {"median": 50.0, "p99": 250.0, "speedup": 5.0}


def target_summary(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Each timed path against the target: median <= 50 us, p99 <= 250 us, >= 5x baseline."""
    base = {(b["scenario"], b["zeta"], b["solver"]): b["step"]["median"] for b in res["baseline"]}
    paths: dict[str, list[tuple[tuple, dict[str, float]]]] = {
        "VM: step()": [],
        "VM: bare fused call": [],
        "compiled: step() (swapped in)": [],
        "compiled: buffer evaluation (no step() overhead)": [],
    }
    for r in res["vm"]:
        key = (r["scenario"], r["zeta"], r["solver"])
        paths["VM: step()"].append((key, r["step"]))
        paths["VM: bare fused call"].append((key, r["fused"]))
    for c in res["compiled"]:
        if "error" in c:
            continue
        key = (c["scenario"], c["zeta"], c["solver"])
        paths["compiled: step() (swapped in)"].append((key, c["step"]))
        paths["compiled: buffer evaluation (no step() overhead)"].append((key, c["fused_buffer"]))
    out = []
    for name, items in paths.items():
        if not items:
            continue
        meds = [s["median"] for _, s in items]
        p99s = [s["p99"] for _, s in items]
        ratios = [base[k] / s["median"] for k, s in items if k in base]
        ok = sum(
            s["median"] <= TARGET["median"]
            and s["p99"] <= TARGET["p99"]
            and (k not in base or base[k] / s["median"] >= TARGET["speedup"])
            for k, s in items
        )
        out.append(
            {
                "path": name,
                "configs": len(items),
                "median_min": min(meds),
                "median_max": max(meds),
                "p99_max": max(p99s),
                "speedup_min": min(ratios) if ratios else float("nan"),
                "speedup_max": max(ratios) if ratios else float("nan"),
                "meets": ok,
            }
        )
    return out


# ----------------------------------------------------------------------------- main
def run_all(
    args: argparse.Namespace,
    res: dict[str, Any],
    reps: int,
    zetas: tuple[float, ...],
    plugins: list[str],
    compile_plugins: list[str],
) -> None:
    """Every measurement, in one process (results appended to ``res``)."""
    for name in args.scenarios:
        problem = problems.load(name)
        res["config"]["steps_per_rollout"] = problem.N
        for zeta in zetas:
            for solver in plugins:
                per_grad: dict[str, dict[str, Any]] = {}
                for gradient in args.gradients:
                    keep: dict[str, Any] = {}
                    try:
                        row = bench_vm(problem, zeta, solver, gradient, reps, keep)
                    except Exception as err:  # noqa: BLE001 - report and go on
                        print(
                            f"# {name} zeta={zeta} {solver} {gradient}: failed: {err}",
                            file=sys.stderr,
                        )
                        continue
                    res["vm"].append(row)
                    per_grad[gradient] = {"row": row, **keep}
                    print(
                        f"# {name} zeta={zeta:g} {solver:8s} {gradient}: step "
                        f"{row['step']['median']:.1f} us, fused {row['fused']['median']:.1f}"
                        " us",
                        file=sys.stderr,
                    )
                    if name == args.scenarios[0] and abs(zeta - args.profile_zeta) < 1e-12:
                        res["profile"].append(bench_profile(keep["ctl"], keep["calls"], reps, row))
                    if not args.no_compiled and solver in compile_plugins:
                        c = bench_compiled(
                            keep["ctl"],
                            keep["calls"],
                            keep["q"],
                            reps,
                            args.cache_dir,
                            tuple(args.flags),
                        )
                        res["compiled"].append(
                            {
                                "scenario": name,
                                "zeta": zeta,
                                "solver": solver,
                                "gradient": gradient,
                                **c,
                            }
                        )
                if not args.no_baseline and "fd" in per_grad:
                    ref = per_grad["fd"]
                    b = bench_baseline(ref["ctl"], ref["q"], reps)
                    b.update(scenario=name, zeta=zeta, solver=solver)
                    b["ratio_fd"] = b["step"]["median"] / ref["row"]["step"]["median"]
                    if "ad" in per_grad:
                        b["ratio_ad"] = (
                            b["step"]["median"] / per_grad["ad"]["row"]["step"]["median"]
                        )
                    res["baseline"].append(b)
                    print(
                        f"# {name} zeta={zeta:g} {solver:8s} baseline: step "
                        f"{b['step']['median']:.1f} us",
                        file=sys.stderr,
                    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="short run: zeta 0 and 0.3, one timed rollout, fewer plugins compiled",
    )
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    ap.add_argument(
        "--reps", type=int, help="timed rollouts per configuration (default 3, quick 1)"
    )
    ap.add_argument("--scenarios", nargs="+", default=["A", "B"])
    ap.add_argument("--zetas", nargs="+", type=float)
    ap.add_argument("--plugins", nargs="+", default=list(CANDIDATE_PLUGINS))
    ap.add_argument("--gradients", nargs="+", default=list(GRADIENTS), choices=GRADIENTS)
    ap.add_argument("--no-baseline", action="store_true")
    ap.add_argument("--no-compiled", action="store_true")
    ap.add_argument("--cache-dir", type=Path, help="codegen cache (default: the user cache)")
    ap.add_argument(
        "--flags",
        nargs="+",
        default=list(codegen.DEFAULT_FLAGS),
        help="C compiler flags for the compiled step",
    )
    ap.add_argument("--profile-zeta", type=float, default=0.3)
    args = ap.parse_args(argv)

    reps = args.reps or (1 if args.quick else 3)
    zetas = tuple(args.zetas) if args.zetas else ((0.0, 0.3) if args.quick else ZETAS)
    plugins = available_plugins(tuple(args.plugins))
    skipped = [p for p in args.plugins if p not in plugins]
    compile_plugins = [p for p in plugins if codegen.codegen_supported(p)]
    if args.quick:
        compile_plugins = compile_plugins[:1]

    res: dict[str, Any] = {
        "machine": machine_info(c_compiler=codegen.find_compiler()),
        "config": {
            "mode": "quick" if args.quick else "full",
            "reps": reps,
            "zetas": list(zetas),
            "scenarios": args.scenarios,
            "plugins": plugins,
            "plugins_unavailable": skipped,
            "gradients": args.gradients,
            "compiled_plugins": compile_plugins,
            "flags": args.flags,
        },
        "vm": [],
        "profile": [],
        "baseline": [],
        "compiled": [],
    }
    t_start = time.perf_counter()
    with quiet_c_stdout():  # solvers' banners (qpOASES prints one per instance) go nowhere
        run_all(args, res, reps, zetas, plugins, compile_plugins)
    res["config"]["wall_s"] = time.perf_counter() - t_start
    res["target"] = target_summary(res)
    res["machine"]["loadavg_at_end"] = loadavg()
    write_results(res, report(res), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
