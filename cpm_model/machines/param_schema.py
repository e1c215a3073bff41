"""The parameter files' schema (`cpm_model.machines.param_files` module docstring): strict
pydantic models of the ``reduced`` and ``plane`` objects, each key's type, range and
unit (mm, deg, dimensionless scale) declared beside it. The machine record is checked by
`cpm_model.machines.machine_file.MachineSpec.check_record`, the geometry (unit, independent
directions) by `cpm_model.kinematics.params`, plausibility by `cpm_model.machines.plausibility`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import Field

from cpm_model.core.schema import Strict, Vector

__all__ = ["Gamma", "PlaneFile", "PlaneLimb", "ReducedFile", "Theta"]

Gamma = Annotated[float, Field(gt=-90.0, lt=90.0)]
"""A revolute axis's tilt from its prismatic axis [deg]."""

Theta = Annotated[float, Field(gt=-45.0, lt=45.0)]
"""A rotation of the reduced model's frame [deg]."""


class _ParamFile(Strict):
    report: dict[str, Any] | None = Field(default=None, description="a calibration report")
    machine: Any = None  # the machine record: MachineSpec.check_record


class ReducedFile(_ParamFile):
    """A ``reduced`` parameter file (d0_mm absent: the machine's d̄0)."""

    model: Literal["reduced"]
    gamma_deg: Vector(Gamma, 3, "3 numbers in deg")
    theta_deg: Vector(Theta, 3, "3 numbers in deg")
    dq_mm: Vector(float, 3, "3 numbers in mm") = [0.0, 0.0, 0.0]
    dl_mm: float = 0.0
    d0_mm: Vector(float, 3, "3 numbers in mm") | None = None
    scale: Vector(float, 3, "3 reading scales k_i") = [1.0, 1.0, 1.0]


class PlaneLimb(Strict):
    """One limb of a ``plane`` file: unit normal u, tilt, plane offset."""

    u: Vector(float, 3, "a unit vector (3 numbers)")
    gamma_deg: Gamma
    n_mm: float


class PlaneFile(_ParamFile):
    """A ``plane`` parameter file (d0_mm absent: the machine's d̄0)."""

    model: Literal["plane"]
    limbs: Annotated[list[PlaneLimb], Field(min_length=3, max_length=3)] = Field(
        description="a list of 3 limb objects"
    )
    d0_mm: Vector(float, 3, "3 numbers in mm") | None = None
