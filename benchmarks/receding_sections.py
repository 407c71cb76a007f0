"""The measurements of ``bench_receding.py``: RecedingQP on the VM, a profile of one step, the
plain baseline, the compiled step, and each path against the target. Times in microseconds."""

from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from common import (
    PlainReceding,
    interleaved_rollouts,
    quiet_stdout,
    step_samples,
    summary,
    time_call,
    timed_rollout,
)

from ocp_slosh.problem import Problem
from ocp_slosh.solvers import RecedingQP, codegen
from ocp_slosh.solvers.receding import QP_PLUGINS

TARGET = {"median": 50.0, "p99": 250.0, "speedup": 5.0}
Calls = list[tuple[np.ndarray, ...]]


# ----------------------------------------------------------------------------- helpers
def available_plugins(wanted: tuple[str, ...]) -> list[str]:
    return [p for p in wanted if p in QP_PLUGINS and ca.has_conic(p)]


def build_receding(problem: Problem, zeta: float, solver: str, gradient: str) -> RecedingQP:
    with quiet_stdout():
        return RecedingQP(problem, zeta, solver=solver, gradient=gradient)


@contextlib.contextmanager
def recorded_inputs(ctl: RecedingQP) -> Iterator[Calls]:
    """Copies of the fused step's inputs (p, z0, lam_x0, lam_a0) at every evaluation inside
    the block: ``ctl._eval`` (the bound buffer's evaluation) is wrapped meanwhile."""
    calls: Calls = []
    evaluate = ctl._eval

    def recording() -> None:
        calls.append(tuple(a.copy() for a in (ctl._p, ctl._z0, ctl._lam_x0, ctl._lam_a0)))
        evaluate()

    ctl._eval = recording
    try:
        yield calls
    finally:
        ctl._eval = evaluate


def reference_rollout(controller: Any, problem: Problem) -> tuple[Any, Any]:
    """The warm-up rollout, whose trajectory the others are compared with (statuses apart)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return timed_rollout(controller, problem)


def replay(f: Callable[..., Any], calls: Calls, reps: int) -> list[int]:
    """Time ``f(*inputs)`` on recorded inputs, ``reps`` passes."""
    out, clock = [], time.perf_counter_ns
    for _ in range(reps):
        for args in calls:
            t0 = clock()
            f(*args)
            out.append(clock() - t0)
    return out


def bind_buffer(f: ca.Function) -> tuple[Any, Callable[[], None], list[np.ndarray], list]:
    """A ``Function.buffer`` with numpy input and output arrays bound to it."""
    buf, evaluate = f.buffer()
    ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
    outs = [np.zeros(f.nnz_out(i)) for i in range(f.n_out())]
    for i, a in enumerate(ins):
        buf.set_arg(i, memoryview(a))
    for i, a in enumerate(outs):
        buf.set_res(i, memoryview(a))
    return buf, evaluate, ins, outs


def replay_buffer(f: ca.Function, calls: Calls, reps: int) -> tuple[list[int], int]:
    """Time a buffer evaluation of ``f`` on recorded inputs (copying inputs is not timed);
    also the number of evaluations that returned nonzero."""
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


# ----------------------------------------------------------------------------- VM
def bench_vm(
    problem: Problem, zeta: float, solver: str, gradient: str, reps: int, baseline: bool
) -> tuple[dict[str, Any], dict[str, Any] | None, dict[str, Any]]:
    """RecedingQP on the VM: step() and the bare fused call (replayed on the recorded inputs);
    with ``baseline``, the plain baseline on the same controller, its rollouts interleaved with
    RecedingQP's. Returns the row, the baseline's row and what later sections reuse (the
    controller, its inputs, its rollout)."""
    t0 = time.perf_counter()
    ctl = build_receding(problem, zeta, solver, gradient)
    build_s = time.perf_counter() - t0
    with recorded_inputs(ctl) as calls:
        ref, timed = reference_rollout(ctl, problem)
    controllers: dict[str, Any] = {"vm": ctl}
    if baseline:
        controllers["baseline"] = PlainReceding(ctl)
        plain_ref = reference_rollout(controllers["baseline"], problem)
        controllers["baseline"].qp_ns.clear()
    runs = interleaved_rollouts(controllers, problem, reps)
    row = {
        "scenario": problem.name,
        "zeta": zeta,
        "solver": solver,
        "gradient": gradient,
        "build_s": build_s,
        "step": summary(step_samples(runs["vm"])),
        "fused": summary(replay(ctl.fused_step, calls, reps)),
        "qp_failures": timed.failures,
        "slack_max": ref.info["slack_max"],
        "status_last": ref.info["statuses"][-1] if ref.info["statuses"] else "",
    }
    base = None
    if baseline:
        base = baseline_row(controllers["baseline"], plain_ref, runs["baseline"], ref.q, row)
    return row, base, {"ctl": ctl, "calls": calls, "q": ref.q}


# ----------------------------------------------------------------------------- profile
def _data_calls(ctl: RecedingQP, calls: Calls) -> Calls:
    """The recorded ``p`` split into ``ctl.qp_data``'s inputs (by ``ctl.layout``)."""
    names = ctl.qp_data.name_in()
    return [tuple(c[0][ctl.layout.slices[name]] for name in names) for c in calls]


def _qp_calls(ctl: RecedingQP, calls: Calls, data_calls: Calls) -> Calls:
    """The inputs of ``ctl.qp`` at each recorded call: the QP data evaluated on the recorded
    state, and the recorded warm start."""
    _, evaluate, ins, outs = bind_buffer(ctl.qp_data)
    data_names = [nm.lower() for nm in ctl.qp_data.name_out()]
    qp = ctl.qp
    out = []
    for c, d in zip(calls, data_calls, strict=True):
        for a, v in zip(ins, d, strict=True):
            a[:] = v
        evaluate()
        values = dict(zip(data_names, outs, strict=True))
        values.update(x0=c[1], lam_x0=c[2], lam_a0=c[3])
        out.append(tuple(values.get(nm, np.zeros(0)).copy() for nm in qp.name_in()))
    return out


def bench_profile(ctl: RecedingQP, calls: Calls, reps: int, vm_row: dict[str, Any]) -> dict:
    """Where one step's time goes (VM): the fused step, the data Function and the QP alone
    through ``Function.buffer``, ``stats()``, and one conversion each way."""
    fused = ctl.fused_step
    data_calls = _data_calls(ctl, calls)
    out: dict[str, Any] = {k: vm_row[k] for k in ("scenario", "zeta", "solver", "gradient")}
    out.update(
        step=vm_row["step"]["median"],
        fused_call=vm_row["fused"]["median"],
        fused_buffer=summary(replay_buffer(fused, calls, reps)[0])["median"],
        qp_data_buffer=summary(replay_buffer(ctl.qp_data, data_calls, reps)[0])["median"],
        qp_data_instructions=int(ctl.qp_data.n_instructions()),
        qp_buffer=summary(replay_buffer(ctl.qp, _qp_calls(ctl, calls, data_calls), reps)[0])[
            "median"
        ],
        stats_call=summary(time_call(fused.stats))["median"],
    )
    p, z0, lx, la = calls[len(calls) // 2]
    res = fused(p, z0, lx, la)
    out.update(
        p_size=int(p.size),
        dm_from_numpy=summary(time_call(lambda: ca.DM(p)))["median"],
        z_size=int(res[0].numel()),
        numpy_from_dm=summary(time_call(lambda: np.asarray(res[0])))["median"],
    )
    out["python_in_step"] = out["step"] - out["fused_call"]
    out["conversions_in_call"] = out["fused_call"] - out["fused_buffer"]
    return out


# ----------------------------------------------------------------------------- baseline
def baseline_row(
    plain: PlainReceding, ref: tuple, runs: list, vm_q: np.ndarray, vm_row: dict[str, Any]
) -> dict[str, Any]:
    """The plain baseline's step() time, its QP call, its agreement with RecedingQP."""
    traj, timed = ref
    step = summary(step_samples(runs))
    return {
        **{k: vm_row[k] for k in ("scenario", "zeta", "solver", "gradient")},
        "step": step,
        "qp_call": summary(plain.qp_ns),
        "ratio": step["median"] / vm_row["step"]["median"],
        "max_dq_vs_receding": float(np.max(np.abs(traj.q - vm_q))),
        "qp_failures": timed.failures,
    }


# ----------------------------------------------------------------------------- compiled
def _output_diff(fused: ca.Function, compiled: ca.Function, calls: Calls) -> tuple[float, int]:
    """Max |output difference| of the compiled and VM functions on the recorded inputs, and
    the number of compiled calls that raised."""
    diff, errors = 0.0, 0
    for args in calls:
        ref = fused(*args)
        try:
            got = compiled(*args)
        except RuntimeError:
            errors += 1
            continue
        diff = max(
            [diff]
            + [
                float(np.max(np.abs(np.asarray(a) - np.asarray(b))))
                for a, b in zip(ref, got, strict=True)
            ]
        )
    return diff, errors


def bench_compiled(
    ctl: RecedingQP,
    calls: Calls,
    vm_q: np.ndarray,
    reps: int,
    cache_dir: Path | None,
    flags: tuple[str, ...],
) -> dict[str, Any]:
    """The fused step compiled to C, swapped in as ``ctl.fused_step``: step(), the bare call
    and a buffer evaluation; agreement with the VM."""
    problem, fused = ctl.problem, ctl.fused_step
    t0 = time.perf_counter()
    try:
        compiled = codegen.compile_function(fused, cache_dir=cache_dir, flags=flags)
    except codegen.CodegenUnsupportedError as err:
        return {"error": str(err)}
    compile_s = time.perf_counter() - t0
    if compiled is None:
        return {"error": "not compiled (no C compiler, or it failed: see the log)"}
    out_diff, call_errors = _output_diff(fused, compiled, calls)
    stats = compiled.stats()
    ctl.fused_step = compiled  # step() binds it (and rebinds the VM step when restored)
    try:
        first, timed = reference_rollout(ctl, problem)
        step_ns = step_samples(interleaved_rollouts({"compiled": ctl}, problem, reps)["compiled"])
    finally:
        ctl.fused_step = fused
    buf_ns, buf_fail = replay_buffer(compiled, calls, reps)
    return {
        "compile_s": compile_s,
        "step": summary(step_ns),
        "fused_call": summary(replay(compiled, calls, reps) if call_errors == 0 else []),
        "fused_buffer": summary(buf_ns),
        "buffer_nonzero_returns": int(buf_fail),
        "call_errors": call_errors,
        "max_output_diff_vs_vm": out_diff,
        "max_dq_vs_vm": float(np.max(np.abs(first.q - vm_q))),
        "stats_of_external": stats,
        "step_statuses": sorted(set(first.info["statuses"])),
        "steps_failed": timed.failures,
    }


# ----------------------------------------------------------------------------- target
def _paths(res: dict[str, Any]) -> dict[str, list[tuple[tuple, dict[str, float]]]]:
    """The timed paths: (scenario, zeta, plugin, gradient) and the time statistics."""
    paths: dict[str, list[tuple[tuple, dict[str, float]]]] = {
        "VM: step()": [],
        "VM: bare fused call": [],
        "compiled: step() (swapped in)": [],
        "compiled: buffer evaluation (no step() overhead)": [],
    }
    for r in res["vm"]:
        key = (r["scenario"], r["zeta"], r["solver"], r["gradient"])
        paths["VM: step()"].append((key, r["step"]))
        paths["VM: bare fused call"].append((key, r["fused"]))
    for c in res["compiled"]:
        if "error" not in c:
            key = (c["scenario"], c["zeta"], c["solver"], c["gradient"])
            paths["compiled: step() (swapped in)"].append((key, c["step"]))
            paths["compiled: buffer evaluation (no step() overhead)"].append(
                (key, c["fused_buffer"])
            )
    return paths


def target_summary(res: dict[str, Any]) -> list[dict[str, Any]]:
    """Each timed path against the target: median <= 50 us, p99 <= 250 us, >= 5x faster than
    the plain baseline of the same scenario, zeta, plugin and gradient."""
    base = {
        (b["scenario"], b["zeta"], b["solver"], b["gradient"]): b["step"]["median"]
        for b in res["baseline"]
    }
    out = []
    for name, items in _paths(res).items():
        if not items:
            continue
        ratios = {k: base[k] / s["median"] for k, s in items if k in base}
        ok = sum(
            s["median"] <= TARGET["median"]
            and s["p99"] <= TARGET["p99"]
            and ratios.get(k, np.inf) >= TARGET["speedup"]
            for k, s in items
        )
        out.append(
            {
                "path": name,
                "configs": len(items),
                "median_min": min(s["median"] for _, s in items),
                "median_max": max(s["median"] for _, s in items),
                "p99_max": max(s["p99"] for _, s in items),
                "speedup_min": min(ratios.values(), default=float("nan")),
                "speedup_max": max(ratios.values(), default=float("nan")),
                "meets": ok,
            }
        )
    return out
