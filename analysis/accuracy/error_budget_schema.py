"""The error-budget file's schema (`analysis.accuracy.error_budget` module docstring): a strict
pydantic model whose fields declare each value's type, range and unit (in the key
names). A key not given keeps `analysis.accuracy.error_budget.ErrorBudget`'s default.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from cpm_model.core.schema import Strict, Vector
from cpm_model.machines.plausibility import MAX_NOISE_UM

__all__ = ["ErrorBudgetFile", "Signed", "Um"]

Um = Annotated[float, Field(ge=0.0, le=MAX_NOISE_UM)]
"""An error of the machine or the instrument, 0 to `MAX_NOISE_UM` [µm]."""

Signed = Annotated[float, Field(ge=-1.0e3, le=1.0e3)]
"""An expansion coefficient [ppm/K] or a temperature drift [K], |value| <= 1000."""


class ErrorBudgetFile(Strict):
    """An error-budget file: per axis X, Y, Z (3 numbers) unless scalar."""

    backlash_um: Vector(Um, 3, "3 numbers in um") = [0.0, 0.0, 0.0]
    periodic_amplitude_um: Vector(Um, 3, "3 numbers in um") = [0.0, 0.0, 0.0]
    periodic_pitch_mm: Vector(
        Annotated[float, Field(gt=0.0, le=1.0e5)], 3, "3 screw leads > 0 mm"
    ) = [10.0, 10.0, 10.0]
    straightness_um: Vector(Um, 3, "3 numbers in um") = [0.0, 0.0, 0.0]
    thermal_ppm_per_K: Vector(Signed, 3, "3 numbers in ppm/K") = [0.0, 0.0, 0.0]  # noqa: N815
    thermal_delta_K: Signed = 0.0  # noqa: N815
    noise_um: Um | None = None
    approach: Literal["direct", "unidirectional"] = "direct"
