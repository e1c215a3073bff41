"""The machine file's schema (`cpm_model.machines.machine_file` module docstring): one strict
pydantic model per table, each key's type, range, unit and cap declared beside it.

`MachineFile.model_validate` of a parsed file refuses wrong types (``"5e4"``, ``true``
for a number), values out of range, unknown keys and missing keys; `cpm_model.core.schema`
renders the refusal as one line. Checks across several keys that need the assembled
chain (independent revolute axes, limbs that close at the home reading) stay in
`cpm_model.machines.machine_file.MachineSpec`; the ``[stiffness]`` table is checked by
`cpm_model.machines.stiffness.parse_stiffness` (it needs the machine for ``from_machine``).
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import AfterValidator, Field, model_validator

from cpm_model.core.file_limits import (
    AXIS_TOLERANCE,
    DEFAULT_POSES,
    MAX_ALPHA_PPM_PER_K,
    MAX_BAR_LENGTHS,
    MAX_DENSITY_KG_M3,
    MAX_GRAVITY_M_S2,
    MAX_MM,
    MAX_NAME_CHARS,
    MAX_PAYLOAD_KG,
    MAX_POSES,
    MAX_YOUNGS_MODULUS_GPA,
    QC10_ACCURACY_UM,
    QC10_RANGE_MM,
)
from cpm_model.core.schema import KeyError_, Strict, Vector
from cpm_model.machines.plausibility import MAX_NOISE_UM

__all__ = [
    "Alpha",
    "Axis",
    "BallbarTable",
    "GravityTable",
    "LimbTable",
    "MachineFile",
    "MaterialTable",
    "Mm",
    "PayloadTable",
    "PositiveMm",
    "SectionsTable",
    "Source",
    "ThermalTable",
]

_MIN_COS_GAMMA = 0.5  # revolute axis within 60 deg of the prismatic axis


def _unit(vec: list[float]) -> list[float]:
    norm = math.sqrt(sum(v * v for v in vec))
    if abs(norm - 1.0) > AXIS_TOLERANCE:
        raise ValueError(
            f"expected a unit vector (norm 1 ± {AXIS_TOLERANCE:g}), got norm {norm:.9g}"
        )
    return vec


def _elbow(value: int) -> int:
    if value not in (1, -1):
        raise ValueError(f"expected 1 or -1, got {value}")
    return value


def _one_line(text: str) -> str:
    if "\n" in text or not text.strip():
        raise ValueError(f"expected a one-line non-empty string, got {text[:60]!r}")
    return text


def _no_newline(text: str) -> str:
    if "\n" in text:
        raise ValueError("expected a one-line string")
    return text


Mm = Annotated[float, Field(gt=-MAX_MM, lt=MAX_MM)]
PositiveMm = Annotated[float, Field(gt=0.0, lt=MAX_MM)]
Axis = Annotated[Vector(float, 3, "a unit vector (3 numbers)"), AfterValidator(_unit)]
Alpha = Annotated[float, Field(gt=-MAX_ALPHA_PPM_PER_K, lt=MAX_ALPHA_PPM_PER_K)]
Source = Annotated[
    str,
    Field(max_length=MAX_NAME_CHARS, description="a string: where the values come from"),
    AfterValidator(_one_line),
]


class LimbTable(Strict):
    """One ``[[limb]]`` table (base frame [mm], unit axes)."""

    rail_point_mm: Vector(Mm, 3, "3 numbers in mm")
    prismatic_axis: Axis
    revolute_axis: Axis
    carriage_mm: Vector(Mm, 3, "3 numbers in mm")
    link_lengths_mm: Vector(PositiveMm, 2, "2 lengths > 0 mm")
    attach_mm: Vector(Mm, 3, "3 numbers in mm")
    elbow: Annotated[int, Field(description="1 or -1"), AfterValidator(_elbow)] = 1
    axial_offsets_mm: Vector(Mm, 2, "2 offsets in mm") = [0.0, 0.0]
    d0_error_mm: Mm = 0.0

    @model_validator(mode="after")
    def _axes(self):
        cos_gamma = sum(a * b for a, b in zip(self.prismatic_axis, self.revolute_axis, strict=True))
        if cos_gamma < _MIN_COS_GAMMA:
            angle = math.degrees(math.acos(max(-1.0, min(1.0, cos_gamma))))
            raise KeyError_(
                "revolute_axis", f"expected within 60 deg of prismatic_axis, got {angle:.6g} deg"
            )
        return self


class BallbarTable(Strict):
    """``[ballbar]``: the instrument and its set-up."""

    pivot_mm: Vector(Mm, 3, "3 numbers in mm")
    lengths_mm: Annotated[
        list[PositiveMm],
        Field(
            min_length=1,
            max_length=MAX_BAR_LENGTHS,
            description=f"1 to {MAX_BAR_LENGTHS} bar lengths > 0 mm",
        ),
    ]
    range_mm: PositiveMm = QC10_RANGE_MM
    accuracy_um: Annotated[float, Field(gt=0.0, le=MAX_NOISE_UM)] = QC10_ACCURACY_UM
    poses: Annotated[int, Field(ge=1, le=MAX_POSES)] = DEFAULT_POSES
    bar_alpha_ppm_per_K: Alpha | None = None
    bar_alpha_source: Source | None = None

    @model_validator(mode="after")
    def _consistent(self):
        if (self.bar_alpha_ppm_per_K is None) != (self.bar_alpha_source is None):
            raise KeyError_(
                "bar_alpha_ppm_per_K",
                "expected it with bar_alpha_source (the value and where it comes from) or neither",
            )
        if self.poses < len(self.lengths_mm):
            raise KeyError_(
                "poses",
                f"expected at least one pose per bar length ({len(self.lengths_mm)}), "
                f"got {self.poses}",
            )
        return self


class ThermalTable(Strict):
    """``[thermal]``: expansion of each axis's scale [ppm/K] and its source."""

    scale_alpha_ppm_per_K: Vector(Alpha, 3, "3 expansion coefficients in ppm/K")
    source: Source


class MaterialTable(Strict):
    """``[material]`` of links and platform (a key not given: `ASSUMED_MATERIAL`'s)."""

    density_kg_m3: Annotated[float, Field(gt=0.0, lt=MAX_DENSITY_KG_M3)] | None = None
    youngs_modulus_gpa: Annotated[float, Field(gt=0.0, lt=MAX_YOUNGS_MODULUS_GPA)] | None = None


class SectionsTable(Strict):
    """``[sections]`` (a key not given: `ASSUMED_SECTIONS`'s; the wall within the
    diameter is checked by `cpm_model.machines.machine_file.SectionSpec`)."""

    link_outer_diameter_mm: PositiveMm | None = None
    link_wall_mm: PositiveMm | None = None
    platform_thickness_mm: PositiveMm | None = None


class PayloadTable(Strict):
    """``[payload]``: mass [kg], centre of mass in the platform frame [mm], what it is."""

    mass_kg: Annotated[
        float, Field(ge=0.0, lt=MAX_PAYLOAD_KG, description="the payload mass in kg")
    ]
    com_mm: Vector(Mm, 3, "3 numbers in mm") = [0.0, 0.0, 0.0]
    source: Annotated[str, Field(max_length=MAX_NAME_CHARS), AfterValidator(_no_newline)] = ""


class GravityTable(Strict):
    """``[gravity]``: the gravity vector, base frame [m/s²]."""

    vector_m_s2: Vector(float, 3, "3 numbers in m/s^2, base frame")

    @model_validator(mode="after")
    def _size(self):
        size = math.sqrt(sum(v * v for v in self.vector_m_s2))
        if size >= MAX_GRAVITY_M_S2:
            raise KeyError_(
                "vector_m_s2", f"expected |g| < {MAX_GRAVITY_M_S2:g} m/s^2, got {size:.6g}"
            )
        return self


class MachineFile(Strict):
    """A machine file (`cpm_model.machines.machine_file` module docstring)."""

    one_based = frozenset({"limb"})

    name: Annotated[
        str,
        Field(max_length=MAX_NAME_CHARS, description="a one-line non-empty string"),
        AfterValidator(_one_line),
    ]
    strokes_mm: Vector(PositiveMm, 3, "3 strokes > 0 mm")
    d0_mm: Vector(Mm, 3, "3 offsets in mm")
    limb: Annotated[list[LimbTable], Field(min_length=3, max_length=3)] = Field(
        description="three [[limb]] tables"
    )
    ballbar: BallbarTable | None = None
    material: MaterialTable | None = None
    sections: SectionsTable | None = None
    payload: PayloadTable | None = None
    gravity: GravityTable | None = None
    stiffness: dict[str, Any] | None = Field(
        default=None, description="the [stiffness] table (cpm_model.machines.stiffness)"
    )
    thermal: ThermalTable | None = None
