"""``ocp-slosh plan``: the offline horizon NLP over the whole motion, written and summarized."""

from __future__ import annotations

import argparse
import sys
import time
from functools import partial
from pathlib import Path
from typing import Any

from .common import PROG, progress, rollout_options_given, steps_hint
from .runs import (
    check_offline_set,
    offline_failed,
    offline_options,
    online_options,
    run_and_write,
    run_offline,
    run_online,
    start_run,
)


def _warm_start(args: argparse.Namespace, problem: Any) -> Any:
    """The initial guess of ``--warm-start``: None, the online run, "coarse", a saved
    trajectory; "auto": the online run up to DEFAULT_COARSE_N steps, "coarse" beyond (as the
    stage-wise planner's own default)."""
    from ocp_slosh.trajectory import Trajectory
    from ocp_slosh.validation import not_a_file

    choice = args.warm_start
    if choice == "auto":  # the stage-wise planner's default start
        from ocp_slosh.solvers.stagewise import default_start

        choice = default_start(problem.N)
    ignored = rollout_options_given(args)
    if ignored and choice != "online":
        start = args.warm_start + (f" ({choice} here)" if choice != args.warm_start else "")
        raise ValueError(
            f"{ignored[0]} is an option of the online receding QP, which --warm-start {start} "
            "does not run (--warm-start online plans from its rollout)"
        )
    if choice == "none":
        return None
    if choice == "coarse":  # the same NLP on a coarse grid first (long horizons)
        return "coarse"
    if choice == "online":
        tic = time.perf_counter()
        # the greedy step imposes no joint-acceleration limit: its rollout is only a start
        greedy_problem = problem.with_options(joint_acceleration_limit=None)
        online = run_online(greedy_problem, args.zeta, **online_options(args))
        progress(
            f"warm start: online receding QP, {time.perf_counter() - tic:.2f} s, "
            f"status {online.info.get('status')}"
        )
        return online
    if not Path(choice).is_file():
        raise ValueError(
            f"--warm-start must be auto, online, none, coarse or a saved trajectory (.npz), "
            f"got {choice!r} (it {not_a_file(choice)})"
        )
    traj = Trajectory.load(args.warm_start)
    try:
        traj.check_matches(problem)
    except ValueError as err:
        hint = steps_hint(traj, problem)
        raise ValueError(f"--warm-start {args.warm_start!r}: {err}{hint}") from None
    return traj


def cmd_plan(args: argparse.Namespace) -> int:
    """Plan offline at ``--zeta`` and write its files; exit 1 when the plan did not succeed
    (its result is written all the same)."""
    out, problem = start_run(args)
    check_offline_set(args, problem, args.zeta)  # before a warm start runs
    warm = _warm_start(args, problem)
    solve = partial(run_offline, problem, args.zeta, warm_start=warm, **offline_options(args))
    traj = run_and_write("plan", "plan (offline NLP)", problem, out, args, solve)
    if offline_failed(traj):
        solver = traj.info.get("solver_status")
        print(
            f"{PROG} plan: error: the offline plan did not succeed (status "
            f"{traj.info.get('status')!r}, solver status {solver!r}); its result was written",
            file=sys.stderr,
        )
        return 1
    return 0
