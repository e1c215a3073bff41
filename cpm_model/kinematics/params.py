"""Parameter dataclasses of the nominal, plane and reduced models.

Inside cpm, lengths are millimetres and angles radians; names carry the unit.
Vectors are read-only numpy arrays. Frames: the plane model lives in the
``base`` frame, the reduced model in the ``reduced`` frame of eq. 14.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import (
    check_fields,
    finite_float,
    frozen_matrix,
    frozen_vector,
    vector3,
)
from cpm_model.kinematics.eta_slots import beta_from_params, beta_gamma, beta_theta

__all__ = ["NominalParams", "PlaneParams", "ReducedParams", "reduced_normals"]


_SCALE_LIMITS = (0.5, 2.0)


def _scale(value: ArrayLike, name: str) -> np.ndarray:
    scale = frozen_vector(value, 3, name)
    low, high = _SCALE_LIMITS
    if np.any(~((scale > low) & (scale < high))):
        raise InputError(f"scale: expected {low:g} < k < {high:g} per axis, got {scale.tolist()}")
    return scale


@dataclass(frozen=True)
class NominalParams:
    """Nominal model (eq. 1): p_base_mm = d_mm + d0_mm."""

    d0_mm: np.ndarray

    def __post_init__(self) -> None:
        check_fields(self, d0_mm=vector3)


def _gamma(value: ArrayLike, name: str) -> np.ndarray:
    gamma = frozen_vector(value, 3, name)
    if np.any(np.abs(gamma) >= np.pi / 2):
        raise InputError(f"gamma: expected |gamma| < 90 deg, got {np.degrees(gamma)} deg")
    return gamma


def _theta(value: ArrayLike, name: str) -> np.ndarray:
    theta = frozen_vector(value, 3, name)
    if np.any(np.abs(theta) >= np.pi / 4):
        raise InputError(f"theta: expected |theta| < 45 deg, got {np.degrees(theta)} deg")
    return theta


def _normals(value: ArrayLike, name: str) -> np.ndarray:
    normals = np.array(frozen_matrix(value, (3, 3), name))
    norms = np.linalg.norm(normals, axis=1)
    for i, norm in enumerate(norms):
        if abs(norm - 1.0) > 1e-6:
            raise InputError(f"limbs[{i}].u: expected a unit vector, got norm {norm:.9g}")
    rescale = np.abs(norms - 1.0) > 4 * np.finfo(float).eps  # keeps file round trips exact
    normals[rescale] /= norms[rescale, None]
    if abs(np.linalg.det(normals)) < 1e-6:
        raise InputError("limbs[*].u: the three revolute-axis directions are coplanar")
    normals.setflags(write=False)
    return normals


@dataclass(frozen=True)
class PlaneParams:
    """Plane model (eq. 2–7), 12 parameters, in the base frame.

    normals: [3 x 3], row i is the unit revolute-axis direction u_i2 of limb i.
    gamma_rad: incident angles γ_i between u_i1 and u_i2 [rad].
    n_mm: total offsets n_i projected on u_i2 (eq. 3) [mm].
    d0_mm: nominal actuator offsets d̄0_i [mm].
    """

    normals: np.ndarray
    gamma_rad: np.ndarray
    n_mm: np.ndarray
    d0_mm: np.ndarray

    def __post_init__(self) -> None:
        check_fields(self, normals=_normals, gamma_rad=_gamma, n_mm=vector3, d0_mm=vector3)


def reduced_normals(theta_rad: ArrayLike) -> np.ndarray:
    """Revolute-axis directions of the reduced frame (section 4.2), rows u_i2.

    theta_rad = (θx, θy, θz):
    u12 = [1, 0, 0], u22 = [-sin θz, cos θz, 0],
    u32 = [cos θx sin θy, -sin θx, cos θx cos θy].
    """
    tx, ty, tz = np.asarray(theta_rad, dtype=float)
    return np.array(
        [
            [1.0, 0.0, 0.0],
            [-np.sin(tz), np.cos(tz), 0.0],
            [np.cos(tx) * np.sin(ty), -np.sin(tx), np.cos(tx) * np.cos(ty)],
        ]
    )


@dataclass(frozen=True)
class ReducedParams:
    """Reduced model of eq. 14 with the ball-bar errors of eq. 15, reduced frame.

    gamma_rad: (γ1, γ2, γ3) [rad]; theta_rad: (θx, θy, θz) [rad];
    dq_mm: fixed-ball centre error δq [mm]; dl_mm: bar length offset δl [mm];
    d0_mm: nominal actuator offsets d̄0 [mm];
    scale: per-axis reading scale k_i [1] (1 = nominal): the reading d_i + d̄0_i is
    multiplied by k_i cos γ_i, so lead-screw and encoder scale errors of either sign
    are represented (lengths identify only the product k_i cos γ_i).
    """

    gamma_rad: np.ndarray
    theta_rad: np.ndarray
    d0_mm: np.ndarray
    dq_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dl_mm: float = 0.0
    scale: np.ndarray = field(default_factory=lambda: np.ones(3))

    def __post_init__(self) -> None:
        check_fields(
            self,
            gamma_rad=_gamma,
            theta_rad=_theta,
            d0_mm=vector3,
            dq_mm=vector3,
            dl_mm=finite_float,
            scale=_scale,
        )

    @property
    def factors(self) -> np.ndarray:
        """c_i = k_i cos γ_i [1], the factor of the reading d_i + d̄0_i (eq. 14)."""
        return self.scale * np.cos(self.gamma_rad)

    @property
    def has_scale(self) -> bool:
        """True when some k_i differs from 1."""
        return bool(np.any(self.scale != 1.0))

    @property
    def beta_rad(self) -> np.ndarray:
        """β′ in the paper's order [γ1, γ2, θz, γ3, θx, θy] (eq. 14) [rad]."""
        return beta_from_params(self)

    @classmethod
    def from_beta(
        cls,
        beta_rad: ArrayLike,
        d0_mm: ArrayLike,
        dq_mm: ArrayLike = (0.0, 0.0, 0.0),
        dl_mm: float = 0.0,
    ) -> ReducedParams:
        """Build from β′ = [γ1, γ2, θz, γ3, θx, θy] [rad] (eq. 14)."""
        b = frozen_vector(beta_rad, 6, "beta_rad")
        return cls(
            gamma_rad=beta_gamma(b),
            theta_rad=beta_theta(b),
            d0_mm=d0_mm,  # type: ignore[arg-type]  # converted by __post_init__
            dq_mm=dq_mm,  # type: ignore[arg-type]
            dl_mm=dl_mm,
        )

    @property
    def normals(self) -> np.ndarray:
        """[3 x 3] rows u_i2 in the reduced frame."""
        return reduced_normals(self.theta_rad)

    def to_plane(self) -> PlaneParams:
        """The same kinematics as a plane model in the reduced frame (n_i = 0).

        Raises InputError when a scale k_i ≠ 1: a per-axis scale belongs to the axis
        drive (lead, encoder), not to the geometry a plane model describes (a
        robot description carries it in its transmission, `analysis.deployment.robot_export`).
        """
        if self.has_scale:
            raise InputError(
                f"scale = {self.scale.tolist()}: a per-axis scale k != 1 has no plane-model "
                "geometry; apply it in the axis drive (cpm export writes it as the "
                "transmission) or set scale to 1"
            )
        return PlaneParams(
            normals=self.normals, gamma_rad=self.gamma_rad, n_mm=np.zeros(3), d0_mm=self.d0_mm
        )
