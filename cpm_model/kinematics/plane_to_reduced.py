"""The exact map plane model → reduced model (section 4.2): a base-frame change.

The reduced frame puts u12 on X′, u12 and u22 in the X′Y′ plane (u22 with a
positive Y′ component), and its origin at the intersection of the planes
u_i2ᵀ p = n_i, which removes the offsets n_i. Ball-bar lengths are invariant
under this rigid change once the fixed ball centre is moved into the new frame;
the shift from the nominal centre is what δq absorbs.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import GeometryError
from cpm_model.core.validation import check_fields, frozen_matrix, vector3
from cpm_model.kinematics.params import PlaneParams, ReducedParams

__all__ = ["ReducedFrame", "reduce_plane"]


@dataclass(frozen=True)
class ReducedFrame:
    """Rigid map base → reduced: p_reduced_mm = rotation @ (p_base_mm − origin_base_mm)."""

    rotation: np.ndarray
    origin_base_mm: np.ndarray

    def __post_init__(self) -> None:
        check_fields(
            self, rotation=partial(frozen_matrix, shape=(3, 3)), origin_base_mm=(vector3, "origin")
        )
        rot = self.rotation
        if np.max(np.abs(rot @ rot.T - np.eye(3))) > 1e-9 or np.linalg.det(rot) < 0:
            raise GeometryError("rotation: expected a proper rotation matrix")

    def to_reduced(self, p_base_mm: ArrayLike) -> np.ndarray:
        """Points (..., 3) in the base frame → reduced frame [mm]."""
        return (np.asarray(p_base_mm, dtype=float) - self.origin_base_mm) @ self.rotation.T

    def to_base(self, p_reduced_mm: ArrayLike) -> np.ndarray:
        """Points (..., 3) in the reduced frame → base frame [mm]."""
        return np.asarray(p_reduced_mm, dtype=float) @ self.rotation + self.origin_base_mm


def reduce_plane(
    params: PlaneParams,
    ball_center_base_mm: ArrayLike | None = None,
    ball_nominal_mm: ArrayLike | None = None,
) -> tuple[ReducedParams, ReducedFrame]:
    """Reduced parameters and frame equivalent to a plane model.

    If the actual fixed-ball centre (base frame) and its nominal value (the q̄ the
    calibration will use) are both given, δq = centre in the reduced frame − q̄.
    """
    u = params.normals
    x_axis = u[0]
    z_axis = np.cross(u[0], u[1])
    z_axis /= np.linalg.norm(z_axis)
    y_axis = np.cross(z_axis, x_axis)
    rotation = np.vstack([x_axis, y_axis, z_axis])
    origin = np.linalg.solve(u, params.n_mm)
    frame = ReducedFrame(rotation=rotation, origin_base_mm=origin)
    u_red = u @ rotation.T
    if u_red[2, 2] <= 0:
        raise GeometryError("limbs[2].u: the Z limb's axis points against u12 × u22")
    theta_z = np.arctan2(-u_red[1, 0], u_red[1, 1])
    theta_x = np.arcsin(np.clip(-u_red[2, 1], -1.0, 1.0))
    theta_y = np.arctan2(u_red[2, 0], u_red[2, 2])
    dq = np.zeros(3)
    if (ball_center_base_mm is None) != (ball_nominal_mm is None):
        raise GeometryError("reduce_plane: give both ball_center_base_mm and ball_nominal_mm")
    if ball_center_base_mm is not None:
        dq = frame.to_reduced(ball_center_base_mm) - np.asarray(ball_nominal_mm, dtype=float)
    reduced = ReducedParams(
        gamma_rad=params.gamma_rad,
        theta_rad=np.array([theta_x, theta_y, theta_z]),
        d0_mm=params.d0_mm,
        dq_mm=dq,
    )
    return reduced, frame
