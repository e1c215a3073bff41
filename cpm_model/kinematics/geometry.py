"""Full 3-PRRR chain geometry (base frame, millimetres) and its plane model.

A limb i is a prismatic joint along u_i1 followed by three revolute joints about
axes parallel to u_i2, at points A_i, M_i, B_i, then the platform point P:

    slider   s_i = rail_point + (d_i + d̄0_i + δd0_i) u_i1
    A_i = s_i + carriage,  M_i = A_i + link1,  B_i = M_i + link2,  P = B_i − attach

`LimbGeometry` stores those vectors at the home configuration (d = 0, revolute
angles 0, platform orientation = base orientation). `LimbDesign` states a limb
by link lengths and offsets; `assemble` solves the home pose of every limb so
the three chains meet at one platform. With parallel revolute axes the plane
model is exact: u_i2ᵀ P = (d_i + d̄0_i) cos γ_i + n_i with
n_i = δd0_i cos γ_i + u_i2ᵀ r_i (eq. 3), r_i = rail_point + carriage + link1 +
link2 − attach.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import GeometryError
from cpm_model.core.validation import (
    check_fields,
    finite_float,
    frozen_vector,
    unit_vector,
    vector3,
)
from cpm_model.kinematics.params import PlaneParams

__all__ = [
    "FullGeometry",
    "LimbDesign",
    "LimbGeometry",
    "assemble",
    "perturb_design",
    "rotate_about",
]

_HOME_TOL_MM = 1e-9


def rotate_about(v: ArrayLike, axis: ArrayLike, angle_rad: float) -> np.ndarray:
    """Rotate vector v about the unit `axis` by `angle_rad` (exp3 of axis · angle)."""
    import pinocchio as pin  # loaded on first use: geometry is imported by every model

    rot = pin.exp3(np.asarray(axis, dtype=float) * float(angle_rad))
    return rot @ np.asarray(v, dtype=float)


@dataclass(frozen=True)
class _LimbRail:
    """The fields a limb's geometry and its design share: rail, offsets, axes, carriage."""

    rail_point_mm: np.ndarray
    prismatic_axis: np.ndarray
    d0_mm: float
    d0_error_mm: float
    revolute_axis: np.ndarray
    carriage_mm: np.ndarray

    def slider_mm(self, d_mm: float) -> np.ndarray:
        """Slider point s_i for actuator reading d_mm (base frame)."""
        return self.rail_point_mm + (d_mm + self.d0_mm + self.d0_error_mm) * self.prismatic_axis


@dataclass(frozen=True)
class LimbGeometry(_LimbRail):
    """One PRRR limb at the home configuration, base frame [mm].

    rail_point_mm: point of the prismatic axis where d_i + d0_i = 0.
    prismatic_axis: unit u_i1. revolute_axis: unit u_i2 (u_i1ᵀu_i2 > 0).
    d0_mm: nominal offset d̄0_i; d0_error_mm: offset error δd0_i.
    carriage_mm: slider point → A_i; link1_mm: A_i → M_i; link2_mm: M_i → B_i.
    attach_mm: P → B_i in the platform frame.
    """

    link1_mm: np.ndarray
    link2_mm: np.ndarray
    attach_mm: np.ndarray

    def __post_init__(self) -> None:
        check_fields(
            self,
            rail_point_mm=vector3,
            carriage_mm=vector3,
            link1_mm=vector3,
            link2_mm=vector3,
            attach_mm=vector3,
            prismatic_axis=unit_vector,
            revolute_axis=unit_vector,
            d0_mm=finite_float,
            d0_error_mm=finite_float,
        )
        if float(self.prismatic_axis @ self.revolute_axis) < 0.5:
            raise GeometryError("revolute_axis: expected within 60 deg of prismatic_axis")

    @property
    def cos_gamma(self) -> float:
        """cos γ_i = u_i1ᵀ u_i2."""
        return float(self.prismatic_axis @ self.revolute_axis)

    @property
    def gamma_rad(self) -> float:
        """Incident angle γ_i ≥ 0 between u_i1 and u_i2 [rad]."""
        return float(np.arccos(np.clip(self.cos_gamma, -1.0, 1.0)))

    def home_platform_mm(self) -> np.ndarray:
        """Platform point P reached by this limb at the home configuration."""
        return (
            self.slider_mm(0.0)
            + self.carriage_mm
            + self.link1_mm
            + self.link2_mm
            - (self.attach_mm)
        )

    @property
    def r_mm(self) -> np.ndarray:
        """r_i of eq. 3 (everything but the actuator travel), base frame [mm]."""
        return (
            self.rail_point_mm + self.carriage_mm + self.link1_mm + self.link2_mm - (self.attach_mm)
        )

    @property
    def n_mm(self) -> float:
        """Total offset n_i = δd0_i cos γ_i + r_iᵀ u_i2 (eq. 3) [mm]."""
        return self.d0_error_mm * self.cos_gamma + float(self.r_mm @ self.revolute_axis)


def _three_limbs(value: Iterable[object], name: str) -> tuple[object, ...]:
    limbs = tuple(value)
    if len(limbs) != 3 or not all(isinstance(x, LimbGeometry) for x in limbs):
        raise GeometryError(f"{name}: expected three LimbGeometry")
    return limbs


@dataclass(frozen=True)
class FullGeometry:
    """The three limbs of a 3-PRRR, assembled at home (base frame, mm)."""

    limbs: tuple[LimbGeometry, ...]

    def __post_init__(self) -> None:
        check_fields(self, limbs=_three_limbs)
        homes = [limb.home_platform_mm() for limb in self.limbs]
        gap = max(float(np.linalg.norm(h - homes[0])) for h in homes)
        if gap > _HOME_TOL_MM:
            raise GeometryError(f"limbs: the chains do not meet at home (gap {gap:.3g} mm)")

    @property
    def home_platform_mm(self) -> np.ndarray:
        """Platform point P at the home configuration (d = 0), base frame."""
        return self.limbs[0].home_platform_mm()

    @property
    def d0_mm(self) -> np.ndarray:
        """Nominal offsets d̄0 [mm]."""
        return np.array([limb.d0_mm for limb in self.limbs])

    def plane_params(self) -> PlaneParams:
        """The exact plane model of this geometry (eq. 3–5)."""
        return PlaneParams(
            normals=np.vstack([limb.revolute_axis for limb in self.limbs]),
            gamma_rad=np.array([limb.gamma_rad for limb in self.limbs]),
            n_mm=np.array([limb.n_mm for limb in self.limbs]),
            d0_mm=self.d0_mm,
        )


@dataclass(frozen=True)
class LimbDesign(_LimbRail):
    """A limb stated by lengths and offsets; `assemble` finds its home pose.

    link_lengths_mm: (ℓ_i1, ℓ_i2), the in-plane lengths A→M and M→B.
    axial_offsets_mm: offsets of M and B along u_i2 from the previous joint.
    elbow: +1 or −1, the side of A→B on which M sits (about u_i2).
    Other fields as in `LimbGeometry`.
    """

    link_lengths_mm: np.ndarray
    axial_offsets_mm: np.ndarray
    attach_mm: np.ndarray
    elbow: int = 1

    def __post_init__(self) -> None:
        vector2 = partial(frozen_vector, size=2)
        check_fields(
            self,
            rail_point_mm=vector3,
            carriage_mm=vector3,
            attach_mm=vector3,
            link_lengths_mm=vector2,
            axial_offsets_mm=vector2,
            prismatic_axis=unit_vector,
            revolute_axis=unit_vector,
        )
        if np.any(self.link_lengths_mm <= 0):
            raise GeometryError(f"link_lengths_mm: expected > 0, got {self.link_lengths_mm}")
        if self.elbow not in (1, -1):
            raise GeometryError(f"elbow: expected +1 or -1, got {self.elbow!r}")


def _plane_point(designs: Sequence[LimbDesign]) -> np.ndarray:
    """Home platform point from the three limb planes (the design's plane model)."""
    normals = np.vstack([ds.revolute_axis for ds in designs])
    rhs = []
    for ds in designs:
        u = ds.revolute_axis
        rhs.append(
            float(u @ (ds.slider_mm(0.0) + ds.carriage_mm - ds.attach_mm))
            + ds.axial_offsets_mm.sum()
        )
    return np.linalg.solve(normals, np.array(rhs))


def assemble(designs: Iterable[LimbDesign]) -> FullGeometry:
    """Solve the home pose of each limb so the three chains meet (planar 2R per limb)."""
    designs = tuple(designs)
    home = _plane_point(designs)
    limbs = []
    for i, ds in enumerate(designs):
        u = ds.revolute_axis
        a_point = ds.rail_point_mm + (ds.d0_mm + ds.d0_error_mm) * ds.prismatic_axis
        a_point = a_point + ds.carriage_mm
        w = home + ds.attach_mm - a_point - ds.axial_offsets_mm.sum() * u
        w = w - (w @ u) * u
        reach = float(np.linalg.norm(w))
        l1, l2 = ds.link_lengths_mm
        if not abs(l1 - l2) < reach < l1 + l2:
            raise GeometryError(
                f"limb {i + 1}: cannot assemble at home: A→B distance {reach:.3f} mm outside "
                f"({abs(l1 - l2):.3f}, {l1 + l2:.3f}) mm"
            )
        cos_a = (l1**2 + reach**2 - l2**2) / (2.0 * l1 * reach)
        dir1 = rotate_about(w / reach, u, ds.elbow * np.arccos(cos_a))
        link1 = l1 * dir1 + ds.axial_offsets_mm[0] * u
        link2 = (w - l1 * dir1) + ds.axial_offsets_mm[1] * u
        limbs.append(
            LimbGeometry(
                rail_point_mm=ds.rail_point_mm,
                prismatic_axis=ds.prismatic_axis,
                d0_mm=ds.d0_mm,
                d0_error_mm=ds.d0_error_mm,
                revolute_axis=u,
                carriage_mm=ds.carriage_mm,
                link1_mm=link1,
                link2_mm=link2,
                attach_mm=ds.attach_mm,
            )
        )
    return FullGeometry(limbs=tuple(limbs))


def _tilt(axis: ArrayLike, max_angle_rad: float, rng: np.random.Generator) -> np.ndarray:
    """Unit vector within `max_angle_rad` of `axis`, uniform angle, random direction."""
    axis = np.asarray(axis, dtype=float)
    perp = np.cross(axis, rng.normal(size=3))
    perp /= np.linalg.norm(perp)
    return rotate_about(axis, perp, rng.uniform(0.0, max_angle_rad))


def perturb_design(
    design: LimbDesign,
    rng: np.random.Generator,
    angle_rad: float = np.radians(0.5),
    offset_mm: float = 2.0,
    length_mm: float = 1.0,
) -> LimbDesign:
    """A random actual limb near `design`: axis errors ≤ angle_rad (u_i1 tilted, and
    u_i2 at incident angle ≤ angle_rad to it), offsets ≤ offset_mm per component
    (δd0, carriage, attachment, axial offsets), link lengths within ±length_mm."""
    u1 = _tilt(design.prismatic_axis, angle_rad, rng)
    u2 = _tilt(u1, angle_rad, rng)

    def off(n: int) -> np.ndarray:
        return rng.uniform(-offset_mm, offset_mm, size=n)

    return replace(
        design,
        prismatic_axis=u1,
        revolute_axis=u2,
        d0_error_mm=design.d0_error_mm + float(off(1)[0]),
        carriage_mm=design.carriage_mm + off(3),
        attach_mm=design.attach_mm + off(3),
        axial_offsets_mm=design.axial_offsets_mm + off(2),
        link_lengths_mm=design.link_lengths_mm + rng.uniform(-length_mm, length_mm, size=2),
    )
