"""Tables and result files, written once for the CLI, ``evaluate``'s tables and the benchmarks.

Markdown tables (GitHub flavour) and JSON files of plain data (numpy to Python, NaN and inf to
``null``, see :mod:`ocp_slosh.jsonutil`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from .contract import UNITS
from .jsonutil import to_json_data

if TYPE_CHECKING:
    from .metrics import Metrics


def fmt(x: Any, digits: int = 2) -> str:
    """``x`` with ``digits`` decimals; "-" for None, NaN and inf."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A markdown table with one header row; cells are written with ``str``."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(lines)


def metrics_table(rows: dict[str, Metrics]) -> str:
    """Markdown: one column per labelled trajectory, one row per scalar metric of
    :func:`ocp_slosh.metrics.evaluate`, one per constraint family (in its unit), the status."""
    from .metrics import Metrics

    names = list(rows)
    body: list[list[str]] = [
        [label] + [f.format(getattr(rows[n], attr)) for n in names]
        for attr, label, f in Metrics.FIELDS
    ]
    for family, unit in UNITS.items():
        values = [rows[n].violations.get(family, float("nan")) for n in names]
        body.append([f"{family} violation [{unit}]"] + [f"{v:.2e}" for v in values])
    body.append(["status"] + [rows[n].status for n in names])
    return markdown_table(["metric", *names], body)


def json_text(data: Any, indent: int = 2) -> str:
    """``data`` as JSON text (plain data, NaN as null), newline-terminated."""
    return json.dumps(to_json_data(data), indent=indent) + "\n"


def write_json(path: str | Path, data: Any, indent: int = 2) -> Path:
    """Write ``data`` as JSON to ``path`` (parent folders created); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json_text(data, indent))
    return path


def write_markdown(path: str | Path, text: str) -> Path:
    """Write markdown ``text`` to ``path`` (parent folders created, newline-terminated)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip("\n") + "\n")
    return path
