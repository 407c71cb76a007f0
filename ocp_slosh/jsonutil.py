"""Conversion of results (numpy arrays and scalars, NaN) to plain JSON data."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def to_json_data(obj: Any, keep_non_finite: bool = False) -> Any:
    """Plain JSON data: numpy to Python, NaN/inf to None (strict JSON), or kept as floats with
    ``keep_non_finite`` (for Python's own reader: ``json.dumps`` writes them as NaN and
    Infinity, which ``json.loads`` reads back; a trajectory's info keeps its NaN step times)."""
    if isinstance(obj, dict):
        return {str(k): to_json_data(v, keep_non_finite) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json_data(v, keep_non_finite) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_json_data(obj.tolist(), keep_non_finite)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return obj if keep_non_finite else None
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    return str(obj)
