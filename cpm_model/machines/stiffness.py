"""Stiffness of the compliant chain: bearings, links, guides and actuators.

Stiffness K_J [2 x 2, N·m/rad, basis (b_x, b_y)] is the series combination, at the
joint's point, of the bearing's bending stiffness (isotropic) and of lumped springs at
the ends of the links that meet there (A: link A→M; M: A→M and M→B; B: M→B). A
link of length L (the machine geometry) gets at each end a bending spring
2EI/L about n = a × t (out of the limb's plane; a the joint axis, t the link
direction) and a torsion spring 2GJ/L about t: two ends in series give the beam's
rotation L/(EI) under a uniform moment and L/(GJ) under a uniform torque. In-plane
bending (about a) is taken up by the joint itself. Optionally (``[stiffness.guides]``)
each carriage rotates about its prismatic joint's b_x, b_y and axis through the slider
point (guide stiffness [N·m/rad]) and each actuator deflects along its axis (axial
stiffness [N/µm]; the reading is that of the motor, the carriage moves by d + δ);
otherwise carriages, guides and actuators are rigid. The platform is rigid.

``[stiffness]`` table of the error-model files and of the machine file (TOML; bearing_Nm_per_rad and
bearing_source required, the rest optional)::

    [stiffness]
    bearing_Nm_per_rad = 5.0e4        # bending stiffness of every revolute bearing
    bearing_source = "preloaded angular-contact pair, 1e4–1e5 N·m/rad class"
    stress_free_mm = [0.0, 0.0, 0.0]  # readings of the stress-free assembly
    bearing_factors = { "limb*_A" = 4.0 }  # joint pattern (fnmatch) = factor
    [stiffness.links]                 # beam bending and torsion of the links
    material = "aluminium"            # aluminium (E 70 GPa, ν 0.33) or steel (210, 0.30),
    # or E_GPa = 70.0, poisson = 0.33, material_source = "..." for another material
    shape = "rectangular"             # or "round" (diameter_mm)
    width_mm = 40.0                   # in the limb's plane, across the link
    depth_mm = 40.0                   # along the joint axis
    wall_mm = 0.0                     # tube wall; 0 = solid section
    # or: from_machine = true (and optionally poisson): the machine file's [material]
    # E and [sections] round tube (link_outer_diameter_mm, link_wall_mm)
    [stiffness.guides]                # optional, either value or both
    actuator_N_per_um = 200.0         # axial stiffness of each actuator (screw, nut)
    guide_Nm_per_rad = 1.0e5          # angular stiffness of each carriage on its rail
    source = "catalogue values of the screw and the rail"

Every value is checked for its type and magnitude by the schema
(`cpm_model.machines.stiffness_schema`), the key named in the message:
bearing and guide stiffness 1e-3 to 1e10 N·m/rad, actuator 1e-6 to 1e6 N/µm, E_GPa
1e-3 to 1e4, section sizes 1e-3 mm to 100 m, wall_mm 0 or at least 1e-3 mm, poisson
in [0, 0.5), bearing factors 1e-6 to 1e6, stress_free_mm below 100 m in size.

Without ``[stiffness.links]`` every bending DOF has the one bearing value (uniform
stiffness: then the minimiser does not depend on that value; energies and moments
scale with it). Section constants: round I = π(D⁴ − D_i⁴)/64, J = 2I; rectangular
I = (w h³ − w_i h_i³)/12 (h the depth, i the inner hole), J ≈ a b³ [1/3 − 0.21 (b/a)
(1 − b⁴/(12 a⁴))] (solid, a ≥ b the sides) or 4 A_m² t / s_m (thin-walled tube, A_m
and s_m the area and perimeter of the wall's mid-line).
"""

from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass, field, replace

import numpy as np

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import read_input_toml, shorten
from cpm_model.core.validation import frozen_vector
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.kinematics.joint_frames import joint_frames

__all__ = [
    "ChainStiffness",
    "LINK_END_FACTOR",
    "LinkSection",
    "MATERIALS",
    "Material",
    "REVOLUTE_JOINTS",
    "load_stiffness",
    "parse_stiffness",
    "study_stiffness",
]

REVOLUTE_JOINTS = tuple(f"limb{i}_{j}" for i in (1, 2, 3) for j in ("A", "M", "B"))
"""The nine revolute joints, order of the bending DOF (two each: b_x, b_y)."""

LINK_END_FACTOR = 2.0
"""Each link end's spring is LINK_END_FACTOR · EI/L (bending) or · GJ/L (torsion)."""

MATERIALS = {
    "aluminium": (70.0, 0.33, "aluminium alloy: E = 70 GPa, ν = 0.33 (handbook value)"),
    "steel": (210.0, 0.30, "structural steel: E = 210 GPa, ν = 0.30 (handbook value)"),
}
"""Built-in materials: name → (E [GPa], Poisson's ratio, source)."""


def _positive(value, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x) or x <= 0:
        raise InputError(f"{name}: expected a finite value > 0, got {value!r}")
    return x


@dataclass(frozen=True)
class Material:
    """Link material: Young's modulus E_GPa, Poisson's ratio, where the values come from."""

    name: str
    E_GPa: float
    poisson: float
    source: str

    def __post_init__(self) -> None:
        object.__setattr__(self, "E_GPa", _positive(self.E_GPa, "E_GPa"))
        nu = float(self.poisson)
        if not (0.0 <= nu < 0.5):
            raise InputError(f"poisson: expected 0 <= ν < 0.5, got {self.poisson!r}")
        object.__setattr__(self, "poisson", nu)

    @property
    def shear_GPa(self) -> float:
        """G = E / (2 (1 + ν)) [GPa]."""
        return self.E_GPa / (2.0 * (1.0 + self.poisson))


@dataclass(frozen=True)
class LinkSection:
    """Cross-section of the links: ``round`` (width = depth = diameter) or
    ``rectangular`` (width in the limb's plane, depth along the joint axis) [mm];
    wall_mm = 0 for a solid section."""

    shape: str
    width_mm: float
    depth_mm: float
    wall_mm: float = 0.0

    def __post_init__(self) -> None:
        if self.shape not in ("round", "rectangular"):
            raise InputError(f"shape: expected 'round' or 'rectangular', got {self.shape!r}")
        w = _positive(self.width_mm, "width_mm")
        h = _positive(self.depth_mm, "depth_mm")
        t = float(self.wall_mm)
        if not math.isfinite(t) or t < 0 or 2 * t >= min(w, h):
            raise InputError(f"wall_mm: expected 0 <= wall < half the section, got {t!r}")
        if self.shape == "round" and w != h:
            raise InputError("round section: width_mm and depth_mm are the one diameter")
        object.__setattr__(self, "width_mm", w)
        object.__setattr__(self, "depth_mm", h)
        object.__setattr__(self, "wall_mm", t)

    @property
    def bending_I_mm4(self) -> float:
        """Second moment of area about n (deflection along the joint axis) [mm⁴]."""
        w, h, t = self.width_mm, self.depth_mm, self.wall_mm
        if self.shape == "round":
            inner = w - 2 * t if t > 0 else 0.0
            return math.pi * (w**4 - inner**4) / 64.0
        solid = w * h**3 / 12.0
        return solid - ((w - 2 * t) * (h - 2 * t) ** 3 / 12.0 if t > 0 else 0.0)

    @property
    def torsion_J_mm4(self) -> float:
        """Torsion constant [mm⁴] (module docstring)."""
        w, h, t = self.width_mm, self.depth_mm, self.wall_mm
        if self.shape == "round":
            return 2.0 * self.bending_I_mm4
        if t > 0:
            am = (w - t) * (h - t)
            return 4.0 * am**2 * t / (2.0 * ((w - t) + (h - t)))
        a, b = max(w, h), min(w, h)
        return a * b**3 * (1.0 / 3.0 - 0.21 * (b / a) * (1.0 - b**4 / (12.0 * a**4)))


@dataclass(frozen=True)
class ChainStiffness:
    """Stiffness of the chain: bearing bending [N·m/rad] (with its source) and optional
    link material and section (module docstring); stress_free_mm: readings d_sf [3]."""

    bearing_Nm_per_rad: float
    bearing_source: str
    material: Material | None = None
    section: LinkSection | None = None
    stress_free_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    actuator_N_per_um: float | None = None
    guide_Nm_per_rad: float | None = None
    guide_source: str = ""
    bearing_factors: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        k = _positive(self.bearing_Nm_per_rad, "bearing_Nm_per_rad")
        object.__setattr__(self, "bearing_Nm_per_rad", k)
        for name in ("actuator_N_per_um", "guide_Nm_per_rad"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, _positive(getattr(self, name), name))
        declared = self.actuator_N_per_um is not None or self.guide_Nm_per_rad is not None
        if declared and not (isinstance(self.guide_source, str) and self.guide_source.strip()):
            raise InputError("guides: source: say where the guide/actuator stiffness comes from")
        factors = []
        for item in tuple(self.bearing_factors):
            if not (isinstance(item, tuple | list) and len(item) == 2 and isinstance(item[0], str)):
                raise InputError(f"bearing_factors: expected (joint pattern, factor), got {item!r}")
            factors.append((item[0], _positive(item[1], f"bearing_factors[{item[0]!r}]")))
        object.__setattr__(self, "bearing_factors", tuple(factors))
        if not isinstance(self.bearing_source, str) or not self.bearing_source.strip():
            raise InputError("bearing_source: say where the bearing stiffness comes from")
        if (self.material is None) != (self.section is None):
            raise InputError("links: give both the material and the section, or neither")
        object.__setattr__(
            self, "stress_free_mm", frozen_vector(self.stress_free_mm, 3, "stress_free_mm")
        )

    @property
    def uniform(self) -> bool:
        """True when every bending DOF has the bearing value (no link compliance, no
        bearing factors)."""
        return self.material is None and not self.bearing_factors

    def guide_slots(self) -> list[tuple[int, float]]:
        """Declared guide DOF: (4 · limb + k, stiffness), k = 0 the actuator's axial
        deflection (stiffness [N/µm] = [J/mm²]), 1–3 the carriage rotations about b_x,
        b_y, axis [N·m/rad]; limb 0-based."""
        out = []
        for limb in range(3):
            if self.actuator_N_per_um is not None:
                out.append((4 * limb, self.actuator_N_per_um))
            if self.guide_Nm_per_rad is not None:
                out += [(4 * limb + k, self.guide_Nm_per_rad) for k in (1, 2, 3)]
        return out

    def with_values(self, **changes) -> ChainStiffness:
        """A copy with some fields changed (`dataclasses.replace`)."""
        return replace(self, **changes)

    def bearing_of(self, joint: str) -> float:
        """Bearing stiffness of a revolute joint [N·m/rad]: the bearing value times the
        factors of every `bearing_factors` pattern (fnmatch) that matches `joint`."""
        import fnmatch

        k = self.bearing_Nm_per_rad
        for pattern, factor in self.bearing_factors:
            if fnmatch.fnmatchcase(joint, pattern):
                k *= factor
        return k

    def link_springs_Nm_per_rad(self, length_mm: float) -> tuple[float, float]:
        """(bending, torsion) spring at each end of a link of length_mm [N·m/rad]."""
        if self.material is None:
            return math.inf, math.inf
        length_m = length_mm * 1e-3
        ei = self.material.E_GPa * 1e9 * self.section.bending_I_mm4 * 1e-12
        gj = self.material.shear_GPa * 1e9 * self.section.torsion_J_mm4 * 1e-12
        return LINK_END_FACTOR * ei / length_m, LINK_END_FACTOR * gj / length_m

    def joint_matrices(self, geometry: FullGeometry) -> np.ndarray:
        """K_J [9 x 2 x 2] N·m/rad in each joint's (b_x, b_y) basis, `REVOLUTE_JOINTS`
        order (series combination of bearing and link ends)."""
        frames = joint_frames(geometry)
        out = np.zeros((9, 2, 2))
        for i, limb in enumerate(geometry.limbs, start=1):
            links = {"A": [limb.link1_mm], "M": [limb.link1_mm, limb.link2_mm]}
            links["B"] = [limb.link2_mm]
            for j, name in enumerate(("A", "M", "B")):
                f = frames[f"limb{i}_{name}"]
                basis = np.vstack([f.b_x, f.b_y])
                compliance = np.eye(2) / self.bearing_of(f"limb{i}_{name}")
                for link in links[name]:
                    length = float(np.linalg.norm(link))
                    k_bend, k_tors = self.link_springs_Nm_per_rad(length)
                    t = basis @ (np.asarray(link) / length)
                    n = basis @ np.cross(f.axis, np.asarray(link) / length)
                    compliance = compliance + np.outer(t, t) / k_tors + np.outer(n, n) / k_bend
                out[3 * (i - 1) + j] = np.linalg.inv(compliance)
        return out

    def summary(self, geometry: FullGeometry) -> dict:
        """JSON-ready description: every value with its source, the link springs and
        the joint stiffness range."""
        k = self.joint_matrices(geometry)
        eig = np.linalg.eigvalsh(k)
        out = {
            "bearing_Nm_per_rad": self.bearing_Nm_per_rad,
            "bearing_source": self.bearing_source,
            "stress_free_mm": self.stress_free_mm.tolist(),
            "uniform": self.uniform,
            "bearing_factors": {p: f for p, f in self.bearing_factors},
            "joint_stiffness_min_Nm_per_rad": float(eig.min()),
            "joint_stiffness_max_Nm_per_rad": float(eig.max()),
        }
        if self.guide_slots():
            out["guides"] = {
                "actuator_N_per_um": self.actuator_N_per_um,
                "guide_Nm_per_rad": self.guide_Nm_per_rad,
                "source": self.guide_source,
            }
        if self.material is not None:
            lengths = sorted(
                {
                    round(float(np.linalg.norm(v)), 6)
                    for lg in geometry.limbs
                    for v in (lg.link1_mm, lg.link2_mm)
                }
            )
            out["links"] = {
                "material": self.material.name,
                "E_GPa": self.material.E_GPa,
                "poisson": self.material.poisson,
                "material_source": self.material.source,
                "shape": self.section.shape,
                "width_mm": self.section.width_mm,
                "depth_mm": self.section.depth_mm,
                "wall_mm": self.section.wall_mm,
                "I_mm4": self.section.bending_I_mm4,
                "J_mm4": self.section.torsion_J_mm4,
                "EI_over_L_Nm_per_rad": {
                    f"{length:g}": self.link_springs_Nm_per_rad(length)[0] / LINK_END_FACTOR
                    for length in lengths
                },
            }
        return out


_MACHINE_POISSON = 0.33  # the machine file's material has no Poisson's ratio: aluminium's


def _links(links, machine, where: str) -> tuple[Material | None, LinkSection | None]:
    """The material and section of a validated ``[stiffness.links]`` table (or None)."""
    if links is None:
        return None, None
    if links.from_machine:
        if machine is None:
            raise InputError(f"{where}: from_machine needs a machine (material and sections)")
        nu = _MACHINE_POISSON if links.poisson is None else links.poisson
        e_gpa = machine.material.youngs_modulus_gpa
        material = Material(
            "machine file",
            e_gpa,
            nu,
            f"machine {machine.name}: [material] youngs_modulus_gpa = {e_gpa:g}, ν = {nu:g}"
            + ("" if links.poisson is not None else " (aluminium value, assumed)"),
        )
        sec = machine.sections
        outer, wall = sec.link_outer_diameter_mm, sec.link_wall_mm
        return material, LinkSection("round", outer, outer, 0.0 if 2 * wall >= outer else wall)
    if links.E_GPa is None:
        if links.material not in MATERIALS:
            raise InputError(
                f"{where}.material: expected one of {sorted(MATERIALS)} or E_GPa (with "
                f"poisson and material_source), got {shorten(repr(links.material))}"
            )
        material = Material(links.material, *MATERIALS[links.material])
    else:
        nu = 0.3 if links.poisson is None else links.poisson
        name = links.material or "declared"
        material = Material(name, links.E_GPa, nu, links.material_source)
    if links.shape == "round":
        size = (links.diameter_mm, links.diameter_mm)
    else:
        size = (links.width_mm, links.depth_mm)
    return material, LinkSection(links.shape, *size, links.wall_mm)


def parse_stiffness(table, source: str = "<stiffness>", machine=None) -> ChainStiffness:
    """`ChainStiffness` from the ``[stiffness]`` table (a dict; module docstring),
    checked by `cpm_model.machines.stiffness_schema.StiffnessTable`; `machine` (a `MachineSpec`)
    for ``from_machine = true``. InputError naming `source` and the key."""
    from cpm_model.core.schema import validate
    from cpm_model.machines.stiffness_schema import StiffnessTable

    where = f"{source}: [stiffness]"
    checked = validate(StiffnessTable, table, source, prefix="[stiffness]")
    guides = checked.guides
    for pattern in checked.bearing_factors:
        if not any(fnmatch.fnmatchcase(j, pattern) for j in REVOLUTE_JOINTS):
            raise InputError(
                f"{where}.bearing_factors: expected patterns of revolute joints, got "
                f"{shorten(repr(pattern))}, which matches no revolute joint; joints are "
                f"{', '.join(REVOLUTE_JOINTS)}"
            )
    try:
        material, section = _links(checked.links, machine, f"{where}.links")
        return ChainStiffness(
            actuator_N_per_um=None if guides is None else guides.actuator_N_per_um,
            guide_Nm_per_rad=None if guides is None else guides.guide_Nm_per_rad,
            guide_source="" if guides is None else guides.source or "",
            bearing_factors=tuple(checked.bearing_factors.items()),
            bearing_Nm_per_rad=checked.bearing_Nm_per_rad,
            bearing_source=checked.bearing_source,
            material=material,
            section=section,
            stress_free_mm=checked.stress_free_mm,
        )
    except InputError as exc:  # the dataclasses' checks across keys (wall within the section)
        message = str(exc)
        raise InputError(message if message.startswith(source) else f"{where}: {message}") from None


def load_stiffness(path, machine=None) -> ChainStiffness | None:
    """The ``[stiffness]`` table of an error-model file, or None if it has none;
    `machine` as in `parse_stiffness`. The file is read by the guarded input layer
    (`cpm_model.core.guarded_files.read_input_toml`: regular file, size cap, UTF-8, nesting cap)."""
    obj = read_input_toml(path, "a UTF-8 TOML error-model file")
    if "stiffness" not in obj:
        return None
    return parse_stiffness(obj["stiffness"], str(path), machine)


def study_stiffness(path, machine) -> tuple[ChainStiffness | None, str]:
    """(stiffness, where it was read) of a study: the ``[stiffness]`` table of the
    error-model file `path` (None: no file, e.g. a preset), else the machine file's
    (`MachineSpec.stiffness`), else (None, ""): every command sees the same compliant
    machine."""
    stiffness = None if path is None else load_stiffness(path, machine)
    if stiffness is not None:
        return stiffness, str(path)
    stiffness = machine.stiffness()
    return stiffness, (machine.source if stiffness is not None else "")
