"""Export of a calibrated model: a full-chain robot description (URDF + loop YAML,
or MJCF) whose exact plane model (eq. 3–5) is an identified parameter set.

A calibration identifies only the plane model: per limb the revolute-axis
direction u_i2, the incident angle γ_i (through cos γ_i) and the total offset n_i.
The full chain also needs what the plane model does not depend on; the export
takes it from the machine (`MachineSpec.designs()`) and fixes
the rest by these conventions:

- Frame. A ``plane`` file is exported in the ``base`` frame. A ``reduced`` file is
  exported in its ``reduced`` frame (eq. 14), used as the robot's base frame, with
  n_i = 0; its ball-bar terms δq and δl describe the measurement, not the robot,
  and are not exported.
- Link lengths, rail points, carriages, platform attachments, axial offsets and
  elbows: those of the machine's design, unchanged (the plane model does not depend
  on them; `assemble` solves the home pose of the two links of each limb).
- Revolute axes: u_i2 = the identified normal.
- Prismatic axes: u_i1 at the angle |γ_i| from u_i2, tilted towards the nominal
  rail direction a_i (in the plane of u_i2 and a_i), i.e. the rail as close to
  nominal as the identified γ_i allows. The direction of the tilt about u_i2 and
  the sign of γ_i are not identifiable (cos γ is even), so the
  description's γ_i is |γ_i|. If u_i2 is within 1e-9 rad of a_i, the tilt is
  towards the next base axis instead (X limb → Y, Y → Z, Z → X; the one after
  that if u_i2 is parallel to it too).
- Offsets: n_i is carried entirely by the slider offset error,
  δd0_i = (n_i − u_i2ᵀ(rail_i + carriage_i − attach_i) − axial_i1 − axial_i2) / cos γ_i,
  which makes n_i = δd0_i cos γ_i + u_i2ᵀ r_i (eq. 3) hold exactly even though the
  design's r_i is orthogonal to the nominal axis only, not to u_i2.
- d̄0 and the strokes: d̄0 from the parameter file, the strokes of the machine
  (the default machine unless one is given; prismatic limits [0, Δd_i]).
- Scale. A reduced file with a per-axis reading scale k_i ≠ 1 (the scale model
  of ``cpm calibrate ballbar``) is exported as a chain in slider travel
  q_i = k_i d_i (its plane model: the reduced one with d̄0_i → k_i d̄0_i, n_i = 0;
  prismatic limits [0, k_i Δd_i]) driven through a transmission of ratio k_i:
  joint position = k_i × actuator reading (no offset; the joint origin holds
  the slider at d_i = 0). The URDF writes it as a SimpleTransmission per motor
  joint with ``mechanicalReduction`` 1/k_i (joint = actuator / reduction), the
  MJCF as the actuator ``gear`` 1/k_i (control = reading). Readers that ignore
  transmissions (Pinocchio) see the joint coordinates q = k d. Plane files and
  reduced files with k = 1 have reduction and gear 1.

`calibrated_geometry` builds the geometry, checks its plane model against the
parameters and that the chain assembles at the corners of the stroke box;
`export_robot` writes the files (all or nothing, never clobbering without `force`).
"""

from __future__ import annotations

import itertools
import re
from dataclasses import replace
from pathlib import Path

import numpy as np

from cpm_model.core.exceptions import ConvergenceError, CpmError, GeometryError, InputError
from cpm_model.core.guarded_files import check_output_path, write_files
from cpm_model.descriptions.generation import generate_loop_yaml, generate_mjcf, generate_urdf
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.geometry import FullGeometry, LimbDesign, assemble
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "EXPORT_FORMATS",
    "calibrated_geometry",
    "export_paths",
    "export_robot",
    "reading_scale",
]

EXPORT_FORMATS = ("mjcf", "urdf")
"""Robot-description formats of `export_robot`."""

_PARALLEL_RAD = 1e-9
_MAX_GAMMA_DEG = 60.0  # LimbGeometry's limit on the angle between u_i1 and u_i2
_CHECK_AXIS = 1e-12
_CHECK_MM = 1e-9
_SUFFIXES = {"urdf": ".urdf", "mjcf": ".xml"}


def _unit_perp(v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Unit component of v orthogonal to the unit u (Gram-Schmidt, twice)."""
    w = v - (v @ u) * u
    w = w - (w @ u) * u
    return w / np.linalg.norm(w)


def _prismatic_axis(u2: np.ndarray, gamma_rad: float, towards) -> np.ndarray:
    """u_i1 at |γ| from u2, tilted towards the first of `towards` not parallel to u2."""
    for v in towards:
        v = np.asarray(v, dtype=float) / np.linalg.norm(v)
        if np.linalg.norm(v - (v @ u2) * u2) > _PARALLEL_RAD:
            g = abs(float(gamma_rad))
            return np.cos(g) * u2 + np.sin(g) * _unit_perp(v, u2)
    raise GeometryError("prismatic axis: no tilt direction found (internal)")


def _calibrated_design(design: LimbDesign, u2, gamma_rad, n_mm, d0_mm, towards) -> LimbDesign:
    u1 = _prismatic_axis(u2, gamma_rad, (design.prismatic_axis, *towards))
    out = replace(design, prismatic_axis=u1, revolute_axis=u2, d0_mm=d0_mm, d0_error_mm=0.0)
    u1, u2 = out.prismatic_axis, out.revolute_axis  # as stored (normalised)
    fixed = float(u2 @ (out.rail_point_mm + out.carriage_mm - out.attach_mm))
    d0_error = (n_mm - fixed - float(out.axial_offsets_mm.sum())) / float(u1 @ u2)
    return replace(out, d0_error_mm=d0_error)


def reading_scale(params: PlaneParams | ReducedParams) -> np.ndarray:
    """The per-axis reading scale k [3] the export puts in the transmission (ones for a
    plane file): slider travel q_i = k_i d_i (`ParameterFamily.reading_scale`)."""
    return family_of(params).reading_scale(params)


def _plane_of(params) -> PlaneParams:
    """The plane model of the exported chain in slider travel q = k d (module docstring)."""
    fam = family_of(params)
    if fam.plane_of_travel is None:
        raise InputError(f"params: the {fam.name} family has no plane model to export")
    return fam.plane_of_travel(params)


def _check_plane(geometry: FullGeometry, plane: PlaneParams) -> None:
    """Raise CpmError unless the geometry's plane model is `plane` (γ up to sign)."""
    got = geometry.plane_params()
    errors = {
        "normals": float(np.max(np.abs(got.normals - plane.normals))),
        "cos gamma": float(np.max(np.abs(np.cos(got.gamma_rad) - np.cos(plane.gamma_rad)))),
        "n_mm": float(np.max(np.abs(got.n_mm - plane.n_mm))),
        "d0_mm": float(np.max(np.abs(got.d0_mm - plane.d0_mm))),
    }
    limits = {"normals": _CHECK_AXIS, "cos gamma": _CHECK_AXIS, "n_mm": _CHECK_MM, "d0_mm": 0.0}
    for key, err in errors.items():
        if not err <= limits[key]:
            raise CpmError(
                f"export: the exported chain's plane model differs in {key} by {err:.3g}"
            )


def calibrated_geometry(params: PlaneParams | ReducedParams, designs, strokes_mm) -> FullGeometry:
    """Full-chain geometry whose exact plane model is `params` (module docstring).

    params: a plane set (base frame) or a reduced set (its reduced frame, n_i = 0;
    with a scale k ≠ 1 the chain is in slider travel q = k d, d̄0_i → k_i d̄0_i).
    designs: the three nominal `LimbDesign`s to start from (a machine's
    `MachineSpec.designs()`); strokes_mm: the reading strokes Δd whose box (in slider
    travel k_i Δd_i) must assemble at its corners. Raises
    GeometryError if a limb's |γ_i| ≥ 60° or the chain cannot assemble; the result's
    `plane_params()` equals the plane form of `params` with γ_i → |γ_i| (checked to
    1e-12 on axes, 1e-9 mm on offsets).
    """
    plane = _plane_of(params)
    travel_mm = reading_scale(params) * np.asarray(strokes_mm, dtype=float)
    designs = tuple(designs)
    if len(designs) != 3 or not all(isinstance(ds, LimbDesign) for ds in designs):
        raise InputError("designs: expected three LimbDesign")
    gamma_deg = np.degrees(np.abs(plane.gamma_rad))
    for i, g in enumerate(gamma_deg):
        if g >= _MAX_GAMMA_DEG:
            raise GeometryError(
                f"limbs[{i}]: |gamma| = {g:.6g} deg; a full chain needs |gamma| < "
                f"{_MAX_GAMMA_DEG:g} deg"
            )
    base_axes = np.eye(3)
    limbs = [
        _calibrated_design(
            ds,
            plane.normals[i],
            plane.gamma_rad[i],
            plane.n_mm[i],
            plane.d0_mm[i],
            towards=(base_axes[(i + 1) % 3], base_axes[(i + 2) % 3]),
        )
        for i, ds in enumerate(designs)
    ]
    geometry = assemble(limbs)
    _check_plane(geometry, plane)
    _check_assembles(geometry, travel_mm)
    return geometry


def _check_assembles(geometry: FullGeometry, strokes_mm) -> None:
    """The chain closes at the 8 corners of the stroke box (Pinocchio, warm-started)."""
    from cpm_model.descriptions.closed_loop import (
        ClosedLoopSolver,  # Pinocchio: only when exporting
    )

    solver = ClosedLoopSolver.from_geometry(geometry, strokes_mm)
    q = None
    for corner in itertools.product(*((0.0, float(s)) for s in strokes_mm)):
        try:
            q = solver.solve(np.array(corner), q_init=q).q
        except ConvergenceError:
            raise GeometryError(
                f"the exported chain does not assemble at the stroke corner d = "
                f"{list(corner)} mm (parameters too far from the default design)"
            ) from None


def export_paths(path, fmt: str) -> dict[str, Path]:
    """The files `export_robot` writes for PATH: {"urdf", "yaml"} (the YAML next to
    the .urdf, same stem) or {"mjcf"} (PATH itself, a .xml, e.g. .mjcf.xml)."""
    if fmt not in EXPORT_FORMATS:
        raise InputError(f"format: expected one of {list(EXPORT_FORMATS)}, got {fmt!r}")
    path = Path(path)
    suffix = _SUFFIXES[fmt]
    if not path.name.endswith(suffix) or path.name == suffix:
        raise InputError(f"{path}: expected a file name ending in {suffix} for --format {fmt}")
    if fmt == "urdf":
        return {"urdf": path, "yaml": path.with_suffix(".yaml")}
    return {"mjcf": path}


def _robot_name(path: Path) -> str:
    """A valid robot name from the file stem (name up to its first '.')."""
    stem = re.sub(r"[^A-Za-z0-9_-]", "_", path.name.split(".")[0])
    return stem if re.match(r"[A-Za-z_]", stem) else f"cpm_{stem}"


def export_robot(
    params: PlaneParams | ReducedParams,
    path,
    fmt: str,
    force: bool = False,
    designs=None,
    *,
    machine: MachineSpec,
) -> list[Path]:
    """Write the robot description of `calibrated_geometry(params, designs)`.

    machine: the `MachineSpec` whose designs (unless `designs` is given) and strokes
    the export starts from, and whose sections, material and pivot size the shapes.

    fmt "urdf": PATH (.urdf) and its loop YAML (same stem, .yaml);
    fmt "mjcf": PATH (.xml). A scale k ≠ 1 goes to the transmission (URDF
    mechanicalReduction, MJCF gear, both 1/k_i; module docstring). All files are
    written or none; existing ones are refused unless `force`; a missing folder is
    created when the files are written. Returns the paths written.
    """
    paths = export_paths(path, fmt)
    for out in paths.values():
        check_output_path(out, force=force, make_dirs=True)
    strokes = machine.strokes_mm
    if designs is None:
        designs = machine.designs()
    geometry = calibrated_geometry(params, designs, strokes)
    name = _robot_name(paths[fmt])
    k = reading_scale(params)
    if fmt == "urdf":
        urdf = generate_urdf(geometry, strokes, name=name, machine=machine, scale=k)
        texts = {paths["urdf"].name: urdf, paths["yaml"].name: generate_loop_yaml(geometry)}
    else:
        mjcf = generate_mjcf(geometry, strokes, name=name, machine=machine, scale=k)
        texts = {paths["mjcf"].name: mjcf}
    return write_files(paths[fmt].parent, texts, force=force)
