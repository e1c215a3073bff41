"""Full-position calibration (eq. 10–13): each limb's plane from measured points.

Eq. 10 holds per limb i and pose j: u_i2ᵀ p_j = (d_ij + d̄0_i) cos γ_i + n_i.
Differencing two poses removes n_i (eq. 11): u_i2ᵀ Δp = Δd_i cos γ_i, i.e. the
vector [u_i2; cos γ_i] spans the null space of the rows [Δpᵀ, −Δd_i].

- Closed form (exactly 4 poses, eq. 13): the three differences to the last pose
  give a 3 x 4 system. The paper divides by u_i2,z, ≈ 0 for the X and Y limbs; here
  the divisor is the component k of largest |u_i2,k|, found without knowing u_i2:
  the 3 x 3 matrix of eq. 13 for divisor k is the system without column k, whose
  determinant is proportional to u_i2,k (Cramer), so k maximises |det|.
- Least squares (more poses): with residuals r_j = u_i2ᵀ p_j − (d_ij + d̄0_i) c_i − n_i
  and ‖u_i2‖ = 1 (isotropic position noise gives every r_j the same variance, so this
  is maximum likelihood), n_i is eliminated by centring (the LS form of eq. 11) and
  c_i by projecting Δd_i out; u_i2 is then the right singular vector of the smallest
  singular value of the projected Δp, with no divisor at all.

u_i2 is normalised to ‖u‖ = 1 with cos γ_i > 0, γ_i = arccos(c_i) ≥ 0, and n_i comes
from eq. 10 (mean over the poses). If noise makes c_i > 1 (γ_i = 0 within noise),
the limb is refitted with c_i = 1 (min ‖Δp u − Δd‖ on ‖u‖ = 1) and γ_i = 0 is flagged.
Degenerate poses (coplanar, repeated, fewer than 4) raise InputError naming the
limb and the condition number of the differenced system.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.measurements import PositionMeasurements
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.eta_slots import s_from_gamma
from cpm_model.kinematics.params import PlaneParams
from cpm_model.kinematics.plane_model import PlaneModel

__all__ = [
    "CONDITION_LIMIT",
    "LimbFit",
    "POINT_CONDITION_LIMIT",
    "PointResiduals",
    "PositionFit",
    "fit_position",
    "limb_closed_form",
    "limb_least_squares",
    "position_fit_names",
]

CONDITION_LIMIT = 1e8
"""Largest accepted condition number σ1/σ3 of the centred [Δp, −Δd_i] (rank 3 expected)."""

POINT_CONDITION_LIMIT = 1e4
"""Largest accepted σ1/σ3 of the centred points: they must span 3-D (not coplanar)."""

_LIMB_NAMES = ("X", "Y", "Z")
_AXES = "xyz"


@dataclass(frozen=True)
class LimbFit:
    """One limb's plane (eq. 10).

    u: unit normal u_i2 (base frame); cos_gamma: the unconstrained estimate c_i (may
    exceed 1 by noise); gamma_at_zero: c_i > 1 was found and the limb refitted with
    c_i = 1; n_mm: total offset n_i [mm]; condition_number: σ1/σ3 of the centred
    differenced system [Δp, −Δd_i].
    """

    limb: int
    u: np.ndarray
    cos_gamma: float
    gamma_at_zero: bool
    n_mm: float
    condition_number: float


class PointResiduals:
    """What a position fit reports of its 3-D residuals: `point_residuals_mm` [n x 3]
    (measured − model point [mm], in the fit's frame) and its `measurements`."""

    measurements: PositionMeasurements

    @property
    def point_residuals_mm(self) -> np.ndarray:
        """[n x 3] measured − model point [mm]."""
        raise NotImplementedError

    @property
    def n_poses(self) -> int:
        """Number of poses n."""
        return int(self.point_residuals_mm.shape[0])

    @property
    def spread_mm(self) -> float:
        """RMS distance of the measured points from their centroid [mm]."""
        p = self.measurements.p_mm
        return float(np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, axis=1))))

    @property
    def rms_um(self) -> float:
        """RMS of the 3-D position residual norms [µm]."""
        return float(np.sqrt(np.mean(np.sum(self.point_residuals_mm**2, axis=1))) * 1e3)

    @property
    def max_abs_um(self) -> float:
        """Largest 3-D position residual norm [µm]."""
        return float(np.max(np.linalg.norm(self.point_residuals_mm, axis=1)) * 1e3)


@dataclass(frozen=True)
class PositionFit(PointResiduals):
    """Result of a full-position calibration.

    params: fitted PlaneParams (base frame); limbs: the three LimbFit;
    method: "closed-form" (eq. 13, 4 poses) or "least-squares";
    plane_residuals_mm: [n x 3] r_ij of eq. 10 (column i = limb i) [mm];
    position_residuals_mm: [n x 3] p_measured − p_model(d) [mm];
    x: [12] fit variables per limb (tilt_a, tilt_b [rad], s = 1 − cos γ, n [mm]) at
    the fit (tilts 0), tangents: [3 x 2 x 3] the tilt directions of each u_i2;
    jacobian: [3n x 12] ∂r/∂x (rows limb-major: limb i, pose j at i·n + j; block
    diagonal by limb); measurements: the campaign fitted; solve_time_s [s].
    """

    params: PlaneParams
    limbs: tuple[LimbFit, LimbFit, LimbFit]
    method: str
    plane_residuals_mm: np.ndarray
    position_residuals_mm: np.ndarray
    names: tuple[str, ...]
    x: np.ndarray
    tangents: np.ndarray
    jacobian: np.ndarray
    measurements: PositionMeasurements
    solve_time_s: float

    @property
    def point_residuals_mm(self) -> np.ndarray:
        """[n x 3] p_measured − p_model(d) [mm] (base frame)."""
        return self.position_residuals_mm


def _where(limb: int) -> str:
    return f"limb {limb + 1} ({_LIMB_NAMES[limb]})"


def _condition(p_mm: np.ndarray, d_i: np.ndarray, limb: int) -> float:
    """σ1/σ3 of the centred [Δp, −Δd_i]; InputError if the poses are degenerate.

    Degenerate: fewer than 4 poses; points not spanning 3-D (σ1/σ3 of the centred Δp
    above POINT_CONDITION_LIMIT: coplanar or repeated); no motion of actuator i; the
    differenced system not clearly of rank 3 (σ1/σ3 above CONDITION_LIMIT, or, with
    redundancy, σ3 < 10 σ4: its third direction is not above the noise).
    """
    n = p_mm.shape[0]
    where = _where(limb)
    if n < 4:
        raise InputError(
            f"{where}: {n} poses give {max(n - 1, 0)} independent differences; eq. 13 "
            "needs at least 4 poses (condition number inf)"
        )
    dp = p_mm - p_mm.mean(0)
    dd = d_i - d_i.mean()
    sv_p = np.linalg.svd(dp, compute_uv=False)
    sv = np.linalg.svd(np.column_stack([dp, -dd]), compute_uv=False)
    kappa_p = float(sv_p[0] / sv_p[2]) if sv_p[2] > 0 else float("inf")
    kappa = float(sv[0] / sv[2]) if sv[2] > 0 else float("inf")
    moving = float(np.linalg.norm(dd)) > 1e-9 * max(float(sv_p[0]), 1.0)
    if not moving:
        kappa = float("inf")
    noisy_rank2 = n > 4 and sv[2] < 10.0 * sv[3]
    if kappa_p > POINT_CONDITION_LIMIT or kappa > CONDITION_LIMIT or noisy_rank2 or not moving:
        raise InputError(
            f"{where}: degenerate poses, condition number {kappa:.3g} of the differenced "
            f"eq. 11 system [dp, -dd{limb + 1}] (of the points alone: {kappa_p:.3g}); use "
            "poses that span the stroke box in all three axes (not coplanar, not repeated)"
        )
    return kappa


def _orient(v: np.ndarray) -> tuple[np.ndarray, float]:
    """[u; c] up to scale → (unit u, c) with c > 0."""
    norm = float(np.linalg.norm(v[:3]))
    u, c = v[:3] / norm, float(v[3]) / norm
    if c < 0:
        u, c = -u, -c
    return u, c


def limb_closed_form(
    p_mm: ArrayLike, d_i_mm: ArrayLike, d0_i_mm: float, limb: int = 0
) -> tuple[np.ndarray, float, float]:
    """Eq. 13 for exactly 4 poses with the robust divisor; returns (u, cos γ, n_mm).

    p_mm: [4 x 3] measured points; d_i_mm: [4] readings of limb i; d0_i_mm: d̄0_i.
    """
    p = np.asarray(p_mm, dtype=float)
    d = np.asarray(d_i_mm, dtype=float)
    if p.shape != (4, 3) or d.shape != (4,):
        raise InputError(f"{_where(limb)}: the closed form (eq. 13) takes exactly 4 poses")
    _condition(p, d, limb)
    # rows p_n − p_j, j = 1..3 (n = the last pose), columns [Δp_x, Δp_y, Δp_z, −Δd_i]
    A = np.column_stack([p[3] - p[:3], -(d[3] - d[:3])])
    dets = [abs(np.linalg.det(np.delete(A, k, axis=1))) for k in range(3)]
    k = int(np.argmax(dets))
    others = [c for c in range(4) if c != k]
    ratios = np.linalg.solve(A[:, others], -A[:, k])  # [u_a/u_k, u_b/u_k, c/u_k]
    v = np.empty(4)
    v[k] = 1.0
    v[others] = ratios
    u, c = _orient(v)
    n = float(np.mean(p @ u - (d + d0_i_mm) * c))
    return u, c, n


def limb_least_squares(
    p_mm: ArrayLike, d_i_mm: ArrayLike, d0_i_mm: float, limb: int = 0
) -> tuple[np.ndarray, float, float]:
    """Divisor-free least squares of eq. 10–11 for n ≥ 4 poses; returns (u, cos γ, n_mm).

    Minimises Σ_j (uᵀp_j − (d_ij + d̄0_i) c − n)² over ‖u‖ = 1, c, n (module docstring).
    """
    p = np.asarray(p_mm, dtype=float)
    d = np.asarray(d_i_mm, dtype=float)
    _condition(p, d, limb)
    dp = p - p.mean(0)
    dd = d - d.mean()
    # project Δd out of Δp: c = (Δdᵀ Δp u) / (Δdᵀ Δd) at the optimum
    dp_perp = dp - np.outer(dd, dd @ dp) / (dd @ dd)
    _, _, vt = np.linalg.svd(dp_perp, full_matrices=False)
    u = vt[-1]
    c = float(dd @ dp @ u) / float(dd @ dd)
    u, c = _orient(np.append(u, c))
    n = float(np.mean(p @ u - (d + d0_i_mm) * c))
    return u, c, n


def _unit_fit_fixed_c(p: np.ndarray, d: np.ndarray, c: float) -> np.ndarray:
    """min_u ‖Δp u − c Δd‖² subject to ‖u‖ = 1 (secular equation on the SVD of Δp)."""
    A = p - p.mean(0)
    b = c * (d - d.mean())
    U, sv, vt = np.linalg.svd(A, full_matrices=False)
    beta = U.T @ b

    def norm2(lam: float) -> float:
        return float(np.sum((sv * beta / (sv**2 + lam)) ** 2))

    # ‖u(λ)‖² decreases in λ > −σ_min² and is ≤ 1 at λ = ‖Aᵀb‖: the root of ‖u(λ)‖² = 1
    # lies in [lo, hi] (at lo itself when b has no component along the last singular vector)
    lo = -(sv[-1] ** 2) * (1 - 1e-12)
    hi = float(np.linalg.norm(A.T @ b))
    if norm2(lo) <= 1.0:
        lam = lo
    else:
        from scipy.optimize import brentq  # scipy loads in ~1 s: only when a fit needs it

        lam = brentq(lambda x: norm2(x) - 1.0, lo, hi, xtol=1e-15 * max(1.0, abs(hi)))
    u = vt.T @ (sv * beta / (sv**2 + lam))
    return u / np.linalg.norm(u)


def _tangents(u: np.ndarray) -> tuple[np.ndarray, str]:
    """Two unit tilt directions ⊥ u (rows) and their axis names."""
    k = int(np.argmax(np.abs(u)))
    j, i = (k + 1) % 3, (k + 2) % 3
    ta = np.eye(3)[j] - u[j] * u
    ta /= np.linalg.norm(ta)
    tb = np.cross(u, ta)
    return np.vstack([ta, tb]), _AXES[j] + _AXES[i]


def position_fit_names(axes: list[str]) -> tuple[str, ...]:
    """Fit-variable names per limb: u{i}_tilt_{a}, u{i}_tilt_{b}, s{i}, n{i}."""
    names = []
    for i, pair in enumerate(axes):
        names += [f"u{i + 1}_tilt_{pair[0]}", f"u{i + 1}_tilt_{pair[1]}", f"s{i + 1}", f"n{i + 1}"]
    return tuple(names)


def fit_position(meas: PositionMeasurements, d0_mm: ArrayLike, method: str = "auto") -> PositionFit:
    """Identify the 12 plane parameters (eq. 6) from measured points (eq. 8, 10–13).

    d0_mm: the machine's nominal offsets d̄0 [mm] (the plane model's d_i + d̄0_i).

    method: "closed-form" (exactly 4 poses, eq. 13), "least-squares" (≥ 4 poses) or
    "auto" (the closed form for 4 poses, least squares otherwise).
    """
    if not isinstance(meas, PositionMeasurements):
        raise InputError(f"expected PositionMeasurements, got {type(meas).__name__}")
    if method not in ("auto", "closed-form", "least-squares"):
        raise InputError(f"method: expected auto, closed-form or least-squares, got {method!r}")
    if method == "auto":
        method = "closed-form" if meas.n_poses == 4 else "least-squares"
    solve = limb_closed_form if method == "closed-form" else limb_least_squares
    d0 = np.array(d0_mm, dtype=float).reshape(3)
    p, d = meas.p_mm, meas.d_mm
    start = time.perf_counter()
    limbs, tangents, axes = [], [], []
    for i in range(3):
        kappa = _condition(p, d[:, i], i)
        u, c, n = solve(p, d[:, i], d0[i], limb=i)
        at_zero = c > 1.0
        if at_zero:
            u = _unit_fit_fixed_c(p, d[:, i], 1.0)
            n = float(np.mean(p @ u - (d[:, i] + d0[i])))
        u = np.array(u)
        u.setflags(write=False)
        t, pair = _tangents(u)
        tangents.append(t)
        axes.append(pair)
        limbs.append(LimbFit(i, u, c, bool(at_zero), n, kappa))
    seconds = time.perf_counter() - start
    params = PlaneParams(
        normals=np.vstack([lf.u for lf in limbs]),
        gamma_rad=np.array(
            [0.0 if lf.gamma_at_zero else float(np.arccos(lf.cos_gamma)) for lf in limbs]
        ),
        n_mm=np.array([lf.n_mm for lf in limbs]),
        d0_mm=d0,
    )
    c_used = np.cos(params.gamma_rad)
    plane_res = p @ params.normals.T - (d + d0) * c_used - params.n_mm
    pos_res = p - PlaneModel(params).forward(d)
    m = meas.n_poses
    J = np.zeros((3 * m, 12))
    for i in range(3):
        rows = slice(i * m, (i + 1) * m)
        J[rows, 4 * i] = p @ tangents[i][0]
        J[rows, 4 * i + 1] = p @ tangents[i][1]
        J[rows, 4 * i + 2] = d[:, i] + d0[i]
        J[rows, 4 * i + 3] = -1.0
    x = np.zeros(12)
    x[2::4] = s_from_gamma(params.gamma_rad)
    x[3::4] = params.n_mm
    tangents_arr = np.array(tangents)
    for arr in (plane_res, pos_res, x, tangents_arr, J):
        arr.setflags(write=False)
    return PositionFit(
        params=params,
        limbs=(limbs[0], limbs[1], limbs[2]),
        method=method,
        plane_residuals_mm=plane_res,
        position_residuals_mm=pos_res,
        names=position_fit_names(axes),
        x=x,
        tangents=tangents_arr,
        jacobian=J,
        measurements=meas,
        solve_time_s=seconds,
    )
