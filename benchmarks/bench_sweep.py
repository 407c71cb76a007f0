"""Sweep throughput: the same sweep with one and with two local worker processes, in one run.

    python benchmarks/bench_sweep.py --out benchmarks/results/sweep.json
    python benchmarks/bench_sweep.py --tasks 4 --repeat 1      # quick

Each pass runs ``ocp_slosh.sweep.run`` on the same generated tasks (greedy and offline at one
zeta by default) into a fresh store, on a new process pool of K workers; its wall time runs
from the call to the last stored record (pool start-up included). Passes alternate 1, 2, 1,
2, ... (``--repeat`` pairs), so that a change of the machine's load hits both; the ratio is
the median throughput with two workers over the median with one. The load average before
and after each pass is recorded (the machine is shared), and so is a control next to each
pass: the same pure-Python CPU work in one and in two spawned processes, whose ratio is the
parallelism the machine offered at that moment (2.0 on two idle cores; less when other
processes take a core). Target (issue 17): >= 1.7x.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from common import finish, header, load_text, loadavg, machine_info, markdown_table

from ocp_slosh import sweep
from ocp_slosh.problems.task_generator import generate

TARGET = 1.7


def _burn(n: int) -> int:
    """Fixed pure-Python CPU work (no library, no memory traffic)."""
    total = 0
    for i in range(n):
        total = (total + i * i) % 1_000_003
    return total


def control(workers: int, n: int = 4_000_000) -> float:
    """Jobs per second of ``2 * workers`` fixed CPU jobs on ``workers`` spawned processes."""
    context = multiprocessing.get_context("spawn")
    with cf.ProcessPoolExecutor(workers, mp_context=context) as pool:
        list(pool.map(_burn, [1000] * workers))  # start the processes first
        tic = time.perf_counter()
        list(pool.map(_burn, [n] * (2 * workers)))
        return 2 * workers / (time.perf_counter() - tic)


def one_pass(tasks: list, methods: list[str], zeta: float, workers: int) -> dict[str, Any]:
    """One sweep on a new pool of ``workers`` processes into a fresh store."""
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "bench.sqlite"
        before = loadavg()
        tic = time.perf_counter()
        summary = sweep.run(tasks, methods, [zeta], store, workers=workers, progress=False)
        wall = time.perf_counter() - tic
        work = float(sweep.read(store).compute_time_s.sum())
    return {
        "control_jobs_per_s": control(workers),
        "workers": workers,
        "records": summary.stored,
        "errors": summary.errors,
        "wall_s": wall,
        "throughput_per_s": summary.stored / wall,
        "record_time_sum_s": work,
        "load_before": before,
        "load_after": loadavg(),
    }


def report(res: dict[str, Any]) -> str:
    rows = [
        [p["workers"], p["records"], f"{p['wall_s']:.1f}", f"{p['throughput_per_s']:.3f}",
         f"{p['record_time_sum_s']:.1f}", f"{p['control_jobs_per_s']:.3f}",
         load_text(p["load_before"]), load_text(p["load_after"])]
        for p in res["passes"]
    ]  # fmt: skip
    c = res["config"]
    verdict = "meets" if res["ratio"] >= TARGET else "misses"
    return "\n".join(
        header("Sweep throughput, 2 workers vs 1", "bench_sweep.py", res)
        + [
            "",
            f"{c['tasks']} tasks (seed {c['seed']}) x {c['methods']} at zeta {c['zeta']} m, "
            f"{res['passes'][0]['records']} records per pass; passes alternate 1 and 2 workers.",
            "",
            markdown_table(
                [
                    "workers",
                    "records",
                    "wall [s]",
                    "records/s",
                    "sum of record times [s]",
                    "control jobs/s",
                    "load before",
                    "load after",
                ],
                rows,
            ),  # fmt: skip
            "",
            f"Throughput ratio (median 2 workers / median 1 worker): **{res['ratio']:.2f}x** "
            f"({verdict} the {TARGET}x target). Control (the same CPU work in 2 processes vs "
            f"1, next to each pass): **{res['control_ratio']:.2f}x**, the parallelism the "
            "machine offered.",
        ]
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", type=int, default=10)
    parser.add_argument("--seed", type=int, default=17)
    parser.add_argument("--methods", default="greedy,offline")
    parser.add_argument("--zeta", type=float, default=0.3)
    parser.add_argument("--repeat", type=int, default=1, help="pairs of passes (1 and 2)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    res: dict[str, Any] = {
        "config": {"argv": sys.argv[1:] if argv is None else argv, "tasks": args.tasks,
                   "seed": args.seed, "methods": args.methods, "zeta": args.zeta},
        "machine": machine_info(),
        "passes": [],
    }  # fmt: skip
    tasks = generate(args.tasks, args.seed)
    methods = args.methods.split(",")
    for _ in range(args.repeat):
        for workers in (1, 2):
            print(f"pass with {workers} worker(s)...", file=sys.stderr, flush=True)
            res["passes"].append(one_pass(tasks, methods, args.zeta, workers))
    thr = {w: [p["throughput_per_s"] for p in res["passes"] if p["workers"] == w] for w in (1, 2)}
    res["ratio"] = float(np.median(thr[2]) / np.median(thr[1]))
    ctl = {w: [p["control_jobs_per_s"] for p in res["passes"] if p["workers"] == w] for w in (1, 2)}
    res["control_ratio"] = float(np.median(ctl[2]) / np.median(ctl[1]))
    finish(res, report, args.out)


if __name__ == "__main__":
    main()
