"""Command line of ocp-slosh: ``ocp-slosh problems | receding | plan | compare | bench``.

Run ``ocp-slosh COMMAND --help`` for the options of each command. :func:`main` returns the
exit code (0 success, 1 bad input, a failed run or any other error, 2 bad usage, 130
interrupted); every error is reported on stderr as one line, never a traceback.

Modules: :mod:`.parser` (arguments, :func:`main`), :mod:`.common` and :mod:`.runs` (shared by
the commands), one module per command (:mod:`.problems`, :mod:`.receding`, :mod:`.plan`,
:mod:`.compare`, :mod:`.bench`).
"""

from __future__ import annotations

from ocp_slosh.quiet import quiet_stdout

from .bench import cmd_bench
from .common import PROG, check_solver, prepare_out, qp_plugins
from .compare import cmd_compare, cmd_compare_problems, compute_table, gap_table
from .parser import (
    UsageError,
    build_parser,
    main,
    positive_float,
    positive_int,
    zeta_list,
    zeta_value,
)
from .plan import cmd_plan
from .problems import cmd_problems
from .receding import cmd_receding
from .runs import (
    load_problem,
    offline_failed,
    offline_options,
    online_options,
    run_offline,
    run_online,
    write_run,
)

__all__ = [
    "PROG",
    "UsageError",
    "build_parser",
    "check_solver",
    "cmd_bench",
    "cmd_compare",
    "cmd_compare_problems",
    "cmd_plan",
    "cmd_problems",
    "cmd_receding",
    "compute_table",
    "gap_table",
    "load_problem",
    "main",
    "offline_failed",
    "offline_options",
    "online_options",
    "positive_float",
    "positive_int",
    "prepare_out",
    "qp_plugins",
    "quiet_stdout",
    "run_offline",
    "run_online",
    "write_run",
    "zeta_list",
    "zeta_value",
]
