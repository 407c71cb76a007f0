"""``ocp-slosh track``: a saved plan replayed on a plant (ideal or MuJoCo), written, judged and
summarized, with the tracking figure."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .common import number_tag, prepare_out, reported_warnings, safe_name, steps_hint
from .runs import (
    closed_loop_options,
    closed_loop_tags,
    problem_from_args,
    problem_label,
    problem_tag,
    run_and_write,
)

#: the replay's default position gain [1/s] (PlanReplay's), left out of the file name
TRACK_GAIN = 5.0


def replay(
    problem: Any,
    plan: Any,
    plan_file: str,
    gain: float,
    closed_loop: dict[str, Any],
    label: str = "",
) -> Any:
    """The ``plan`` saved in ``plan_file`` replayed by ``PlanReplay(problem, plan, gain)`` on
    the closed loop ``closed_loop`` (:func:`ocp_slosh.simulate.simulate`'s keywords);
    ValueError for a plan of another problem (``label``: the problem as the message names it,
    default its name)."""
    from ocp_slosh.solvers.replay import PlanReplay

    try:
        controller = PlanReplay(problem, plan, gain=gain)
    except ValueError as err:
        hint = steps_hint(plan, problem)
        raise ValueError(
            f"plan {str(plan_file)!r} does not fit problem {label or problem.name}: {err}{hint}"
        ) from None
    with reported_warnings():
        return controller.run(**closed_loop)


def track_name(plan_stem: str, problem: Any, args: argparse.Namespace) -> list[str]:
    """The plan's stem, then the problem's tag and ``--steps`` where the stem does not already
    name them: a plan replayed on two problems (``runs/offline-zeta0.3`` of ``compare
    --problem A,B``, or one plan on A and on a modified A) would write the same files."""
    stem = safe_name(plan_stem)
    tokens = set(stem.split("_"))
    tags = [stem]
    problem_name = problem_tag(problem, args)
    if f"_{problem_name}_" not in f"_{stem}_":  # (a file's tag may hold "_" itself)
        tags.append(problem_name)
    steps = getattr(args, "steps", None)
    if steps is not None and f"N{steps}" not in tokens:
        tags.append(f"N{steps}")
    return tags


def recorded_problem(plan: Any, plan_file: str) -> str:
    """The problem to replay ``plan`` (read from ``plan_file``) on without ``--problem``: the
    built-in problem the CLI saved it on (``info["problem"]``), A for a file that records none;
    a ValueError for a plan of a problem file (its constraints, not A's, judge it: the file is
    needed)."""
    from ocp_slosh.problems import BUILTIN  # noqa: PLC0415 - the CLI loads problems lazily

    recorded = plan.info.get("problem")
    if recorded is None:
        return "A"
    if str(recorded).upper() not in BUILTIN:
        raise ValueError(
            f"plan {str(plan_file)!r} was saved on problem {recorded!r}, which is not built "
            "in: give its file with --problem FILE.toml"
        )
    return str(recorded)


def cmd_track(args: argparse.Namespace) -> int:
    """Replay ``args.plan`` on ``--plant`` and write its files into ``--out``."""
    from ocp_slosh.trajectory import Trajectory  # noqa: PLC0415 - loaded lazily, as the CLI does

    plan = Trajectory.load(args.plan)
    if args.problem is None:
        args.problem = recorded_problem(plan, args.plan)
    out, problem = prepare_out(args.out), problem_from_args(args)
    tags = ["track", *track_name(Path(args.plan).stem, problem, args)]
    if args.gain != TRACK_GAIN:
        tags.append(f"gain{number_tag(args.gain)}")
    stem = "_".join([*tags, *closed_loop_tags(args)])
    loop = closed_loop_options(args)
    title = f"track {Path(args.plan).name}"

    def solve() -> Any:
        return replay(problem, plan, args.plan, args.gain, loop, problem_label(problem, args))

    run_and_write("track", title, problem, out, args, solve, stem=stem)
    return 0
