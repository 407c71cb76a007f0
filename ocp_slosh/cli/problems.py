"""``ocp-slosh problems``: the built-in problems with their descriptions."""

from __future__ import annotations

import argparse
import textwrap

import numpy as np

from .common import one_line


def cmd_problems(args: argparse.Namespace) -> int:
    """List the built-in problems (with ``--verbose``, their parameters too)."""
    from ocp_slosh import problems

    for name in problems.available():
        p = problems.load(name)
        indent = " " * (len(name) + 2)
        text = one_line(p.description) or "(no description)"
        print(textwrap.fill(text, width=100, initial_indent=f"{name}  ", subsequent_indent=indent))
        if args.verbose:
            disp = np.round(p.displacement, 4).tolist()
            print(
                f"{indent}robot {p.robot.name}, displacement {disp} m"
                f", t_f {p.t_f:g} s, dt {p.dt:g} s ({p.N} steps), container "
                f"R {p.container.radius:g} m h {p.container.fill_height:g} m "
                f"({p.container.natural_frequency_hz:.2f} Hz)"
            )
    return 0
