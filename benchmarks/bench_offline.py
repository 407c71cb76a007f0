#!/usr/bin/env python
"""Offline horizon NLP (Ipopt): solve time, iterations, growth with the horizon, profile.

Everything is measured in one run, so that ratios hold on a noisy, shared machine:

1. ``HorizonNLP`` for scenarios x zeta x Hessian (exact, limited-memory) x start: warm (the
   online rollout ``run_receding(problem, zeta)``, computed once) and cold (the paper's
   reference rollout, ``warm_start="reference"``, computed once). The NLP is built once per
   (scenario, zeta, Hessian) and reused for every repeat; the build is timed separately.
   Times are ``info["solve_time"]`` (the Ipopt call only), median over the repeats;
2. the horizon: N = 100, 200, 400 (dt = 0.02, 0.01, 0.005 s, same t_f) for one scenario and
   zeta, warm start, exact Hessian: build time, solve time, iterations, time per iteration
   and the log-log slope of time per iteration (and of each part of it) against N;
3. a profile of one N = 200 solve: CasADi's per-function timers (``nlp._solver.stats()``),
   Ipopt's own timing statistics (``print_timing_statistics``, captured from C stdout), and
   bare calls of the Hessian and Jacobian Functions, so one sees whether the time goes into
   evaluating derivatives (CasADi VM) or into Ipopt's linear algebra (MUMPS);
4. the issue-7 targets: N = 200 warm-started <= 2 s; growth with N close to linear.

Usage::

    python benchmarks/bench_offline.py [--quick] [--out results.json] [--ipopt mu_init=1e-3]
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import os
import re
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np
from common import loadavg, machine_info, write_results  # noqa: I001 - sibling module of the script

from ocp_slosh import problems, run_receding
from ocp_slosh.problem import Problem
from ocp_slosh.solvers import HorizonNLP
from ocp_slosh.trajectory import Trajectory

ZETAS = (0.1, 0.3)
HESSIANS = ("exact", "limited-memory")
STARTS = ("warm", "cold")
HORIZON_DTS = {100: 0.02, 200: 0.01, 400: 0.005}
MAX_ITER, MAX_WALL_TIME = 1000, 120.0
TARGET_SECONDS = 2.0  # N = 200, warm-started
LINEAR_BAND = 0.2  # "close to linear": |slope - 1| <= this
FUNCTIONS = ("nlp_hess_l", "nlp_jac_g", "nlp_grad_f", "nlp_g", "nlp_f")
REPO = Path(__file__).resolve().parents[1]


# ----------------------------------------------------------------------------- helpers
@contextlib.contextmanager
def capture_c_stdout() -> Iterator[list[str]]:
    """Redirect file descriptor 1 (Ipopt prints there) to a temporary file; the captured text
    is appended to the yielded list when the block ends."""
    out: list[str] = []
    sys.stdout.flush()
    try:
        libc = ctypes.CDLL(None)
    except OSError:  # pragma: no cover - no libc handle
        libc = None
    with tempfile.TemporaryFile(mode="w+b") as tmp:
        saved = os.dup(1)
        os.dup2(tmp.fileno(), 1)
        try:
            yield out
        finally:
            sys.stdout.flush()
            if libc is not None:
                libc.fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            tmp.seek(0)
            out.append(tmp.read().decode(errors="replace"))


def git_info() -> dict[str, Any]:
    """Commit and uncommitted changes of the package sources (others edit them concurrently)."""

    def git(*args: str) -> str:
        try:
            return subprocess.run(
                ["git", *args], cwd=REPO, capture_output=True, text=True, timeout=10, check=False
            ).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""

    dirty = git("status", "--porcelain", "--", "ocp_slosh", "solvers", "problems")
    return {"commit": git("rev-parse", "--short", "HEAD") or None, "dirty": dirty.splitlines()}


def horizon_problem(base: Problem, dt: float) -> Problem:
    """``base`` with another control interval (same duration, robot, start, goal, container)."""
    if abs(dt - base.dt) < 1e-12:
        return base
    return Problem(
        base.robot,
        base.q0,
        base.displacement,
        t_f=base.t_f,
        dt=dt,
        container=base.container,
        options=base.options,
        name=base.name,
        description=base.description,
    )


def parse_value(text: str) -> Any:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def ipopt_options(pairs: list[str]) -> dict[str, Any]:
    """``KEY=VALUE`` pairs as nlpsol options (Ipopt's names get the ``ipopt.`` prefix that
    ``HorizonNLP(ipopt_options=...)`` needs; keys with a dot are passed unchanged)."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep:
            raise SystemExit(f"--ipopt expects KEY=VALUE, got {pair!r}")
        out[key if "." in key else f"ipopt.{key}"] = parse_value(value)
    return out


def build(
    problem: Problem, zeta: float, hessian: str, extra: dict[str, Any], **kw: Any
) -> tuple[HorizonNLP, float]:
    t0 = time.perf_counter()
    nlp = HorizonNLP(
        problem,
        zeta,
        hessian=hessian,
        max_iter=MAX_ITER,
        max_wall_time=MAX_WALL_TIME,
        print_level=kw.pop("print_level", 0),
        on_failure="return",
        ipopt_options={**extra, **kw.pop("ipopt_options", {})},
        **kw,
    )
    return nlp, time.perf_counter() - t0


def starts(problem: Problem, zeta: float, nlp: HorizonNLP) -> dict[str, Any]:
    """The warm (online rollout) and cold (reference rollout) starts, computed once."""
    t0 = time.perf_counter()
    online = run_receding(problem, zeta)
    t_online = time.perf_counter() - t0
    q_ref, _, _ = nlp.initial_guess("reference")
    reference = Trajectory.from_joints(problem.robot, problem.grid.t, q_ref)
    return {
        "warm": online,
        "cold": reference,
        "online_rollout_s": t_online,
        "online_objective": float(online.info["objective"]),
    }


def solve_once(nlp: HorizonNLP, start: Trajectory) -> dict[str, Any]:
    cpu0 = time.process_time()
    traj = nlp.solve(start)
    cpu = time.process_time() - cpu0
    info, stats = traj.info, nlp._solver.stats()
    calls = {f: int(stats.get(f"n_call_{f}", 0)) for f in FUNCTIONS}
    wall = {f: float(stats.get(f"t_wall_{f}", 0.0)) for f in FUNCTIONS}
    proc = {f: float(stats.get(f"t_proc_{f}", 0.0)) for f in FUNCTIONS}
    return {
        "status": info["status"],
        "success": bool(info["success"]),
        "iterations": int(info["iterations"]),
        "solve_s": float(info["solve_time"]),
        "cpu_s_solve_call": cpu,
        "objective": float(info["objective"]),
        "start_objective": float(info["start_objective"]),
        "arrival_error": float(info["arrival_error"]),
        "calls": calls,
        "t_wall": wall,
        "t_proc": proc,
        "x": np.asarray(traj.q[1:], dtype=float).ravel(),
        "load": loadavg(),
    }


def repeat(
    nlp: HorizonNLP, start: Trajectory, reps: int, budget_s: float
) -> tuple[dict[str, Any], np.ndarray]:
    """``reps`` solves from the same start (fewer when the first one exceeds ``budget_s``)."""
    runs = [solve_once(nlp, start)]
    if runs[0]["solve_s"] <= budget_s:
        runs += [solve_once(nlp, start) for _ in range(reps - 1)]
    times = [r["solve_s"] for r in runs]
    first = runs[0]
    out = {k: v for k, v in first.items() if k not in ("solve_s", "x")}
    med = float(np.median(times))
    out.update(
        reps=len(runs),
        solve_s=med,
        solve_s_all=times,
        per_iter_ms=1e3 * med / max(first["iterations"], 1),
        same_iterations=len({r["iterations"] for r in runs}) == 1,
        load=runs[-1]["load"],
    )
    return out, first["x"]


def loglog_slope(ns: list[int], ys: list[float]) -> float:
    ok = [(n, y) for n, y in zip(ns, ys, strict=True) if y and y > 0 and np.isfinite(y)]
    if len(ok) < 2:
        return float("nan")
    x, y = np.log([n for n, _ in ok]), np.log([y for _, y in ok])
    return float(np.polyfit(x, y, 1)[0])


# ----------------------------------------------------------------------------- sections
def bench_grid(args: argparse.Namespace, extra: dict[str, Any], res: dict[str, Any]) -> None:
    for name in args.scenarios:
        problem = problems.load(name)
        for zeta in args.zetas:
            st = None
            for hessian in args.hessians:
                nlp, t_build = build(problem, zeta, hessian, extra)
                res["builds"].append(
                    {
                        "scenario": name,
                        "zeta": zeta,
                        "hessian": hessian,
                        "N": problem.N,
                        "build_s": t_build,
                        "n_variables": nlp.n_variables,
                        "n_constraints": nlp.n_constraints,
                    }
                )
                if st is None:
                    st = starts(problem, zeta, nlp)
                for start in args.starts:
                    row, _ = repeat(nlp, st[start], args.reps, args.repeat_budget)
                    row.update(
                        scenario=name,
                        zeta=zeta,
                        hessian=hessian,
                        start=start,
                        N=problem.N,
                        build_s=t_build,
                        online_objective=st["online_objective"],
                        online_rollout_s=st["online_rollout_s"],
                    )
                    res["grid"].append(row)
                    print(
                        f"# {name} zeta={zeta:g} {hessian:14s} {start}: {row['status']}, "
                        f"{row['iterations']} it, {row['solve_s']:.2f} s (load {row['load']})",
                        file=sys.stderr,
                    )


def bench_horizon(args: argparse.Namespace, extra: dict[str, Any], res: dict[str, Any]) -> None:
    base = problems.load(args.horizon_scenario)
    zeta = args.horizon_zeta
    for N in args.horizons:
        dt = HORIZON_DTS.get(N, base.t_f / N)
        problem = horizon_problem(base, dt)
        nlp, t_build = build(problem, zeta, "exact", extra)
        st = starts(problem, zeta, nlp)
        row, _ = repeat(nlp, st["warm"], args.reps, args.repeat_budget)
        it = max(row["iterations"], 1)
        func_s = sum(row["t_wall"].values())
        row.update(
            scenario=args.horizon_scenario,
            zeta=zeta,
            N=problem.N,
            dt=dt,
            build_s=t_build,
            n_variables=nlp.n_variables,
            n_constraints=nlp.n_constraints,
            online_rollout_s=st["online_rollout_s"],
            online_objective=st["online_objective"],
            hess_ms_per_call=1e3 * row["t_wall"]["nlp_hess_l"] / max(row["calls"]["nlp_hess_l"], 1),
            jac_ms_per_call=1e3 * row["t_wall"]["nlp_jac_g"] / max(row["calls"]["nlp_jac_g"], 1),
            # Ipopt's own work (linear algebra, line search) in the first solve, per iteration
            ipopt_internal_ms_per_iter=1e3 * (row["solve_s_all"][0] - func_s) / it,
        )
        res["horizon"].append(row)
        print(
            f"# horizon N={problem.N}: build {t_build:.2f} s, {row['status']}, "
            f"{row['iterations']} it, {row['solve_s']:.2f} s, {row['per_iter_ms']:.1f} ms/it "
            f"(load {row['load']})",
            file=sys.stderr,
        )
    rows = res["horizon"]
    ns = [r["N"] for r in rows]
    res["horizon_fit"] = {
        key: loglog_slope(ns, [r[key] for r in rows])
        for key in (
            "per_iter_ms",
            "hess_ms_per_call",
            "jac_ms_per_call",
            "ipopt_internal_ms_per_iter",
            "solve_s",
            "build_s",
        )
    }


_TIMING_LINE = re.compile(
    r"^\s*([A-Za-z][\w ]*?)\.{2,}:\s*([-\d.eE+]+)\s*\(sys:\s*([-\d.eE+]+)\s*wall:\s*([-\d.eE+]+)\)"
)
_TOTAL_LINE = re.compile(
    r"^Total seconds in (IPOPT \(w/o function evaluations\)|NLP function evaluations)"
    r"\s*=\s*([-\d.eE+]+)"
)


def parse_ipopt_timing(text: str) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    for line in text.splitlines():
        m = _TIMING_LINE.match(line)
        if m:
            out[m.group(1).strip()] = {
                "cpu": float(m.group(2)),
                "sys": float(m.group(3)),
                "wall": float(m.group(4)),
            }
            continue
        m = _TOTAL_LINE.match(line.strip())
        if m:
            out["total " + m.group(1)] = {"cpu": float(m.group(2))}
    return out


def bare_calls(nlp: HorizonNLP, x: np.ndarray, reps: int = 15) -> dict[str, float]:
    """Median wall time [ms] of one plain call of each NLP Function at ``x`` (multipliers 1)."""
    out = {}
    for name in FUNCTIONS:
        try:
            f = nlp._solver.get_function(name)
        except RuntimeError:
            continue
        ins = []
        for i in range(f.n_in()):
            if f.name_in(i) == "x":
                ins.append(ca.DM(x))
            elif f.nnz_in(i):
                ins.append(ca.DM.ones(f.sparsity_in(i)))
            else:
                ins.append(ca.DM(*f.size_in(i)))
        f(*ins)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f(*ins)
            ts.append(time.perf_counter() - t0)
        out[name] = 1e3 * float(np.median(ts))
    return out


def _linear_solver(text: str) -> str | None:
    m = re.search(r"running with linear solver ([^\n]*?)\.?\s*$", text, re.MULTILINE)
    return m.group(1) if m else None


def bench_profile(args: argparse.Namespace, extra: dict[str, Any], res: dict[str, Any]) -> None:
    """One N = 200 warm-started exact-Hessian solve with Ipopt's timing statistics."""
    problem = problems.load(args.profile_scenario)
    zeta = args.profile_zeta
    nlp, t_build = build(
        problem,
        zeta,
        "exact",
        extra,
        print_level=3,
        ipopt_options={"ipopt.print_timing_statistics": "yes"},
    )
    st = starts(problem, zeta, nlp)
    with capture_c_stdout() as captured:
        run = solve_once(nlp, st["warm"])
    text = "".join(captured)
    x = run.pop("x")
    run.update(
        scenario=args.profile_scenario,
        zeta=zeta,
        N=problem.N,
        build_s=t_build,
        ipopt_timing=parse_ipopt_timing(text),
        bare_call_ms=bare_calls(nlp, x),
        linear_solver=_linear_solver(text)
        or str(extra.get("ipopt.linear_solver", "mumps (Ipopt's default in CasADi)")),
    )
    if not run["ipopt_timing"]:
        run["ipopt_output_tail"] = text[-2000:]
    res["profile"] = run
    print(
        f"# profile {args.profile_scenario} zeta={zeta:g}: {run['status']}, "
        f"{run['iterations']} it, {run['solve_s']:.2f} s",
        file=sys.stderr,
    )


def target_summary(res: dict[str, Any]) -> list[dict[str, Any]]:
    out = []
    for r in res["grid"]:
        if r["hessian"] == "exact" and r["start"] == "warm" and r["N"] == 200:
            out.append(
                {
                    "target": f"N=200 warm, {r['scenario']} zeta={r['zeta']:g}: "
                    f"<= {TARGET_SECONDS:g} s",
                    "value": f"{r['solve_s']:.2f} s ({r['iterations']} it, {r['status']})",
                    "met": bool(r["success"] and r["solve_s"] <= TARGET_SECONDS),
                }
            )
    fit = res.get("horizon_fit") or {}
    if np.isfinite(fit.get("per_iter_ms", float("nan"))):
        s = fit["per_iter_ms"]
        out.append(
            {
                "target": f"time per iteration ~ N^p, p within 1 +- {LINEAR_BAND:g}",
                "value": f"p = {s:.2f}",
                "met": bool(abs(s - 1) <= LINEAR_BAND),
            }
        )
        s = fit["solve_s"]
        out.append(
            {
                "target": f"whole solve ~ N^p (iterations included), p within 1 +- {LINEAR_BAND:g}",
                "value": f"p = {s:.2f}",
                "met": bool(abs(s - 1) <= LINEAR_BAND),
            }
        )
    return out


# ----------------------------------------------------------------------------- report
def fmt(x: Any, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not np.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def table(headers: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def _load(x: Any) -> str:
    return "-" if not x else "/".join(f"{v:.2f}" for v in x)


def report(res: dict[str, Any]) -> str:
    m, cfg = res["machine"], res["config"]
    g = m["git"]
    dirty = f"; uncommitted changes in {len(g['dirty'])} package file(s)" if g["dirty"] else ""
    argv = " ".join(cfg.get("argv") or [])
    parts = [
        f"# Offline horizon NLP: `python benchmarks/bench_offline.py{' ' + argv if argv else ''}`",
        "",
        "## Machine",
        f"{m['cpu']}; {m['logical_cores']} logical cores ({m['usable_cores']} usable); load "
        f"average (1/5/15 min) at start {_load(m['loadavg_at_start'])}, at end "
        f"{_load(m.get('loadavg_at_end'))}; Python {m['python']}, CasADi {m['casadi']}, "
        f"Pinocchio {m['pinocchio']}, numpy {m['numpy']}; commit {g['commit']}{dirty}.",
        f"Mode: {cfg['mode']}; up to {cfg['reps']} solves per configuration (median; one when "
        f"the first takes more than {cfg['repeat_budget']:g} s); Ipopt max_iter {MAX_ITER}, "
        f"max_wall_time {MAX_WALL_TIME:g} s; extra options {cfg['ipopt'] or 'none'}; "
        f"wall time of the run {cfg.get('wall_s', 0):.0f} s.",
        "Times are wall clock on a shared machine: with the load average near or above the "
        "2 cores, other processes take CPU from the solve (compare `CPU s` with `time s`).",
    ]
    if res["grid"]:
        parts += [
            "",
            "## Offline solve (HorizonNLP, Ipopt + MUMPS)",
            "warm: from the online rollout `run_receding(problem, zeta)`; cold: from the "
            'reference rollout (`warm_start="reference"`). time: `info["solve_time"]` (the '
            "Ipopt call), median of `n`; CPU s: process time of one `solve()` call; "
            "objective: the shared objective (higher is better); start / online: the "
            "objective of the start.",
            "",
        ]
        rows = []
        for r in res["grid"]:
            rows.append(
                [
                    r["scenario"],
                    fmt(r["zeta"], 1),
                    r["hessian"],
                    r["start"],
                    r["status"],
                    str(r["iterations"]) + ("" if r["same_iterations"] else "*"),
                    fmt(r["solve_s"]),
                    str(r["reps"]),
                    fmt(r["per_iter_ms"], 1),
                    fmt(r["cpu_s_solve_call"]),
                    f"{r['objective']:.6f}",
                    f"{r['start_objective']:.6f}",
                    fmt(r["build_s"]),
                    _load(r["load"][:1]),
                ]
            )
        parts.append(
            table(
                [
                    "scen",
                    "zeta",
                    "Hessian",
                    "start",
                    "status",
                    "iter",
                    "time s",
                    "n",
                    "ms/iter",
                    "CPU s",
                    "objective",
                    "start obj",
                    "build s",
                    "load",
                ],
                rows,
            )
        )
        if any(not r["same_iterations"] for r in res["grid"]):
            parts.append("\n`*`: the iteration count differed between repeats (first shown).")
        parts.append(_objective_notes(res["grid"]))
    if res["horizon"]:
        fit = res["horizon_fit"]
        h0 = res["horizon"][0]
        parts += [
            "",
            f"## Horizon: {h0['scenario']}, zeta {h0['zeta']:g}, warm start, exact Hessian, "
            f"t_f fixed",
            "ms/iter: solve time / iterations; Hessian, Jacobian: CasADi's timers per call; "
            "Ipopt own: (solve time - all function evaluations) / iterations, first solve "
            "(MUMPS and Ipopt's bookkeeping).",
            "",
        ]
        rows = [
            [
                str(r["N"]),
                fmt(r["dt"], 3),
                str(r["n_variables"]),
                str(r["n_constraints"]),
                fmt(r["build_s"]),
                fmt(r["online_rollout_s"]),
                r["status"],
                str(r["iterations"]),
                fmt(r["solve_s"]),
                fmt(r["per_iter_ms"], 1),
                fmt(r["hess_ms_per_call"], 1),
                fmt(r["jac_ms_per_call"], 1),
                fmt(r["ipopt_internal_ms_per_iter"], 1),
                _load(r["load"][:1]),
            ]
            for r in res["horizon"]
        ]
        parts.append(
            table(
                [
                    "N",
                    "dt",
                    "vars",
                    "constraints",
                    "build s",
                    "online s",
                    "status",
                    "iter",
                    "time s",
                    "ms/iter",
                    "Hessian ms/call",
                    "Jacobian ms/call",
                    "Ipopt own ms/iter",
                    "load",
                ],
                rows,
            )
        )
        lin = abs(fit["per_iter_ms"] - 1) <= LINEAR_BAND
        parts += [
            "",
            "Log-log slope p (cost ~ N^p): time per iteration "
            f"**{fmt(fit['per_iter_ms'])}** ({'close to' if lin else 'not close to'} linear, "
            f"band 1 +- {LINEAR_BAND:g}); Hessian per call {fmt(fit['hess_ms_per_call'])}, "
            f"Jacobian per call {fmt(fit['jac_ms_per_call'])}, Ipopt's own work per iteration "
            f"{fmt(fit['ipopt_internal_ms_per_iter'])}; whole solve {fmt(fit['solve_s'])} "
            f"(iteration counts included); build {fmt(fit['build_s'])}.",
        ]
    if res["builds"]:
        parts += ["", "## NLP build time (once per planner)", ""]
        rows = [
            [
                b["scenario"],
                str(b["N"]),
                fmt(b["zeta"], 1),
                b["hessian"],
                str(b["n_variables"]),
                str(b["n_constraints"]),
                fmt(b["build_s"]),
            ]
            for b in res["builds"]
        ]
        rows += [
            [
                r["scenario"],
                str(r["N"]),
                fmt(r["zeta"], 1),
                "exact",
                str(r["n_variables"]),
                str(r["n_constraints"]),
                fmt(r["build_s"]),
            ]
            for r in res["horizon"]
            if r["N"] != 200
        ]
        parts.append(
            table(["scen", "N", "zeta", "Hessian", "vars", "constraints", "build s"], rows)
        )
    if res.get("profile"):
        parts += ["", profile_report(res["profile"])]
    if res["target"]:
        parts += ["", "## Against the issue-7 targets", ""]
        rows = [
            [t["target"], t["value"], "yes" if t["met"] else "**MISSED**"] for t in res["target"]
        ]
        parts.append(table(["target", "measured", "met"], rows))
    return "\n".join(parts)


def _objective_notes(grid: list[dict[str, Any]]) -> str:
    lines = []
    keys = sorted({(r["scenario"], r["zeta"]) for r in grid})
    for key in keys:
        rs = [r for r in grid if (r["scenario"], r["zeta"]) == key]
        best = max(r["objective"] for r in rs)
        worst = min(r["objective"] for r in rs)
        online = rs[0]["online_objective"]
        lines.append(
            f"{key[0]} zeta {key[1]:g}: objectives {worst:.6f}..{best:.6f} (spread "
            f"{best - worst:.1e}); online rollout {online:.6f} ({rs[0]['online_rollout_s']:.2f} s)"
        )
    return "\n" + "; ".join(lines) + "."


def profile_report(p: dict[str, Any]) -> str:
    solve = p["solve_s"]
    it = max(p["iterations"], 1)
    parts = [
        f"## Profile: {p['scenario']}, zeta {p['zeta']:g}, N {p['N']}, warm start, exact "
        f"Hessian ({p['status']}, {p['iterations']} iterations, {solve:.2f} s, CPU "
        f"{p['cpu_s_solve_call']:.2f} s, linear solver {p.get('linear_solver') or '?'}, load "
        f"{_load(p['load'])})",
        "",
        "CasADi's timers (`nlp._solver.stats()`): wall time per NLP Function over the solve; "
        "bare call: the same Function called alone at the solution (median).",
        "",
    ]
    rows = []
    total_f = 0.0
    for f in FUNCTIONS:
        w, n = p["t_wall"][f], p["calls"][f]
        total_f += w
        rows.append(
            [
                f,
                str(n),
                fmt(w),
                fmt(p["t_proc"][f]),
                fmt(1e3 * w / max(n, 1), 1),
                fmt(p["bare_call_ms"].get(f), 1),
                fmt(100 * w / solve, 0),
            ]
        )
    rest = solve - total_f
    rows.append(
        [
            "Ipopt itself (solve time - the above)",
            "-",
            fmt(rest),
            "-",
            "-",
            "-",
            fmt(100 * rest / solve, 0),
        ]
    )
    rows.append(
        ["solve time", str(it) + " it", fmt(solve), "-", fmt(1e3 * solve / it, 1), "-", "100"]
    )
    parts.append(
        table(
            ["function", "calls", "wall s", "CPU s", "ms/call", "bare call ms", "% of solve"],
            rows,
        )
    )
    t = p["ipopt_timing"]
    if t:
        parts += [
            "",
            "Ipopt's own timing statistics (`print_timing_statistics`), wall seconds; MUMPS' "
            "numeric factorization is not reported separately (LinearSystemFactorization "
            "stays 0 with MUMPS): it is inside PDSystemSolverTotal.",
            "",
        ]
        overall = t.get("OverallAlgorithm", {}).get("wall", float("nan"))
        entries = [
            ("OverallAlgorithm", "whole Ipopt run"),
            ("Function Evaluations", "all NLP Function evaluations"),
            ("Lagrangian Hessian", "  Hessian of the Lagrangian"),
            ("Inequality constraint Jacobian", "  constraint Jacobian"),
            ("Objective function gradient", "  objective gradient"),
            ("Inequality constraints", "  constraints"),
            ("Objective function", "  objective"),
            ("PDSystemSolverTotal", "KKT linear algebra (MUMPS factorize + solve)"),
            ("LinearSystemSymbolicFactorization", "  symbolic factorization"),
            ("LinearSystemBackSolve", "  back solves"),
            ("ComputeResiduals", "  residuals"),
        ]
        rows = []
        for key, label in entries:
            if key in t:
                w = t[key]["wall"]
                rows.append(
                    [label, key, fmt(w, 3), fmt(t[key]["cpu"], 3), fmt(100 * w / overall, 0)]
                )
        fe = t.get("Function Evaluations", {}).get("wall", 0.0)
        kkt = t.get("PDSystemSolverTotal", {}).get("wall", 0.0)
        other = overall - fe - kkt
        rows.append(
            [
                "everything else (line search, updates, output)",
                "-",
                fmt(other, 3),
                "-",
                fmt(100 * other / overall, 0),
            ]
        )
        parts.append(table(["part", "Ipopt timer", "wall s", "CPU s", "% of overall"], rows))
    elif p.get("ipopt_output_tail"):
        parts.append("\n(Ipopt's timing statistics could not be parsed.)")
    return "\n".join(parts)


# ----------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="short run (< ~1 min): A, zeta 0.3, N 200, warm vs cold, exact Hessian, 1 solve "
        "each, profile; no horizon sweep",
    )
    ap.add_argument("--out", type=Path, help="write the results as JSON here")
    ap.add_argument("--reps", type=int, help="solves per configuration (default 3, quick 1)")
    ap.add_argument(
        "--repeat-budget",
        type=float,
        default=20.0,
        help="no repeats when the first solve takes longer than this [s]",
    )
    ap.add_argument("--scenarios", nargs="+")
    ap.add_argument("--zetas", nargs="+", type=float)
    ap.add_argument("--hessians", nargs="+", choices=HESSIANS)
    ap.add_argument("--starts", nargs="+", choices=STARTS, default=list(STARTS))
    ap.add_argument("--horizons", nargs="*", type=int, help="N values (default 100 200 400)")
    ap.add_argument("--horizon-scenario", default="A")
    ap.add_argument("--horizon-zeta", type=float, default=0.3)
    ap.add_argument("--profile-scenario", default="A")
    ap.add_argument("--profile-zeta", type=float, default=0.3)
    ap.add_argument("--no-profile", action="store_true")
    ap.add_argument(
        "--ipopt",
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="extra Ipopt options for every NLP (e.g. mu_strategy=monotone mu_init=1e-4)",
    )
    args = ap.parse_args(argv)

    q = args.quick
    args.reps = args.reps or (1 if q else 3)
    args.scenarios = args.scenarios or (["A"] if q else ["A", "B"])
    args.zetas = tuple(args.zetas) if args.zetas else ((0.3,) if q else ZETAS)
    args.hessians = args.hessians or (["exact"] if q else list(HESSIANS))
    if args.horizons is None:
        args.horizons = [] if q else sorted(HORIZON_DTS)
    extra = ipopt_options(args.ipopt)

    res: dict[str, Any] = {
        "machine": machine_info(git=git_info()),
        "config": {
            "mode": "quick" if q else "full",
            "argv": list(sys.argv[1:] if argv is None else argv),
            "reps": args.reps,
            "repeat_budget": args.repeat_budget,
            "scenarios": args.scenarios,
            "zetas": list(args.zetas),
            "hessians": args.hessians,
            "starts": args.starts,
            "horizons": args.horizons,
            "ipopt": extra,
            "max_iter": MAX_ITER,
            "max_wall_time": MAX_WALL_TIME,
        },
        "builds": [],
        "grid": [],
        "horizon": [],
        "horizon_fit": {},
        "profile": None,
    }
    t_start = time.perf_counter()
    bench_grid(args, extra, res)
    if args.horizons:
        bench_horizon(args, extra, res)
    if not args.no_profile:
        bench_profile(args, extra, res)
    res["config"]["wall_s"] = time.perf_counter() - t_start
    res["machine"]["loadavg_at_end"] = loadavg()
    res["target"] = target_summary(res)
    write_results(res, report(res), args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
