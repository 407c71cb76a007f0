"""MPC (issue 14): the acceptance points and the per-step time, in one run with the greedy QP.

Part 1, quality: on each problem and zeta, the greedy RecedingQP, the offline plan
(plan_offline) and the MPC configurations: objective, share of the greedy -> offline gap
recovered, status, worst family, arrival, per-step time; the MPC with ``init="offline"``
counts the offline solve made in reset() (``reset s``). Then the closed loop with noise
1e-3 rad and a latency of one step.

Part 2, time: per-step time (p50, p99, max) of the MPC against horizon and mode, each MPC
rollout interleaved with a greedy rollout (same load), VM and compiled.

    python benchmarks/bench_mpc.py            # both parts, A and B, zeta 0.1 and 0.3
    python benchmarks/bench_mpc.py --quick    # A, zeta 0.3, fewer configurations

Results: benchmarks/results/mpc.md and mpc.json (machine and load included).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

import ocp_slosh as osl
from ocp_slosh.report import fmt, write_json, write_markdown
from ocp_slosh.solvers.mpc import MPC
from ocp_slosh.solvers.receding import RecedingQP

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import RESULTS, columns_table, machine_info, machine_text  # noqa: E402

#: MPC configurations of part 1: label -> options
CONFIGS = {
    "mpc H=10 fine": {"horizon": 10, "fine": 10, "block": 1},
    "mpc H=20 (5+5x3)": {"horizon": 20, "fine": 5, "block": 5},
    "mpc H=40 (5+5x7)": {"horizon": 40, "fine": 5, "block": 5},
    "mpc H=10 fine, init=offline": {"horizon": 10, "fine": 10, "block": 1, "init": "offline"},
}
#: part 2: (horizon, fine, block, mode)
TIMING = [(10, 10, 1, "rti"), (20, 5, 5, "rti"), (20, 5, 5, "iterations"), (40, 5, 5, "rti")]


def step_stats(traj: osl.Trajectory) -> dict[str, float]:
    st = 1e3 * np.asarray(traj.info["step_times"], dtype=float)
    st = st[np.isfinite(st)]
    return {
        "p50": float(np.median(st)),
        "p99": float(np.percentile(st, 99)),
        "max": float(st.max()),
    }


def row_of(label: str, traj: osl.Trajectory, problem: Any, ref: dict[str, float]) -> dict:
    m = osl.evaluate(traj, problem)
    gap = ref["offline"] - ref["greedy"]
    rec = 100 * (m.objective - ref["greedy"]) / gap if gap > 0 else float("nan")
    times = step_stats(traj) if "step_times" in traj.info else {}
    return {
        "method": label,
        "objective": m.objective,
        "recovered_pct": rec,
        "status": m.status,
        "worst_family": m.worst_family,
        "worst_violation": m.worst_violation,
        "arrival_mm": m.arrival_error_mm,
        "fallback_steps": traj.info.get("fallback_steps", 0),
        "reset_s": traj.info.get("reset_time", 0.0),
        "solve_s": traj.info.get("solve_time"),
        **times,
    }


def quality(names: list[str], zetas: list[float], configs: dict[str, dict]) -> list[dict]:
    rows = []
    for name in names:
        problem = osl.problems.load(name)
        for zeta in zetas:
            greedy = RecedingQP(problem, zeta).run(warn=False)
            offline = osl.plan_offline(problem, zeta)
            ref = {"greedy": greedy.info["objective"], "offline": offline.info["objective"]}
            block = [
                row_of("greedy", greedy, problem, ref),
                row_of("offline", offline, problem, ref),
            ]
            for label, opts in configs.items():
                traj = MPC(problem, zeta, **opts).run(warn=False)
                block.append(row_of(label, traj, problem, ref))
            for r in block:
                r.update(problem=name, zeta=zeta)
            rows += block
            print(f"{name} zeta={zeta}: done", flush=True)
    return rows


def noisy(names: list[str], opts: dict[str, Any]) -> list[dict]:
    rows = []
    for name in names:
        problem = osl.problems.load(name)
        for label, ctl in (
            ("greedy", RecedingQP(problem, 0.3)),
            ("mpc", MPC(problem, 0.3, **opts)),
        ):
            traj = ctl.run(noise=1e-3, latency=1, seed=0, warn=False)
            m = osl.evaluate(traj, problem)
            rows.append(
                {
                    "problem": name,
                    "method": label,
                    "arrival_mm": m.arrival_error_mm,
                    "status": m.status,
                    "worst_family": m.worst_family,
                    "fallback_steps": traj.info.get("fallback_steps", 0),
                }
            )
    return rows


def timing(name: str, zeta: float, specs: list[tuple], compiled: bool) -> list[dict]:
    """Each MPC rollout followed by a greedy rollout of the same problem (the same load)."""
    problem = osl.problems.load(name)
    rows = []
    for H, fine, block, mode in specs:
        for comp in (False, True) if compiled else (False,):
            ctl = MPC(problem, zeta, horizon=H, fine=fine, block=block, mode=mode, compiled=comp)
            mpc = step_stats(ctl.run(warn=False))
            greedy = step_stats(RecedingQP(problem, zeta, compiled=comp).run(warn=False))
            rows.append(
                {
                    "problem": name,
                    "zeta": zeta,
                    "horizon": H,
                    "fine": fine,
                    "block": block,
                    "mode": mode,
                    "compiled": ctl.compiled,
                    "mpc": mpc,
                    "greedy": greedy,
                    "load": list(os.getloadavg()),
                }
            )
            print(f"timing H={H} {mode} compiled={ctl.compiled}: {mpc}", flush=True)
    return rows


QUALITY = [
    ("method", lambda r: r["method"]),
    ("objective", lambda r: fmt(r["objective"], 4)),
    ("gap recovered %", lambda r: fmt(r["recovered_pct"], 0)),
    ("status", lambda r: r["status"]),
    ("worst family", lambda r: f"{r['worst_family']} {r['worst_violation']:.3g}"),
    ("arrival mm", lambda r: fmt(r["arrival_mm"], 3)),
    ("fallbacks", lambda r: r["fallback_steps"]),
    *[(f"step {s} ms", lambda r, s=s: fmt(r.get(s), 2)) for s in ("p50", "p99", "max")],
    ("reset s", lambda r: fmt(r["reset_s"], 2)),
]
NOISE = [
    ("problem", lambda r: r["problem"]),
    ("method", lambda r: r["method"]),
    ("arrival mm", lambda r: fmt(r["arrival_mm"], 3)),
    ("status", lambda r: r["status"]),
    ("worst", lambda r: r["worst_family"]),
    ("fallbacks", lambda r: r["fallback_steps"]),
]
TIMING = [
    *[(k, lambda r, k=k: r[k]) for k in ("problem", "horizon", "fine", "block", "mode")],
    ("compiled", lambda r: r["compiled"]),
    *[(f"mpc {s}", lambda r, s=s: fmt(r["mpc"][s], 2)) for s in ("p50", "p99", "max")],
    *[(f"greedy {s}", lambda r, s=s: fmt(r["greedy"][s], 3)) for s in ("p50", "p99", "max")],
    ("load 1 min", lambda r: fmt(r["load"][0], 2)),
]


def report(res: dict[str, Any]) -> str:
    """The markdown report: quality per problem and zeta, noise and latency, step times."""
    lines = ["# MPC (issue 14): acceptance points and per-step time", ""]
    lines += [machine_text(res["machine"]), ""]
    q = res["quality"]
    for name, zeta in sorted({(r["problem"], r["zeta"]) for r in q}):
        rows = [r for r in q if (r["problem"], r["zeta"]) == (name, zeta)]
        lines += [f"## {name}, zeta = {zeta}", "", columns_table(QUALITY, rows), ""]
    lines += ["## Noise 1e-3 rad, latency 1 step (zeta = 0.3)", ""]
    lines += [columns_table(NOISE, res["noise"]), ""]
    lines += ["## Per-step time [ms], each MPC rollout beside a greedy rollout", ""]
    lines += [columns_table(TIMING, res["timing"]), ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--no-compile", action="store_true")
    ap.add_argument("--out", type=Path, default=RESULTS / "mpc")
    a = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    names, zetas = (["A"], [0.3]) if a.quick else (["A", "B"], [0.1, 0.3])
    configs = dict(list(CONFIGS.items())[:2]) if a.quick else CONFIGS
    res: dict[str, Any] = {"machine": machine_info(loadavg_at_start=list(os.getloadavg()))}
    tic = time.perf_counter()
    res["quality"] = quality(names, zetas, configs)
    res["noise"] = noisy(names, next(iter(configs.values())))
    res["timing"] = timing(names[-1], 0.3, TIMING[:2] if a.quick else TIMING, not a.no_compile)
    res["machine"]["loadavg_at_end"] = list(os.getloadavg())
    res["wall_s"] = time.perf_counter() - tic
    write_json(a.out.with_suffix(".json"), res)
    write_markdown(a.out.with_suffix(".md"), report(res))
    print(report(res))


if __name__ == "__main__":
    main()
