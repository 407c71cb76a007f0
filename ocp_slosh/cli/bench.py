"""``ocp-slosh bench``: quick timing of the online step and the offline solve per zeta."""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterable, Iterator, Sequence
from typing import Any

import numpy as np

from ocp_slosh.quiet import quiet_stdout
from ocp_slosh.report import fmt, markdown_table

from .common import check_solver, reported_warnings
from .runs import load_problem, problem_label, run_offline

ONLINE_HEADERS = [
    "ζ [m]",
    "build [s]",
    "step median [ms]",
    "step p99 [ms]",
    "step max [ms]",
    "steps",
]
OFFLINE_HEADERS = ["ζ [m]", "offline solve [s]", "iterations", "status"]


def print_table(headers: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """Print a markdown table (the layout of :func:`ocp_slosh.report.markdown_table`) one row
    at a time, as ``rows`` computes them."""
    print(markdown_table(headers, []), flush=True)
    for row in rows:
        print(markdown_table(headers, [row]).splitlines()[-1], flush=True)


def _online_rows(
    args: argparse.Namespace, problem: Any, last: dict[float, Any]
) -> Iterator[list[Any]]:
    """Build the receding QP and time ``--repeat`` rollouts per zeta; the last rollout of each
    zeta goes into ``last`` (the offline warm start)."""
    from ocp_slosh.solvers import RecedingQP

    for z in args.zetas:
        tic = time.perf_counter()
        with reported_warnings(), quiet_stdout():
            ctl = RecedingQP(problem, z, solver=args.solver)
            build = time.perf_counter() - tic
            times = []
            for i in range(args.repeat):  # the same rollout each time: its warning once
                last[z] = ctl.run(warn=i == 0)
                times.append(np.asarray(last[z].info["step_times"], dtype=float))
        st = 1e3 * np.concatenate(times)
        spread = (np.median(st), np.percentile(st, 99), st.max())
        yield [f"{z:g}", fmt(build), *(fmt(v, 3) for v in spread), st.size]


def _offline_rows(
    args: argparse.Namespace, problem: Any, warm: dict[float, Any]
) -> Iterator[list[Any]]:
    """Time the offline plan per zeta, warm-started from the online rollout."""
    for z in args.zetas:
        tic = time.perf_counter()
        info = run_offline(problem, z, warm_start=warm[z]).info
        solve = float(info.get("solve_time", time.perf_counter() - tic))
        yield [f"{z:g}", fmt(solve), info.get("iterations", "-"), info.get("status", "-")]


def cmd_bench(args: argparse.Namespace) -> int:
    """Print the online step timing table and (unless --no-offline) the offline solve table."""
    check_solver(args.solver)
    problem = load_problem(args.problem)
    print(
        f"bench: problem {problem_label(problem, args)}, QP solver {args.solver}, "
        f"{args.repeat} rollouts of {problem.N} steps per ζ\n"
    )
    warm: dict[float, Any] = {}
    print_table(ONLINE_HEADERS, _online_rows(args, problem, warm))
    if not args.no_offline:
        print()
        print_table(OFFLINE_HEADERS, _offline_rows(args, problem, warm))
    return 0
