"""The MPC's windows: one prebuilt step Function per window length (issue 14).

A fixed-length window (``horizon=H``) is one :class:`Window`. ``horizon="to_end"`` builds a
ladder of windows whose lengths halve from N (the whole motion) down to a few steps
(:func:`ladder`): at step k the controller uses the shortest window that still reaches t_f
(``Window.horizon >= N - k``), so the window always holds the put-down stage and the rows
of every remaining step, and the nodes get finer as the motion ends (a single window of
length N with fixed blocks would leave the last steps between two coarse nodes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import casadi as ca

from ocp_slosh.constraints import ConstraintSet
from ocp_slosh.problem import Problem

from .buffered import BufferedCall
from .mpc_model import Schedule, fused_function, qp_function


@dataclass
class Window:
    """One window length: its schedule, QP data Function, fused step and bound buffers."""

    schedule: Schedule
    qp_data: ca.Function
    step_function: ca.Function
    call: BufferedCall
    compiled: bool

    @property
    def horizon(self) -> int:
        """Control steps in the window."""
        return self.schedule.horizon


#: the largest generated step source compiled [bytes]. Measured on a 2-core Xeon with gcc 12
#: -O3: a window of H = 20 steps (3.0 MB of C) compiles in 40-60 s; the windows of
#: ``horizon="to_end"`` for N = 200 are 9.7-34.5 MB, and the largest did not finish in the
#: 600 s timeout, so those stay on the CasADi virtual machine (with a warning) instead of
#: waiting up to 10 min per window
MAX_STEP_SOURCE = 8_000_000


def ladder(steps: int, fine: int, block: int) -> list[tuple[int, int, int]]:
    """(horizon, fine, block) of the windows of ``horizon="to_end"``: lengths N, ceil(N/2),
    ... down to about fine + 2 (no two within a step of each other), each with ``block``
    scaled by its length / N (at least 1), so every window has about as many nodes as the
    first."""
    out, H = [], int(steps)
    while True:
        out.append((H, min(fine, H), max(1, math.ceil(block * H / steps))))
        shorter = max(math.ceil(H / 2), fine + 2)
        if shorter >= H - 1:
            return out
        H = shorter


def build_window(
    problem: Problem,
    cs: ConstraintSet,
    schedule: Schedule,
    rho: float,
    solver: str,
    plugin_options: dict[str, Any],
    iterations: int,
    compiled: bool,
    slosh_model: bool = False,
) -> Window:
    """The window's Functions (compiled to C when asked and possible) and buffers;
    ``slosh_model``: the liquid's observer and rows in the window."""
    qp_data = qp_function(problem, cs, schedule, rho, slosh_model)
    step = fused_function(problem, qp_data, schedule, solver, plugin_options, iterations)
    vm, done = None, False
    if compiled:
        from .codegen import codegen_supported, compile_function  # noqa: PLC0415

        if codegen_supported(solver):
            fc = compile_function(step, max_source_bytes=MAX_STEP_SOURCE)
            if fc is not None:
                vm, step, done = step, fc, True
    return Window(schedule, qp_data, step, BufferedCall(step, vm=vm, solver=solver), done)
