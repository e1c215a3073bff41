"""to_json_builtin: numpy values become the JSON types json.loads gives back."""

from __future__ import annotations

import json
import math

import numpy as np

from cpm_model.core.jsonable import to_json_builtin


def test_numpy_values_become_python_numbers_and_lists():
    value = {
        "a": np.arange(3, dtype=np.int64),
        "b": (np.float32(0.5), np.bool_(True)),
        "c": [np.array([[1.5, 2.0]]), "text", None],
        "d": np.float64(1e-300),
    }
    out = to_json_builtin(value)
    assert out == {"a": [0, 1, 2], "b": [0.5, True], "c": [[[1.5, 2.0]], "text", None], "d": 1e-300}
    assert type(out["a"][0]) is int and type(out["b"][1]) is bool and type(out["d"]) is float
    assert json.loads(json.dumps(out, allow_nan=False)) == out


def test_non_finite_floats_become_null():
    out = to_json_builtin([math.nan, np.inf, -np.inf, np.array([1.0, np.nan]), 2.0])
    assert out == [None, None, None, [1.0, None], 2.0]
    assert json.dumps(out, allow_nan=False) == "[null, null, null, [1.0, null], 2.0]"
