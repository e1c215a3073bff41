"""What the `cpm` commands print on stdout."""

from __future__ import annotations

import json

__all__ = ["print_json"]


def print_json(obj) -> None:
    """Print a JSON object on stdout (numpy values converted)."""
    print(json.dumps(obj, default=_to_builtin, allow_nan=False))


def _to_builtin(value):
    import numpy as np  # loaded already: the values it converts are numpy's

    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
