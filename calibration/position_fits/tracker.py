"""Position calibration with the points in a laser tracker's own (unknown) frame.

The tracker reports q_j in its frame; the machine's points are p = R q + t in the
machine's frame, (R, t) the registration. Fitted together with the plane model
(eq. 10) the problem has a gauge: rotating and shifting the machine frame moves the
normals u_i2 and the offsets n_i, and the registration follows, with the same
points (:func:`tracker_gauge` computes it: rank 12 of 18). Only the incident angles
γ_i and the three angles between the normals are properties of the machine.

The gauge is fixed with the reduced frame of eq. 14 (section 4.2): u12 on X′,
u22 in the X′Y′ plane, the origin at the intersection of the planes (n_i = 0). The
fit variables x [12] are

- kinematics: s_i = 1 − c_i with c_i = k_i cos γ_i the unconstrained factor of the
  reading d_i + d̄0_i (eq. 10; c_i > 1 is a scale k_i > 1, kept), θx, θy, θz [rad];
- registration ``T_reduced_tracker``: t [mm] and a rotation increment ω [rad]
  (left, in the reduced frame: R = exp3(ω) R̂, Pinocchio's SO(3) exponential); the
  rotation is reported as its rotation vector log3(R) [deg].

Residuals e_j = R q_j + t − p_reduced(d_j) [mm] (3 per pose, the tracker's 3-D
error expressed in the reduced frame: same norm, isotropic noise stays isotropic),
minimised by Gauss–Newton from the plane fit of the points as given
(:func:`calibration.position_fits.fit.fit_position` in the tracker frame, reduced with
:func:`cpm_model.kinematics.plane_to_reduced.reduce_plane`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.measurements import PositionMeasurements
from calibration.position_fits.fit import PointResiduals, PositionFit, fit_position
from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.kinematics.params import ReducedParams, reduced_normals
from cpm_model.kinematics.plane_to_reduced import reduce_plane

__all__ = [
    "GAUGE_NAMES",
    "Registration",
    "TRACKER_NAMES",
    "TrackerFit",
    "TrackerGauge",
    "fit_tracker_position",
    "tracker_gauge",
    "tracker_jacobian",
    "tracker_residuals",
]

TRACKER_NAMES = (
    "s1",
    "s2",
    "s3",
    "theta_x",
    "theta_y",
    "theta_z",
    "reg_t_x",
    "reg_t_y",
    "reg_t_z",
    "reg_rot_x",
    "reg_rot_y",
    "reg_rot_z",
)
"""Fit variables of the free-frame fit (module docstring): s [1], θ [rad], t [mm], ω [rad]."""

GAUGE_NAMES = (
    *(f"{k}{i}" for i in (1, 2, 3) for k in ("u_tilt_a", "u_tilt_b", "s", "n")),
    *TRACKER_NAMES[6:],
)
"""The 18 variables of the ungauged problem: per limb two tilts of u_i2 [rad], s_i, n_i
[mm] (the plane model of :func:`calibration.position_fits.fit.fit_position`), then t, ω."""

_MAX_ITERATIONS = 50
_STEP_TOL = 1e-10
"""Converged when every step component is below this (s, rad, and mm / 1000 mm)."""


def _skew(v: np.ndarray) -> np.ndarray:
    """[..., 3] → [..., 3, 3] cross-product matrices, skew(a) b = a × b."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    rows = (np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1))
    return np.stack(rows, -2)


def _exp3(omega: ArrayLike) -> np.ndarray:
    import pinocchio as pin  # loaded on first use

    return np.array(pin.exp3(np.asarray(omega, dtype=float)))


@dataclass(frozen=True)
class Registration:
    """The rigid map tracker → reduced frame: p_reduced_mm = rotation @ q_tracker_mm + t_mm."""

    rotation: np.ndarray
    translation_mm: np.ndarray

    def __post_init__(self) -> None:
        rot = np.array(self.rotation, dtype=float).reshape(3, 3)
        t = np.array(self.translation_mm, dtype=float).reshape(3)
        if np.max(np.abs(rot @ rot.T - np.eye(3))) > 1e-9 or np.linalg.det(rot) < 0:
            raise InputError("registration: expected a proper rotation matrix")
        for arr in (rot, t):
            arr.setflags(write=False)
        object.__setattr__(self, "rotation", rot)
        object.__setattr__(self, "translation_mm", t)

    @classmethod
    def from_rotation_vector(
        cls, rotation_deg: ArrayLike, translation_mm: ArrayLike
    ) -> Registration:
        """R = exp3(rotation vector [deg]) (axis · angle), t [mm]."""
        rotation = _exp3(np.radians(np.asarray(rotation_deg, dtype=float)))
        return cls(rotation, translation_mm)  # type: ignore[arg-type]  # converted by __post_init__

    @property
    def rotation_vector_deg(self) -> np.ndarray:
        """log3(R) [deg]: axis · angle of the rotation tracker → reduced."""
        import pinocchio as pin

        return np.degrees(np.array(pin.log3(self.rotation)))

    def to_reduced(self, q_tracker_mm: ArrayLike) -> np.ndarray:
        """Points (..., 3) in the tracker frame → reduced frame [mm]."""
        return np.asarray(q_tracker_mm, dtype=float) @ self.rotation.T + self.translation_mm

    def to_tracker(self, p_reduced_mm: ArrayLike) -> np.ndarray:
        """Points (..., 3) in the reduced frame → tracker frame [mm]."""
        return (np.asarray(p_reduced_mm, dtype=float) - self.translation_mm) @ self.rotation


def _model(
    s: ArrayLike, theta: ArrayLike, d_mm: np.ndarray, d0_mm: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(p_reduced [n x 3], N [3 x 3]) of the reduced model with factors c = 1 − s."""
    normals = reduced_normals(theta)
    b = (1.0 - np.asarray(s)) * (d_mm + d0_mm)
    return np.linalg.solve(normals, b.T).T, normals


def tracker_residuals(
    x: ArrayLike, registration: Registration, meas: PositionMeasurements, d0_mm: ArrayLike
) -> np.ndarray:
    """e [n x 3] = R exp… (x's registration increments applied) q + t − p_reduced(d) [mm].

    x: [12] as :data:`TRACKER_NAMES`; its rotation increment ω is applied on the left
    of ``registration.rotation`` and t replaces ``registration.translation_mm``.
    """
    x = np.asarray(x, dtype=float)
    rot = _exp3(x[9:12]) @ registration.rotation
    p, _ = _model(x[:3], x[3:6], meas.d_mm, np.asarray(d0_mm, dtype=float))
    return meas.p_mm @ rot.T + x[6:9] - p


def tracker_jacobian(
    x: ArrayLike, registration: Registration, meas: PositionMeasurements, d0_mm: ArrayLike
) -> np.ndarray:
    """∂e/∂x [3n x 12] at ω = 0 (rows pose-major: pose j, axis k at 3j + k)."""
    x = np.asarray(x, dtype=float)
    d0 = np.asarray(d0_mm, dtype=float)
    n = meas.n_poses
    p, normals = _model(x[:3], x[3:6], meas.d_mm, d0)
    inv = np.linalg.inv(normals)
    tx, ty, tz = x[3:6]
    dn = np.zeros((3, 3, 3))  # ∂N/∂θ_k, k = x, y, z (rows u_i2 of reduced_normals)
    dn[0, 2] = [-np.sin(tx) * np.sin(ty), -np.cos(tx), -np.sin(tx) * np.cos(ty)]
    dn[1, 2] = [np.cos(tx) * np.cos(ty), 0.0, -np.cos(tx) * np.sin(ty)]
    dn[2, 1] = [-np.cos(tz), -np.sin(tz), 0.0]
    J = np.zeros((n, 3, 12))
    for i in range(3):
        J[:, :, i] = np.outer(d0[i] + meas.d_mm[:, i], inv[:, i])  # −∂p/∂s_i
    for k in range(3):
        J[:, :, 3 + k] = p @ (inv @ dn[k]).T  # −∂p/∂θ_k = N⁻¹ ∂N p
    J[:, :, 6:9] = np.eye(3)
    J[:, :, 9:12] = -_skew(meas.p_mm @ registration.rotation.T)
    return J.reshape(3 * n, 12)


@dataclass(frozen=True)
class TrackerFit(PointResiduals):
    """A free-frame position fit (module docstring).

    params: ReducedParams (reduced frame; γ_i = acos c_i with scale 1, or γ_i = 0 and
    scale k_i = c_i when c_i > 1); factors: [3] the unconstrained c_i;
    registration: tracker → reduced; x: [12] at the fit (ω = 0), names
    :data:`TRACKER_NAMES`; jacobian: [3n x 12] ∂e/∂x; residuals_tracker_mm: [n x 3]
    measured − model point in the tracker frame [mm]; start: the plane fit of the
    points as given (tracker frame); iterations, solve_time_s [s].
    """

    params: ReducedParams
    factors: np.ndarray
    registration: Registration
    names: tuple[str, ...]
    x: np.ndarray
    jacobian: np.ndarray
    residuals_tracker_mm: np.ndarray
    measurements: PositionMeasurements
    start: PositionFit
    iterations: int
    solve_time_s: float

    @property
    def point_residuals_mm(self) -> np.ndarray:
        """[n x 3] measured − model point [mm] (tracker frame)."""
        return self.residuals_tracker_mm


def _reduced_params(x: np.ndarray, d0: np.ndarray) -> ReducedParams:
    c = 1.0 - x[:3]
    gamma = np.arccos(np.clip(c, -1.0, 1.0))
    scale = np.where(c > 1.0, c, 1.0)
    return ReducedParams(gamma_rad=gamma, theta_rad=x[3:6], d0_mm=d0, scale=scale)


def fit_tracker_position(meas: PositionMeasurements, d0_mm: ArrayLike) -> TrackerFit:
    """Identify the 6 kinematic parameters (γ, θ of eq. 14) and the registration
    tracker → reduced frame from points measured in the tracker frame.

    meas.p_mm: the points in the tracker's frame [mm]; d0_mm: the machine's d̄0 [mm].
    Raises InputError for degenerate poses (as `fit_position`), ConvergenceError if
    Gauss–Newton does not converge in 50 iterations.
    """
    if not isinstance(meas, PositionMeasurements):
        raise InputError(f"expected PositionMeasurements, got {type(meas).__name__}")
    import pinocchio  # noqa: F401  (loaded before the clock starts)

    d0 = np.array(d0_mm, dtype=float).reshape(3)
    start_time = time.perf_counter()
    start = fit_position(meas, d0, method="least-squares" if meas.n_poses > 4 else "auto")
    reduced, frame = reduce_plane(start.params)
    # tracker → reduced: p_red = F (q − o) = F q − F o
    registration = Registration(frame.rotation, -frame.rotation @ frame.origin_base_mm)
    x = np.zeros(12)
    x[:3] = [1.0 - limb.cos_gamma for limb in start.limbs]
    x[3:6] = reduced.theta_rad
    x[6:9] = registration.translation_mm
    scale = np.array([1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1e3, 1e3, 1e3, 1.0, 1.0, 1.0])
    iterations = 0
    while iterations < _MAX_ITERATIONS:
        iterations += 1
        e = tracker_residuals(x, registration, meas, d0).reshape(-1)
        J = tracker_jacobian(x, registration, meas, d0)
        norms = np.linalg.norm(J, axis=0)
        step = -np.linalg.lstsq(J / norms, e, rcond=None)[0] / norms
        x = x + np.concatenate([step[:9], np.zeros(3)])
        registration = Registration(_exp3(step[9:12]) @ registration.rotation, x[6:9])
        x[6:9] = registration.translation_mm
        if np.all(np.abs(step) / scale < _STEP_TOL * np.maximum(1.0, np.abs(x) / scale)):
            break
    else:
        raise ConvergenceError(
            f"tracker registration: Gauss-Newton did not converge in {_MAX_ITERATIONS} "
            "iterations; check that the points and readings belong together"
        )
    e = tracker_residuals(x, registration, meas, d0)
    J = tracker_jacobian(x, registration, meas, d0)
    residuals = e @ registration.rotation  # reduced → tracker frame (R ᵀ e per row)
    for arr in (x, J, residuals):
        arr.setflags(write=False)
    factors = 1.0 - x[:3]
    factors.setflags(write=False)
    return TrackerFit(
        params=_reduced_params(x, d0),
        factors=factors,
        registration=registration,
        names=TRACKER_NAMES,
        x=x,
        jacobian=J,
        residuals_tracker_mm=residuals,
        measurements=meas,
        start=start,
        iterations=iterations,
        solve_time_s=time.perf_counter() - start_time,
    )


@dataclass(frozen=True)
class TrackerGauge:
    """Identifiability of the ungauged problem: plane model (12) + registration (6).

    names: :data:`GAUGE_NAMES`; singular_values: [18] of the column-scaled Jacobian
    (unit 2-norm columns), descending; rank: how many exceed 1e-9 σ1;
    null_share: [18] the largest |component| of each variable over the null space
    (0: identifiable, fixed by the data; > 0: it trades with the registration).
    """

    names: tuple[str, ...]
    singular_values: np.ndarray
    rank: int
    null_share: np.ndarray

    def traded(self, limit: float = 1e-6) -> tuple[str, ...]:
        """The variables with a null-space share above `limit` (they need the gauge)."""
        return tuple(n for n, s in zip(self.names, self.null_share, strict=True) if s > limit)


def tracker_gauge(fit: TrackerFit) -> TrackerGauge:
    """The 18-variable Jacobian of the plane model in the base frame (the plane model
    of the fit, its frame the reduced one) with a free registration, at the fit.

    Rows: plane residuals u_i2ᵀ (R q_j + t) − (d_ij + d̄0_i) c_i − n_i, limb-major as
    `fit_position`'s Jacobian; columns :data:`GAUGE_NAMES`.
    """
    meas, reg = fit.measurements, fit.registration
    p = reg.to_reduced(meas.p_mm)
    normals = fit.params.normals
    d0 = np.asarray(fit.params.d0_mm, dtype=float)
    m = meas.n_poses
    J = np.zeros((3 * m, 18))
    for i in range(3):
        u = normals[i]
        k = int(np.argmax(np.abs(u)))
        ta = np.eye(3)[(k + 1) % 3] - u[(k + 1) % 3] * u
        ta /= np.linalg.norm(ta)
        tb = np.cross(u, ta)
        rows = slice(i * m, (i + 1) * m)
        J[rows, 4 * i] = p @ ta
        J[rows, 4 * i + 1] = p @ tb
        J[rows, 4 * i + 2] = meas.d_mm[:, i] + d0[i]
        J[rows, 4 * i + 3] = -1.0
        J[rows, 12:15] = u
        J[rows, 15:18] = _skew(p) @ u  # ∂/∂ω of uᵀ exp3(ω) R q = −uᵀ [Rq]× = ([Rq]× u)ᵀ
    norms = np.linalg.norm(J, axis=0)
    _, sv, vt = np.linalg.svd(J / norms, full_matrices=False)
    rank = int(np.sum(sv > 1e-9 * sv[0]))
    null = vt[rank:]
    share = np.max(np.abs(null), axis=0) if null.size else np.zeros(18)
    for arr in (sv, share):
        arr.setflags(write=False)
    return TrackerGauge(GAUGE_NAMES, sv, rank, share)
