"""The scales' expansion coefficients α fitted with the kinematic parameters.

When a campaign spans enough temperature, the readings' expansion d_i α_i (T_i − 20)
differs from a scale error k_i (d_i + d̄0_i) and α can be fitted with the rest. The
joint fit min over (x, α) of Σ h(x; d (1 + α ΔT))² is solved by variable projection:
for each α the kinematic fit (`fit_ballbar` or `fit_position`, unchanged) runs on
the readings compensated with α, and α takes the Gauss–Newton step of the projected
problem, δα = −(P J_α)⁺ h with P the projector orthogonal to the kinematic Jacobian
J_x. The residuals depend on α almost linearly, so it converges in a few steps.

J_α [m x 3] = ∂h/∂α_i [mm per ppm/K] at fixed x: for the ball bar
(∂h_j/∂d_ji) d_ji ΔT_ji 1e-6, the derivative in d by central differences of the
vectorised residual (linear in d through p, so exact to round-off); for positions the
plane residual of limb i, r = uᵀp − c_i (d_i (1 + α_i ΔT_i) + d̄0_i) − n_i, gives
−c_i d_i ΔT_i 1e-6. A common α (``common=True``) is one column, their sum.

Identifiability is read from the joint Jacobian [J_x, J_α] actually used: σ(α) from
the residual variance (as every report's σ), the correlation of α_i with the scale
k_i, and the column-scaled condition number. α_i counts as identified when
σ(α_i) ≤ ``ALPHA_SIGMA_LIMIT_PPM_PER_K``; a joint Jacobian of numerical rank below
its column count (``RANK_TOL``: a constant temperature makes α a scale change plus a
constant offset, exactly) is refused.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.fit import BallbarFit, fit_ballbar
from calibration.ballbar_fits.lsq import LinearBallbarModel
from calibration.campaigns.measurements import BallbarMeasurements, PositionMeasurements
from calibration.campaigns.thermal import (
    REFERENCE_TEMP_C,
    axis_temperatures_C,
    compensate_ballbar,
    expansion_factors,
)
from calibration.position_fits.fit import PositionFit, fit_position
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import ConvergenceError, InputError

__all__ = [
    "ALPHA_SIGMA_LIMIT_PPM_PER_K",
    "AlphaFit",
    "RANK_TOL",
    "fit_ballbar_alpha",
    "fit_position_alpha",
]

ALPHA_SIGMA_LIMIT_PPM_PER_K = 1.0
"""A fitted α_i is reported as identified when σ(α_i) is at most this [ppm/K]: then a
steel scale (11.5) is told from a glass one (8–9) at 3σ. Above it the value is
flagged as not identified by the campaign's temperature span."""

RANK_TOL = 1e-9
"""σ_min / σ_max of the column-scaled joint Jacobian below which α is unidentifiable."""

_MAX_STEPS = 20
_STEP_TOL = 1e-6  # of σ(α): the last step is this small a fraction of the uncertainty
_DIFF_MM = 1e-3  # central-difference step in the readings [mm]


@dataclass(frozen=True)
class AlphaFit:
    """A kinematic fit with the scales' expansion fitted.

    fit: the kinematic fit (BallbarFit or PositionFit) of the readings compensated with
    alpha_ppm_per_K (so its parameters are the machine at 20 °C); names: the α names
    (alpha1..3, or alpha for a common one); alpha_ppm_per_K: [3] fitted α [ppm/K];
    sigma_ppm_per_K: [3] their σ; corr_alpha_k: [3] correlation of α_i with the scale
    k_i of axis i; sigma_k_ppm: [3] σ(k_i) with α fitted [ppm]; identified: [3]
    σ(α_i) ≤ ALPHA_SIGMA_LIMIT_PPM_PER_K; condition_number of the column-scaled joint
    Jacobian; jacobian: [m x (p + q)] the joint Jacobian [J_x, J_α]; steps: variable
    projection steps taken; common: one α for the three axes.
    """

    fit: BallbarFit | PositionFit
    names: tuple[str, ...]
    alpha_ppm_per_K: np.ndarray
    sigma_ppm_per_K: np.ndarray
    corr_alpha_k: np.ndarray
    sigma_k_ppm: np.ndarray
    identified: np.ndarray
    condition_number: float
    jacobian: np.ndarray
    steps: int
    common: bool


def _temperatures(meas: BallbarMeasurements | PositionMeasurements, where: str) -> np.ndarray:
    temps = axis_temperatures_C(meas)
    if temps is None:
        raise InputError(
            f"{where}: fitting alpha needs temperature columns (temp_C or temp1_C,temp2_C,temp3_C)"
        )
    return temps


def _alpha0(alpha0_ppm_per_K: ArrayLike | None) -> np.ndarray:
    alpha = np.zeros(3) if alpha0_ppm_per_K is None else np.asarray(alpha0_ppm_per_K, float)
    if alpha.shape != (3,) or not np.all(np.isfinite(alpha)):
        raise InputError(f"alpha0_ppm_per_K: expected 3 finite numbers, got {alpha0_ppm_per_K!r}")
    return alpha


def _project_step(Jx: np.ndarray, Ja: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The variable-projection Gauss–Newton step δα = −(P J_α)⁺ h."""
    norms = np.linalg.norm(Jx, axis=0)
    q, _ = np.linalg.qr(Jx / np.where(norms > 0, norms, 1.0))
    Ja_perp = Ja - q @ (q.T @ Ja)
    return -np.linalg.lstsq(Ja_perp, h - q @ (q.T @ h), rcond=None)[0]


def _solve(
    inner: Callable[[np.ndarray], tuple[Any, np.ndarray, np.ndarray]],
    jac_alpha: Callable[[Any, np.ndarray], np.ndarray],
    alpha0: np.ndarray,
    common: bool,
) -> tuple[Any, np.ndarray, np.ndarray, np.ndarray, int]:
    """(fit, α [3], joint Jacobian, residuals, steps) of the variable projection."""
    alpha = alpha0.mean() * np.ones(3) if common else alpha0.copy()
    for steps in range(1, _MAX_STEPS + 1):
        fit, h, Jx = inner(alpha)
        Ja = jac_alpha(fit, alpha)
        if common:
            Ja = Ja.sum(axis=1, keepdims=True)
        J = np.column_stack([Jx, Ja])
        _check_rank(J)
        step = _project_step(Jx, Ja, h)
        sd = linearised_statistics(J, h, [f"v{k}" for k in range(J.shape[1])]).std[-Ja.shape[1] :]
        alpha = alpha + (np.repeat(step, 3) if common else step)
        if np.all(np.abs(step) <= _STEP_TOL * np.maximum(sd, 1e-12)):
            fit, h, Jx = inner(alpha)
            Ja = jac_alpha(fit, alpha)
            Ja = Ja.sum(axis=1, keepdims=True) if common else Ja
            return fit, alpha, np.column_stack([Jx, Ja]), h, steps
    raise ConvergenceError(f"alpha fit: no convergence in {_MAX_STEPS} variable-projection steps")


def _check_rank(J: np.ndarray) -> None:
    norms = np.linalg.norm(J, axis=0)
    if np.any(norms == 0):
        raise InputError(
            "alpha cannot be fitted: the campaign's temperatures are at 20 C throughout "
            "(no expansion to see); drop --fit-alpha"
        )
    sv = np.linalg.svd(J / norms, compute_uv=False)
    if sv[-1] < RANK_TOL * sv[0]:
        raise InputError(
            f"alpha cannot be fitted: the temperature does not vary enough over the campaign "
            f"(column-scaled joint Jacobian of condition {sv[0] / sv[-1]:.3g}, limit "
            f"{1 / RANK_TOL:.0e}): alpha is then a scale change plus a constant offset; "
            "drop --fit-alpha"
        )


def _result(
    fit: BallbarFit | PositionFit,
    alpha: np.ndarray,
    J: np.ndarray,
    h: np.ndarray,
    steps: int,
    k_slots: Sequence[int],
    common: bool,
) -> AlphaFit:
    q = 1 if common else 3
    p = J.shape[1] - q
    names = ("alpha",) if common else ("alpha1", "alpha2", "alpha3")
    ident = linearised_statistics(J, h, [*fit.names, *names])
    sd_a = ident.std[p:]
    sigma = np.repeat(sd_a, 3) if common else sd_a
    a_idx = [p] * 3 if common else [p, p + 1, p + 2]
    # k_i = 1 − (axis variable): corr(α, k) = −corr(α, v)
    corr = np.array([-ident.correlation[a, k] for a, k in zip(a_idx, k_slots, strict=True)])
    sigma_k = ident.std[list(k_slots)] * 1e6
    sv = ident.singular_values
    arrays = [np.array(v, dtype=float) for v in (alpha, sigma, corr, sigma_k)]
    identified = np.asarray(sigma <= ALPHA_SIGMA_LIMIT_PPM_PER_K)
    for arr in (*arrays, identified, J):
        arr.setflags(write=False)
    return AlphaFit(
        fit=fit,
        names=names,
        alpha_ppm_per_K=arrays[0],
        sigma_ppm_per_K=arrays[1],
        corr_alpha_k=arrays[2],
        sigma_k_ppm=arrays[3],
        identified=identified,
        condition_number=float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf"),
        jacobian=J,
        steps=steps,
        common=common,
    )


def fit_ballbar_alpha(
    meas: BallbarMeasurements,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    *,
    alpha0_ppm_per_K: ArrayLike | None = None,
    bar_alpha_ppm_per_K: float | None = None,
    common: bool = False,
    **fit_options: Any,
) -> AlphaFit:
    """A ball-bar fit (`fit_ballbar`, same center_mm, d0_mm and options) with the scales'
    α fitted (per axis, or one common α); alpha0_ppm_per_K: the start [3] (default 0);
    bar_alpha_ppm_per_K: the bar's α, applied (not fitted) when given."""
    if not isinstance(meas, BallbarMeasurements):
        raise InputError(f"expected BallbarMeasurements, got {type(meas).__name__}")
    dT = _temperatures(meas, "ball-bar campaign") - REFERENCE_TEMP_C
    centre = np.asarray(center_mm, dtype=float)
    d0 = np.asarray(d0_mm, dtype=float)
    options = dict(fit_options)

    def inner(alpha: np.ndarray) -> tuple[BallbarFit, np.ndarray, np.ndarray]:
        comp = compensate_ballbar(meas, alpha, bar_alpha_ppm_per_K)
        fit = fit_ballbar(comp, centre, d0, **options)
        return fit, fit.residuals_mm, fit.jacobian

    def jac_alpha(fit: BallbarFit, alpha: np.ndarray) -> np.ndarray:
        m = fit.measurements
        model = LinearBallbarModel(fit.x, centre, d0, fit.layout)
        out = np.empty((m.n_poses, 3))
        for i in range(3):
            step = np.zeros(3)
            step[i] = _DIFF_MM
            hp = model.residuals_mm(m.d_mm + step, m.length_mm)
            hm = model.residuals_mm(m.d_mm - step, m.length_mm)
            out[:, i] = (hp - hm) / (2 * _DIFF_MM) * meas.d_mm[:, i] * dT[:, i] * 1e-6
        return out

    fit, alpha, J, h, steps = _solve(inner, jac_alpha, _alpha0(alpha0_ppm_per_K), common)
    return _result(fit, alpha, J, h, steps, fit.layout.axis_slots, common)


def fit_position_alpha(
    meas: PositionMeasurements,
    d0_mm: ArrayLike,
    *,
    alpha0_ppm_per_K: ArrayLike | None = None,
    common: bool = False,
    method: str = "auto",
) -> AlphaFit:
    """A position fit (`fit_position`) with the scales' α fitted (module docstring)."""
    if not isinstance(meas, PositionMeasurements):
        raise InputError(f"expected PositionMeasurements, got {type(meas).__name__}")
    temps = _temperatures(meas, "position campaign")
    dT = temps - REFERENCE_TEMP_C
    d0 = np.asarray(d0_mm, dtype=float)

    def inner(alpha: np.ndarray) -> tuple[PositionFit, np.ndarray, np.ndarray]:
        comp = dataclasses.replace(meas, d_mm=meas.d_mm * expansion_factors(temps, alpha))
        fit = fit_position(comp, d0, method=method)
        return fit, fit.plane_residuals_mm.T.reshape(-1), fit.jacobian

    def jac_alpha(fit: PositionFit, alpha: np.ndarray) -> np.ndarray:
        n = meas.n_poses
        out = np.zeros((3 * n, 3))
        for i in range(3):
            c = 1.0 - fit.x[4 * i + 2]
            out[i * n : (i + 1) * n, i] = -c * meas.d_mm[:, i] * dT[:, i] * 1e-6
        return out

    fit, alpha, J, h, steps = _solve(inner, jac_alpha, _alpha0(alpha0_ppm_per_K), common)
    return _result(fit, alpha, J, h, steps, (2, 6, 10), common)
