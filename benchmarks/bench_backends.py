"""Whole-horizon backends against today's default (HorizonNLP, Ipopt on the CasADi VM), issue 13.

For every task (problem:zeta), horizon length N (same duration, dt = t_f/N) and start (warm:
the online receding-QP rollout; cold: the paper's reference rollout, zeta 0 and no
manipulability; coarse, with ``--starts coarse`` and N > 200: each planner's
``warm_start="coarse"``, its coarse plan counted in the solve time), every backend is built
once (build time reported on its own: it includes compiling the per-step C code the first
time, later builds load it from the cache) and solved
``--reps`` times, the backends interleaved and their order alternating, so that the load of
the shared machine falls on all alike. Reported per row: iterations, median solve time, its
ratio to HorizonNLP's in the same run, the shared objective, its relative difference and the
largest |dq| to HorizonNLP's plan, and the contract status. A log-log slope of the solve time
over N per backend, task and start summarizes the growth.

    python benchmarks/bench_backends.py                      # the full table (minutes)
    python benchmarks/bench_backends.py --tasks A:0.3 --N 200 --reps 3 --out ''
    python benchmarks/bench_backends.py --slosh-aware --tasks A:0.3 --N 200 --reps 1 \
        --out benchmarks/results/backends_slosh
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from common import (  # noqa: E402
    RESULTS,
    comma_list,
    finish,
    header,
    loadavg,
    loglog_slope,
    machine_info,
    task_problem,
    write_results,
)

import ocp_slosh as osl  # noqa: E402
from ocp_slosh.problem import Problem  # noqa: E402
from ocp_slosh.report import markdown_table, write_json  # noqa: E402
from ocp_slosh.solvers.horizon_start import COARSE_STEPS  # noqa: E402

#: backend name -> (class path, options); "horizon" is today's default and the reference
BACKENDS: dict[str, tuple[str, dict[str, Any]]] = {
    "horizon": ("HorizonNLP", {}),
    "horizon-compiled": ("HorizonNLP", {"compiled": True}),
    # StagewiseNLP's default (solver="auto"): the condensed interior point, Ipopt as fallback
    "stagewise": ("StagewiseNLP", {}),
    "stagewise-ipopt": ("StagewiseNLP", {"solver": "ipopt"}),
    "condensed": ("StagewiseNLP", {"solver": "condensed"}),
    "stagewise-vm": ("StagewiseNLP", {"compiled": False}),
    "stagewise-threads": ("StagewiseNLP", {"threads": 2}),
    "stagewise-convex": ("StagewiseNLP", {"hessian": "convex-objective"}),
    "fatrop": ("StagewiseNLP", {"solver": "fatrop", "max_iter": 300}),
    # MUMPS options (session 9): its work space at 100 % above the estimate (Ipopt's default
    # 1000 %), and without MUMPS's own scaling and permutation
    "stagewise-mem100": ("StagewiseNLP", {"solver_options": {"mumps_mem_percent": 100}}),
    # Ipopt's residual check and refinement of each step (the stage-wise default before session
    # 12 turned it off, STEP_IPOPT)
    "stagewise-checked": ("StagewiseNLP", {"solver_options": {"fast_step_computation": "no"}}),
    "stagewise-noscale": (
        "StagewiseNLP",
        {"solver_options": {"mumps_permuting_scaling": 0, "mumps_scaling": 0}},
    ),
}
DEFAULT_BACKENDS = ("horizon", "stagewise-ipopt", "stagewise")
REFERENCE = "horizon"


def build(
    backend: str, problem: Problem, zeta: float, extra: dict[str, Any] | None = None
) -> tuple[Any, float]:
    """The backend's planner (with ``extra`` options, e.g. the liquid model) and its build
    time [s]."""
    import ocp_slosh.solvers as solvers  # noqa: PLC0415 - lazy package attribute
    from ocp_slosh.solvers.stagewise import StagewiseNLP  # noqa: PLC0415

    cls_name, options = BACKENDS[backend]
    cls = StagewiseNLP if cls_name == "StagewiseNLP" else getattr(solvers, cls_name)
    tic = time.perf_counter()
    planner = cls(
        problem,
        zeta,
        **options,
        **(extra or {}),
        **({"on_failure": "return"} if cls_name == "HorizonNLP" else {}),
    )
    return planner, time.perf_counter() - tic


def starts(problem: Problem, zeta: float, which: list[str]) -> dict[str, osl.Trajectory | str]:
    """The starts: warm (online rollout), cold (the reference rollout) and coarse (each
    planner's ``warm_start="coarse"``: the plan on a coarse grid, counted in its solve time)."""
    from ocp_slosh.solvers import RecedingQP  # noqa: PLC0415

    out: dict[str, osl.Trajectory | str] = {}
    if "warm" in which:
        out["warm"] = RecedingQP(problem, zeta).run(warn=False)
    if "cold" in which:
        out["cold"] = RecedingQP(problem, 0.0, manipulability=False).run(warn=False)
    if "coarse" in which and problem.N > COARSE_STEPS:  # a finer grid than the coarse one
        out["coarse"] = "coarse"
    return out


def solve_interleaved(
    planners: dict[str, Any], start: osl.Trajectory, reps: dict[str, int]
) -> tuple[dict[str, Any], dict[str, list[float]], list[float] | None]:
    """Solve every planner ``reps[name]`` times from ``start``, order alternating; the last
    trajectory and all solve times per planner, and the load average after."""
    times: dict[str, list[float]] = {k: [] for k in planners}
    last: dict[str, Any] = {}
    for rep in range(max(reps.values())):
        order = list(planners) if rep % 2 == 0 else list(planners)[::-1]
        for name in order:
            if rep >= reps[name]:
                continue
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                traj = planners[name].solve(start, warn=False)
            times[name].append(float(traj.info["solve_time"]))
            last[name] = traj
    return last, times, loadavg()


def row_of(name: str, traj: Any, times: list[float], ref: Any, ref_time: float) -> dict[str, Any]:
    info = traj.info
    t = float(np.median(times))
    J, J_ref = float(info["objective"]), float(ref.info["objective"])
    return {
        "backend": name,
        "iterations": int(info.get("iterations", -1)),
        "solve_time": t,
        "solve_times": times,
        "ratio": t / ref_time,
        "objective": J,
        "objective_rel_diff": abs(J - J_ref) / abs(J_ref),
        "dq_max": float(np.abs(traj.q - ref.q).max()),
        "status": info["status"],
        "solver": info.get("solver"),
        "solver_status": info.get("solver_status"),
        "fallback": info.get("fallback"),
    }


def run_case(task: str, zeta: float, N: int, args: argparse.Namespace) -> list[dict[str, Any]]:
    """All backends on one task at one N, warm and cold."""
    problem = task_problem(task).with_steps(N)
    extra = {"slosh_model": True} if args.slosh_aware else {}
    planners, build_times = {}, {}
    for name in args.backends:
        if name == "fatrop" and N > args.fatrop_max_n:
            continue
        planners[name], build_times[name] = build(name, problem, zeta, extra)
    rows = []
    if args.slosh_aware:  # the slosh-aware NLP refines the quasi-static plan (its default)
        start_of = {"quasi-static": osl.plan_offline(problem, zeta, backend="horizon")}
    else:
        start_of = starts(problem, zeta, args.starts)
    for start_name, start in start_of.items():
        if start_name == "coarse":  # build the coarse planners outside the timed solves
            from ocp_slosh.solvers.horizon_start import coarse_planner  # noqa: PLC0415

            for name, planner in planners.items():
                tic = time.perf_counter()
                coarse_planner(planner)
                build_times[name] += time.perf_counter() - tic
        reps = {
            k: (args.reps if N <= args.reference_full_n or k != REFERENCE else 1) for k in planners
        }
        last, times, load = solve_interleaved(planners, start, reps)
        ref, ref_time = last[REFERENCE], float(np.median(times[REFERENCE]))
        for name in planners:
            row = row_of(name, last[name], times[name], ref, ref_time)
            row.update(
                task=task,
                zeta=zeta,
                N=N,
                start=start_name,
                build_time=build_times[name],
                loadavg_after=load,
            )
            coarse = last[name].info.get("coarse")
            if coarse:
                row["coarse"] = coarse
            rows.append(row)
            print(_line(row), file=sys.stderr, flush=True)
    # the coarse start against today's default: HorizonNLP from the online rollout
    warm = [r for r in rows if r["start"] == "warm" and r["backend"] == REFERENCE]
    for r in rows:
        if r["start"] == "coarse" and warm:
            r["ratio_to_warm_reference"] = r["solve_time"] / warm[0]["solve_time"]
            r["objective_rel_to_warm_reference"] = (r["objective"] - warm[0]["objective"]) / abs(
                warm[0]["objective"]
            )
    return rows


def _line(r: dict[str, Any]) -> str:
    return (
        f"{r['task']} zeta={r['zeta']} N={r['N']} {r['start']:4s} {r['backend']:18s} "
        f"it {r['iterations']:4d} {r['solve_time']:8.3f} s x{r['ratio']:.3f} "
        f"J {r['objective']:.8f} dJ {r['objective_rel_diff']:.1e} dq {r['dq_max']:.1e} "
        f"{r['status']} build {r['build_time']:.2f} s load {r['loadavg_after']}"
    )


def slopes(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Log-log slope of the median solve time over N, per (task, start, backend)."""
    out = []
    keys = sorted({(r["task"], r["zeta"], r["start"], r["backend"]) for r in rows})
    for task, zeta, start, backend in keys:
        sel = [
            r
            for r in rows
            if (r["task"], r["zeta"], r["start"], r["backend"]) == (task, zeta, start, backend)
        ]
        if len(sel) < 2:
            continue
        out.append(
            {
                "task": task,
                "zeta": zeta,
                "start": start,
                "backend": backend,
                "slope": loglog_slope([r["N"] for r in sel], [r["solve_time"] for r in sel]),
                "N": [r["N"] for r in sel],
            }
        )
    return out


def _solver_label(r: dict[str, Any]) -> str:
    """The solver that planned; after a fallback, the one that failed first and its status."""
    fb = r.get("fallback")
    if not fb:
        return str(r.get("solver"))
    return f"{r.get('solver')} after {fb['from']} ({fb['solver_status']}, {fb['iterations']} it)"


def report(res: dict[str, Any]) -> str:
    rows, lines = res["rows"], header("Whole-horizon backends (issue 13)", "bench_backends.py", res)
    cols = [
        "task",
        "N",
        "start",
        "backend",
        "solver",
        "iterations",
        "solve [s]",
        "x horizon",
        "objective",
        "rel dJ",
        "max dq",
        "status",
        "build [s]",
        "load after",
    ]
    table = [
        [
            f"{r['task']} z={r['zeta']}",
            r["N"],
            r["start"],
            r["backend"],
            _solver_label(r),
            r["iterations"],
            f"{r['solve_time']:.3f}",
            f"{r['ratio']:.3f}",
            f"{r['objective']:.8f}",
            f"{r['objective_rel_diff']:.1e}",
            f"{r['dq_max']:.1e}",
            r["status"],
            f"{r['build_time']:.2f}",
            "/".join(f"{v:.2f}" for v in (r["loadavg_after"] or [])),
        ]
        for r in rows
    ]
    lines += [
        "",
        "## Solves",
        "",
        "Solve time: median of the repetitions (HorizonNLP once at "
        f"N > {res['config']['reference_full_n']}); `x horizon`: ratio to HorizonNLP's "
        "median in the same run; rel dJ, max dq: against HorizonNLP's plan.",
        "",
        markdown_table(cols, table),
        "",
        *coarse_section(rows),
        "## Growth with N (log-log slope of solve time)",
        "",
    ]
    lines.append(
        markdown_table(
            ["task", "start", "backend", "slope", "N"],
            [
                [
                    f"{s['task']} z={s['zeta']}",
                    s["start"],
                    s["backend"],
                    f"{s['slope']:.2f}",
                    ",".join(map(str, s["N"])),
                ]
                for s in res["slopes"]
            ],
        )
    )
    return "\n".join(lines)


def coarse_section(rows: list[dict[str, Any]]) -> list[str]:
    """The coarse-start rows against today's default (HorizonNLP from the online rollout at
    the same N): the coarse plan's solver, iterations and time, and the whole solve."""
    coarse = [r for r in rows if r.get("coarse") and "ratio_to_warm_reference" in r]
    if not coarse:
        return []
    cols = ["task", "N", "backend", "coarse plan", "fine solve", "solve [s]", "x horizon warm"]
    cols += ["J - J(horizon warm), relative", "status"]
    table = []
    for r in coarse:
        c = r["coarse"]
        table.append(
            [
                f"{r['task']} z={r['zeta']}",
                r["N"],
                r["backend"],
                f"N={c['N']} {c['solver']} {c['iterations']} it {c['start_time']:.3f} s",
                f"{_solver_label(r)} {r['iterations']} it {c['fine_solve_time']:.3f} s",
                f"{r['solve_time']:.3f}",
                f"{r['ratio_to_warm_reference']:.3f}",
                f"{r['objective_rel_to_warm_reference']:+.1e}",
                r["status"],
            ]
        )
    return [
        "## The coarse start against today's default",
        "",
        '`warm_start="coarse"`: the same NLP planned on at most `COARSE_STEPS` steps (125 since '
        "session 12, 200 before) from its online "
        "rollout, resampled by a rest-to-rest spline, moved onto the fine grid's corridor centre "
        "(since session 13), then solved on the fine grid; its solve time includes the coarse "
        "plan (rollout, solve, resampling and projection; the columns coarse plan and fine "
        "solve are the last repetition's, solve [s] the median). `x horizon warm`: against "
        "HorizonNLP from the online rollout at the same N (today's default) in the same run; "
        "J: the shared objective (maximized), relative to that plan's.",
        "",
        markdown_table(cols, table),
        "",
    ]


def task_zeta(text: str) -> tuple[str, float]:
    """A ``problem:zeta`` pair of ``--tasks`` (ValueError when it is not one)."""
    name, sep, zeta = text.partition(":")
    if not (name and sep):
        raise ValueError(text)
    return name, float(zeta)


def parse(argv: list[str]) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument(
        "--tasks",
        type=comma_list(task_zeta),
        default="A:0.3,B:0.1",
        help="problem:zeta pairs (A, B or generated tasks gen0..gen11)",
    )
    p.add_argument("--N", type=comma_list(int), default="100,200,400,1000,2000", help="horizons")
    p.add_argument("--starts", type=comma_list(), default="warm,cold")
    p.add_argument(
        "--backends",
        type=comma_list(),
        default=",".join(DEFAULT_BACKENDS),
        help=f"comma-separated, from {', '.join(BACKENDS)}",
    )
    p.add_argument("--reps", type=int, default=3)
    p.add_argument(
        "--reference-full-n",
        type=int,
        default=400,
        help="above this N HorizonNLP is solved once per start (it takes long)",
    )
    p.add_argument("--fatrop-max-n", type=int, default=200)
    p.add_argument(
        "--slosh-aware",
        action="store_true",
        help="the liquid model in every backend, started from the quasi-static plan",
    )
    p.add_argument("--out", default=str(RESULTS / "backends"), help="'' for no files")
    p.add_argument("--from-json", default="", help="only rewrite the report of a results JSON")
    args = p.parse_args(argv)
    unknown = set(args.backends) - set(BACKENDS)
    if unknown or REFERENCE not in args.backends:
        p.error(f"backends must include {REFERENCE!r} and come from {list(BACKENDS)}")
    return args


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    args = parse(argv)
    if args.from_json:
        res = json.loads(Path(args.from_json).read_text())
        res["slopes"] = slopes(res["rows"])
        write_results(res, report(res), Path(args.out) if args.out else None)
        return
    res: dict[str, Any] = {
        "machine": machine_info(),
        "config": {
            "argv": argv,
            "tasks": args.tasks,
            "N": args.N,
            "starts": args.starts,
            "backends": args.backends,
            "reps": args.reps,
            "reference_full_n": args.reference_full_n,
            "slosh_aware": args.slosh_aware,
        },
    }
    rows: list[dict[str, Any]] = []
    res["rows"] = rows
    out = Path(args.out) if args.out else None
    for task, zeta in args.tasks:
        for N in args.N:
            rows += run_case(task, zeta, N, args)
            if out:  # partial results survive an interrupted run
                res["slopes"] = slopes(rows)
                write_json(out.with_suffix(".json"), res)
    res["slopes"] = slopes(rows)
    finish(res, report, out)


if __name__ == "__main__":
    main()
