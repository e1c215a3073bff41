"""The ``[stiffness]`` table's schema (`cpm_model.machines.stiffness` module docstring): strict
pydantic models whose fields declare each value's type, range and unit.

Which keys go together (E_GPa with material_source, the keys of each section shape,
``from_machine`` with only ``poisson``, a source with the guide values) is checked by
the models' validators. What needs the library's tables (a material name of
`cpm_model.machines.stiffness.MATERIALS`, joint patterns that match a revolute joint) and
``from_machine`` (it needs the machine) are checked by
`cpm_model.machines.stiffness.parse_stiffness`.
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import AfterValidator, Field, model_validator

from cpm_model.core.schema import KeyError_, Strict, Vector

__all__ = ["BearingNmPerRad", "GuidesTable", "LinksTable", "StiffnessTable"]

_MIN_WALL_MM = 1.0e-3
_SIZE_MM = Field(ge=1.0e-3, lt=1.0e5)


def _wall(value: float) -> float:
    if 0.0 < value < _MIN_WALL_MM:
        raise ValueError(f"expected 0 (a solid section) or >= {_MIN_WALL_MM:g} mm, got {value!r}")
    return value


BearingNmPerRad = Annotated[float, Field(ge=1.0e-3, lt=1.0e10)]
"""An angular stiffness of a bearing or a guide [N·m/rad]."""


class LinksTable(Strict):
    """``[stiffness.links]``: beam bending and torsion of the links."""

    from_machine: bool = False
    material: str | None = None
    E_GPa: Annotated[float, Field(ge=1.0e-3, lt=1.0e4)] | None = None  # noqa: N815
    poisson: Annotated[float, Field(ge=0.0, lt=0.5)] | None = None
    material_source: str | None = None
    shape: Literal["round", "rectangular"] | None = None
    diameter_mm: Annotated[float, _SIZE_MM] | None = None
    width_mm: Annotated[float, _SIZE_MM] | None = None
    depth_mm: Annotated[float, _SIZE_MM] | None = None
    wall_mm: Annotated[float, Field(ge=0.0, lt=1.0e5), AfterValidator(_wall)] = 0.0

    @model_validator(mode="after")
    def _together(self):
        given = self.model_fields_set
        if self.from_machine:
            extra = sorted(given - {"from_machine", "poisson"})
            if extra:
                raise KeyError_(
                    "from_machine", f"expected only poisson besides from_machine, got {extra}"
                )
            return self
        if self.E_GPa is not None and not (self.material_source or "").strip():
            raise KeyError_("material_source", "expected where E_GPa and poisson come from")
        if self.shape is None:
            raise KeyError_("shape", "expected 'round' or 'rectangular', got nothing")
        needed = ("diameter_mm",) if self.shape == "round" else ("width_mm", "depth_mm")
        missing = [key for key in needed if getattr(self, key) is None]
        if missing:
            raise KeyError_(missing[0], f"expected it for a {self.shape} section")
        return self


class GuidesTable(Strict):
    """``[stiffness.guides]``: the actuators' axial and the carriages' angular stiffness."""

    actuator_N_per_um: Annotated[float, Field(ge=1.0e-6, lt=1.0e6)] | None = None  # noqa: N815
    guide_Nm_per_rad: BearingNmPerRad | None = None  # noqa: N815
    source: str | None = None

    @model_validator(mode="after")
    def _source(self):
        if self.model_fields_set and not (self.source or "").strip():
            raise KeyError_("source", "expected where the guide and actuator values come from")
        return self


class StiffnessTable(Strict):
    """The ``[stiffness]`` table of an error-model or machine file."""

    bearing_Nm_per_rad: BearingNmPerRad  # noqa: N815
    bearing_source: Annotated[
        str, Field(min_length=1, description="a string: where the bearing value comes from")
    ]
    bearing_factors: dict[str, Annotated[float, Field(ge=1.0e-6, lt=1.0e6)]] = Field(
        default_factory=dict, description="a table: joint pattern = factor"
    )
    stress_free_mm: Vector(Annotated[float, Field(gt=-1.0e5, lt=1.0e5)], 3, "3 readings in mm") = [
        0.0,
        0.0,
        0.0,
    ]
    links: LinksTable | None = None
    guides: GuidesTable | None = None
