"""``ocp-slosh track``: a saved plan replayed on a plant (ideal or MuJoCo), written, judged and
summarized, with the tracking figure."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import number_tag, prepare_out, reported_warnings, safe_name
from .runs import closed_loop_options, closed_loop_tags, problem_from_args, run_and_write

#: the replay's default position gain [1/s] (PlanReplay's), left out of the file name
TRACK_GAIN = 5.0


def replay(problem: Any, plan_file: str, gain: float, closed_loop: dict[str, Any]) -> Any:
    """The plan saved in ``plan_file`` replayed by ``PlanReplay(problem, plan, gain)`` on the
    closed loop ``closed_loop`` (:func:`ocp_slosh.simulate.simulate`'s keywords); ValueError for
    a file that is not a trajectory or a plan of another problem."""
    from ocp_slosh.solvers.replay import PlanReplay
    from ocp_slosh.trajectory import Trajectory

    plan = Trajectory.load(plan_file)
    try:
        controller = PlanReplay(problem, plan, gain=gain)
    except ValueError as err:
        steps = len(plan.t) - 1
        same_duration = abs(float(plan.t[-1] - plan.t[0]) - problem.t_f) < 1e-9
        fits = steps != problem.N and same_duration
        hint = f" (a plan on {steps} steps: --steps {steps})" if fits else ""
        raise ValueError(
            f"plan {str(plan_file)!r} does not fit problem {problem.name}: {err}{hint}"
        ) from None
    with reported_warnings():
        return controller.run(**closed_loop)


def cmd_track(args: argparse.Namespace) -> int:
    """Replay ``args.plan`` on ``--plant`` and write its files into ``--out``."""
    out, problem = prepare_out(args.out), problem_from_args(args)
    tags = ["track", safe_name(Path(args.plan).stem)]  # (--steps must be the plan's own)
    if args.gain != TRACK_GAIN:
        tags.append(f"gain{number_tag(args.gain)}")
    stem = "_".join([*tags, *closed_loop_tags(args)])
    loop = closed_loop_options(args)
    title = f"track {Path(args.plan).name}"

    def solve() -> Any:
        return replay(problem, args.plan, args.gain, loop)

    run_and_write("track", title, problem, out, args, solve, stem=stem)
    return 0
