"""Machine files: a 3-PRRR CPM stated in TOML (base frame, millimetres, unit vectors).

A machine file holds what `cpm_model.machines.builtin` holds as Python constants for the
embedded default: strokes, nominal offsets d̄0, the three limbs (rail, axes,
carriage, links, attachment point, elbow side), the ball-bar set-up, and the
material and sections of the links for inertia and stiffness. `load_machine`
reads a file and validates it with its schema (`cpm_model.machines.machine_schema`; the
chain's assembly by `MachineSpec`); every error is one line naming the file and the key
path, e.g. ``machine.toml: limb[2].prismatic_axis: expected a unit vector (norm
1 ± 1e-09), got norm 1.2``. Limbs are numbered 1, 2, 3 in actuator order:
``limb[1]`` is the first ``[[limb]]`` table. `default_machine_toml` writes the
embedded default with comments; parsed back it gives exactly
`cpm_model.machines.builtin.default_designs()`. Example machines that differ from the
prototype ship with cpm as package data: `example_machine_names`,
`example_machine_path` (a path to pass as ``--machine``) and `load_example_machine`.

Schema (keys, units; defaults in brackets, keys without a default are required):

- ``name`` (string), ``strokes_mm`` (3 numbers > 0: readings d_i lie in
  [0, Δd_i]), ``d0_mm`` (3 numbers: the nominal model is p = d + d̄0).
- ``[[limb]]`` x3: ``rail_point_mm``, ``prismatic_axis`` (unit u_i1),
  ``revolute_axis`` (unit u_i2, within 60 deg of u_i1), ``carriage_mm``,
  ``link_lengths_mm`` (2 numbers > 0), ``attach_mm`` (P → B_i), ``elbow``
  (1 or -1) [1], ``axial_offsets_mm`` (2 numbers) [0, 0], ``d0_error_mm`` [0].
- ``[ballbar]`` [`derived_ballbar`: the pivot at the platform point of the
  mid-stroke reading, lengths 1/3 and 1/2 of the smallest stroke]: ``pivot_mm``,
  ``lengths_mm`` (numbers > 0), ``range_mm`` (> 0, measuring range ± about each
  length) [1.0, QC10 class], ``accuracy_um`` (> 0) [0.5, QC10], ``poses``
  (integer >= 1) [32], ``bar_alpha_ppm_per_K`` (the bar's thermal expansion
  coefficient [ppm/K]) with ``bar_alpha_source`` (where the value comes from, a
  string; required with it) [absent: the bar's length is not compensated].
- ``[thermal]`` [absent: no thermal model]: ``scale_alpha_ppm_per_K`` (3 numbers: the
  expansion coefficient of each axis's scale or screw [ppm/K]) and ``source`` (a
  string: where the values come from). The reference temperature is
  `REFERENCE_TEMP_C` (20 °C).
- ``[material]`` [aluminium, assumed]: ``density_kg_m3`` [2700],
  ``youngs_modulus_gpa`` [69].
- ``[sections]`` [assumed]: ``link_outer_diameter_mm`` [30], ``link_wall_mm``
  (<= half the diameter: solid) [3], ``platform_thickness_mm`` [20].
- ``[payload]`` [none]: ``mass_kg`` (>= 0, below `MAX_PAYLOAD_KG`), ``com_mm`` (its
  centre of mass in the platform frame: origin at the platform point P, axes
  parallel to the base frame) [0, 0, 0], ``source`` (what it is) [""].
- ``[gravity]`` [standard gravity along −Z of the base frame]: ``vector_m_s2``
  (3 numbers, base frame, |g| below `MAX_GRAVITY_M_S2`): a machine mounted on a
  wall or upside down states its own.
- ``[stiffness]`` [none: the machine is rigid]: the compliant chain, the table of
  the error-model files (`cpm_model.joint_errors.compliance` module docstring:
  ``bearing_Nm_per_rad`` and ``bearing_source`` required, ``[stiffness.links]``
  with ``from_machine = true`` for this file's material and sections, optional
  ``[stiffness.guides]``); with it, gravity and the payload deflect the machine
  (`cpm_model.machines.loads`).

These defaults belong to the file format (`QC10_RANGE_MM`, `ASSUMED_MATERIAL`, …);
the dataclasses themselves have none.

Magnitudes (refused with the key named; the caps are the constants of
`cpm_model.core.file_limits`, shared with the schema): every value in mm below `MAX_MM`
(100 m) in size, density below `MAX_DENSITY_KG_M3`, Young's modulus below
`MAX_YOUNGS_MODULUS_GPA`, expansion coefficients below `MAX_ALPHA_PPM_PER_K`
in size; ``[ballbar]`` ``poses`` at most `MAX_POSES`,
at most `MAX_BAR_LENGTHS` bar lengths, ``accuracy_um`` at most
`cpm_model.machines.plausibility.MAX_NOISE_UM`; ``name`` at most `MAX_NAME_CHARS` characters.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass, field, fields

import numpy as np

from cpm_model.core import file_limits
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import parse_toml, read_input_text, shorten
from cpm_model.kinematics.geometry import FullGeometry, LimbDesign, assemble
from cpm_model.kinematics.params import NominalParams, PlaneParams
from cpm_model.machines.plausibility import MAX_NOISE_UM

__all__ = [
    "ASSUMED_MATERIAL",
    "ASSUMED_SECTIONS",
    "BallbarSpec",
    "LimbSpec",
    "MachineSpec",
    "MaterialSpec",
    "PayloadSpec",
    "REFERENCE_TEMP_C",
    "STANDARD_GRAVITY_M_S2",
    "STROKE_TOLERANCE_MM",
    "SectionSpec",
    "ThermalSpec",
    "default_machine",
    "default_machine_toml",
    "derived_ballbar",
    "example_machine_names",
    "example_machine_path",
    "load_example_machine",
    "load_machine",
    "machine_from_dict",
    "machine_record",
    "parse_machine",
]

STANDARD_GRAVITY_M_S2 = (0.0, 0.0, -9.80665)
"""Gravity of a machine file without ``[gravity]``: standard gravity along −Z of the
base frame [m/s²]."""

REFERENCE_TEMP_C = 20.0
"""The reference temperature of lengths and scales [°C] (ISO 1): a fit with a thermal
model is the machine at this temperature."""

_LIMITS = (
    ("_mm", file_limits.MAX_MM),
    ("_kg_m3", file_limits.MAX_DENSITY_KG_M3),
    ("_gpa", file_limits.MAX_YOUNGS_MODULUS_GPA),
)

_MIN_COS_GAMMA = 0.5  # revolute axis within 60 deg of the prismatic axis (as LimbGeometry)
_MIN_SIGMA = 1e-6  # smallest singular value of the revolute-axis matrix accepted

STROKE_TOLERANCE_MM = 1e-3
"""Readings may lie this far outside the strokes [0, Δd] (rounding of a written
campaign) [mm]: the one tolerance of every stroke-box test."""

_PAYLOAD_KEYS = ("mass_kg", "com_mm", "source")
_LIMB_REQUIRED = (
    "rail_point_mm",
    "prismatic_axis",
    "revolute_axis",
    "carriage_mm",
    "link_lengths_mm",
    "attach_mm",
)
_LIMB_OPTIONAL = ("elbow", "axial_offsets_mm", "d0_error_mm")
_BALLBAR_REQUIRED = ("pivot_mm", "lengths_mm")
_BALLBAR_OPTIONAL = ("range_mm", "accuracy_um", "poses")
_BALLBAR_THERMAL = ("bar_alpha_ppm_per_K", "bar_alpha_source")
_THERMAL_KEYS = ("scale_alpha_ppm_per_K", "source")
_MATERIAL_KEYS = ("density_kg_m3", "youngs_modulus_gpa")
_SECTION_KEYS = ("link_outer_diameter_mm", "link_wall_mm", "platform_thickness_mm")


# ---------------------------------------------------------------- value checks
def _type_name(value) -> str:
    names = {bool: "a boolean", str: "a string", int: "an integer", float: "a number"}
    for kind, label in names.items():
        if type(value) is kind:
            return label
    if isinstance(value, (list, tuple)):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    return type(value).__name__


def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_)
    )


def _float(value, key: str) -> float:
    """A finite float from a number (booleans and strings refused)."""
    if not _is_number(value):
        raise InputError(f"{key}: expected a number, got {_type_name(value)} {_short(value)}")
    try:
        out = float(value)
    except OverflowError:
        out = math.inf
    if not math.isfinite(out):
        raise InputError(f"{key}: expected a finite number, got {_short(value)}")
    name = key.split("[")[0].lower()
    for suffix, limit in _LIMITS:
        if name.endswith(suffix) and abs(out) >= limit:
            unit = suffix[1:].replace("_", "/").replace("kg/m3", "kg/m^3").replace("gpa", "GPa")
            raise InputError(
                f"{key}: {out:.6g} {unit} is implausible; expected |value| < {limit:g}"
            )
    return out + 0.0  # -0.0 → 0.0, for a stable fingerprint


def _positive(value, key: str, unit: str) -> float:
    out = _float(value, key)
    if out <= 0.0:
        raise InputError(f"{key}: expected a number > 0 {unit}, got {out:g}")
    return out


def _numbers(value, key: str, size: int | None) -> tuple[float, ...]:
    """A tuple of `size` finite floats (any size ≥ 1 if None)."""
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, (list, tuple)):
        what = f"{size} numbers" if size else "an array of numbers"
        raise InputError(f"{key}: expected {what}, got {_type_name(value)} {_short(value)}")
    if (size is not None and len(value) != size) or not value:
        what = f"{size} numbers" if size else "at least one number"
        raise InputError(f"{key}: expected {what}, got {len(value)}")
    return tuple(_float(v, f"{key}[{k}]") for k, v in enumerate(value))


def _alpha(value, key: str) -> float:
    out = _float(value, key)
    if abs(out) >= file_limits.MAX_ALPHA_PPM_PER_K:
        raise InputError(
            f"{key}: {out:.6g} ppm/K is implausible; expected |value| < "
            f"{file_limits.MAX_ALPHA_PPM_PER_K:g} ppm/K (steel 11.5)"
        )
    return out


def _source(value, key: str) -> str:
    if not isinstance(value, str) or not value.strip() or "\n" in value:
        raise InputError(
            f"{key}: expected a one-line non-empty string saying where the value comes from, "
            f"got {_short(value)}"
        )
    if len(value) > file_limits.MAX_NAME_CHARS:
        raise InputError(
            f"{key}: {len(value)} characters, expected at most {file_limits.MAX_NAME_CHARS}"
        )
    return value


def _unit(value, key: str) -> tuple[float, float, float]:
    vec = _numbers(value, key, 3)
    norm = math.sqrt(sum(v * v for v in vec))
    if abs(norm - 1.0) > file_limits.AXIS_TOLERANCE:
        raise InputError(
            f"{key}: expected a unit vector (norm 1 ± {file_limits.AXIS_TOLERANCE:g}), "
            f"got norm {norm:.9g}"
        )
    return vec


def _short(value, limit: int = 60) -> str:
    if isinstance(value, str):
        if len(value) > limit:  # the head only: a long name is never copied whole
            head = " ".join(repr(value[: limit // 2]).split())
            return f"{head[:-1]}... ({len(value)} characters)"
        return shorten(repr(value), limit)
    return shorten(value if isinstance(value, list | tuple) else repr(value), limit)


def _plain(value):
    """A numpy array as a tuple of Python numbers; anything else unchanged."""
    return tuple(value.tolist()) if isinstance(value, np.ndarray) else value


def _fmt(values) -> str:
    return "(" + ", ".join(f"{v:g}" for v in values) + ")"


# ---------------------------------------------------------------- specs
@dataclass(frozen=True)
class PayloadSpec:
    """A payload carried by the platform: mass_kg [kg], com_mm [3]: its centre of
    mass in the platform frame (origin at the platform point P, axes parallel to the
    base frame) [mm]; source: what it is (reports state it)."""

    mass_kg: float
    com_mm: tuple[float, float, float]
    source: str = ""

    def __post_init__(self) -> None:
        mass = _float(self.mass_kg, "mass_kg")
        if not 0.0 <= mass < file_limits.MAX_PAYLOAD_KG:
            raise InputError(
                f"mass_kg: expected 0 <= mass < {file_limits.MAX_PAYLOAD_KG:g} kg, got {mass:g}"
            )
        object.__setattr__(self, "mass_kg", mass)
        object.__setattr__(self, "com_mm", _numbers(self.com_mm, "com_mm", 3))
        if not isinstance(self.source, str) or "\n" in self.source:
            raise InputError(f"source: expected a one-line string, got {_short(self.source)}")
        if len(self.source) > file_limits.MAX_NAME_CHARS:
            raise InputError(
                f"source: {len(self.source)} characters, expected at most "
                f"{file_limits.MAX_NAME_CHARS}"
            )


def _gravity(value) -> tuple[float, float, float]:
    vec = _numbers(value, "vector_m_s2", 3)
    size = math.sqrt(sum(v * v for v in vec))
    if size >= file_limits.MAX_GRAVITY_M_S2:
        raise InputError(
            f"vector_m_s2: |g| = {size:.6g} m/s^2 is implausible; expected < "
            f"{file_limits.MAX_GRAVITY_M_S2:g}"
        )
    return vec


@dataclass(frozen=True)
class LimbSpec:
    """One PRRR limb of a machine file (base frame [mm], unit axes).

    rail_point_mm: rail point where d_i + d̄0_i = 0. prismatic_axis: unit u_i1.
    revolute_axis: unit u_i2 (within 60 deg of u_i1). carriage_mm: slider → A_i.
    link_lengths_mm: in-plane lengths (A→M, M→B) > 0. attach_mm: P → B_i.
    elbow: +1 or −1, side of A→B on which M sits about u_i2.
    axial_offsets_mm: offsets of M and B along u_i2. d0_error_mm: slider offset error δd0_i.
    """

    rail_point_mm: tuple[float, float, float]
    prismatic_axis: tuple[float, float, float]
    revolute_axis: tuple[float, float, float]
    carriage_mm: tuple[float, float, float]
    link_lengths_mm: tuple[float, float]
    attach_mm: tuple[float, float, float]
    elbow: int = 1
    axial_offsets_mm: tuple[float, float] = (0.0, 0.0)
    d0_error_mm: float = 0.0

    def __post_init__(self) -> None:
        for key in ("rail_point_mm", "carriage_mm", "attach_mm"):
            object.__setattr__(self, key, _numbers(getattr(self, key), key, 3))
        for key in ("prismatic_axis", "revolute_axis"):
            object.__setattr__(self, key, _unit(getattr(self, key), key))
        lengths = _numbers(self.link_lengths_mm, "link_lengths_mm", 2)
        for k, v in enumerate(lengths):
            if v <= 0.0:
                raise InputError(f"link_lengths_mm[{k}]: expected a length > 0 mm, got {v:g}")
        object.__setattr__(self, "link_lengths_mm", lengths)
        object.__setattr__(
            self, "axial_offsets_mm", _numbers(self.axial_offsets_mm, "axial_offsets_mm", 2)
        )
        object.__setattr__(self, "d0_error_mm", _float(self.d0_error_mm, "d0_error_mm"))
        if (
            isinstance(self.elbow, (bool, np.bool_))
            or not isinstance(self.elbow, (int, np.integer))
            or self.elbow not in (1, -1)
        ):
            raise InputError(f"elbow: expected 1 or -1, got {_short(self.elbow)}")
        object.__setattr__(self, "elbow", int(self.elbow))
        cos_gamma = float(np.dot(self.prismatic_axis, self.revolute_axis))
        if cos_gamma < _MIN_COS_GAMMA:
            angle = math.degrees(math.acos(max(-1.0, min(1.0, cos_gamma))))
            raise InputError(
                f"revolute_axis: expected within 60 deg of prismatic_axis, got {angle:.6g} deg"
            )

    def design(self, d0_mm: float) -> LimbDesign:
        """The `LimbDesign` of this limb with nominal offset d0_mm."""
        return LimbDesign(d0_mm=d0_mm, **{name: getattr(self, name) for name in _LIMB_FIELDS})

    @classmethod
    def from_design(cls, design: LimbDesign) -> LimbSpec:
        """The spec of a `LimbDesign` (its d0_mm goes to the machine's d0_mm)."""
        return cls(**{name: _plain(getattr(design, name)) for name in _LIMB_FIELDS})


# every field of a LimbSpec is a LimbDesign field (the design adds d0_mm)
_LIMB_FIELDS = tuple(f.name for f in fields(LimbSpec))


@dataclass(frozen=True)
class BallbarSpec:
    """The ball-bar instrument and its set-up (every field required; a machine file
    that omits ``[ballbar]`` or one of its optional keys gets `derived_ballbar` or
    the QC10-class values of `QC10_RANGE_MM`, `QC10_ACCURACY_UM`, `DEFAULT_POSES`).

    pivot_mm: nominal fixed-ball centre q̄, base frame [mm]. lengths_mm: the bar
    lengths (hemisphere radii) of a campaign [mm]. range_mm: measuring range ± about
    each nominal length [mm]. accuracy_um: instrument accuracy ± [µm].
    poses: number of poses of a campaign. bar_alpha_ppm_per_K: the bar's thermal
    expansion coefficient [ppm/K] and bar_alpha_source where it comes from (both None:
    no bar compensation).
    """

    pivot_mm: tuple[float, float, float]
    lengths_mm: tuple[float, ...]
    range_mm: float
    accuracy_um: float
    poses: int
    bar_alpha_ppm_per_K: float | None = None
    bar_alpha_source: str | None = None

    def __post_init__(self) -> None:
        if (self.bar_alpha_ppm_per_K is None) != (self.bar_alpha_source is None):
            raise InputError(
                "bar_alpha_ppm_per_K, bar_alpha_source: expected both (the value and where it "
                "comes from) or neither"
            )
        if self.bar_alpha_ppm_per_K is not None:
            alpha = _alpha(self.bar_alpha_ppm_per_K, "bar_alpha_ppm_per_K")
            object.__setattr__(self, "bar_alpha_ppm_per_K", alpha)
            _source(self.bar_alpha_source, "bar_alpha_source")
        object.__setattr__(self, "pivot_mm", _numbers(self.pivot_mm, "pivot_mm", 3))
        if (
            isinstance(self.lengths_mm, list | tuple)
            and len(self.lengths_mm) > file_limits.MAX_BAR_LENGTHS
        ):
            raise InputError(
                f"lengths_mm: {len(self.lengths_mm)} bar lengths; expected at most "
                f"{file_limits.MAX_BAR_LENGTHS}"
            )
        lengths = _numbers(self.lengths_mm, "lengths_mm", None)
        for k, v in enumerate(lengths):
            if v <= 0.0:
                raise InputError(f"lengths_mm[{k}]: expected a length > 0 mm, got {v:g}")
        object.__setattr__(self, "lengths_mm", lengths)
        object.__setattr__(self, "range_mm", _positive(self.range_mm, "range_mm", "mm"))
        accuracy = _positive(self.accuracy_um, "accuracy_um", "um")
        if accuracy > MAX_NOISE_UM:
            raise InputError(
                f"accuracy_um: {accuracy:.6g} um; expected at most {MAX_NOISE_UM:g} um (10 mm)"
            )
        object.__setattr__(self, "accuracy_um", accuracy)
        if (
            isinstance(self.poses, (bool, np.bool_))
            or not isinstance(self.poses, (int, np.integer))
            or self.poses < 1
        ):
            raise InputError(f"poses: expected an integer >= 1, got {_short(self.poses)}")
        if self.poses > file_limits.MAX_POSES:
            raise InputError(
                f"poses: {_short(self.poses)}; expected at most {file_limits.MAX_POSES}"
            )
        if self.poses < len(lengths):
            raise InputError(
                f"poses: {self.poses} poses for {len(lengths)} bar lengths; expected at least "
                "one pose per bar length"
            )
        object.__setattr__(self, "poses", int(self.poses))

    def length_deviation_mm(self, length_mm) -> np.ndarray:
        """Signed deviation [mm] of measured bar lengths (...) from the nearest
        nominal length; a reading is inside the instrument's range when
        |deviation| <= range_mm."""
        length = np.asarray(length_mm, dtype=float)
        nominal = np.array(self.lengths_mm)
        dev = length[..., None] - nominal
        return np.take_along_axis(dev, np.abs(dev).argmin(axis=-1)[..., None], axis=-1)[..., 0]


@dataclass(frozen=True)
class MaterialSpec:
    """Material of links and platform: density [kg/m³], Young's modulus [GPa]
    (a machine file without ``[material]`` gets `ASSUMED_MATERIAL`)."""

    density_kg_m3: float
    youngs_modulus_gpa: float

    def __post_init__(self) -> None:
        for key, unit in (("density_kg_m3", "kg/m^3"), ("youngs_modulus_gpa", "GPa")):
            object.__setattr__(self, key, _positive(getattr(self, key), key, unit))


@dataclass(frozen=True)
class ThermalSpec:
    """The thermal expansion of the axes' scales (a machine file's ``[thermal]``).

    scale_alpha_ppm_per_K: [3] expansion coefficient α_i of each axis's scale or screw
    [ppm/K]; source: where the values come from. A reading d_i taken with the scale at
    T_i is the displacement d_i (1 + α_i (T_i − REFERENCE_TEMP_C)) from the scale's
    datum (calibration.campaigns.thermal).
    """

    scale_alpha_ppm_per_K: tuple[float, float, float]
    source: str

    def __post_init__(self) -> None:
        key = "scale_alpha_ppm_per_K"
        values = _numbers(self.scale_alpha_ppm_per_K, key, 3)
        alpha = tuple(_alpha(v, f"{key}[{k}]") for k, v in enumerate(values))
        object.__setattr__(self, key, alpha)
        _source(self.source, "source")


@dataclass(frozen=True)
class SectionSpec:
    """Link and platform sections [mm]: links are round tubes (solid when the wall
    is half the outer diameter); the platform is a plate of the given thickness
    (a machine file without ``[sections]`` gets `ASSUMED_SECTIONS`)."""

    link_outer_diameter_mm: float
    link_wall_mm: float
    platform_thickness_mm: float

    def __post_init__(self) -> None:
        for key in _SECTION_KEYS:
            object.__setattr__(self, key, _positive(getattr(self, key), key, "mm"))
        if self.link_wall_mm > self.link_outer_diameter_mm / 2.0:
            raise InputError(
                f"link_wall_mm: expected <= link_outer_diameter_mm / 2 = "
                f"{self.link_outer_diameter_mm / 2.0:g} mm (solid), got {self.link_wall_mm:g}"
            )

    @property
    def link_area_mm2(self) -> float:
        """Cross-section area of a link [mm²]."""
        r_out = self.link_outer_diameter_mm / 2.0
        r_in = r_out - self.link_wall_mm
        return math.pi * (r_out**2 - r_in**2)

    @property
    def link_second_moment_mm4(self) -> float:
        """Second moment of area of a link section about a diameter [mm⁴]."""
        r_out = self.link_outer_diameter_mm / 2.0
        r_in = r_out - self.link_wall_mm
        return math.pi * (r_out**4 - r_in**4) / 4.0


@dataclass(frozen=True)
class MachineSpec:
    """A 3-PRRR CPM: strokes, nominal offsets, three limbs, instrument, material.

    strokes_mm: Δd_i, readings d_i in [0, Δd_i] [mm]. d0_mm: nominal offsets d̄0 [mm].
    limbs: three `LimbSpec`, actuator order. source: where it was read (messages only;
    not part of equality or of the fingerprint). thermal: the scales' expansion
    (`ThermalSpec`), None without a ``[thermal]`` table (no thermal model). Validated
    at construction: the revolute axes are independent and every limb reaches at the
    home reading d = 0.
    """

    name: str
    strokes_mm: tuple[float, float, float]
    d0_mm: tuple[float, float, float]
    limbs: tuple[LimbSpec, LimbSpec, LimbSpec]
    # None at construction: derived / assumed in __post_init__, never None after it
    ballbar: BallbarSpec = None  # type: ignore[assignment]
    material: MaterialSpec = None  # type: ignore[assignment]
    sections: SectionSpec = None  # type: ignore[assignment]
    payload: PayloadSpec | None = None
    gravity_m_s2: tuple[float, float, float] = STANDARD_GRAVITY_M_S2
    stiffness_table: str | None = None
    """The ``[stiffness]`` table as canonical JSON (hashable), or None: rigid."""
    source: str = field(default="<machine>", compare=False)
    thermal: ThermalSpec | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or "\n" in self.name:
            raise InputError(f"name: expected a one-line non-empty string, got {_short(self.name)}")
        if len(self.name) > file_limits.MAX_NAME_CHARS:
            raise InputError(
                f"name: {len(self.name)} characters, expected at most {file_limits.MAX_NAME_CHARS} "
                f"(it labels reports and drawings), got {_short(self.name)}"
            )
        strokes = _numbers(self.strokes_mm, "strokes_mm", 3)
        for k, v in enumerate(strokes):
            if v <= 0.0:
                raise InputError(f"strokes_mm[{k}]: expected a stroke > 0 mm, got {v:g}")
        object.__setattr__(self, "strokes_mm", strokes)
        object.__setattr__(self, "d0_mm", _numbers(self.d0_mm, "d0_mm", 3))
        limbs = tuple(self.limbs)
        if len(limbs) != 3 or not all(isinstance(x, LimbSpec) for x in limbs):
            raise InputError(f"limb: expected three [[limb]] tables, got {len(limbs)}")
        object.__setattr__(self, "limbs", limbs)
        if self.material is None:
            object.__setattr__(self, "material", ASSUMED_MATERIAL)
        if self.sections is None:
            object.__setattr__(self, "sections", ASSUMED_SECTIONS)
        for key, kind in (
            ("material", MaterialSpec),
            ("sections", SectionSpec),
        ):
            if not isinstance(getattr(self, key), kind):
                raise InputError(f"{key}: expected a {kind.__name__}")
        if self.ballbar is not None and not isinstance(self.ballbar, BallbarSpec):
            raise InputError("ballbar: expected a BallbarSpec")
        if self.payload is not None and not isinstance(self.payload, PayloadSpec):
            raise InputError("payload: expected a PayloadSpec")
        object.__setattr__(self, "gravity_m_s2", _gravity(self.gravity_m_s2))
        if self.stiffness_table is not None and not isinstance(self.stiffness_table, str):
            raise InputError("stiffness_table: expected the [stiffness] table as JSON text")
        if self.thermal is not None and not isinstance(self.thermal, ThermalSpec):
            raise InputError("thermal: expected a ThermalSpec or None")
        sigma = float(np.linalg.svd(self.normals, compute_uv=False)[-1])
        if sigma < _MIN_SIGMA:
            raise InputError(
                f"limb[*].revolute_axis: the three revolute axes are (nearly) coplanar "
                f"(smallest singular value {sigma:.3g}); expected independent directions"
            )
        i = self.unclosed_limb(np.zeros(3))
        if i is not None:
            l1, l2 = limbs[i].link_lengths_mm
            raise InputError(
                f"limb[{i + 1}].link_lengths_mm: links {l1:g} + {l2:g} mm cannot join A "
                f"and B at the home reading d_mm = (0, 0, 0): A->B distance "
                f"{self.reach_mm(np.zeros(3))[i]:.6g} mm, expected between {abs(l1 - l2):g} "
                f"and {l1 + l2:g} mm"
            )
        if self.ballbar is None:
            object.__setattr__(self, "ballbar", derived_ballbar(self))

    # ------------------------------------------------------------ kinematics
    @property
    def normals(self) -> np.ndarray:
        """[3 x 3] rows u_i2, the revolute-axis directions (base frame)."""
        return np.array([limb.revolute_axis for limb in self.limbs])

    def designs(self) -> tuple[LimbDesign, LimbDesign, LimbDesign]:
        """The three `LimbDesign` of this machine, actuator order."""
        return tuple(limb.design(d0) for limb, d0 in zip(self.limbs, self.d0_mm, strict=True))

    def geometry(self) -> FullGeometry:
        """Full-chain geometry at home (`geometry.assemble` of the designs)."""
        return assemble(self.designs())

    def nominal_params(self) -> NominalParams:
        """Nominal model p = d + d̄0 of this machine."""
        return NominalParams(d0_mm=self.d0_mm)

    def plane_params(self) -> PlaneParams:
        """The exact plane model of this machine (from the design, without assembling):
        n_i = δd0_i cos γ_i + u_i2ᵀ(rail_point + carriage − attach) + axial offsets."""
        cos_gamma, offsets = [], []
        for limb in self.limbs:
            u = np.array(limb.revolute_axis)
            c = float(np.dot(limb.prismatic_axis, u))
            r = np.array(limb.rail_point_mm) + limb.carriage_mm - np.array(limb.attach_mm)
            cos_gamma.append(c)
            offsets.append(limb.d0_error_mm * c + float(u @ r) + sum(limb.axial_offsets_mm))
        return PlaneParams(
            normals=self.normals,
            gamma_rad=np.arccos(np.clip(cos_gamma, -1.0, 1.0)),
            n_mm=offsets,
            d0_mm=self.d0_mm,
        )

    def stroke_box_mm(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper corners of the actuator-reading box [mm]."""
        return np.zeros(3), np.array(self.strokes_mm)

    def outside_strokes(self, d_mm, margin_mm: float = 0.0) -> np.ndarray:
        """Mask (..., 3) of readings d_mm (..., 3) [mm] outside [margin, Δd − margin]
        by more than `STROKE_TOLERANCE_MM` (the one stroke-box test)."""
        d = np.asarray(d_mm, dtype=float)
        strokes = np.array(self.strokes_mm)
        tol = STROKE_TOLERANCE_MM
        return (d < margin_mm - tol) | (d > strokes - margin_mm + tol)

    def in_strokes(self, d_mm, margin_mm: float = 0.0) -> np.ndarray:
        """Mask (...) of reading triples d_mm (..., 3) [mm] inside the stroke box."""
        return ~np.any(self.outside_strokes(d_mm, margin_mm), axis=-1)

    def stroke_violation(self, d_mm) -> tuple[int, int, str] | None:
        """(row, axis, "d2 = 301.875 mm is outside the stroke [0, 300] mm") of the
        first reading of d_mm (n, 3) [mm] outside the stroke box, or None."""
        d = np.asarray(d_mm, dtype=float).reshape(-1, 3)
        bad = self.outside_strokes(d)
        if not np.any(bad):
            return None
        j, i = (int(v) for v in np.argwhere(bad)[0])
        return (
            j,
            i,
            f"d{i + 1} = {d[j, i]:.3f} mm is outside the stroke [0, {self.strokes_mm[i]:g}] mm"
            f" of machine {self.name!r}",
        )

    def stroke_box_text(self) -> str:
        """The strokes as "400 × 400 × 300 mm" (for reports)."""
        return " × ".join(f"{s:g}" for s in self.strokes_mm) + " mm"

    def platform_mm(self, d_mm) -> np.ndarray:
        """Platform point P (..., 3), base frame [mm], at readings d_mm (..., 3):
        the plane model, exact for this chain."""
        prm = self.plane_params()
        d = np.asarray(d_mm, dtype=float)
        rhs = (d + prm.d0_mm) * np.cos(prm.gamma_rad) + prm.n_mm
        return np.linalg.solve(prm.normals, rhs.reshape(-1, 3).T).T.reshape(d.shape)

    def elbow_vectors_mm(self, d_mm) -> np.ndarray:
        """In-plane vectors A_i → B_i (..., 3 limbs, 3), base frame [mm], at readings
        d_mm (..., 3): B_i = P + attach_i, minus the axial offsets, projected on the
        plane normal to u_i2 (the two links of limb i must span this vector)."""
        d = np.asarray(d_mm, dtype=float)
        p = self.platform_mm(d)
        out = np.empty(d.shape[:-1] + (3, 3))
        for i, limb in enumerate(self.limbs):
            u = np.array(limb.revolute_axis)
            slide = d[..., i] + self.d0_mm[i] + limb.d0_error_mm
            a_point = (
                np.array(limb.rail_point_mm)
                + slide[..., None] * np.array(limb.prismatic_axis)
                + limb.carriage_mm
            )
            w = p + limb.attach_mm - a_point
            out[..., i, :] = w - (w @ u)[..., None] * u
        return out

    def unclosed_limb(self, d_mm) -> int | None:
        """Index of the first limb whose two links cannot join A and B at readings d_mm
        [3] [mm] (|l1 − l2| < |AB| < l1 + l2 fails), or None when the chain closes."""
        reach = self.reach_mm(d_mm)
        for i, limb in enumerate(self.limbs):
            l1, l2 = limb.link_lengths_mm
            if not abs(l1 - l2) < reach[i] < l1 + l2:
                return i
        return None

    def reach_mm(self, d_mm) -> np.ndarray:
        """In-plane distances |A_i → B_i| (..., 3) [mm] at readings d_mm (..., 3)."""
        return np.linalg.norm(self.elbow_vectors_mm(d_mm), axis=-1)

    def link_mass_kg(self, length_mm: float) -> float:
        """Mass [kg] of a link of the given length [mm] (section and material)."""
        volume_m3 = self.sections.link_area_mm2 * _float(length_mm, "length_mm") * 1e-9
        return self.material.density_kg_m3 * volume_m3

    # ------------------------------------------------------------ loads
    def stiffness(self):
        """The machine's compliant chain (`cpm_model.joint_errors.compliance.ChainStiffness`)
        from its ``[stiffness]`` table, or None when the file declares none (rigid)."""
        if self.stiffness_table is None:
            return None
        from cpm_model.machines.stiffness import parse_stiffness

        return parse_stiffness(json.loads(self.stiffness_table), self.source, self)

    @property
    def payload_kg(self) -> float:
        """Payload mass [kg] (0 without ``[payload]``)."""
        return 0.0 if self.payload is None else self.payload.mass_kg

    # ------------------------------------------------------------ records
    def record(self) -> dict:
        """{"name", "fingerprint"} to store in parameter files and campaign reports."""
        return {"name": self.name, "fingerprint": self.fingerprint()}

    def check_record(self, record, where: str) -> None:
        """InputError naming `where` unless `record` (from `record()`, e.g. read from
        a parameter file's "machine" key) belongs to this machine."""
        if not isinstance(record, dict) or not isinstance(record.get("fingerprint"), str):
            raise InputError(
                f"{where}: machine: expected an object with a string 'fingerprint', "
                f"got {_short(record)}"
            )
        if record["fingerprint"] != self.fingerprint():
            raise InputError(
                f"{where}: machine: recorded for machine {_short(record.get('name'))} "
                f"(fingerprint {record['fingerprint']}), but this run uses {self.name!r} "
                f"(fingerprint {self.fingerprint()}) from {self.source}; pass the matching "
                "--machine file"
            )

    # ------------------------------------------------------------ files
    def to_dict(self) -> dict:
        """The machine-file content (every key, defaults filled in; the optional thermal
        keys only when present), TOML/JSON-ready."""
        content = {
            "name": self.name,
            "strokes_mm": list(self.strokes_mm),
            "d0_mm": list(self.d0_mm),
            "limb": [
                {key: _plain(getattr(limb, key)) for key in _LIMB_REQUIRED + _LIMB_OPTIONAL}
                for limb in self.limbs
            ],
            "ballbar": {
                key: _plain(getattr(self.ballbar, key))
                for key in _BALLBAR_REQUIRED + _BALLBAR_OPTIONAL + _BALLBAR_THERMAL
                if getattr(self.ballbar, key) is not None
            },
            "material": {key: getattr(self.material, key) for key in _MATERIAL_KEYS},
            "sections": {key: getattr(self.sections, key) for key in _SECTION_KEYS},
            **self._load_tables(),
        }
        if self.thermal is not None:
            content["thermal"] = {key: _plain(getattr(self.thermal, key)) for key in _THERMAL_KEYS}
        return content

    def _load_tables(self) -> dict:
        """The optional tables ([payload], [gravity] when not standard, [stiffness])."""
        out: dict = {}
        if self.payload is not None:
            out["payload"] = {key: _plain(getattr(self.payload, key)) for key in _PAYLOAD_KEYS}
        if self.gravity_m_s2 != STANDARD_GRAVITY_M_S2:
            out["gravity"] = {"vector_m_s2": list(self.gravity_m_s2)}
        if self.stiffness_table is not None:
            out["stiffness"] = json.loads(self.stiffness_table)
        return out

    def fingerprint(self) -> str:
        """Stable 16-hex-digit hash of the kinematics (strokes, d̄0, limbs).

        The name, ball-bar, material and sections do not enter: two files that
        describe the same chain share the fingerprint. SHA-256 of canonical JSON
        with floats in shortest round-trip form.
        """
        content = {key: self.to_dict()[key] for key in ("strokes_mm", "d0_mm", "limb")}
        text = json.dumps(content, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]

    def to_toml(self, header: str = "") -> str:
        """Machine-file text with explanatory comments; `header` lines go on top
        (each prefixed with "# ")."""
        return _render_toml(self, header)

    @classmethod
    def from_designs(
        cls,
        name: str,
        strokes_mm,
        designs,
        ballbar: BallbarSpec | None = None,
        material: MaterialSpec | None = None,
        sections: SectionSpec | None = None,
        source: str = "<machine>",
        thermal: ThermalSpec | None = None,
    ) -> MachineSpec:
        """A machine from three `LimbDesign` (d̄0 taken from the designs)."""
        designs = tuple(designs)
        if len(designs) != 3 or not all(isinstance(ds, LimbDesign) for ds in designs):
            raise InputError("designs: expected three LimbDesign")
        return cls(
            name=name,
            strokes_mm=strokes_mm,
            d0_mm=tuple(ds.d0_mm for ds in designs),
            limbs=tuple(LimbSpec.from_design(ds) for ds in designs),
            ballbar=ballbar,
            material=material,
            sections=sections,
            source=source,
            thermal=thermal,
        )


def _plain(value):
    return list(value) if isinstance(value, tuple) else value


ASSUMED_MATERIAL = MaterialSpec(density_kg_m3=2700.0, youngs_modulus_gpa=69.0)
"""Aluminium: the material of a machine file without ``[material]`` (an assumption
that every report using masses or stiffness states)."""

ASSUMED_SECTIONS = SectionSpec(
    link_outer_diameter_mm=30.0, link_wall_mm=3.0, platform_thickness_mm=20.0
)
"""Round tubes 30 × 3 mm and a 20 mm plate: the sections of a machine file without
``[sections]`` (an assumption that every report using them states)."""


def derived_ballbar(machine: MachineSpec) -> BallbarSpec:
    """The ball-bar set-up of a machine file without ``[ballbar]``, from its strokes:
    the pivot at the platform point of the mid-stroke reading (base frame), bar
    lengths 1/3 and 1/2 of the smallest stroke (the upper hemispheres then stay in
    the strokes), a QC10-class instrument, `DEFAULT_POSES` poses."""
    strokes = np.array(machine.strokes_mm)
    mid = machine.platform_mm(strokes / 2.0)
    short = float(strokes.min())
    return BallbarSpec(
        pivot_mm=tuple(float(v) for v in mid),
        lengths_mm=(short / 3.0, short / 2.0),
        range_mm=file_limits.QC10_RANGE_MM,
        accuracy_um=file_limits.QC10_ACCURACY_UM,
        poses=file_limits.DEFAULT_POSES,
    )


# ---------------------------------------------------------------- the default
_DEFAULT_HEADER = """\
The embedded default machine: the prototype CPM of the paper (cpm_model/machines/builtin.py).
Table 1 of the paper lost its labels; its values are used as
  225.0, 226.8 d0 of X and Y; 223.9, 0.0 the X, Y position of the Z rail;
  400.0 the drop of the Y rail below the X rail (and of the X limb's first axis);
  373.0, 406.0, 384.0 the link lengths of the X, Y, Z limbs; 105.0 the radius of
  the attachment circle about the platform point P.
d0 of Z is -680.0 (not Table 1's 914.4) so the Z stroke spans both hemispheres of
the ball-bar experiment. Numbers are written in full (e.g. -1.93e-14 mm, which is 105 cos 270
deg in floating point) so that this file is exactly the built-in machine."""


def default_machine() -> MachineSpec:
    """The embedded default machine of `cpm_model.machines.builtin` as a `MachineSpec`."""
    from cpm_model.machines import builtin as machine

    return MachineSpec.from_designs(
        name="cpm-prototype",
        strokes_mm=machine.STROKES_MM,
        designs=machine.default_designs(),
        ballbar=BallbarSpec(
            pivot_mm=machine.BALL_CENTER_MM,
            lengths_mm=machine.BALL_RADII_MM,
            range_mm=1.0,
            accuracy_um=machine.BALLBAR_ACCURACY_UM,
            poses=machine.BALLBAR_POSES,
        ),
        source="<built-in default>",
    )


@functools.lru_cache(maxsize=1)
def _default_fingerprint() -> str:
    return default_machine().fingerprint()


def machine_record(machine: MachineSpec | None) -> dict | None:
    """The record a file written for `machine` carries (`MachineSpec.record()`), or
    None for None and for the embedded default kinematics: files of the default
    machine stay exactly as they were before machine files existed."""
    if machine is None:
        return None
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec or None, got {type(machine).__name__}")
    if machine.fingerprint() == _default_fingerprint():
        return None
    return machine.record()


def default_machine_toml() -> str:
    """Text of the embedded default machine file, with comments (`cpm machine init`)."""
    return default_machine().to_toml(_DEFAULT_HEADER)


# ---------------------------------------------------------------- writing
def _toml_value(value) -> str:
    if isinstance(value, bool):  # never written, but never as 1/0 either
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value + 0.0)
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string
    return "[" + ", ".join(_toml_value(v) for v in value) + "]"


_LIMB_COMMENTS = {
    "rail_point_mm": "rail point where d + d0 = 0 [mm]",
    "prismatic_axis": "unit direction u1 of the slider",
    "revolute_axis": "unit direction u2 of the revolute axes",
    "carriage_mm": "slider point -> first revolute axis A [mm]",
    "link_lengths_mm": "lengths A->M, M->B > 0 [mm]",
    "attach_mm": "platform point P -> last axis B [mm]",
    "elbow": "1 or -1: side of A->B where M sits",
    "axial_offsets_mm": "M, B offsets along u2 [mm] (optional, 0)",
    "d0_error_mm": "slider offset error [mm] (optional, 0)",
}

_LIMB_NAMES = ("X", "Y", "Z")


def _render_toml(spec: MachineSpec, header: str) -> str:
    content = spec.to_dict()
    lines = [f"# {line}".rstrip() for line in header.splitlines()]
    if lines:
        lines.append("#")
    lines += [
        "# cpm machine file (TOML) of a 3-PRRR Cartesian parallel manipulator.",
        "# Units: millimetres (keys *_mm), micrometres (*_um); axes are unit vectors.",
        "# Frame: every position and direction is in the base frame (Z up).",
        "# Check it with `cpm machine check FILE`; show it with `cpm machine show FILE`.",
        "",
        f"name = {_toml_value(content['name'])}",
        "# Actuator strokes: reading d_i lies in [0, stroke_i] [mm].",
        f"strokes_mm = {_toml_value(content['strokes_mm'])}",
        "# Nominal actuator offsets d0: the nominal model is p = d + d0 [mm].",
        f"d0_mm = {_toml_value(content['d0_mm'])}",
        "",
        "# Three [[limb]] tables, actuator order 1, 2, 3. Limb i: a slider on its rail,",
        "# then revolute joints A, M, B about parallel axes u2, then the platform point P:",
        "#   slider = rail_point + (d_i + d0_i + d0_error) u1,  A = slider + carriage,",
        "#   |A->M| = link_lengths[0], |M->B| = link_lengths[1] (in the plane normal to u2),",
        "#   P = B - attach.  The platform keeps the base orientation.",
    ]
    for i, limb in enumerate(content["limb"]):
        label = _LIMB_NAMES[i] if np.argmax(np.abs(limb["prismatic_axis"])) == i else str(i + 1)
        lines += ["", f"[[limb]]  # limb {i + 1} ({label} actuator)"]
        width = max(len(f"{key} = {_toml_value(v)}") for key, v in limb.items())
        for key, value in limb.items():
            text = f"{key} = {_toml_value(value)}"
            if i == 0:
                text = f"{text:<{width}}  # {_LIMB_COMMENTS[key]}"
            lines.append(text)
    bb, mat, sec = content["ballbar"], content["material"], content["sections"]
    lines += [
        "",
        "# The ball-bar instrument and set-up of a calibration campaign.",
        "[ballbar]",
        f"pivot_mm = {_toml_value(bb['pivot_mm'])}  # nominal fixed-ball centre [mm]",
        f"lengths_mm = {_toml_value(bb['lengths_mm'])}  # bar lengths (hemisphere radii) [mm]",
        f"range_mm = {_toml_value(bb['range_mm'])}  # measuring range +/- about each length [mm]",
        f"accuracy_um = {_toml_value(bb['accuracy_um'])}  # instrument accuracy +/- [um]",
        f"poses = {_toml_value(bb['poses'])}  # poses of a campaign",
    ]
    if "bar_alpha_ppm_per_K" in bb:
        lines += [
            f"bar_alpha_ppm_per_K = {_toml_value(bb['bar_alpha_ppm_per_K'])}  # bar expansion "
            "[ppm/K]",
            f"bar_alpha_source = {_toml_value(bb['bar_alpha_source'])}",
        ]
    lines += [
        "",
        "# Material of links and platform, for masses, inertias and stiffness",
        "# (the built-in values are assumed: aluminium).",
        "[material]",
        f"density_kg_m3 = {_toml_value(mat['density_kg_m3'])}",
        f"youngs_modulus_gpa = {_toml_value(mat['youngs_modulus_gpa'])}",
        "",
        "# Sections (assumed): links are round tubes (solid when the wall is half the",
        "# diameter); the platform is a plate over the attachment points.",
        "[sections]",
        f"link_outer_diameter_mm = {_toml_value(sec['link_outer_diameter_mm'])}",
        f"link_wall_mm = {_toml_value(sec['link_wall_mm'])}",
        f"platform_thickness_mm = {_toml_value(sec['platform_thickness_mm'])}",
    ]
    if "payload" in content:
        pay = content["payload"]
        lines += [
            "",
            "# The payload on the platform (its weight deflects a compliant machine).",
            "[payload]",
            f"mass_kg = {_toml_value(pay['mass_kg'])}",
            f"com_mm = {_toml_value(pay['com_mm'])}  # centre of mass, platform frame [mm]",
            f"source = {_toml_value(pay['source'])}",
        ]
    if "gravity" in content:
        lines += [
            "",
            "[gravity]",
            f"vector_m_s2 = {_toml_value(content['gravity']['vector_m_s2'])}  # base frame",
        ]
    if "stiffness" in content:
        lines += ["", "# The compliant chain (cpm_model.joint_errors.compliance)."]
        lines += _toml_table("stiffness", content["stiffness"])
    if "thermal" in content:
        th = content["thermal"]
        lines += [
            "",
            "# Thermal expansion of the axes' scales (reference 20 C): a reading d_i taken",
            "# with scale i at T_i is the displacement d_i (1 + alpha_i (T_i - 20)).",
            "[thermal]",
            f"scale_alpha_ppm_per_K = {_toml_value(th['scale_alpha_ppm_per_K'])}  # [ppm/K]",
            f"source = {_toml_value(th['source'])}",
        ]
    return "\n".join(lines) + "\n"


def _toml_table(name: str, table: dict) -> list[str]:
    """Lines of a TOML table `name` (sub-tables after the values; inline tables for
    tables of numbers)."""
    lines, subs = [f"[{name}]"], []
    for key, value in table.items():
        if isinstance(value, dict) and all(not isinstance(v, dict) for v in value.values()):
            if key == "bearing_factors":
                inner = ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items())
                lines.append(f"{key} = {{ {inner} }}")
            else:
                subs.append((key, value))
        else:
            lines.append(f"{key} = {_toml_value(value)}")
    for key, value in subs:
        lines += ["", *_toml_table(f"{name}.{key}", value)]
    return lines


# ---------------------------------------------------------------- reading


def _as_dict(spec) -> dict:
    return {f.name: getattr(spec, f.name) for f in fields(spec)}


def machine_from_dict(obj, source: str = "<machine>") -> MachineSpec:
    """A `MachineSpec` from parsed TOML content; InputError naming `source` and the key.

    The content is checked by the schema (`cpm_model.machines.machine_schema.MachineFile`: types,
    ranges, caps, unknown and missing keys); the chain's assembly by `MachineSpec`."""
    from cpm_model.core.schema import validate
    from cpm_model.machines.machine_schema import MachineFile

    top = validate(MachineFile, obj, source)
    extra: dict = {}
    for key, kind, defaults in (
        ("ballbar", BallbarSpec, {}),
        ("material", MaterialSpec, _as_dict(ASSUMED_MATERIAL)),
        ("sections", SectionSpec, _as_dict(ASSUMED_SECTIONS)),
        ("payload", PayloadSpec, {}),
        ("thermal", ThermalSpec, {}),
    ):
        table = getattr(top, key)
        if table is not None:
            values = {**defaults, **table.model_dump(exclude_unset=defaults != {})}
            try:  # the checks across keys of the dataclasses (the wall within the section)
                extra[key] = kind(**values)
            except InputError as exc:
                raise InputError(f"{source}: {key}.{exc}") from None
    if top.gravity is not None:
        extra["gravity_m_s2"] = tuple(top.gravity.vector_m_s2)
    if top.stiffness is not None:
        extra["stiffness_table"] = json.dumps(top.stiffness, sort_keys=True)
    try:
        spec = MachineSpec(
            name=top.name,
            strokes_mm=top.strokes_mm,
            d0_mm=top.d0_mm,
            limbs=tuple(LimbSpec(**limb.model_dump()) for limb in top.limb),
            source=source,
            **extra,
        )
    except InputError as exc:  # the assembly: axes independent, limbs closing at home
        raise InputError(f"{source}: {exc}") from None
    if spec.stiffness_table is not None:
        spec.stiffness()  # checked now: one line naming the file and the key
    return spec


def parse_machine(text: str, source: str = "<machine>") -> MachineSpec:
    """A `MachineSpec` from machine-file text; InputError (one line) naming `source`,
    the line for malformed TOML, and the key path for bad content."""
    return machine_from_dict(parse_toml(text, source), source)


def load_machine(path) -> MachineSpec:
    """Read and validate a machine file (UTF-8 TOML); InputError names the file."""
    text = read_input_text(path, "a UTF-8 TOML machine file")
    return parse_machine(text, str(path))


def example_machine_names() -> tuple[str, ...]:
    """Names of the example machine files shipped with cpm (package data
    ``cpm_model/machines/NAME.toml``), sorted: machines that differ from the built-in
    prototype in strokes, links, attachments and elbow sides."""
    from importlib.resources import files

    folder = files("cpm_model") / "machines"
    return tuple(sorted(f.name[:-5] for f in folder.iterdir() if f.name.endswith(".toml")))


def example_machine_path(name: str):
    """Path of the example machine file `name` (see `example_machine_names`) in the
    installed package, e.g. to pass as ``cpm ... --machine PATH``; InputError naming
    the known names for any other name."""
    from importlib.resources import files
    from pathlib import Path

    names = example_machine_names()
    if name not in names:
        raise InputError(f"example machine {name!r}: expected one of {', '.join(names)}")
    return Path(str(files("cpm_model") / "machines" / f"{name}.toml"))


def load_example_machine(name: str) -> MachineSpec:
    """The example machine `name` (`load_machine` of `example_machine_path(name)`)."""
    return load_machine(example_machine_path(name))
