"""Fit reports: a JSON-able dict (the ``report`` object of FIT.json) and a text summary.

Every report holds the residual RMS / max [µm], the number of poses, the
identification Jacobian's singular values, condition number and observability
indices O1–O5 on the column-scaled Jacobian (unit-norm columns, see
:mod:`calibration.statistics.identifiability`), the standard deviations from the residual
variance (σ² = SSR/(m − p), cov = σ² (JᵀJ)⁻¹ in the fit's own units, reported in
deg / mm at the interface), the correlation matrix, flags, and the solver's status.
``cross_validation``: the k-fold prediction RMS on held-out poses beside the fit RMS,
their ratio and its white-noise expectation (:mod:`calibration.uncertainty.crossval`; folds
interleaved by pose index); a ratio above CROSS_VALIDATION_LIMIT times the
expectation is flagged. ``drift``: a campaign with identical readings at different
rows (repeated reference poses) gets the change of their lengths from first to last
visit, flagged when it exceeds the instrument noise (:mod:`calibration.plans.pose_order`).
``uncertainty``: the uncertainty budget (:mod:`calibration.uncertainty.budget`): per
parameter and for the compensated circle the contributions, u_c, k and U95.

Ball-bar fits come in two models (``report["model"]``). The scale model fits
e_i = 1 − k_i cos γ_i unbounded and reports the per-axis scale k_i (``scale``
section: ``scale_ppm`` = (k − 1)·1e6 ± σ). Lead (scale) error and cos γ cannot be
told apart by any position measurement (:data:`SCALE_GAMMA_SENTENCE`); the reading
γ_i = arccos k_i is an interpretation only, valid when k_i ≤ 1 and the lead is
exact, and absent when k_i > 1 (a long lead or scale). It stays in the JSON
(``gamma_interpretation_deg``); the text summary prints it only on request.
In the paper's model incident angles γ_i are fitted through s_i = 1 − cos γ_i ≥ 0.
Their σ is the delta method σ_γ = σ_s / sin γ where γ is clearly non-zero
(s > 3 σ_s); otherwise it is ``null`` and the one-sided 95 % bound
γ ≤ arccos(1 − (max(s, 0) + 1.645 σ_s)) is what the data say.
``gamma_upper_95_deg`` is given for every γ.

First-order sensitivity: the 2-norm of the residuals' derivative with respect to each
physical parameter (γ_i by the chain rule ∂r/∂γ = ∂r/∂s · sin γ, which vanishes at
γ = 0), with angles converted to a length by the characteristic length L (RMS distance
of the poses from the ball centre, or from their centroid for position data). A
parameter whose scaled sensitivity is below 1e-3 of the largest is flagged.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.bar_length import bar_length_propagation, bar_length_section
from calibration.ballbar_fits.fit import GAUSS_NEWTON_STATUS, BallbarFit
from calibration.plans.pose_order import RepeatDrift, repeat_drift
from calibration.position_fits.fit import PositionFit
from calibration.statistics.identifiability import (
    CORRELATION_LIMIT,
    Identifiability,
    linearised_statistics,
)
from calibration.uncertainty.budget import (
    BudgetInputs,
    UncertaintyBudget,
    uncertainty_budget,
    uncertainty_section,
)
from calibration.uncertainty.crossval import (
    CrossValidation,
    cross_validate_ballbar,
    cross_validate_position,
    cross_validation_section,
)
from calibration.uncertainty.montecarlo import MonteCarloResult
from cpm_model.core.exceptions import InputError
from cpm_model.core.jsonable import to_json_builtin
from cpm_model.kinematics.eta_slots import (
    DL_SLOT,
    DQ_SLOTS,
    ETA_NAMES,
    GAMMA_SLOTS,
    THETA_SLOTS,
    gamma_from_s,
)
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, SCALE_LAYOUT

__all__ = [
    "CROSS_VALIDATION_LIMIT",
    "SCALE_GAMMA_SENTENCE",
    "SENSITIVITY_LIMIT",
    "ballbar_report",
    "format_summary",
    "position_report",
]

SENSITIVITY_LIMIT = 1e-3
"""Scaled first-order sensitivities below this fraction of the largest are flagged."""

CROSS_VALIDATION_LIMIT = 1.3
"""A cross-validation ratio above this multiple of its white-noise expectation is flagged
(noise alone: 1 % of simulated default ball-bar campaigns; see calibration.uncertainty.crossval)."""

_Z95 = 1.6448536269514722  # one-sided 95 % quantile of N(0, 1)
_MC_TOLERANCE = 0.10

_SIGN_NOTE = (
    "the sign of gamma_i cannot be identified from ball-bar lengths (cos gamma is even): "
    "gamma_i >= 0 is reported"
)


def _num(value: Any) -> float | None:
    """A JSON-safe float (None for nan / inf)."""
    return to_json_builtin(float(value))


def _nums(values: Any) -> list[Any]:
    """JSON-safe floats of `values`, flattened (None for nan / inf)."""
    return to_json_builtin(np.ravel(np.asarray(values, dtype=float)))


def _gamma_stats(
    s: Iterable[float], sigma_s: Iterable[float]
) -> tuple[list[float], list[float | None], list[float | None]]:
    """(γ [deg], σ_γ [deg] or None, one-sided 95 % upper bound [deg]) per limb."""
    gamma: list[float] = []
    sigma: list[float | None] = []
    upper: list[float | None] = []
    for si, ss in zip(s, sigma_s, strict=True):
        g = float(gamma_from_s(si))
        gamma.append(math.degrees(g))
        clear = math.isfinite(ss) and si > 3.0 * ss and g > 0
        sigma.append(math.degrees(ss / math.sin(g)) if clear else None)
        if math.isfinite(ss):
            bound = min(max(si, 0.0) + _Z95 * ss, 2.0)
            # arccos(1 − s), not gamma_from_s: keeps the reported bound's digits
            upper.append(math.degrees(math.acos(1.0 - bound)))
        else:
            upper.append(None)
    return gamma, sigma, upper


def _jacobian_section(ident: Identifiability) -> dict:
    return {
        "column_scaling": "unit 2-norm columns (J_s = J diag(1/||J_k||))",
        "shape": [ident.n_rows, len(ident.names)],
        "singular_values": _nums(ident.singular_values),
        "condition_number": _num(ident.condition_number),
        "observability": {k: _num(v) for k, v in ident.observability.items()},
    }


def _correlation_section(ident: Identifiability) -> dict:
    return {
        "names": list(ident.names),
        "matrix": [[_num(round(float(v), 6)) for v in row] for row in ident.correlation],
    }


def _common_flags(ident: Identifiability, labels: dict[str, str]) -> list[str]:
    flags = []
    if not math.isfinite(ident.condition_number):
        flags.append(
            "identification Jacobian is rank deficient: some parameters are not identifiable"
        )
    for a, b, rho in ident.correlated_pairs(CORRELATION_LIMIT):
        flags.append(
            f"{labels.get(a, a)} and {labels.get(b, b)} are strongly correlated "
            f"(rho = {rho:+.3f}, |rho| > {CORRELATION_LIMIT})"
        )
    return flags


def _sensitivity_flags(names: list[str], scaled: np.ndarray) -> list[str]:
    top = float(np.max(scaled)) if scaled.size else 0.0
    flags = []
    for name, value in zip(names, scaled, strict=True):
        if top > 0 and value < SENSITIVITY_LIMIT * top:
            reason = (
                " (cos gamma is even: dr/dgamma = 0 at gamma = 0; identified only to "
                "second order, through 1 - cos gamma)"
                if name.startswith("gamma")
                else ""
            )
            flags.append(f"{name}: (near) zero first-order sensitivity{reason}")
    return flags


# --------------------------------------------------------------------------- ball-bar


_BALLBAR_LABELS = {
    name: f"gamma{i} (1 - cos)" for i, name in enumerate(FIT_LAYOUT.axis_names, start=1)
}
_SCALE_LABELS = {
    name: f"scale{i} (1 - k)" for i, name in enumerate(SCALE_LAYOUT.axis_names, start=1)
}
SCALE_GAMMA_SENTENCE = (
    "lead (scale) error and cos(gamma) cannot be told apart by any position measurement: "
    "axis i moves the platform by k_i = scale_i * cos(gamma_i) per unit reading, whatever "
    "the split"
)
"""Why a per-axis scale k is reported as scale, and its γ reading only on request."""

_SCALE_NOTE = (
    "scale model: the fit identifies the per-axis product k_i = scale_i * cos(gamma_i), "
    "unbounded, reported as k_i - 1 in ppm with gamma = 0 written"
)


_NO_GAMMA = "k > 1: a long lead/scale, no gamma"


def _scale_section(fit: BallbarFit, sd: np.ndarray) -> dict:
    """k_i = 1 − v_i (the identified product k_i cos γ_i), in ppm, with its γ reading."""
    slots = fit.layout.axis_slots
    k = 1.0 - fit.x[slots]
    interpretation: list[float | str] = []
    for ki in k:
        if ki <= 1.0:
            interpretation.append(math.degrees(math.acos(ki)))
        else:
            interpretation.append(_NO_GAMMA)
    return {
        "k": _nums(k),
        "scale_ppm": _nums((k - 1.0) * 1e6),
        "k_minus_1_ppm": _nums((k - 1.0) * 1e6),
        "sigma_ppm": _nums(sd[slots] * 1e6),
        "gamma_interpretation_deg": interpretation,
        "note": (
            "k_i is the identified product scale_i * cos(gamma_i) of axis i (lengths "
            "identify only the product); "
            + SCALE_GAMMA_SENTENCE
            + ". gamma_i = acos(k_i) holds only when k_i <= 1 and the lead (scale) is "
            "assumed exact; k_i > 1 is a long lead or scale, no gamma"
            if fit.layout.axes.bounded is False
            else "paper model: k_i = cos(gamma_i) <= 1 (the scale is assumed exact)"
        ),
    }


def ballbar_report(
    fit: BallbarFit,
    monte_carlo: MonteCarloResult | None = None,
    *,
    inputs: BudgetInputs | None = None,
    accuracy_um: float | None = None,
    folds: int | None = None,
    uncertainty: UncertaintyBudget | None = None,
) -> dict:
    """The report of a ball-bar fit (module docstring), JSON-able. inputs: what the
    instrument and the set-up declare (:class:`calibration.uncertainty.budget.BudgetInputs`:
    its accuracy checks the residuals and the drift; its bar lengths add ``bar_length``,
    :mod:`calibration.ballbar_fits.bar_length`; all of it makes the ``uncertainty``
    section, :mod:`calibration.uncertainty.budget`); accuracy_um: the instrument's ±
    accuracy [µm] for a caller that declares nothing else (``BudgetInputs(accuracy_um)``;
    given with inputs, it must be theirs); folds: of the cross-validation (default
    :data:`calibration.uncertainty.crossval.DEFAULT_FOLDS`); uncertainty: a budget
    already computed (then the inputs make no other)."""
    inputs = _declared(inputs, accuracy_um)
    accuracy_um = inputs.accuracy_um
    ident = linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names)
    x, sd = fit.x, ident.std
    slots, theta_idx, dq_idx = fit.layout.axis_slots, list(THETA_SLOTS), list(DQ_SLOTS)
    paper = fit.layout.axes.bounded
    gamma, sigma_gamma, upper = _gamma_stats(x[slots], sd[slots])
    if not paper:  # the scale model: γ = 0, no γ statistics
        gamma, sigma_gamma, upper = [0.0] * 3, [None] * 3, [None] * 3
    sigma = {
        "scale": _nums(sd[slots]),
        "gamma_deg": sigma_gamma,
        "theta_deg": _nums(np.degrees(sd[theta_idx])),
        "dq_mm": _nums(sd[dq_idx]),
        "dl_mm": _num(sd[DL_SLOT]) if fit.fit_length_offset else None,
    }
    # first-order sensitivities of the physical parameters, angles scaled by L
    length_scale = float(np.sqrt(np.mean(fit.distance_mm**2)))
    g = np.radians(gamma)
    cols = ident.column_norms
    sens_names = [ETA_NAMES[k] for k in (*GAMMA_SLOTS, *THETA_SLOTS, *DQ_SLOTS)]
    axis_sens = cols[slots] * np.sin(g)
    if not paper:  # ∂r/∂k_i = −∂r/∂e_i: first order, no saddle
        sens_names[:3] = [f"scale{i}" for i in (1, 2, 3)]
        axis_sens = cols[slots]
    raw = np.concatenate([axis_sens, cols[theta_idx], cols[dq_idx]])
    scaled = np.concatenate([raw[:6] / length_scale, raw[6:]])
    flags = []
    for i in range(3 if paper else 0):
        s_i, sd_i = x[slots[i]], sd[slots[i]]
        if fit.gamma_at_zero[i]:
            flags.append(
                f"gamma{i + 1}: at zero, within noise (the bound 1 - cos gamma >= 0 is active); "
                f"gamma{i + 1} <= {_fmt(upper[i], '.4f')} deg (95 %)"
            )
        elif math.isfinite(sd_i) and not s_i > 3.0 * sd_i:
            flags.append(
                f"gamma{i + 1}: not distinguishable from zero (1 - cos gamma = {s_i:.3g} "
                f"+/- {sd_i:.2g}); gamma{i + 1} <= {_fmt(upper[i], '.4f')} deg (95 %)"
            )
    flags += _sensitivity_flags(sens_names, scaled)
    flags += _common_flags(ident, _BALLBAR_LABELS if paper else _SCALE_LABELS)
    if fit.status not in ("Solve_Succeeded", GAUSS_NEWTON_STATUS):
        flags.append(f"solver: {fit.status}")
    cv = cross_validate_ballbar(fit, folds)
    flags += _cross_validation_flags(cv)
    noise_sigma_um = accuracy_um / math.sqrt(3.0)
    drift = repeat_drift(fit.measurements.d_mm, fit.measurements.length_mm, noise_sigma_um)
    if drift is not None and drift.flagged:
        flags.append(
            f"drift: {drift.change_um.size} repeated readings changed by "
            f"{drift.rms_change_um:.3g} um RMS (mean {drift.mean_change_um:+.3g} um) from first "
            f"to last visit, above the instrument noise (chi2 {drift.chi2:.2f} > "
            f"{drift.limit:.2f}): the machine drifted during the campaign; the fitted "
            "parameters, the scale k most, may be biased by it unless the order is "
            "drift-proof (cpm plan --order balanced)"
        )
    if fit.rms_um > 2.0 * accuracy_um:
        flags.append(
            f"residual RMS {fit.rms_um:.3g} um exceeds twice the ball bar's accuracy "
            f"(+/-{accuracy_um:g} um): errors the reduced model does not hold?"
        )
    report: dict[str, Any] = {
        "method": "ballbar",
        "model": fit.model,
        "equations": "paper eq. 15-17; reduced frame (eq. 14)",
        "frame": "reduced",
        "n_poses": fit.n_poses,
        "n_parameters": len(fit.names),
        "fit_length_offset": fit.fit_length_offset,
        "center_mm": _nums(fit.center_mm),
        "residuals": {
            "rms_um": fit.rms_um,
            "max_abs_um": fit.max_abs_um,
            "sigma_um": _num(ident.sigma_residual * 1e3),
        },
        "solver": {
            "name": fit.solver,
            "status": fit.status,
            "iterations": fit.iterations,
            "polish_steps": fit.polish_steps,
            "time_ms": fit.solve_time_s * 1e3,
        },
        "cross_validation": cross_validation_section(cv, _BALLBAR_PREDICTION),
        "drift": _drift_section(drift, noise_sigma_um),
        "sigma": sigma,
        "scale": _scale_section(fit, sd),
        "bounds_active": [
            f"{name} at 0 (gamma{i + 1} = 0)"
            for i, name in enumerate(fit.layout.axis_names)
            if fit.gamma_at_zero[i]
        ],
        "gamma_at_zero": [bool(v) for v in fit.gamma_at_zero],
        "gamma_upper_95_deg": upper,
        "fit_variables": {
            "names": list(fit.names),
            "definition": fit.layout.definition,
            "values": _nums(x),
            "sigma": _nums(sd),
        },
        "sensitivity": {
            "characteristic_length_mm": length_scale,
            "names": sens_names,
            "norm_mm_per_unit": _nums(raw),
            "units": ["rad" if paper else "1"] * 3 + ["rad"] * 3 + ["mm"] * 3,
            "scaled": _nums(scaled),
        },
        "jacobian": _jacobian_section(ident),
        "correlation": _correlation_section(ident),
        "flags": flags,
        "notes": [_SIGN_NOTE] if paper else [_SCALE_NOTE],
    }
    if inputs.bar_lengths_mm is not None:
        prop = bar_length_propagation(fit, inputs.bar_lengths_mm, inputs.bar_uncertainty_um)
        report["bar_length"] = bar_length_section(prop, fit.layout.axis_slots)
    if uncertainty is None and fit.n_poses > len(fit.names):
        uncertainty = uncertainty_budget(fit, inputs)
    if uncertainty is not None:
        report["uncertainty"] = uncertainty_section(uncertainty)
    if monte_carlo is not None:
        report["monte_carlo"] = _monte_carlo_section(monte_carlo, fit.model)
        report["flags"] += _monte_carlo_flags(monte_carlo, bounded=paper)
    return report


def _declared(inputs: BudgetInputs | None, accuracy_um: float | None) -> BudgetInputs:
    """The report's declared inputs: `inputs`, or the accuracy alone."""
    if inputs is None:
        if accuracy_um is None:
            raise InputError("ballbar_report: give inputs (BudgetInputs) or accuracy_um")
        return BudgetInputs(accuracy_um)
    if accuracy_um is not None and float(accuracy_um) != inputs.accuracy_um:
        raise InputError(
            f"accuracy_um: {accuracy_um:g} um, but inputs declare {inputs.accuracy_um:g} um"
        )
    return inputs


_BALLBAR_PREDICTION = "bar length of each held-out pose minus the length its fold predicts"
_POSITION_PREDICTION = "3-D distance of each held-out point from the point its fold predicts"


def _drift_section(drift: RepeatDrift | None, sigma_um: float) -> dict:
    """The ``report.drift`` object: the repeated readings' change from first to last visit."""
    explanation = (
        "readings repeated at different rows (e.g. cpm plan --repeats N: reference poses "
        "at the start, middle and end); change = length at the last visit minus the "
        "first; chi2 = sum((change / (sigma sqrt 2))^2) / N with sigma the instrument "
        "noise (accuracy / sqrt 3); flagged when chi2 > 1 + 3 sqrt(2 / N)"
    )
    if drift is None:
        return {"repeated_readings": 0, "noise_sigma_um": sigma_um, "explanation": explanation}
    return {
        "repeated_readings": int(drift.change_um.size),
        "rows": [list(r) for r in drift.rows],
        "change_um": _nums(drift.change_um),
        "mean_change_um": _num(drift.mean_change_um),
        "rms_change_um": _num(drift.rms_change_um),
        "noise_sigma_um": sigma_um,
        "chi2": _num(drift.chi2),
        "limit": drift.limit,
        "flagged": drift.flagged,
        "explanation": explanation,
    }


def _cross_validation_flags(cv: CrossValidation | None) -> list[str]:
    if cv is None or not math.isfinite(cv.ratio):
        return []
    flags = []
    if cv.failed:
        flags.append(f"cross-validation: the refits of folds {list(cv.failed)} failed")
    if cv.ratio > CROSS_VALIDATION_LIMIT * cv.expected_ratio:
        flags.append(
            f"cross-validation: prediction RMS {cv.prediction_rms_um:.3g} um is "
            f"{cv.ratio:.2f} x the fit RMS, above {CROSS_VALIDATION_LIMIT:g} x its white-noise "
            f"expectation {cv.expected_ratio:.2f}: the residuals carry structure the model "
            "lacks?"
        )
    return flags


def _monte_carlo_section(mc: MonteCarloResult, model: str = "paper") -> dict:
    return {
        "n_runs": mc.n_runs,
        "seed": mc.seed,
        "noise": f"uniform +/-{mc.noise_half_width_um:.4g} um (std = the fit's residual sigma)",
        "names": list(mc.names),
        "units": "fit units, as fit_variables (1 - cos gamma [1], rad, mm)",
        "sigma_linear": _nums(mc.sigma_linear),
        "std_free": _nums(mc.std_free),
        "std_bounded": _nums(mc.std_bounded),
        "ratio_free": _nums(mc.ratio_free),
        "ratio_bounded": _nums(mc.ratio_bounded),
        "mean_shift_bounded_over_sigma": _nums(mc.mean_shift_bounded / mc.sigma_linear),
        "bias_free": _nums(mc.bias_free),
        "bias_bounded": _nums(mc.bias_bounded),
        "rms_error_free": _nums(mc.rms_error_free),
        "rms_error_bounded": _nums(mc.rms_error_bounded),
        "estimator_of_the_fit": "free" if model == "scale" else "bounded",
        "gamma_std_bounded_deg": _nums(np.degrees(mc.gamma_std_bounded_rad)),
        "ipopt_checks": mc.n_checked,
        "ipopt_check_max_diff_over_sigma": _num(mc.check_max_rel_diff),
        "seconds": mc.seconds,
        "explanation": (
            "free: refits with the axis variable unbounded (the scale model's estimator; "
            "checks the linearisation); bounded: 1 - cos gamma >= 0 (the paper model's "
            "estimator). Near an active bound the bounded spread is that model's "
            "uncertainty. bias = mean refit - fit; rms_error = sqrt(bias^2 + spread^2)."
        ),
    }


def _monte_carlo_flags(mc: MonteCarloResult, bounded: bool = True) -> list[str]:
    flags = []
    for name, rf, rb in zip(mc.names, mc.ratio_free, mc.ratio_bounded, strict=True):
        label = _BALLBAR_LABELS.get(name, _SCALE_LABELS.get(name, name))
        if abs(rf - 1.0) > _MC_TOLERANCE:
            flags.append(
                f"{label}: Monte Carlo spread {rf:.3f} x the linearised sigma "
                "(the linearisation is poor here)"
            )
        elif bounded and abs(rb - 1.0) > _MC_TOLERANCE:
            flags.append(
                f"{label}: with the bound 1 - cos gamma >= 0 the Monte Carlo spread is "
                f"{rb:.3f} x the linearised sigma (a gamma at zero within noise); "
                "use the Monte Carlo value"
            )
    return flags


# --------------------------------------------------------------------------- position


def _position_scale_section(fit: PositionFit, sigma_c: ArrayLike) -> dict[str, Any]:
    """k_i = the unconstrained c_i = scale_i cos γ_i of each limb's plane (eq. 10)."""
    k = np.array([limb.cos_gamma for limb in fit.limbs])
    interpretation = [math.degrees(math.acos(ki)) if ki <= 1.0 else _NO_GAMMA for ki in k]
    return {
        "k": _nums(k),
        "scale_ppm": _nums((k - 1.0) * 1e6),
        "k_minus_1_ppm": _nums((k - 1.0) * 1e6),
        "sigma_ppm": _nums(np.asarray(sigma_c) * 1e6),
        "gamma_interpretation_deg": interpretation,
        "note": (
            "k_i is the closed form's unconstrained product scale_i * cos(gamma_i) of limb i; "
            + SCALE_GAMMA_SENTENCE
            + ". gamma_i = acos(k_i) only when k_i <= 1 and the lead is assumed exact. The "
            "plane parameters written hold cos(gamma_i) = min(k_i, 1)"
        ),
    }


def position_report(fit: PositionFit, *, folds: int | None = None) -> dict:
    """The report of a full-position fit (module docstring), JSON-able; folds: of the
    cross-validation (default :data:`calibration.uncertainty.crossval.DEFAULT_FOLDS`)."""
    residuals = np.asarray(fit.plane_residuals_mm).T.reshape(-1)  # limb-major like J
    ident = linearised_statistics(fit.jacobian, residuals, fit.names)
    sd, cov = ident.std, ident.covariance
    s = fit.x[2::4]
    gamma, sigma_gamma, upper = _gamma_stats(s, sd[2::4])
    limbs_sigma = []
    for i in range(3):
        t = fit.tangents[i]  # [2 x 3]
        block = cov[4 * i : 4 * i + 2, 4 * i : 4 * i + 2]
        sigma_u = np.sqrt(np.clip(np.diag(t.T @ block @ t), 0.0, None))
        limbs_sigma.append(
            {
                "u": _nums(sigma_u),
                "tilt_deg": _nums(np.degrees(sd[4 * i : 4 * i + 2])),
                "gamma_deg": sigma_gamma[i],
                "n_mm": _num(sd[4 * i + 3]),
            }
        )
    cols = ident.column_norms
    sens_names: list[str] = []
    raw_columns: list[float] = []
    flags = []
    for i, limb in enumerate(fit.limbs):
        sens_names += [fit.names[4 * i], fit.names[4 * i + 1], f"gamma{i + 1}", f"n{i + 1}"]
        g = math.radians(gamma[i])
        raw_columns += [
            cols[4 * i],
            cols[4 * i + 1],
            cols[4 * i + 2] * math.sin(g),
            cols[4 * i + 3],
        ]
        if limb.gamma_at_zero:
            flags.append(
                f"gamma{i + 1}: at zero, within noise (cos gamma = {limb.cos_gamma:.9f} > 1 was "
                f"fitted; refitted with cos gamma = 1); "
                f"gamma{i + 1} <= {_fmt(upper[i], '.4f')} deg (95 %)"
            )
        elif math.isfinite(sd[4 * i + 2]) and not s[i] > 3.0 * sd[4 * i + 2]:
            flags.append(
                f"gamma{i + 1}: not distinguishable from zero (1 - cos gamma = {s[i]:.3g} "
                f"+/- {sd[4 * i + 2]:.2g}); gamma{i + 1} <= {_fmt(upper[i], '.4f')} deg (95 %)"
            )
    raw = np.array(raw_columns)
    length_scale = fit.spread_mm
    scaled = raw.copy()
    angle = np.array([k % 4 != 3 for k in range(12)])
    scaled[angle] = raw[angle] / length_scale
    flags += _sensitivity_flags(sens_names, scaled)
    labels = {f"s{i}": f"gamma{i} (1 - cos)" for i in (1, 2, 3)}
    flags += _common_flags(ident, labels)
    if fit.n_poses * 3 <= 12:
        flags.append("no redundancy (4 poses): the noise and the standard deviations are unknown")
    cv = cross_validate_position(fit, folds)
    flags += _cross_validation_flags(cv)
    return {
        "method": "position",
        "equations": f"paper eq. 10-13 ({fit.method})",
        "frame": "base",
        "n_poses": fit.n_poses,
        "n_parameters": 12,
        "residuals": {
            "rms_um": fit.rms_um,
            "max_abs_um": fit.max_abs_um,
            "plane_rms_um": float(np.sqrt(np.mean(residuals**2)) * 1e3),
            "sigma_um": _num(ident.sigma_residual * 1e3),
        },
        "solver": {
            "name": fit.method,
            "status": "closed form (no iterations)" if fit.method == "closed-form" else "SVD",
            "iterations": 0,
            "time_ms": fit.solve_time_s * 1e3,
        },
        "limbs": [
            {
                "condition_number": _num(limb.condition_number),
                "cos_gamma_unconstrained": limb.cos_gamma,
                "gamma_at_zero": limb.gamma_at_zero,
            }
            for limb in fit.limbs
        ],
        "cross_validation": cross_validation_section(cv, _POSITION_PREDICTION),
        "sigma": {"limbs": limbs_sigma},
        "scale": _position_scale_section(fit, sd[2::4]),
        "bounds_active": [
            f"cos gamma{i + 1} at 1 (unconstrained k = {limb.cos_gamma:.9f} > 1; the plane "
            "model cannot hold a scale > 1)"
            for i, limb in enumerate(fit.limbs)
            if limb.gamma_at_zero
        ],
        "gamma_upper_95_deg": upper,
        "fit_variables": {
            "names": list(fit.names),
            "definition": (
                "per limb: tilts of u_i2 along two unit tangents [rad], "
                "s_i = 1 - cos(gamma_i) [1], n_i [mm]"
            ),
            "values": _nums(fit.x),
            "sigma": _nums(sd),
        },
        "sensitivity": {
            "characteristic_length_mm": length_scale,
            "names": sens_names,
            "norm_mm_per_unit": _nums(raw),
            "scaled": _nums(scaled),
        },
        "jacobian": _jacobian_section(ident),
        "correlation": _correlation_section(ident),
        "flags": flags,
        "notes": [
            "residuals: rms_um/max_abs_um are 3-D position errors; plane_rms_um the eq. 10 "
            "plane distances the fit minimises",
            "gamma_i >= 0 is reported: the plane model depends on cos gamma_i only",
        ],
    }


# --------------------------------------------------------------------------- summary


def format_summary(
    report: dict, params_dict: dict | None = None, *, gamma_reading: bool = False
) -> str:
    """A human-readable multi-line summary of a report (and of the fitted parameters).

    The per-axis scale prints as k − 1 [ppm] ± σ; gamma_reading: also its reading as an
    incident angle γ = acos k (exact lead assumed), with :data:`SCALE_GAMMA_SENTENCE`.
    """
    lines = []
    res, sol = report["residuals"], report["solver"]
    lines.append(
        f"{report['method']} calibration ({report['equations']}): {report['n_poses']} poses, "
        f"{report['n_parameters']} parameters"
    )
    polish = f" + {sol['polish_steps']} Gauss-Newton polish steps" if "polish_steps" in sol else ""
    lines.append(
        f"  solver: {sol['name']}, {sol['status']}, {sol['iterations']} iterations{polish}, "
        f"{sol['time_ms']:.1f} ms"
    )
    lines.append(
        f"  residuals: RMS {res['rms_um']:.3f} um, max |r| {res['max_abs_um']:.3f} um, "
        f"sigma {_fmt(res.get('sigma_um'), '.3f')} um"
    )
    cv = report.get("cross_validation")
    if cv is not None and cv.get("k") is not None:
        lines.append(
            f"  cross-validation ({cv['k']} folds interleaved by pose index): prediction RMS "
            f"{_fmt(cv['prediction_rms_um'], '.3f')} um, {_fmt(cv['ratio'], '.2f')} x the fit "
            f"RMS (white noise alone: {_fmt(cv['expected_ratio_white_noise'], '.2f')} x)"
        )
    drift = report.get("drift")
    if drift is not None and drift.get("repeated_readings"):
        lines.append(
            f"  drift: {drift['repeated_readings']} repeated readings, change first to last "
            f"visit RMS {_fmt(drift['rms_change_um'], '.3f')} um (noise sigma "
            f"{drift['noise_sigma_um']:.3f} um per reading; chi2 {_fmt(drift['chi2'], '.2f')}, "
            f"limit {drift['limit']:.2f})"
        )
    bar = report.get("bar_length")
    if bar is not None:
        lines += _bar_length_lines(bar)
    if params_dict is not None:
        lines += _parameter_lines(report, params_dict)
    scale = report.get("scale")
    if scale is not None:
        ppm_values = scale.get("scale_ppm", scale["k_minus_1_ppm"])
        parts = [
            f"{ppm:+.2f} +/- {_fmt(sd, '.2f')}"
            for ppm, sd in zip(ppm_values, scale["sigma_ppm"], strict=True)
        ]
        label = report.get("model", report["method"])
        lines.append(f"  {label}: k - 1 [ppm]: " + ", ".join(parts))
        if gamma_reading:
            readings = [
                g if isinstance(g, str) else f"gamma{i} = acos k{i} = {g:.4f} deg"
                for i, g in enumerate(scale["gamma_interpretation_deg"], start=1)
            ]
            lines.append("  gamma reading (exact lead assumed): " + ", ".join(readings))
            lines.append(f"    {SCALE_GAMMA_SENTENCE}")
    for bound in report.get("bounds_active", []):
        lines.append(f"  bound active: {bound}")
    jac = report["jacobian"]
    obs = jac["observability"]
    lines.append(
        f"  Jacobian {jac['shape'][0]} x {jac['shape'][1]} ({jac['column_scaling']}): "
        f"condition number {_fmt(jac['condition_number'], '.4g')}"
    )
    lines.append("  observability: " + ", ".join(f"{k} {_fmt(v, '.3g')}" for k, v in obs.items()))
    unc = report.get("uncertainty")
    if unc is not None:
        lines += _uncertainty_lines(unc)
    mc = report.get("monte_carlo")
    if mc is not None:
        lines.append(
            f"  Monte Carlo ({mc['n_runs']} runs, {mc['noise']}): std / linearised sigma; "
            "bias and RMS error (fit units)"
        )
        rows = zip(
            mc["names"],
            mc["ratio_free"],
            mc["ratio_bounded"],
            mc.get("bias_free") or [None] * len(mc["names"]),
            mc.get("rms_error_free") or [None] * len(mc["names"]),
            mc.get("bias_bounded") or [None] * len(mc["names"]),
            mc.get("rms_error_bounded") or [None] * len(mc["names"]),
            strict=True,
        )
        for name, rf, rb, bf, ef, bb, eb in rows:
            lines.append(
                f"    {name:8s} free {_fmt(rf, '.3f')}  bounded {_fmt(rb, '.3f')}  "
                f"bias free {_fmt(bf, '+.3g')} bounded {_fmt(bb, '+.3g')}  "
                f"rms error free {_fmt(ef, '.3g')} bounded {_fmt(eb, '.3g')}"
            )
    for note in report.get("notes", []):
        lines.append(f"  note: {note}")
    for flag in report.get("flags", []):
        lines.append(f"  flag: {flag}")
    return "\n".join(lines)


_SHORT = {
    "instrument": "instr",
    "residual_non_kinematic": "resid",
    "bar_calibration": "bar",
    "centring": "centr",
    "temperature_measurement": "temp",
    "drift": "drift",
    "thermal_drift": "thermal",
    "straightness": "straight",
}


def _uncertainty_lines(unc: dict) -> list[str]:
    """The uncertainty budget as a table: standard uncertainties, u_c, k, U95."""
    names = [c["name"] for c in unc["contributions"]]
    heads = [_SHORT.get(n, n.replace("periodic", "period"))[:10] for n in names]
    lines = [
        "  uncertainty budget (standard uncertainties in the parameter's unit; "
        f"{unc['expanded']}):",
        "    "
        + f"{'parameter':22s}{'unit':>5s}"
        + "".join(f"{h:>11s}" for h in heads)
        + f"{'u_c':>11s}{'k':>6s}{'U95':>11s}{'corr':>11s}",
    ]
    for row in unc["parameters"]:
        unit = row["unit"]
        c = row[f"contributions_{unit}"]
        lines.append(
            "    "
            + f"{row['parameter']:22s}{unit:>5s}"
            + "".join(f"{_fmt(c[n], '.3g'):>11s}" for n in names)
            + f"{_fmt(row[f'u_c_{unit}'], '.3g'):>11s}{_fmt(row['k'], '.2f'):>6s}"
            + f"{_fmt(row[f'U95_{unit}'], '.3g'):>11s}{_correction(row[f'correction_{unit}']):>11s}"
        )
    circle = unc.get("circle_after_compensation")
    if circle:
        lines.append(
            f"    circle after compensation ({circle['plane']} R = {circle['radius_mm']:g} mm "
            f"about the pivot): u_c <= {circle['u_c_max_um']:.3g} um, U95 <= "
            f"{circle['U95_max_um']:.3g} um pointwise; max |radial error| <= "
            f"{circle['max_abs_radial_error_95_um']:.3g} um (95 %)"
        )
    zero = [f"{c['name']} ({c['reason']})" for c in unc["contributions"] if not c["evaluated"]]
    if zero:
        lines.append("    set to 0: " + ", ".join(zero))
    cov = unc.get("coverage_95")
    if cov is not None:
        lines.append(
            f"    coverage of the 95 % intervals over {cov['n_runs']} simulated campaigns "
            f"({cov['budget_file']}; binomial sd {cov['binomial_sd']:.3f}); in brackets the "
            "white-noise interval t sigma sqrt(diag((J^T J)^-1)):"
        )
        lines.append(
            "      "
            + ", ".join(
                f"{r['parameter'].split(' ')[0]} {r['coverage']:.3f} "
                f"({r['coverage_white_noise_interval']:.3f})"
                for r in cov["parameters"]
            )
        )
    return lines


def _correction(value: float) -> str:
    return "0" if value == 0 else _fmt(value, "+.3g")


def _ppm_list(values: Iterable[float | None]) -> str:
    return ", ".join(_fmt(v, ".2f") for v in values)


def _bar_length_lines(bar: dict) -> list[str]:
    """The bar's calibration: shift per µm, σ with U, and what δl does to σ(k)."""
    common = bar["shift_per_um_longer"]["common"]["scale_ppm"]
    offset = bar["length_offset"]
    lines = [
        f"  bar length: 1 um longer than assumed (all lengths) shifts k by "
        f"{_ppm_list(common)} ppm; sigma(k) {_ppm_list(offset['sigma_without_dl']['scale_ppm'])}"
        f" ppm without dl fitted, {_ppm_list(offset['sigma_with_dl']['scale_ppm'])} ppm with "
        "(--fit-length-offset absorbs a common length error, not independent ones)"
    ]
    if bar.get("sigma_combined") is not None:
        lines.append(
            f"  bar uncertainty {bar['uncertainty_um']:g} um per length: sigma_bar(k) "
            f"{_ppm_list(bar['sigma_bar']['scale_ppm'])} ppm; combined sigma(k) "
            f"{_ppm_list(bar['sigma_combined']['scale_ppm'])} ppm, sigma(dq) "
            + ", ".join(_fmt(v * 1e3, ".3g") for v in bar["sigma_combined"]["dq_mm"])
            + " um"
        )
    return lines


def _fmt(value: float | None, spec: str) -> str:
    return "n/a" if value is None else format(value, spec)


def _parameter_lines(report: dict, params: dict) -> list[str]:
    sigma = report["sigma"]
    out = []
    if params.get("model") == "reduced":
        for key, label, factor, unit in (
            ("gamma_deg", "gamma", 1.0, "deg"),
            ("theta_deg", "theta", 1.0, "deg"),
            ("dq_mm", "dq", 1e3, "um"),
        ):
            parts = []
            for k, v in enumerate(params[key]):
                sd = sigma[key][k] if sigma[key] is not None else None
                sd_txt = "n/a" if sd is None else f"{sd * factor:.4g}"
                parts.append(f"{v * factor:.5f} +/- {sd_txt}")
            out.append(f"  {label} [{unit}]: " + ", ".join(parts))
        if report.get("fit_length_offset"):
            sd = sigma["dl_mm"]
            out.append(f"  dl [um]: {params['dl_mm'] * 1e3:.4f} +/- {_fmt(sd and sd * 1e3, '.4g')}")
    else:
        for i, limb in enumerate(params["limbs"]):
            sl = sigma["limbs"][i]
            u = ", ".join(f"{v:.9f}" for v in limb["u"])
            known = [v for v in sl["u"] if v is not None]
            sd_u = _fmt(max(known) if len(known) == 3 else None, ".2g")
            out.append(
                f"  limb {i + 1}: u [{u}] (+/- {sd_u}), "
                f"gamma {limb['gamma_deg']:.5f} +/- {_fmt(sl['gamma_deg'], '.3g')} deg, "
                f"n {limb['n_mm']:.5f} +/- {_fmt(sl['n_mm'], '.3g')} mm"
            )
    return out
