"""Input checks shared by the dataclasses and functions of every package.

Each returns the checked value (read-only arrays for vectors) or raises InputError
with one line naming `name`, what was found and what was expected.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any, SupportsFloat, cast

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import shorten

__all__ = [
    "bounded_float",
    "bounded_vector",
    "check_fields",
    "finite_float",
    "float_triple",
    "frozen_matrix",
    "frozen_rows",
    "frozen_vector",
    "integer",
    "noise_level_um",
    "point_mm",
    "positive_int",
    "read_only",
    "unit_vector",
    "vector3",
]


def check_fields(
    obj: object, **checks: Callable[..., Any] | tuple[Callable[..., Any], str]
) -> None:
    """Check fields of the frozen dataclass `obj` and store the checked values.

    For `__post_init__`: each keyword is a field, its value a check called as
    ``check(value, name=name)`` (the functions of this module, or a `functools.partial`
    of them) whose result replaces the field; ``(check, name)`` names the field
    differently in messages. Fields are checked in the order given.
    """
    for field, spec in checks.items():
        check, name = spec if isinstance(spec, tuple) else (spec, field)
        object.__setattr__(obj, field, check(getattr(obj, field), name=name))


def float_triple(values: Iterable[SupportsFloat]) -> tuple[float, float, float]:
    """`tuple(float(v) for v in values)`, typed as the 3-tuple it is for 3 values (no checks)."""
    return cast("tuple[float, float, float]", tuple(float(v) for v in values))


def read_only(value: ArrayLike) -> np.ndarray:
    """A read-only float copy of `value` (for results; no checks)."""
    arr = np.array(value, dtype=float)
    arr.setflags(write=False)
    return arr


def frozen_vector(value: ArrayLike, size: int, name: str) -> np.ndarray:
    """A read-only float vector of the given size; InputError naming `name` otherwise."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected {size} numbers, got {shorten(repr(value))}") from exc
    if arr.shape != (size,):
        raise InputError(f"{name}: expected {size} numbers, got {arr.size}")
    # Short vectors (readings, configurations: checked per solve) through Python's
    # math.isfinite, about a tenth of the cost of np.all(np.isfinite(.)) up to a dozen
    # values (0.7 of it at 32 values).
    finite = all(map(math.isfinite, arr.tolist())) if size <= 16 else np.isfinite(arr).all()
    if not finite:
        raise InputError(f"{name}: expected finite numbers, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def bounded_vector(
    value: ArrayLike, size: int, name: str, low: float, unit: str, strict: bool = False
) -> np.ndarray:
    """A read-only float vector (see frozen_vector) whose values are ≥ `low` (> if `strict`)
    [`unit`, named in the message]."""
    arr = frozen_vector(value, size, name)
    if np.any(arr < low) or (strict and np.any(arr == low)):
        sign = ">" if strict else ">="
        raise InputError(f"{name}: expected values {sign} {low:g} {unit}, got {arr.tolist()}")
    return arr


def vector3(value: ArrayLike, name: str) -> np.ndarray:
    """A read-only float 3-vector (frozen_vector of size 3)."""
    return frozen_vector(value, 3, name)


def frozen_matrix(value: ArrayLike, shape: tuple[int, int], name: str) -> np.ndarray:
    """A read-only float matrix of the given shape; InputError naming `name` otherwise."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a {shape[0]}x{shape[1]} matrix") from exc
    if arr.shape != shape:
        raise InputError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite numbers")
    arr.setflags(write=False)
    return arr


def frozen_rows(value: ArrayLike, name: str) -> np.ndarray:
    """A read-only float [n x 3] array, n ≥ 1 (readings or points [mm])."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(
            f"{name}: expected an [n x 3] array of numbers, got {shorten(repr(value))}"
        ) from None
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise InputError(f"{name}: expected an [n x 3] array with n >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite numbers")
    arr.setflags(write=False)
    return arr


def finite_float(value: Any, name: str) -> float:
    """A finite float; InputError naming `name` otherwise."""
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a number, got {shorten(repr(value))}") from exc
    if not math.isfinite(out):
        raise InputError(f"{name}: expected a finite number, got {out}")
    return out


def unit_vector(value: ArrayLike, name: str, tol: float = 1e-6) -> np.ndarray:
    """A read-only unit 3-vector; rejects vectors whose norm is not 1 within `tol`."""
    arr = np.array(frozen_vector(value, 3, name))
    norm = float(np.linalg.norm(arr))
    if abs(norm - 1.0) > tol:
        raise InputError(f"{name}: expected a unit vector, got norm {norm:.9g}")
    if abs(norm - 1.0) > 4 * np.finfo(float).eps:
        arr = arr / norm
    arr.setflags(write=False)
    return arr


def _is_int(value: Any, minimum: int) -> bool:
    return bool(
        not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= minimum
    )


def integer(value: Any, name: str, minimum: int = 1) -> int:
    """An integer ≥ `minimum` (bool refused)."""
    if not _is_int(value, minimum):
        raise InputError(f"{name}: expected an integer >= {minimum}, got {shorten(repr(value))}")
    return int(value)


def positive_int(value: Any, name: str) -> int:
    """An integer ≥ 1 (bool refused)."""
    if not _is_int(value, 1):
        raise InputError(f"{name}: expected a positive integer, got {shorten(repr(value))}")
    return int(value)


def noise_level_um(value: Any, name: str = "noise_um") -> float:
    """A finite noise level ≥ 0 [µm]."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number of µm, got {shorten(repr(value))}") from None
    if not math.isfinite(out) or out < 0:
        raise InputError(
            f"{name}: expected a finite noise level >= 0 µm, got {shorten(repr(value))}"
        )
    return out


def bounded_float(value: Any, name: str, low: float, strict: bool = False) -> float:
    """A finite float ≥ `low` (> `low` if `strict`)."""
    try:
        out = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {shorten(repr(value))}") from None
    if not math.isfinite(out) or out < low or (strict and out == low):
        sign = ">" if strict else ">="
        raise InputError(
            f"{name}: expected a finite number {sign} {low:g}, got {shorten(repr(value))}"
        )
    return out


def point_mm(value: ArrayLike, name: str) -> np.ndarray:
    """A read-only point x, y, z of 3 finite numbers [mm]."""
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(
            f"{name}: expected 3 numbers x,y,z in mm, got {shorten(repr(value))}"
        ) from None
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(
            f"{name}: expected 3 finite numbers x,y,z in mm, got {shorten(repr(value))}"
        )
    arr.setflags(write=False)
    return arr
