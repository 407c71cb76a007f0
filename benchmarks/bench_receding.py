#!/usr/bin/env python
"""Per-step timing of the online receding QP, a plain (unfused) baseline and the compiled step.

Everything is measured in one run, so that ratios hold on a noisy, shared machine:

1. ``RecedingQP`` on the CasADi VM: scenarios x zeta x QP plugin x gradient. Per control step,
   the whole ``step()`` call (what a user's loop pays, Python included) and the bare
   ``fused_step`` call (replayed on the inputs ``step()`` gave it in the same rollout);
2. a profile of one configuration per plugin: where a step's time goes;
3. the plain baseline (``common.PlainReceding``): what a user would write without the fused
   call, on the project's own parts: ``ctl.qp_data`` and ``ctl.qp`` called separately per
   step with numpy arguments, the state updated in Python. Its rollout reproduces
   ``RecedingQP``'s, so the ratio measures what fusion and buffer binding buy;
4. the fused step compiled to C (``ocp_slosh.solvers.codegen``) for the plugins CasADi can
   generate: swapped into ``RecedingQP`` (``ctl.fused_step = compiled``) and timed as above,
   plus the bare compiled call, plain and through ``Function.buffer``.

Rollouts go through ``ocp_slosh.simulate`` (the ideal plant). Times are
``time.perf_counter_ns`` samples pooled over ``--reps`` rollouts after one warm-up rollout, in
microseconds. Usage::

    python benchmarks/bench_receding.py [--quick] [--out benchmarks/results/receding.json]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from common import finish, machine_info, quiet_stdout
from receding_report import report
from receding_sections import (
    available_plugins,
    bench_compiled,
    bench_profile,
    bench_vm,
    target_summary,
)

from ocp_slosh import problems
from ocp_slosh.problem import Problem
from ocp_slosh.solvers import codegen

CANDIDATE_PLUGINS = ("qpoases", "daqp", "osqp", "proxqp", "qrqp")
ZETAS = (0.0, 0.1, 0.3, 0.5)
GRADIENTS = ("ad", "fd")


def progress(text: str) -> None:
    print(f"# {text}", file=sys.stderr, flush=True)


def run_config(
    args: argparse.Namespace, res: dict[str, Any], problem: Problem, zeta: float, solver: str
) -> None:
    """Every section for one scenario, zeta and plugin, each gradient (appended to ``res``)."""
    key = {"scenario": problem.name, "zeta": zeta, "solver": solver}
    label = f"{problem.name} zeta={zeta:g} {solver:8s}"
    for gradient in args.gradients:
        try:
            row, base, keep = bench_vm(
                problem, zeta, solver, gradient, args.reps, baseline=not args.no_baseline
            )
        except Exception as err:  # noqa: BLE001 - report and go on
            progress(f"{label} {gradient}: failed: {err}")
            continue
        res["vm"].append(row)
        progress(
            f"{label} {gradient}: step {row['step']['median']:.1f} us, fused "
            f"{row['fused']['median']:.1f} us"
            + (f", baseline step {base['step']['median']:.1f} us" if base else "")
        )
        if base:
            res["baseline"].append(base)
        ctl, calls, q = keep["ctl"], keep["calls"], keep["q"]
        if problem.name == args.scenarios[0] and abs(zeta - args.profile_zeta) < 1e-12:
            res["profile"].append(bench_profile(ctl, calls, args.reps, row))
        if not args.no_compiled and solver in args.compile_plugins:
            c = bench_compiled(ctl, calls, q, args.reps, args.cache_dir, tuple(args.flags))
            res["compiled"].append({**key, "gradient": gradient, **c})


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="short run: zeta 0 and 0.3, one timed rollout, fewer plugins compiled",
    )
    ap.add_argument("--out", type=Path, help="write the results as JSON (and .md) here")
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
    args.argv = list(sys.argv[1:] if argv is None else argv)
    args.reps = args.reps or (1 if args.quick else 3)
    args.zetas = tuple(args.zetas) if args.zetas else ((0.0, 0.3) if args.quick else ZETAS)
    args.available = available_plugins(tuple(args.plugins))
    args.compile_plugins = [p for p in args.available if codegen.codegen_supported(p)]
    if args.quick:
        args.compile_plugins = args.compile_plugins[:1]
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    res: dict[str, Any] = {
        "machine": machine_info(c_compiler=codegen.find_compiler()),
        "config": {
            "mode": "quick" if args.quick else "full",
            "argv": args.argv,
            "reps": args.reps,
            "zetas": list(args.zetas),
            "scenarios": args.scenarios,
            "plugins": args.available,
            "plugins_unavailable": [p for p in args.plugins if p not in args.available],
            "gradients": args.gradients,
            "compiled_plugins": args.compile_plugins,
            "flags": args.flags,
        },
        **{section: [] for section in ("vm", "profile", "baseline", "compiled")},
    }
    t_start = time.perf_counter()
    with quiet_stdout():  # solvers' banners (qpOASES prints one per instance) go nowhere
        for name in args.scenarios:
            problem = problems.load(name)
            res["config"]["steps_per_rollout"] = problem.N
            for zeta in args.zetas:
                for solver in args.available:
                    run_config(args, res, problem, zeta, solver)
    res["config"]["wall_s"] = time.perf_counter() - t_start
    res["target"] = target_summary(res)
    finish(res, report, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
