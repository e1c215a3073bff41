"""Twist angles between adjacent revolute axes of each limb (paper, section 6).

A limb's revolute joints A_i, M_i, B_i are parallel to u_i2 in the plane model.
`TwistGeometry` adds two twist angles per limb, in the Denavit-Hartenberg sense
(rotation of the next axis about the common normal of the two axes):

* twist_rad[i, 0] = τ_i1 between the A and M axes, taken about e_i1, the unit
  direction of the link A_i → M_i projected perpendicular to u_i2:
  a_M = R(e_i1, τ_i1) u_i2;
* twist_rad[i, 1] = τ_i2 between the M and B axes, about e_i2, the link M_i → B_i
  projected perpendicular to a_M: a_B = R(e_i2, τ_i2) a_M.

R(e, τ) is a right-handed rotation (Rodrigues). Joint positions are unchanged
(the home points A, M, B, P of `FullGeometry` stay exact): the twisted chain is
assembled without stress at the home configuration (d = 0, passive angles 0)
and binds elsewhere. Zero twist gives the parallel axes of `FullGeometry`
exactly (bit for bit), hence today's robot descriptions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .checks import check_fields
from .errors import GeometryError, InputError
from .geometry import FullGeometry, rotate_about

__all__ = ["MAX_TWIST_RAD", "TwistGeometry", "twist_from_deg"]

MAX_TWIST_RAD = float(np.radians(1.0))
"""Largest accepted |twist| [rad]: the model is a small-error model (1 deg)."""


def _unit_perpendicular(v: np.ndarray, axis: np.ndarray, what: str) -> np.ndarray:
    w = v - float(v @ axis) * axis
    norm = float(np.linalg.norm(w))
    if norm < 1e-9 * max(1.0, float(np.linalg.norm(v))):
        raise GeometryError(f"{what}: link is parallel to its joint axis; twist undefined")
    return w / norm


def _twists(value, name: str) -> np.ndarray:
    try:
        tw = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"twist_rad: expected [3 x 2] numbers, got {value!r}") from None
    if tw.shape != (3, 2) or not np.all(np.isfinite(tw)):
        raise InputError(f"twist_rad: expected [3 x 2] finite numbers, got {tw.tolist()}")
    if np.any(np.abs(tw) > MAX_TWIST_RAD):
        raise InputError(
            f"twist_rad: |twist| must be <= {np.degrees(MAX_TWIST_RAD):g} deg "
            f"(small-error model), got max {np.degrees(np.abs(tw).max()):.4g} deg"
        )
    tw = tw + 0.0  # −0 → 0
    tw.setflags(write=False)
    return tw


@dataclass(frozen=True)
class TwistGeometry:
    """A full 3-PRRR geometry with twisted revolute axes (base frame, mm, rad).

    geometry: the home geometry (points, prismatic and first revolute axes).
    twist_rad: [3 x 2] per limb (τ_i1 between A and M, τ_i2 between M and B) [rad],
    |τ| ≤ MAX_TWIST_RAD.
    """

    geometry: FullGeometry
    twist_rad: np.ndarray

    def __post_init__(self) -> None:
        if not isinstance(self.geometry, FullGeometry):
            raise InputError(
                f"geometry: expected a FullGeometry, got {type(self.geometry).__name__}"
            )
        check_fields(self, twist_rad=_twists)

    @property
    def is_zero(self) -> bool:
        """True when every twist is exactly zero."""
        return not np.any(self.twist_rad)

    def twist_directions(self, limb: int) -> tuple[np.ndarray, np.ndarray]:
        """Unit directions (e_i1, e_i2) about which limb `limb` (0-based) is twisted."""
        lg = self.geometry.limbs[limb]
        a_axis = lg.revolute_axis
        e1 = _unit_perpendicular(np.asarray(lg.link1_mm), a_axis, f"limb {limb + 1} link1")
        m_axis = rotate_about(a_axis, e1, float(self.twist_rad[limb, 0]))
        e2 = _unit_perpendicular(np.asarray(lg.link2_mm), m_axis, f"limb {limb + 1} link2")
        return e1, e2

    def joint_axes(self, limb: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit axes (a_A, a_M, a_B) of limb `limb` (0-based), base frame at home."""
        a_axis = np.asarray(self.geometry.limbs[limb].revolute_axis)
        e1, e2 = self.twist_directions(limb)
        m_axis = rotate_about(a_axis, e1, float(self.twist_rad[limb, 0]))
        b_axis = rotate_about(m_axis, e2, float(self.twist_rad[limb, 1]))
        return a_axis, m_axis, b_axis


def twist_from_deg(geometry: FullGeometry, twist_deg) -> TwistGeometry:
    """`TwistGeometry` from twists in degrees: a number (all six) or [3 x 2]."""
    arr = np.array(twist_deg, dtype=float)
    if arr.ndim == 0:
        arr = np.full((3, 2), float(arr))
    return TwistGeometry(geometry, np.radians(arr))
