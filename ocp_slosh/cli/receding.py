"""``ocp-slosh receding``: one rollout of the online receding QP, written and summarized."""

from __future__ import annotations

import argparse
from functools import partial

from .runs import check_greedy_problem, online_options, run_and_write, run_online, start_run


def cmd_receding(args: argparse.Namespace) -> int:
    """Roll out the receding QP at ``--zeta`` and write its files into ``--out``."""
    out, problem = start_run(args)
    check_greedy_problem(problem, "plan it with ocp-slosh plan or ocp-slosh mpc")
    solve = partial(run_online, problem, args.zeta, **online_options(args))
    run_and_write("receding", "receding", problem, out, args, solve)
    return 0
