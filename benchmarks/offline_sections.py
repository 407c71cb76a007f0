"""The measurements of ``bench_offline.py``: the offline solve grid (scenario x zeta x Hessian x
start), the horizon sweep and each against the issue-7 targets."""

from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import numpy as np
from common import loadavg, loglog_slope

from ocp_slosh import problems, run_receding
from ocp_slosh.problem import Problem
from ocp_slosh.solvers import HorizonNLP
from ocp_slosh.trajectory import Trajectory

ZETAS = (0.1, 0.3)
HESSIANS = ("exact", "limited-memory")
STARTS = ("warm", "cold")
#: the horizons of the growth-with-N section (each over the scenario's own duration)
HORIZONS = (100, 200, 400)
MAX_ITER, MAX_WALL_TIME = 1000, 120.0
TARGET_SECONDS = 2.0  # N = 200, warm-started
LINEAR_BAND = 0.2  # "close to linear": |slope - 1| <= this
FUNCTIONS = ("nlp_hess_l", "nlp_jac_g", "nlp_grad_f", "nlp_g", "nlp_f")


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
        problem = base.with_steps(N)
        nlp, t_build = build(problem, zeta, "exact", extra)
        st = starts(problem, zeta, nlp)
        row, _ = repeat(nlp, st["warm"], args.reps, args.repeat_budget)
        it = max(row["iterations"], 1)
        func_s = sum(row["t_wall"].values())
        row.update(
            scenario=args.horizon_scenario,
            zeta=zeta,
            N=problem.N,
            dt=problem.dt,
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
