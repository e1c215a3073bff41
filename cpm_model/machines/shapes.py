"""Solid shapes of a 3-PRRR for its robot descriptions and drawings (metres).

Every body of the generated URDF/MJCF tree (`cpm_model.descriptions.generation`) carries a few
primitives sized from the machine; the same `Shape` list feeds the URDF
``<visual>``/``<collision>``, the MJCF ``<geom>`` and the matplotlib drawing, and
the inertial of each body is the sum of its shapes' inertias (uniform density
of the declared material, all solid except the tubes; the base link is fixed,
so its mass only makes the file complete). With D the link outer diameter and
t its wall:

==============  =========  ====================================================
body            shape      size
==============  =========  ====================================================
base_link       rail i     box along u_i1 over the stroke plus one carriage
                           length (3 D), section D x D
base_link       pivot      sphere of diameter D at the ball-bar pivot
limb{i}_slider  carriage   box 3 D along u_i1, 2 D x 2 D section, at the slider
limb{i}_slider  strut      tube (D, t) slider → A, when |carriage| > 1.5 D
limb{i}_link1   axle A     cylinder along u_i2, diameter 1.5 D, length 1.5 D
limb{i}_link1   link       tube (D, t) A → M
limb{i}_link2   axle M     as axle A; link tube M → B
limb{i}_link3   axle B     as axle A
platform        plate      cylinder along base Z at P, radius = the largest
                           horizontal |attach_i|, thickness from the sections
==============  =========  ====================================================

A shape's frame: local z is its axis (box length, cylinder axis), obtained by
the minimal rotation from base Z; positions and rotations are in the body
frame, which at the home configuration is parallel to the base frame and sits
at the body's joint point (slider origin, A_i, M_i, B_i, P). The tube bore is
not drawn: it enters the mass and inertia only.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.units import mm_to_m
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.machines.machine_file import MaterialSpec, SectionSpec

__all__ = [
    "BODY_NAMES",
    "ROLE_RGBA",
    "SHAPE_KINDS",
    "Shape",
    "body_inertia",
    "body_origins_m",
    "machine_shapes",
    "shape_inertia",
]

SHAPE_KINDS = ("box", "cylinder", "sphere")
"""Primitive kinds: box (full sizes x, y, z), cylinder (radius, length), sphere (radius)."""

BODY_NAMES = (
    "base_link",
    *(f"limb{i}_{part}" for i in (1, 2, 3) for part in ("slider", "link1", "link2", "link3")),
    "platform",
)
"""Bodies that carry shapes, in tree order."""

ROLE_RGBA = {
    "rail": "0.6 0.6 0.65 1",
    "pivot": "0.8 0.1 0.1 1",
    "carriage": "0.2 0.4 0.8 1",
    "strut": "0.2 0.4 0.8 1",
    "axle": "0.25 0.25 0.25 1",
    "link": "0.9 0.55 0.1 1",
    "plate": "0.2 0.65 0.3 1",
}
"""Colour (URDF/MJCF rgba text) of each shape role."""

_CARRIAGE_LENGTH = 3.0  # x D, along the prismatic axis
_CARRIAGE_WIDTH = 2.0  # x D
_RAIL_WIDTH = 1.0  # x D
_AXLE_DIAMETER = 1.5  # x D
_AXLE_LENGTH = 1.5  # x D
_PIVOT_DIAMETER = 1.0  # x D
_MIN_STRUT = 1.5  # x D: shorter carriage offsets have no strut


@dataclass(frozen=True)
class Shape:
    """One primitive of a body (metres, body frame at the home configuration).

    body: the URDF link / MJCF body name. name: unique shape name. role: rail,
    pivot, carriage, strut, axle, link or plate (colour and drawing).
    kind: one of `SHAPE_KINDS`. center_m: centre in the body frame.
    rotation: [3 x 3] shape frame → body frame (local z = the shape's axis).
    size_m: box (x, y, z) full sizes; cylinder (radius, length); sphere (radius,).
    bore_radius_m: inner radius of a tube (cylinder only; 0 = solid).
    collide: True if the MJCF gives it contacts; False for visual-only shapes.
    """

    body: str
    name: str
    role: str
    kind: str
    center_m: np.ndarray
    rotation: np.ndarray
    size_m: tuple[float, ...]
    bore_radius_m: float = 0.0
    collide: bool = True

    def __post_init__(self) -> None:
        if self.kind not in SHAPE_KINDS:
            raise InputError(f"kind: expected one of {SHAPE_KINDS}, got {self.kind!r}")
        center = np.array(self.center_m, dtype=float).reshape(3)
        rotation = np.array(self.rotation, dtype=float).reshape(3, 3)
        center.setflags(write=False)
        rotation.setflags(write=False)
        object.__setattr__(self, "center_m", center)
        object.__setattr__(self, "rotation", rotation)
        object.__setattr__(self, "size_m", tuple(float(s) for s in self.size_m))

    @property
    def volume_m3(self) -> float:
        """Material volume [m³] (tube bore removed)."""
        if self.kind == "box":
            return float(np.prod(self.size_m))
        if self.kind == "cylinder":
            radius, length = self.size_m
            return float(np.pi * (radius**2 - self.bore_radius_m**2) * length)
        return float(4.0 / 3.0 * np.pi * self.size_m[0] ** 3)

    @property
    def axis(self) -> np.ndarray:
        """Unit axis (local z) in the body frame."""
        return self.rotation[:, 2].copy()


def _z_to(axis: ArrayLike) -> np.ndarray:
    """Minimal rotation taking base Z onto the unit `axis` (identity if parallel)."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    z = np.array([0.0, 0.0, 1.0])
    if a @ z < -1.0 + 1e-12:  # antiparallel: half turn about X
        return np.diag([1.0, -1.0, -1.0])
    rot = pin.Quaternion.FromTwoVectors(z, a).toRotationMatrix()
    rot[np.abs(rot) < 1e-15] = 0.0  # exact zeros for axis-aligned shapes
    return rot


def _between(p_m: ArrayLike, q_m: ArrayLike) -> tuple[np.ndarray, np.ndarray, float]:
    """(centre, rotation, length) of a segment p → q [m]."""
    p, q = np.asarray(p_m, dtype=float), np.asarray(q_m, dtype=float)
    v = q - p
    return 0.5 * (p + q), _z_to(v), float(np.linalg.norm(v))


def body_origins_m(geometry: FullGeometry) -> dict[str, np.ndarray]:
    """Home-configuration body origins, base frame [m]: slider origin, A_i, M_i,
    B_i, platform point P (base_link at the base origin)."""
    out = {"base_link": np.zeros(3)}
    for i, limb in enumerate(geometry.limbs, start=1):
        s = limb.slider_mm(0.0)
        a = s + limb.carriage_mm
        m = a + limb.link1_mm
        b = m + limb.link2_mm
        for part, point in (("slider", s), ("link1", a), ("link2", m), ("link3", b)):
            out[f"limb{i}_{part}"] = mm_to_m(point)
    out["platform"] = mm_to_m(geometry.home_platform_mm)
    return out


def machine_shapes(
    geometry: FullGeometry,
    strokes_mm: ArrayLike,
    sections: SectionSpec,
    pivot_mm: ArrayLike | None = None,
) -> tuple[Shape, ...]:
    """The shapes of every body (module table), body frames, metres.

    geometry: the chain at home (base frame, mm). strokes_mm: Δd_i [mm] (rail
    lengths). sections: link diameter, wall and platform thickness. pivot_mm:
    ball-bar pivot, base frame [mm] (None: no pivot sphere).
    """
    pivot = None if pivot_mm is None else mm_to_m(np.asarray(pivot_mm, dtype=float))
    strokes = mm_to_m(np.asarray(strokes_mm, dtype=float))
    dia = mm_to_m(sections.link_outer_diameter_mm)
    bore = max(0.0, dia / 2.0 - mm_to_m(sections.link_wall_mm))
    origins = body_origins_m(geometry)
    shapes: list[Shape] = []

    def add(
        body: str,
        name: str,
        role: str,
        kind: str,
        center_world: ArrayLike,
        rotation: np.ndarray,
        size: tuple[float, ...],
        bore_r: float = 0.0,
        collide: bool = True,
    ) -> None:
        center = np.asarray(center_world, dtype=float) - origins[body]
        shapes.append(Shape(body, name, role, kind, center, rotation, size, bore_r, collide))

    def tube(body: str, name: str, role: str, p: ArrayLike, q: ArrayLike) -> None:
        center, rot, length = _between(p, q)
        add(body, name, role, "cylinder", center, rot, (dia / 2.0, length), bore)

    def axle(body: str, name: str, point: ArrayLike, axis: ArrayLike) -> None:
        size = (_AXLE_DIAMETER * dia / 2.0, _AXLE_LENGTH * dia)
        add(body, name, "axle", "cylinder", point, _z_to(axis), size)

    carriage_len = _CARRIAGE_LENGTH * dia
    for i, limb in enumerate(geometry.limbs, start=1):
        p = f"limb{i}"
        u1, u2 = limb.prismatic_axis, limb.revolute_axis
        s0 = origins[f"{p}_slider"]
        rail_len = strokes[i - 1] + carriage_len
        add(
            "base_link",
            f"{p}_rail",
            "rail",
            "box",
            s0 + 0.5 * strokes[i - 1] * u1,
            _z_to(u1),
            (_RAIL_WIDTH * dia, _RAIL_WIDTH * dia, rail_len),
        )
        width = _CARRIAGE_WIDTH * dia
        add(
            f"{p}_slider",
            f"{p}_carriage",
            "carriage",
            "box",
            s0,
            _z_to(u1),
            (width, width, carriage_len),
        )
        a, m, b = (origins[f"{p}_link{k}"] for k in (1, 2, 3))
        if np.linalg.norm(a - s0) > _MIN_STRUT * dia:
            tube(f"{p}_slider", f"{p}_strut", "strut", s0, a)
        axle(f"{p}_link1", f"{p}_axle_A", a, u2)
        tube(f"{p}_link1", f"{p}_link1_tube", "link", a, m)
        axle(f"{p}_link2", f"{p}_axle_M", m, u2)
        tube(f"{p}_link2", f"{p}_link2_tube", "link", m, b)
        axle(f"{p}_link3", f"{p}_axle_B", b, u2)
    radius = max(float(np.hypot(*mm_to_m(limb.attach_mm)[:2])) for limb in geometry.limbs)
    thickness = mm_to_m(sections.platform_thickness_mm)
    add(
        "platform",
        "platform_plate",
        "plate",
        "cylinder",
        origins["platform"],
        np.eye(3),
        (radius, thickness),
    )
    if pivot is None:
        return tuple(shapes)
    add(
        "base_link",
        "ballbar_pivot",
        "pivot",
        "sphere",
        pivot,
        np.eye(3),
        (_PIVOT_DIAMETER * dia / 2.0,),
        collide=False,
    )
    return tuple(shapes)


def shape_inertia(shape: Shape, density_kg_m3: float) -> pin.Inertia:
    """Spatial inertia of a uniform-density shape about its body frame origin
    (mass [kg], centre [m], rotational inertia [kg m²] in the body frame)."""
    rho = float(density_kg_m3)
    if shape.kind == "box":
        local = pin.Inertia.FromBox(rho * shape.volume_m3, *shape.size_m)
    elif shape.kind == "cylinder":
        radius, length = shape.size_m
        full = pin.Inertia.FromCylinder(rho * np.pi * radius**2 * length, radius, length)
        local = full
        if shape.bore_radius_m > 0.0:
            r_in = shape.bore_radius_m
            core = pin.Inertia.FromCylinder(rho * np.pi * r_in**2 * length, r_in, length)
            local = pin.Inertia(full.mass - core.mass, np.zeros(3), full.inertia - core.inertia)
    else:
        local = pin.Inertia.FromSphere(rho * shape.volume_m3, shape.size_m[0])
    return pin.SE3(shape.rotation, shape.center_m).act(local)


def body_inertia(shapes: Iterable[Shape], body: str, material: MaterialSpec) -> pin.Inertia:
    """Sum of the inertias of `body`'s shapes (`shape_inertia`), body frame;
    zero inertia if the body has no shape. material: its density."""
    density = material.density_kg_m3
    total = pin.Inertia.Zero()
    for shape in shapes:
        if shape.body == body:
            total = total + shape_inertia(shape, density)
    return total
