"""Reports: JSON-able, units in the keys, σ against an independent computation, flags."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.simulation import simulate_ballbar, simulate_position
from calibration.position_fits.fit import fit_position
from calibration.reports.fit_report import ballbar_report, format_summary, position_report
from calibration.uncertainty.budget import BudgetInputs
from calibration.uncertainty.montecarlo import monte_carlo_ballbar
from cpm_model.core.exceptions import InputError
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from cpm_model.machines.param_files import params_to_dict
from tests.helpers import BUILTIN, paper_ballbar_lsq, random_plane, tilted_truth


def _json_round_trip(report: dict) -> dict:
    return json.loads(json.dumps(report, allow_nan=False))


def test_ballbar_report_keys_and_json():
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    report = _json_round_trip(ballbar_report(fit, monte_carlo_ballbar(fit, 50), accuracy_um=0.5))
    assert report["n_poses"] == 32 and report["n_parameters"] == 9
    assert set(report["residuals"]) == {"rms_um", "max_abs_um", "sigma_um"}
    assert report["residuals"]["rms_um"] == fit.rms_um
    assert set(report["sigma"]) == {"scale", "gamma_deg", "theta_deg", "dq_mm", "dl_mm"}
    assert report["solver"]["name"] == "ipopt" and report["solver"]["iterations"] > 0
    assert report["solver"]["status"] == "Solve_Succeeded"
    jac = report["jacobian"]
    assert len(jac["singular_values"]) == 9 and jac["condition_number"] > 1
    assert set(jac["observability"]) == {
        "O1_borm_menq",
        "O2_driels_pathre",
        "O3_nahvi_hollerbach",
        "O4_noise_amplification",
        "O5_sun_hollerbach",
    }
    corr = np.array(report["correlation"]["matrix"])
    np.testing.assert_allclose(corr, corr.T)
    np.testing.assert_allclose(np.diag(corr), 1.0)
    assert "monte_carlo" in report and len(report["monte_carlo"]["std_free"]) == 9
    assert any("sign of gamma_i cannot be identified" in n for n in report["notes"])


def test_default_machine_flags_gamma_at_zero_and_the_correlation():
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    assert fit.gamma_at_zero[0]
    report = ballbar_report(fit, accuracy_um=0.5)
    flags = " | ".join(report["flags"])
    assert "gamma1: at zero, within noise" in flags
    assert "gamma1: (near) zero first-order sensitivity" in flags
    assert "gamma1 (1 - cos) and dq_x are strongly correlated" in flags
    assert report["sigma"]["gamma_deg"][0] is None
    assert 0 < report["gamma_upper_95_deg"][0] < 0.5


def test_sigma_equals_an_independent_finite_difference_computation():
    """σ of θ, δq and γ against scipy's Jacobian of eq. 16 in the paper's η."""
    meas = simulate_ballbar(tilted_truth(np.random.default_rng(9)), seed=4, machine=BUILTIN)
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    report = ballbar_report(fit, accuracy_um=0.5)
    eta = np.r_[fit.params.beta_rad, fit.params.dq_mm]
    sol = paper_ballbar_lsq(meas, eta)
    J = sol.jac
    sigma2 = np.sum(sol.fun**2) / (32 - 9)
    sd = np.sqrt(np.diag(sigma2 * np.linalg.inv(J.T @ J)))
    np.testing.assert_allclose(report["sigma"]["theta_deg"], np.degrees(sd[[4, 5, 2]]), rtol=1e-4)
    np.testing.assert_allclose(report["sigma"]["dq_mm"], sd[6:9], rtol=1e-4)
    np.testing.assert_allclose(report["sigma"]["gamma_deg"], np.degrees(sd[[0, 1, 3]]), rtol=1e-3)


def test_position_report_and_summary():
    truth = random_plane(np.random.default_rng(2), angle_deg=1.0)
    fit = fit_position(
        simulate_position(truth, n=80, noise_um=5.0, seed=3, machine=BUILTIN), d0_mm=D0_MM
    )
    report = _json_round_trip(position_report(fit))
    assert report["method"] == "position" and report["n_parameters"] == 12
    assert len(report["sigma"]["limbs"]) == 3
    assert set(report["sigma"]["limbs"][0]) == {"u", "tilt_deg", "gamma_deg", "n_mm"}
    assert len(report["jacobian"]["singular_values"]) == 12
    text = format_summary(report, params_to_dict(fit.params))
    assert "position calibration" in text and "RMS" in text and "limb 3" in text


def test_ballbar_summary_lists_parameters_and_flags():
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    report = ballbar_report(fit, accuracy_um=0.5)
    text = format_summary(report, params_to_dict(fit.params))
    assert "theta [deg]" in text and "dq [um]" in text and "condition number" in text
    assert "flag: gamma1: at zero, within noise" in text


def _rms_flags(report):
    return [f for f in report["flags"] if f.startswith("residual RMS")]


def test_the_rms_flag_uses_the_instruments_accuracy():
    """Uniform ±0.5 µm noise leaves an RMS ≤ 0.5 µm: not flagged against a ±0.5 µm
    instrument (threshold 1 µm), flagged against a declared ±0.05 µm one (0.1 µm)."""
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, noise_um=0.5, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    assert 0.1 < fit.rms_um <= 0.5
    assert _rms_flags(ballbar_report(fit, accuracy_um=0.5)) == []
    (flag,) = _rms_flags(ballbar_report(fit, accuracy_um=0.05))
    assert "+/-0.05 um" in flag


def test_the_report_takes_the_declared_inputs_or_the_accuracy_alone():
    """The inputs' accuracy checks the residuals; their bar lengths add ``bar_length``
    and the budget's circle: the XY circle of the longest length about the fit's pivot."""
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, noise_um=0.5, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    lengths = (100.0, 150.0)
    inputs = BudgetInputs(0.05, bar_lengths_mm=lengths, bar_uncertainty_um=1.0)
    report = ballbar_report(fit, inputs=inputs)
    (flag,) = _rms_flags(report)
    assert "+/-0.05 um" in flag
    assert report["bar_length"]["nominal_lengths_mm"] == list(lengths)
    assert report["bar_length"]["uncertainty_um"] == 1.0
    circle = report["uncertainty"]["circle_after_compensation"]
    assert circle["radius_mm"] == 150.0 and circle["center_mm"] == list(BALL_CENTER_MM)
    again = ballbar_report(fit, inputs=inputs, accuracy_um=0.05)  # their own accuracy again
    for key in ("flags", "bar_length", "uncertainty"):
        assert again[key] == report[key]
    alone = ballbar_report(fit, accuracy_um=0.05)
    assert "bar_length" not in alone
    assert alone["uncertainty"]["circle_after_compensation"] is None
    with pytest.raises(InputError, match="accuracy_um: 0.5 um, but inputs declare 0.05 um"):
        ballbar_report(fit, inputs=inputs, accuracy_um=0.5)
    with pytest.raises(InputError, match="give inputs"):
        ballbar_report(fit)
