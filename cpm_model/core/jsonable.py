"""JSON-ready values: numpy arrays and scalars as Python lists and numbers.

The one conversion used before ``json.dumps(..., allow_nan=False)`` by every report.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["to_json_builtin"]


def to_json_builtin(value: Any) -> Any:
    """`value` with numpy arrays as lists, numpy scalars as Python numbers and
    non-finite floats (nan, ±inf) as None (JSON null), through dicts, lists and tuples."""
    if isinstance(value, dict):
        return {key: to_json_builtin(item) for key, item in value.items()}
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, (list, tuple)):
        return [to_json_builtin(item) for item in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
