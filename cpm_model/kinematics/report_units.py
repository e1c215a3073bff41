"""The fit variables in report units, defined once for every report.

A ball-bar or position fit works in fit units (`cpm_model.kinematics.fit_layout`): the
per-axis variables (s_i or e_i, dimensionless), θ [rad], δq and δl [mm]. Reports
write them in ppm, degrees and micrometres.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import CpmError
from cpm_model.kinematics.fit_layout import LAYOUTS

__all__ = ["report_rows", "report_unit"]

_AXIS_VARIABLES = frozenset(n for layout in LAYOUTS.values() for n in layout.axis_names)
"""The per-axis fit variables of the fit models (s1..3, e1..3)."""


def report_unit(name: str) -> tuple[str, float]:
    """(unit, factor from fit units) of the fit variable `name` in reports: the per-axis
    variables in ppm, θ in deg, δq and δl in µm; CpmError for another name."""
    if name in ("theta_x", "theta_y", "theta_z"):
        return "deg", math.degrees(1.0)
    if name in ("dq_x", "dq_y", "dq_z", "dl"):
        return "um", 1e3
    if name in _AXIS_VARIABLES:
        return "ppm", 1e6
    raise CpmError(f"report units: {name!r} is not a fit variable")


def report_rows(
    names: Sequence[str], label: str, columns: Mapping[str, ArrayLike | None]
) -> list[dict[str, Any]]:
    """One dict a fit variable, in `names` order: {label: name, "unit": its report unit,
    column: value [p] in that unit for each column} (a column given as None is None)."""
    arrays = {key: None if v is None else np.asarray(v, dtype=float) for key, v in columns.items()}
    rows = []
    for k, name in enumerate(names):
        unit, factor = report_unit(name)
        row: dict[str, Any] = {label: name, "unit": unit}
        for key, values in arrays.items():
            row[key] = None if values is None else float(values[k] * factor)
        rows.append(row)
    return rows
