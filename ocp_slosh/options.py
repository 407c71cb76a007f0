"""Keyword options passed through a convenience function to a solver: unknown ones are named."""

from __future__ import annotations

import inspect
from typing import Any


def check_options(target: Any, options: dict[str, Any], caller: str) -> None:
    """ValueError naming the unknown keyword ``options`` of ``caller`` (which passes them on
    to ``target``, a class or function), with the keywords it accepts."""
    params = inspect.signature(target).parameters
    accepted = [p for p in params if p not in ("self", "problem", "zeta")]
    unknown = sorted(set(options) - set(accepted))
    if unknown:
        raise ValueError(f"{caller}: unknown option(s) {unknown}; expected among {accepted}")
