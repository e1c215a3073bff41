"""Drawing of a machine at a reading: the robot-description shapes in 3D (PNG).

The shapes are those of the generated URDF/MJCF (`cpm_model.machines.shapes`),
placed by the closed-loop solve of the chain at the readings d (Pinocchio,
`ClosedLoopSolver`), and drawn as shaded polygons with matplotlib's 3D axes
(Agg canvas; matplotlib is imported when a figure is made). Axes are the base
frame in millimetres.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.machines.machine_file import MachineSpec

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from cpm_model.machines.shapes import Shape

__all__ = ["body_placements", "draw_machine", "machine_figure", "shape_polygons_mm"]

_SEGMENTS = 24  # facets around a cylinder or sphere
_LIGHT = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


def _check(spec: MachineSpec, d_mm: ArrayLike | None) -> np.ndarray:
    if not isinstance(spec, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(spec).__name__}")
    lower, upper = spec.stroke_box_mm()
    d = 0.5 * (lower + upper) if d_mm is None else np.asarray(d_mm, dtype=float).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise InputError(f"reading: expected 3 finite numbers d1,d2,d3 in mm, got {d_mm!r}")
    if spec.outside_strokes(d).any():
        raise InputError(
            f"reading: d_mm = {d.tolist()} is outside the stroke box "
            f"[0, {list(spec.strokes_mm)}] mm"
        )
    i = spec.unclosed_limb(d)
    if i is not None:
        l1, l2 = spec.limbs[i].link_lengths_mm
        raise InputError(
            f"reading: d_mm = {d.tolist()}: the chain cannot close there: limb {i + 1}'s "
            f"links {l1:g} + {l2:g} mm cannot join A and B {spec.reach_mm(d)[i]:.6g} mm apart "
            f"(expected between {abs(l1 - l2):g} and {l1 + l2:g} mm); choose another reading"
        )
    return d


def body_placements(spec: MachineSpec, d_mm: ArrayLike | None = None) -> dict[str, Any]:
    """{body name: pinocchio.SE3 body → base frame [m]} at readings d_mm [mm]
    (default: the centre of the stroke box), from the closed-loop solve."""
    import pinocchio as pin

    from cpm_model.descriptions.closed_loop import ClosedLoopSolver
    from cpm_model.machines.shapes import BODY_NAMES

    d = _check(spec, d_mm)
    solver = ClosedLoopSolver.from_geometry(spec.geometry(), spec.strokes_mm)
    solution = solver.solve(d)
    model = solver.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, solution.q)
    return {name: data.oMf[model.getFrameId(name)].copy() for name in BODY_NAMES}


def _local_polygons(shape: Shape) -> list[np.ndarray]:
    """Polygons [k x 3] of a shape in its own frame (local z = axis) [m]."""
    if shape.kind == "box":
        hx, hy, hz = np.asarray(shape.size_m) / 2.0
        c = np.array(
            [[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]
        )
        faces = ((0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3))
        return [c[list(f)] for f in faces]
    t = np.linspace(0.0, 2.0 * np.pi, _SEGMENTS + 1)
    if shape.kind == "cylinder":
        r, length = shape.size_m
        ring = np.stack([r * np.cos(t), r * np.sin(t), np.zeros_like(t)], axis=1)
        lo, hi = ring - [0, 0, length / 2.0], ring + [0, 0, length / 2.0]
        sides = [np.array([lo[k], lo[k + 1], hi[k + 1], hi[k]]) for k in range(_SEGMENTS)]
        return [*sides, lo[:-1], hi[:-1][::-1]]
    r = shape.size_m[0]
    lat = np.linspace(-np.pi / 2.0, np.pi / 2.0, _SEGMENTS // 2 + 1)
    pts = r * np.stack(
        [
            np.cos(lat)[:, None] * np.cos(t)[None, :],
            np.cos(lat)[:, None] * np.sin(t)[None, :],
            np.repeat(np.sin(lat)[:, None], t.size, axis=1),
        ],
        axis=-1,
    )
    return [
        np.array([pts[i, k], pts[i, k + 1], pts[i + 1, k + 1], pts[i + 1, k]])
        for i in range(lat.size - 1)
        for k in range(_SEGMENTS)
    ]


def shape_polygons_mm(
    spec: MachineSpec, d_mm: ArrayLike | None = None
) -> tuple[list[np.ndarray], list[str]]:
    """(polygons, roles): every shape's facets in the base frame [mm] at readings
    d_mm, each polygon [k x 3], with the shape role of each polygon."""
    from cpm_model.machines.shapes import machine_shapes

    placements = body_placements(spec, d_mm)
    shapes = machine_shapes(spec.geometry(), spec.strokes_mm, spec.sections, spec.ballbar.pivot_mm)
    polygons, roles = [], []
    for shape in shapes:
        body = placements[shape.body]
        rot = body.rotation @ shape.rotation
        origin = body.rotation @ shape.center_m + body.translation
        for poly in _local_polygons(shape):
            polygons.append(1000.0 * (poly @ rot.T + origin))
            roles.append(shape.role)
    return polygons, roles


def _shaded(polygons: Sequence[np.ndarray], roles: Sequence[str]) -> np.ndarray:
    from cpm_model.machines.shapes import ROLE_RGBA

    colours = []
    for poly, role in zip(polygons, roles, strict=True):
        rgba = np.array([float(x) for x in ROLE_RGBA[role].split()])
        normal = np.cross(poly[1] - poly[0], poly[2] - poly[0])
        norm = np.linalg.norm(normal)
        light = abs(float(normal @ _LIGHT)) / norm if norm > 0 else 1.0
        colours.append(np.append(rgba[:3] * (0.45 + 0.55 * light), rgba[3]))
    return np.array(colours)


def machine_figure(
    spec: MachineSpec,
    d_mm: ArrayLike | None = None,
    elev_deg: float = 22.0,
    azim_deg: float = -58.0,
) -> Figure:
    """A matplotlib Figure of the machine at readings d_mm [mm] (default: the
    centre of the stroke box), base frame axes in mm, viewed from elev/azim [deg]."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    from analysis.circle_tests.plots import new_figure

    d = _check(spec, d_mm)
    polygons, roles = shape_polygons_mm(spec, d)
    fig = new_figure(8.0, 7.0)
    ax = fig.add_subplot(projection="3d")
    points = np.vstack(polygons)
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float(np.max(hi - lo)) * 1.05
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_zlim(centre[2] - half, centre[2] + half)
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.add_collection3d(
        Poly3DCollection(polygons, facecolors=_shaded(polygons, roles), edgecolors="none"),
        autolim=False,
    )
    ax.view_init(elev=elev_deg, azim=azim_deg)
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    p = spec.platform_mm(d)
    reading = ", ".join(f"{v:g}" for v in d)
    ax.set_title(
        f"{spec.name}: d = ({reading}) mm\n"
        f"platform P = ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm, base frame",
        fontsize=10,
    )
    return fig


def draw_machine(
    spec: MachineSpec, d_mm: ArrayLike | None, path: str | Path, force: bool = False, dpi: int = 110
) -> Path:
    """Render the machine at readings d_mm [mm] (None: centre of the stroke box)
    to a PNG at `path` (atomic; refuses to overwrite unless `force`)."""
    from analysis.circle_tests.plots import save_figure_png

    return save_figure_png(machine_figure(spec, d_mm), path, force=force, dpi=dpi)
