"""Command-line value types shared by the `cpm` commands (argparse `type=` callables).

Each raises `argparse.ArgumentTypeError` with "expected …, got '…'", which the CLI
turns into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

__all__ = [
    "MIN_RADIUS_MM",
    "center_mm",
    "finite_float",
    "float_list",
    "monte_carlo_runs",
    "noise_um",
    "nonnegative_float",
    "positive_float",
    "positive_int",
    "radii_mm",
    "seed",
]

MIN_RADIUS_MM = 10.0
"""Smallest accepted ball-bar radius: shorter values suggest metres [mm]."""


def _fail(what: str, text: str):
    return argparse.ArgumentTypeError(f"expected {what}, got {text!r}")


def float_list(text: str, count: int | None, what: str) -> list[float]:
    """Comma-separated finite numbers (exactly `count` of them unless None)."""
    try:
        values = [float(t.strip()) for t in text.split(",")]
    except ValueError:
        raise _fail(what, text) from None
    if (count is not None and len(values) != count) or not all(map(math.isfinite, values)):
        raise _fail(what, text)
    return values


def center_mm(text: str) -> list[float]:
    """A point X,Y,Z [mm]."""
    return float_list(text, 3, "three comma-separated numbers X,Y,Z in mm")


def radii_mm(text: str) -> list[float]:
    """Comma-separated ball-bar radii ≥ MIN_RADIUS_MM [mm]."""
    values = float_list(text, None, "comma-separated radii in mm, e.g. 100,150")
    if any(v <= 0 for v in values):
        raise _fail("positive radii in mm", text)
    if any(v < MIN_RADIUS_MM for v in values):
        raise _fail(
            f"finite hemisphere radii >= {MIN_RADIUS_MM:g} mm (millimetres, not metres)", text
        )
    return values


def _number(text: str, what: str, ok: Callable[[float], bool]) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _fail(what, text) from None
    if not math.isfinite(value) or not ok(value):
        raise _fail(what, text)
    return value


def finite_float(text: str) -> float:
    """Any finite number."""
    return _number(text, "a finite number", lambda v: True)


def nonnegative_float(what: str) -> Callable[[str], float]:
    """A type for finite numbers ≥ 0, e.g. nonnegative_float("a noise level >= 0 µm")."""
    return lambda text: _number(text, what, lambda v: v >= 0)


def positive_float(what: str) -> Callable[[str], float]:
    """A type for finite numbers > 0, e.g. positive_float("a tolerance > 0 mm")."""
    return lambda text: _number(text, what, lambda v: v > 0)


def positive_int(text: str) -> int:
    """An integer ≥ 1."""
    try:
        value = int(text)
    except ValueError:
        raise _fail("a positive integer", text) from None
    if value < 1:
        raise _fail("a positive integer", text)
    return value


def seed(text: str) -> int:
    """A random seed, an integer ≥ 0."""
    try:
        value = int(text)
    except ValueError:
        raise _fail("an integer >= 0", text) from None
    if value < 0:
        raise _fail("an integer >= 0", text)
    return value


noise_um = nonnegative_float("a finite noise level >= 0 µm")
"""A noise level ≥ 0 [µm]."""


def monte_carlo_runs(text: str) -> int:
    """A number of Monte Carlo runs, at least 2."""
    value = positive_int(text)
    if value < 2:
        raise _fail("at least 2 runs", text)
    return value
