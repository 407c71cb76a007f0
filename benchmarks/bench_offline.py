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
import sys
import time
from pathlib import Path
from typing import Any

from common import finish, machine_info
from offline_profile import bench_profile
from offline_report import report
from offline_sections import (
    HESSIANS,
    HORIZONS,
    MAX_ITER,
    MAX_WALL_TIME,
    STARTS,
    ZETAS,
    bench_grid,
    bench_horizon,
    target_summary,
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


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--quick",
        action="store_true",
        help="short run (< ~1 min): A, zeta 0.3, N 200, warm vs cold, exact Hessian, 1 solve "
        "each, profile; no horizon sweep",
    )
    ap.add_argument("--out", type=Path, help="write the results as JSON (and .md) here")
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
        args.horizons = [] if q else list(HORIZONS)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    extra = ipopt_options(args.ipopt)
    res: dict[str, Any] = {
        "machine": machine_info(),
        "config": {
            "mode": "quick" if args.quick else "full",
            "argv": args.argv,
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
        **{section: [] for section in ("builds", "grid", "horizon")},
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
    res["target"] = target_summary(res)
    finish(res, report, args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
