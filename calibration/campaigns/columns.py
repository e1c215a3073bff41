"""The optional time and temperature columns of a campaign CSV.

After the required columns (``d1_mm,d2_mm,d3_mm,length_mm`` or
``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm``) a campaign file may carry, by name, in any
order, any subset of:

- ``t_s``: time since the start of the campaign [s], non-decreasing down the file;
- ``temp_C``: one machine temperature [°C] for all three axes, or
  ``temp1_C,temp2_C,temp3_C``: the temperature of each axis's scale [°C] (all three
  or none, and not together with ``temp_C``);
- ``bar_temp_C`` (ball-bar files only): the bar's temperature [°C].

A temperature below absolute zero (−273.15 °C) is refused; one outside
``PLAUSIBLE_TEMP_C`` (0–50 °C, a workshop) is possible but implausible and is flagged
(`temperature_findings`). The writers write the columns present in this fixed order:
``t_s, temp_C, temp1_C, temp2_C, temp3_C, bar_temp_C``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import shorten
from cpm_model.core.validation import read_only
from cpm_model.machines.plausibility import Finding

__all__ = [
    "ABSOLUTE_ZERO_C",
    "AXIS_TEMP_COLUMNS",
    "BALLBAR_OPTIONAL_COLUMNS",
    "PLAUSIBLE_TEMP_C",
    "POSITION_OPTIONAL_COLUMNS",
    "checked_temperatures",
    "checked_times",
    "column_values",
    "optional_columns",
    "temperature_findings",
]

ABSOLUTE_ZERO_C = -273.15
"""Absolute zero [°C]: a temperature below it is refused."""

PLAUSIBLE_TEMP_C = (0.0, 50.0)
"""Temperatures outside this range [°C] are flagged as implausible for a workshop."""

AXIS_TEMP_COLUMNS = ("temp1_C", "temp2_C", "temp3_C")
"""Per-axis scale temperatures [°C], actuator order."""

BALLBAR_OPTIONAL_COLUMNS = ("t_s", "temp_C", *AXIS_TEMP_COLUMNS, "bar_temp_C")
"""Optional columns of a ball-bar file, in the order the writer writes them."""

POSITION_OPTIONAL_COLUMNS = ("t_s", "temp_C", *AXIS_TEMP_COLUMNS)
"""Optional columns of a position file, in the order the writer writes them."""


def optional_columns(
    path: Path, cells: list[str], required: tuple[str, ...], allowed: tuple[str, ...], at: int
) -> tuple[str, ...]:
    """The optional column names after `required` in the header `cells` (line `at`);
    InputError for an unknown or repeated name, an incomplete per-axis set, or
    ``temp_C`` beside the per-axis columns. Only called when the required part matches."""
    extra = tuple(cells[len(required) :])
    for k, name in enumerate(extra):
        column = len(required) + k + 1
        if name not in allowed:
            raise InputError(
                f"{path}: line {at}: column {column} {shorten(repr(name))} is not a campaign "
                f"column; expected optional columns among {','.join(allowed)}"
            )
        if name in extra[:k]:
            raise InputError(f"{path}: line {at}: column {column} {name!r} appears twice")
    axes = [c for c in AXIS_TEMP_COLUMNS if c in extra]
    if axes and len(axes) != 3:
        missing = ",".join(c for c in AXIS_TEMP_COLUMNS if c not in extra)
        raise InputError(
            f"{path}: line {at}: per-axis temperatures need all of {','.join(AXIS_TEMP_COLUMNS)}; "
            f"missing {missing}"
        )
    if axes and "temp_C" in extra:
        raise InputError(
            f"{path}: line {at}: both temp_C and {','.join(AXIS_TEMP_COLUMNS)}; expected one "
            "machine temperature or one per axis, not both"
        )
    return extra


def column_values(
    path: str | Path, columns: tuple[str, ...], data: np.ndarray, lines: Callable[[], Sequence[int]]
) -> dict[str, np.ndarray]:
    """The optional columns of the parsed rows `data` [n x len(columns)] as the
    measurement fields (t_s, temp_C, axis_temp_C, bar_temp_C; absent ones omitted),
    each checked with the file's line numbers `lines` (a callable giving them)."""
    out = {}
    for name in columns:
        if name in BALLBAR_OPTIONAL_COLUMNS and name not in AXIS_TEMP_COLUMNS:
            values = data[:, columns.index(name)]
            if name == "t_s":
                _check_times(values, lambda j: f"{path}: line {lines()[j]}: column t_s")
            else:
                _check_absolute(values, lambda j, n=name: f"{path}: line {lines()[j]}: column {n}")
            out[name] = values
    if AXIS_TEMP_COLUMNS[0] in columns:
        axis = np.column_stack([data[:, columns.index(c)] for c in AXIS_TEMP_COLUMNS])
        for i, name in enumerate(AXIS_TEMP_COLUMNS):
            _check_absolute(axis[:, i], lambda j, n=name: f"{path}: line {lines()[j]}: column {n}")
        out["axis_temp_C"] = axis
    return out


def _check_times(t_s: np.ndarray, where: Callable[..., str]) -> None:
    back = np.flatnonzero(np.diff(t_s) < 0)
    if back.size:
        j = int(back[0]) + 1
        raise InputError(
            f"{where(j)}: {t_s[j]:.6g} s is before the previous row's {t_s[j - 1]:.6g} s; "
            "expected time since the start, non-decreasing"
        )


def _check_absolute(temp_C: np.ndarray, where: Callable[..., str]) -> None:
    below = np.flatnonzero(temp_C < ABSOLUTE_ZERO_C)
    if below.size:
        j = int(below[0])
        raise InputError(
            f"{where(j)}: {temp_C[j]:.6g} C is below absolute zero ({ABSOLUTE_ZERO_C} C); "
            "expected a temperature in degrees Celsius"
        )


def _vector(value: ArrayLike, name: str, n: int, width: int | None = None) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected numbers, got {shorten(repr(value))}") from None
    shape = (n,) if width is None else (n, width)
    if arr.shape != shape:
        raise InputError(f"{name}: expected shape {shape} (one row a pose), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite numbers")
    return arr


def checked_times(value: ArrayLike | None, name: str, n: int) -> np.ndarray | None:
    """None, or a read-only [n] non-decreasing time since the start [s]."""
    if value is None:
        return None
    t_s = _vector(value, name, n)
    _check_times(t_s, lambda j: f"{name}[{j}]")
    return read_only(t_s)


def checked_temperatures(
    value: ArrayLike | None, name: str, n: int, width: int | None = None
) -> np.ndarray | None:
    """None, or read-only temperatures [°C] of shape [n] (width None) or [n x width],
    none below absolute zero."""
    if value is None:
        return None
    temp = _vector(value, name, n, width)
    columns = temp.reshape(n, -1)
    for i in range(columns.shape[1]):
        _check_absolute(
            columns[:, i], lambda j, i=i: f"{name}[{j}]" + ("" if width is None else f"[{i}]")
        )
    return read_only(temp)


def temperature_findings(meas: object) -> list[Finding]:
    """Implausible (flagged, not refused) temperatures of a campaign: outside
    PLAUSIBLE_TEMP_C; one finding per column, naming its first such data row (1 = the
    first row after the header)."""
    lo, hi = PLAUSIBLE_TEMP_C
    columns = []
    temp, axis, bar = (getattr(meas, n, None) for n in ("temp_C", "axis_temp_C", "bar_temp_C"))
    if temp is not None:
        columns.append(("temp_C", temp))
    if axis is not None:
        columns += [(c, axis[:, i]) for i, c in enumerate(AXIS_TEMP_COLUMNS)]
    if bar is not None:
        columns.append(("bar_temp_C", bar))
    out = []
    for name, values in columns:
        bad = np.flatnonzero((values < lo) | (values > hi))
        if bad.size:
            j = int(bad[0])
            out.append(
                Finding(
                    name,
                    f"{bad.size} rows outside {lo:g}-{hi:g} C (first: data row {j + 1}, "
                    f"{values[j]:.6g} C)",
                    False,
                )
            )
    return out
