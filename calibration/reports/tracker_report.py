"""The report of a free-frame (laser tracker) position fit, and its text summary.

Like :func:`calibration.reports.fit_report.position_report`: residuals [µm], the column-scaled
Jacobian's singular values and observability indices, σ from the residual variance
(cov = σ² (JᵀJ)⁻¹, :mod:`calibration.statistics.identifiability`) and the 12 x 12 correlation
matrix of the fit variables (:data:`calibration.position_fits.tracker.TRACKER_NAMES`). Added: the
registration tracker → reduced frame with its σ (the rotation vector's σ through
d log3(exp3(ω) R)/dω = Jlog3(R) Rᵀ), the correlation of every kinematic parameter
with the registration, and the gauge: rank and null space of the 18-variable problem
(:func:`calibration.position_fits.tracker.tracker_gauge`), what it leaves identifiable and what the
reduced-frame convention fixes. ``cross_validation``: the k-fold prediction of
held-out points, each fold refitted by the plane fit in the tracker frame (a plane
model in any rigid frame is the reduced model with a registration; that fit minimises
the plane distances instead of the 3-D errors, which moves the estimates by far less
than σ).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from calibration.position_fits.tracker import TrackerFit, tracker_gauge
from calibration.reports.fit_report import (
    _NO_GAMMA,
    SCALE_GAMMA_SENTENCE,
    _common_flags,
    _correlation_section,
    _cross_validation_flags,
    _fmt,
    _gamma_stats,
    _jacobian_section,
    _num,
    _nums,
    format_summary,
)
from calibration.statistics.identifiability import linearised_statistics
from calibration.uncertainty.crossval import cross_validate_position, cross_validation_section

__all__ = ["GAUGE_CONVENTION", "tracker_report", "tracker_summary"]

GAUGE_CONVENTION = (
    "reduced frame of eq. 14: u12 on X', u22 in the X'Y' plane, origin where the three "
    "planes meet (n_i = 0)"
)
"""How the 6 free directions of a tracker campaign are fixed."""

_PREDICTION = (
    "3-D distance (tracker frame) of each held-out point from the point its fold predicts; "
    "folds refitted by the plane fit in the tracker frame (the same model family)"
)

_LABELS = {f"s{i}": f"gamma{i} (1 - cos)" for i in (1, 2, 3)}


def _registration_section(fit: TrackerFit, cov: np.ndarray, sd: np.ndarray) -> dict:
    import pinocchio as pin

    rot = fit.registration.rotation
    a = np.degrees(np.array(pin.Jlog3(rot)) @ rot.T)  # [deg / rad]
    cov_r = a @ cov[9:12, 9:12] @ a.T
    return {
        "direction": "p_reduced_mm = R q_tracker_mm + t_mm",
        "translation_mm": _nums(fit.registration.translation_mm),
        "sigma_translation_mm": _nums(sd[6:9]),
        "rotation_vector_deg": _nums(fit.registration.rotation_vector_deg),
        "sigma_rotation_vector_deg": _nums(np.sqrt(np.clip(np.diag(cov_r), 0.0, None))),
        "rotation_angle_deg": _num(np.linalg.norm(fit.registration.rotation_vector_deg)),
        "rotation_matrix": [_nums(row) for row in rot],
        "parameterisation": (
            "R = exp3(omega) R_hat (Pinocchio SO(3) exponential; omega [rad] in the reduced "
            "frame, 0 at the fit), t [mm]; reported as log3(R) [deg]"
        ),
    }


def _gauge_section(fit: TrackerFit) -> dict:
    gauge = tracker_gauge(fit)
    traded = gauge.traded()
    return {
        "names": list(gauge.names),
        "singular_values": _nums(gauge.singular_values),
        "rank": gauge.rank,
        "n_variables": len(gauge.names),
        "null_share": _nums(gauge.null_share),
        "traded_with_registration": list(traded),
        "convention": GAUGE_CONVENTION,
        "identifiable": [
            "gamma_i (through s_i = 1 - k_i cos gamma_i): no share in the null space",
            "theta_x, theta_y, theta_z: the angles between the three normals u_i2",
            "the registration relative to the reduced frame (the planes of the machine)",
        ],
        "not_identifiable": [
            "n_i (the offsets) and the orientation of the normal triad u_i2 in any "
            "frame but the machine's own: they trade with the registration "
            f"({len(gauge.names) - gauge.rank} free directions, the rigid motions)",
        ],
        "note": (
            "plane model (12: two tilts of each u_i2, s_i, n_i) with a free registration (6); "
            "column-scaled plane-residual Jacobian at the fit"
        ),
    }


def _kinematic_registration_correlation(corr: np.ndarray, names: Sequence[str]) -> dict:
    block = np.abs(np.asarray(corr)[:6, 6:])
    top = block.argmax(axis=1)
    return {
        name: {"max_abs": _num(round(float(block[k, top[k]]), 6)), "with": names[6 + top[k]]}
        for k, name in enumerate(names[:6])
    }


def tracker_report(fit: TrackerFit, *, folds: int | None = None) -> dict:
    """The report of a free-frame position fit (module docstring), JSON-able; folds: of
    the cross-validation (default :data:`calibration.uncertainty.crossval.DEFAULT_FOLDS`)."""
    residuals = (fit.residuals_tracker_mm @ fit.registration.rotation.T).reshape(-1)
    ident = linearised_statistics(fit.jacobian, residuals, fit.names)
    sd, cov = ident.std, ident.covariance
    s = fit.x[:3]
    gamma, sigma_gamma, upper = _gamma_stats(s, sd[:3])
    k = np.asarray(fit.factors)
    flags = []
    for i in range(3):
        if math.isfinite(sd[i]) and not s[i] > 3.0 * sd[i]:
            flags.append(
                f"gamma{i + 1}: not distinguishable from zero (1 - k cos gamma = {s[i]:.3g} "
                f"+/- {sd[i]:.2g}); gamma{i + 1} <= {_fmt(upper[i], '.4f')} deg (95 %)"
            )
    flags += _common_flags(ident, _LABELS)
    if fit.n_poses * 3 <= 12:
        flags.append("no redundancy (4 poses): the noise and the standard deviations are unknown")
    cv = cross_validate_position(fit.start, folds)
    flags += _cross_validation_flags(cv)
    return {
        "method": "position",
        "equations": "paper eq. 10 and 14, free tracker frame (Gauss-Newton)",
        "frame": "reduced",
        "measurement_frame": "tracker",
        "model": "reduced",
        "n_poses": fit.n_poses,
        "n_parameters": 12,
        "residuals": {
            "rms_um": fit.rms_um,
            "max_abs_um": fit.max_abs_um,
            "sigma_um": _num(ident.sigma_residual * 1e3),
            "frame": "tracker",
        },
        "solver": {
            "name": "gauss-newton",
            "status": "converged",
            "iterations": fit.iterations,
            "time_ms": fit.solve_time_s * 1e3,
        },
        "cross_validation": cross_validation_section(cv, _PREDICTION),
        "sigma": {
            "gamma_deg": sigma_gamma,
            "theta_deg": _nums(np.degrees(sd[3:6])),
            "dq_mm": None,
        },
        "gamma_upper_95_deg": upper,
        "scale": {
            "k": _nums(k),
            "scale_ppm": _nums((k - 1.0) * 1e6),
            "k_minus_1_ppm": _nums((k - 1.0) * 1e6),
            "sigma_ppm": _nums(sd[:3] * 1e6),
            "gamma_interpretation_deg": [
                math.degrees(math.acos(ki)) if ki <= 1.0 else _NO_GAMMA for ki in k
            ],
            "note": (
                "k_i is the fitted factor k_i cos(gamma_i) of the reading of limb i; "
                + SCALE_GAMMA_SENTENCE
                + ". The parameters written hold gamma_i = acos(k_i) when k_i <= 1, else "
                "gamma_i = 0 and scale k_i"
            ),
        },
        "registration": _registration_section(fit, cov, sd),
        "kinematic_registration_correlation": _kinematic_registration_correlation(
            ident.correlation, fit.names
        ),
        "gauge": _gauge_section(fit),
        "fit_variables": {
            "names": list(fit.names),
            "definition": (
                "s_i = 1 - k_i cos(gamma_i) [1], theta [rad], registration t [mm] and "
                "rotation increment omega [rad]"
            ),
            "values": _nums(fit.x),
            "sigma": _nums(sd),
        },
        "jacobian": _jacobian_section(ident),
        "correlation": _correlation_section(ident),
        "flags": flags,
        "notes": [
            "points measured in the tracker frame; parameters in the reduced frame "
            f"({GAUGE_CONVENTION}); the registration maps one to the other",
            "residuals: 3-D position errors in the tracker frame, the quantity minimised",
            "gamma_i >= 0 is reported: the model depends on cos gamma_i only",
        ],
    }


def tracker_summary(report: dict, params_dict: dict) -> str:
    """The text summary of a tracker report: `format_summary` plus the kinematic
    parameters, the registration and the gauge."""
    sigma = report["sigma"]
    lines = [format_summary(report)]
    for key, label in (("gamma_deg", "gamma"), ("theta_deg", "theta")):
        parts = [
            f"{v:.5f} +/- {_fmt(sd, '.3g')}"
            for v, sd in zip(params_dict[key], sigma[key], strict=True)
        ]
        lines.append(f"  {label} [deg] (reduced frame): " + ", ".join(parts))
    reg = report["registration"]
    for key, sd_key, unit, spec in (
        ("translation_mm", "sigma_translation_mm", "mm", ".4f"),
        ("rotation_vector_deg", "sigma_rotation_vector_deg", "deg", ".6f"),
    ):
        parts = [
            f"{v:{spec}} +/- {_fmt(sd, '.2g')}" for v, sd in zip(reg[key], reg[sd_key], strict=True)
        ]
        lines.append(f"  registration {key.rsplit('_', 1)[0]} [{unit}]: " + ", ".join(parts))
    corr = report["kinematic_registration_correlation"]
    lines.append(
        "  largest |correlation| with the registration: "
        + ", ".join(f"{name} {c['max_abs']:.2f} ({c['with']})" for name, c in corr.items())
    )
    gauge = report["gauge"]
    lines.append(
        f"  gauge: the plane model with a free frame has rank {gauge['rank']} of "
        f"{gauge['n_variables']}; fixed by the {gauge['convention']}"
    )
    return "\n".join(lines)
