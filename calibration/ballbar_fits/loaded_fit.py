"""Ball-bar calibration of a machine that has weight: the predicted deflection in the model.

A loaded machine's platform sits at p(d) + δ(d), δ its deflection under gravity and
the payload (`cpm_model.weight.deflection`, known stiffness), so the bar reads

    l_j = ‖p(d_j) + c δ(d_j) − (q̄ + δq)‖ − δl

with c = 1 (c: a compliance factor on the predicted deflection). The fit runs the
ordinary ball-bar fit (`calibration.ballbar_fits.fit.fit_ballbar`) on the lengths of the
weightless machine, l_j − Δ_j with Δ_j = ‖p + c δ − q‖ − ‖p − q‖ taken at the current
fit (p(d_j) and q = q̄ + δq of the model), repeated until Δ no longer changes (below
1e-9 mm; Δ depends on the parameters only through the bar direction, so it settles in
two or three rounds). The fitted kinematics are the weightless machine's.

With ``fit_compliance`` c is fitted too (one factor on the whole predicted deflection:
for uniform stiffness the deflection is proportional to the compliance), by
minimising the sum of squares over c; its σ and its correlations with the kinematic
parameters come from the Jacobian of the joint problem [J_x, ∂h/∂c] at the answer,
σ² = SSR/(m − p − 1): whether the data can tell c from the kinematics is reported in
that parameterisation, not assumed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.fit import BallbarFit, fit_ballbar
from calibration.campaigns.measurements import BallbarMeasurements
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import read_only
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel

__all__ = ["LoadedFit", "fit_ballbar_loaded", "length_correction_mm"]

_ROUNDS = 8
_SETTLED_MM = 1e-9
_MAX_FACTOR = 10.0


@dataclass(frozen=True)
class LoadedFit:
    """A ball-bar fit with the predicted deflection in the model.

    fit: the kinematic fit (`BallbarFit`) on the weightless lengths; deflection_mm
    [n x 3]: the predicted deflection δ at every pose (frame of the positions);
    correction_mm [n]: Δ_j subtracted from the readings; factor: c (1 unless fitted);
    factor_sigma: σ(c) (None unless fitted); factor_correlation: {parameter name:
    correlation with c} (empty unless fitted); rounds: fits run.
    """

    fit: BallbarFit
    deflection_mm: np.ndarray
    correction_mm: np.ndarray
    factor: float
    factor_sigma: float | None
    factor_correlation: dict
    rounds: int


def length_correction_mm(
    params: ReducedParams, d_mm: ArrayLike, center_mm: ArrayLike, deflection_mm: ArrayLike
) -> np.ndarray:
    """Δ [n] = ‖p + δ − q‖ − ‖p − q‖ [mm]: how much the deflection δ [n x 3] lengthens
    the bar at readings d_mm [n x 3] of the reduced model `params` (q = q̄ + δq)."""
    p = ReducedModel(params).forward(np.asarray(d_mm, dtype=float))
    q = np.asarray(center_mm, dtype=float) + params.dq_mm
    sag = np.asarray(deflection_mm, dtype=float).reshape(p.shape)
    return np.linalg.norm(p + sag - q, axis=-1) - np.linalg.norm(p - q, axis=-1)


def _fit_at(
    meas: BallbarMeasurements,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    sag: np.ndarray,
    options: dict[str, Any],
    start: ReducedParams | None = None,
) -> tuple[BallbarFit, np.ndarray, int]:
    """(fit, Δ, rounds): the fixed point of fit ↔ length correction for deflection sag."""
    params = start
    correction = np.zeros(meas.n_poses)
    fit = None
    for rounds in range(1, _ROUNDS + 1):
        if params is not None:
            correction = length_correction_mm(params, meas.d_mm, center_mm, sag)
        weightless = replace(meas, length_mm=read_only(meas.length_mm - correction))
        x0 = None if fit is None else fit.x
        fit = fit_ballbar(weightless, center_mm=center_mm, d0_mm=d0_mm, x0=x0, **options)
        change = length_correction_mm(fit.params, meas.d_mm, center_mm, sag) - correction
        params = fit.params
        if params is not None and np.max(np.abs(change)) < _SETTLED_MM and rounds > 1:
            return fit, correction, rounds
    assert fit is not None  # _ROUNDS >= 1
    return fit, correction, _ROUNDS


def _ssr(fit: BallbarFit) -> float:
    return float(fit.residuals_mm @ fit.residuals_mm)


def fit_ballbar_loaded(
    meas: BallbarMeasurements,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    deflection_mm: ArrayLike,
    *,
    fit_compliance: bool = False,
    **options: Any,
) -> LoadedFit:
    """The ball-bar fit with the predicted deflection deflection_mm [n x 3] (one row
    per pose, frame of the fit) in the model (module docstring); options go to
    `fit_ballbar` (fit_length_offset, layout, solver)."""
    if not isinstance(meas, BallbarMeasurements):
        raise InputError(f"meas: expected BallbarMeasurements, got {type(meas).__name__}")
    sag = np.asarray(deflection_mm, dtype=float)
    if sag.shape != (meas.n_poses, 3) or not np.all(np.isfinite(sag)):
        raise InputError(
            f"deflection_mm: expected finite [{meas.n_poses} x 3] mm, got shape {sag.shape}"
        )
    fit, correction, rounds = _fit_at(meas, center_mm, d0_mm, sag, options)
    if not fit_compliance:
        return LoadedFit(fit, read_only(sag), read_only(correction), 1.0, None, {}, rounds)
    from scipy.optimize import minimize_scalar

    cache: dict = {}

    def at(c: float) -> tuple[BallbarFit, np.ndarray, int]:
        if c not in cache:
            cache[c] = _fit_at(meas, center_mm, d0_mm, c * sag, options, start=fit.params)
        return cache[c]

    best = minimize_scalar(
        lambda c: _ssr(at(float(c))[0]),
        bounds=(0.0, _MAX_FACTOR),
        method="bounded",
        options={"xatol": 1e-6},
    )
    c = float(best.x)
    fit_c, correction, rounds_c = at(c)
    sigma, corr = _factor_uncertainty(fit_c, meas, center_mm, sag, c)
    return LoadedFit(
        fit_c, read_only(sag), read_only(correction), c, sigma, corr, rounds + rounds_c
    )


def _factor_uncertainty(
    fit: BallbarFit, meas: BallbarMeasurements, center_mm: ArrayLike, sag: np.ndarray, c: float
) -> tuple[float, dict[str, float]]:
    """σ(c) and {name: corr(c, x_name)} from the joint Jacobian [J_x, ∂h/∂c] at the fit."""
    step = 1e-4
    plus = length_correction_mm(fit.params, meas.d_mm, center_mm, (c + step) * sag)
    minus = length_correction_mm(fit.params, meas.d_mm, center_mm, (c - step) * sag)
    dh_dc = (plus - minus) / (2 * step)  # h = model − (l − Δ(c)): ∂h/∂c = ∂Δ/∂c
    a = np.column_stack([fit.jacobian, dh_dc])
    m, p = a.shape
    if m <= p:
        raise InputError(f"fit_compliance: {m} poses for {p} parameters; expected more poses")
    s2 = _ssr(fit) / (m - p)
    cov = s2 * np.linalg.pinv(a.T @ a)
    sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = {
        name: float(cov[k, -1] / (sd[k] * sd[-1])) if sd[k] > 0 and sd[-1] > 0 else 0.0
        for k, name in enumerate(fit.names)
    }
    return float(sd[-1]), corr
