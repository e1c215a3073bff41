"""Compliance of a per-joint error model over the stroke box, and its sensitivity.

For an error model with a declared stiffness (`cpm_model.joint_errors.compliance`), every
parameter is set to one size (`ANGLE_SIZE_DEG` for angles, `OFFSET_SIZE_MM` for
offsets, all positive) and the compliant equilibrium is solved at a grid of readings
spanning the stroke box: platform displacement from the error-free chain [µm, base
frame], the same less its value at the stress-free pose (the part a re-zeroing of
the readings there cannot remove), platform tilt about base x and y and rotation
[µrad], and the largest joint moment [N·m]. The same is repeated with the
stress-free pose at the corner d = 0 and at the box centre, and with the stiffness
as declared, bearing only (uniform: links rigid), and the bearing value × 0.1 and ×
10 against the links (joint-to-link ratio); a declaration without links is compared
with `REFERENCE_LINKS` (a stated assumption, marked as such). Per parameter, the
first-order response G = ∂P/∂e at the declared stiffness gives the largest
displacement and moment per size. Gravity is left out.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from cpm_model.joint_errors.compliance import CompliantErrorChain
    from cpm_model.joint_errors.model import ErrorModel
    from cpm_model.machines.machine_file import MachineSpec
    from cpm_model.machines.stiffness import ChainStiffness

__all__ = [
    "ANGLE_SIZE_DEG",
    "OFFSET_SIZE_MM",
    "REFERENCE_LINKS",
    "compliance_markdown",
    "compliance_poses",
    "run_compliance_study",
    "size_vector",
]

ANGLE_SIZE_DEG = 0.01
"""Size of every angle parameter in the study [deg]."""

OFFSET_SIZE_MM = 0.01
"""Size of every offset parameter in the study [mm]."""

REFERENCE_LINKS = {
    "material": "aluminium",
    "shape": "rectangular",
    "width_mm": 40.0,
    "depth_mm": 40.0,
}
"""Link section compared with a declaration that has no links (assumed, 40 mm square
aluminium: EI/L ≈ 4e4 N·m/rad at 373 mm)."""


def size_vector(model: ErrorModel) -> np.ndarray:
    """[m] every parameter of `model` at its study size (rad or mm)."""
    return np.array(
        [np.radians(ANGLE_SIZE_DEG) if p.is_angle else OFFSET_SIZE_MM for p in model.parameters]
    )


def compliance_poses(strokes_mm: Iterable[float], n_per_axis: int = 3) -> np.ndarray:
    """Grid of readings [n³ x 3, mm] of the stroke box, corners included."""
    axes = [np.linspace(0.0, s, n_per_axis) for s in strokes_mm]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _case(
    compliant: CompliantErrorChain, d_rows: ArrayLike, e: ArrayLike, d_sf: np.ndarray
) -> dict[str, Any]:
    sols = compliant.equilibria(d_rows, e, d_sf)
    ref = compliant.solve(d_sf, e)
    disp = np.array([s.displacement_mm for s in sols])
    rot = np.array([s.platform_rotation_rad for s in sols])
    return {
        "stress_free_mm": [float(v) for v in d_sf],
        "max_displacement_um": float(np.linalg.norm(disp, axis=1).max() * 1e3),
        "max_displacement_from_stress_free_um": float(
            np.linalg.norm(disp - ref.displacement_mm, axis=1).max() * 1e3
        ),
        "max_joint_moment_Nm": float(max(s.max_joint_moment_Nm for s in sols)),
        "max_platform_rotation_urad": float(np.linalg.norm(rot, axis=1).max() * 1e6),
        "platform_tilt_range_urad": [float(np.ptp(rot[:, k]) * 1e6) for k in (0, 1)],
        "max_platform_tilt_urad": float(np.linalg.norm(rot[:, :2], axis=1).max() * 1e6),
    }


def _variants(stiffness: ChainStiffness, machine: MachineSpec) -> list[tuple[str, ChainStiffness]]:
    from cpm_model.machines.stiffness import parse_stiffness

    out = [("declared", stiffness)]
    links = stiffness
    if stiffness.material is None:
        table = {
            "bearing_Nm_per_rad": stiffness.bearing_Nm_per_rad,
            "bearing_source": stiffness.bearing_source,
            "links": REFERENCE_LINKS,
        }
        links = parse_stiffness(table, "reference links", machine)
        out.append(("reference links 40 mm square aluminium (assumed)", links))
    else:
        out.append(
            ("bearing only (links rigid)", stiffness.with_values(material=None, section=None))
        )
    k = links.bearing_Nm_per_rad
    out.append(("bearing x 0.1 vs links", links.with_values(bearing_Nm_per_rad=0.1 * k)))
    out.append(("bearing x 10 vs links", links.with_values(bearing_Nm_per_rad=10.0 * k)))
    return out


def run_compliance_study(
    machine: MachineSpec,
    model: ErrorModel,
    stiffness: ChainStiffness,
    stress_free_mm: ArrayLike | None = None,
    grid: int = 3,
) -> dict[str, Any]:
    """The compliance section (module docstring) as a JSON-ready dict."""
    from cpm_model.joint_errors.chain import ErrorChain
    from cpm_model.joint_errors.compliance import CompliantErrorChain

    geometry = machine.geometry()
    chain = ErrorChain(geometry, model)
    d_rows = compliance_poses(machine.strokes_mm, grid)
    declared_sf = (
        np.array(stiffness.stress_free_mm) if stress_free_mm is None else np.ravel(stress_free_mm)
    )
    centre = np.asarray(machine.strokes_mm, dtype=float) / 2.0
    e = size_vector(model)
    rows = []
    for name, variant in _variants(stiffness, machine):
        compliant = CompliantErrorChain(chain, variant)
        for sf_name, d_sf in (
            ("declared", declared_sf),
            ("corner", np.zeros(3)),
            ("centre", centre),
        ):
            if sf_name != "declared" and np.allclose(d_sf, declared_sf):
                continue
            row = {"stiffness": name, "stress_free": sf_name}
            row.update(_case(compliant, d_rows, e, d_sf))
            rows.append(row)
    compliant = CompliantErrorChain(chain, stiffness)
    responses = compliant.responses(d_rows, declared_sf)
    g = np.array([r.position_mm for r in responses]) * e  # [n x 3 x m] per size
    moments = np.array([np.linalg.norm(r.joint_moment_Nm, axis=1) for r in responses]) * e
    per_parameter = [
        {
            "parameter": p.label,
            "size": float(ANGLE_SIZE_DEG if p.is_angle else OFFSET_SIZE_MM),
            "unit": p.unit,
            "max_displacement_um": float(np.linalg.norm(g[:, :, k], axis=1).max() * 1e3),
            "max_joint_moment_Nm": float(moments[:, :, k].max()),
        }
        for k, p in enumerate(model.parameters)
    ]
    return {
        "assumptions": (
            "bending of every revolute bearing and lumped link-end beam springs "
            "(cpm_model.joint_errors.compliance); carriages, guides, actuators and platform "
            "rigid; gravity left out"
        ),
        "angle_size_deg": ANGLE_SIZE_DEG,
        "offset_size_mm": OFFSET_SIZE_MM,
        "poses": int(len(d_rows)),
        "stiffness": stiffness.summary(geometry),
        "stress_free_mm": declared_sf.tolist(),
        "cases": rows,
        "per_parameter": per_parameter,
    }


def compliance_markdown(section: dict) -> str:
    """The report.md section of `run_compliance_study`'s dict."""
    from cpm_model.core.markdown import markdown_table

    st = section["stiffness"]
    lines = [
        "## Compliance",
        "",
        f"Every parameter at {section['angle_size_deg']}° (angles) / "
        f"{section['offset_size_mm']} mm (offsets); {section['poses']} poses of the stroke "
        f"box; {section['assumptions']}. Bearing {st['bearing_Nm_per_rad']:g} N·m/rad "
        f"({st['bearing_source']}); joint stiffness {st['joint_stiffness_min_Nm_per_rad']:.3g}"
        f"–{st['joint_stiffness_max_Nm_per_rad']:.3g} N·m/rad.",
    ]
    if "links" in st:
        lk = st["links"]
        eil = ", ".join(f"{v:.3g} ({k} mm)" for k, v in lk["EI_over_L_Nm_per_rad"].items())
        lines.append(
            f"Links: {lk['shape']} {lk['width_mm']:g} × {lk['depth_mm']:g} mm, wall "
            f"{lk['wall_mm']:g} mm, {lk['material_source']}; EI/L = {eil} N·m/rad."
        )
    header = ["stiffness", "stress-free", "d_sf [mm]", "max ΔP [µm]", "ΔP less ΔP(d_sf) [µm]"]
    header += ["max moment [N·m]", "max tilt x,y [µrad]", "max rotation [µrad]"]
    cases = [
        [r["stiffness"], r["stress_free"], ", ".join(f"{v:g}" for v in r["stress_free_mm"])]
        + [
            f"{r[key]:.3g}"
            for key in (
                "max_displacement_um",
                "max_displacement_from_stress_free_um",
                "max_joint_moment_Nm",
                "max_platform_tilt_urad",
                "max_platform_rotation_urad",
            )
        ]
        for r in section["cases"]
    ]
    lines += ["", *markdown_table(header, cases)]
    lines += ["", "First order, declared stiffness, per parameter at its size:", ""]
    per_parameter = [
        [p["parameter"], f"{p['size']:g} {p['unit']}", f"{p['max_displacement_um']:.3g}"]
        + [f"{p['max_joint_moment_Nm']:.3g}"]
        for p in section["per_parameter"]
    ]
    header = ["parameter", "size", "max ΔP [µm]", "max moment [N·m]"]
    lines += markdown_table(header, per_parameter)
    return "\n".join(lines) + "\n"
