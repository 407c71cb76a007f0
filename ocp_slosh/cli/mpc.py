"""``ocp-slosh mpc``: one rollout of the receding-horizon MPC, written and summarized."""

from __future__ import annotations

import argparse
from functools import partial

from .runs import check_mpc, mpc_options, run_and_write, run_mpc, start_run


def cmd_mpc(args: argparse.Namespace) -> int:
    """Roll out the MPC at ``--zeta`` on ``--plant`` and write its files into ``--out``."""
    out, problem = start_run(args)
    check_mpc(problem, args.zeta, args)
    solve = partial(run_mpc, problem, args.zeta, **mpc_options(args))
    run_and_write("mpc", "mpc", problem, out, args, solve)
    return 0
