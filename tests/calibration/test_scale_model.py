"""The per-axis scale model of the ball-bar fit against simulated machines with known scale.

Ground truth: lengths from the paper's equations written out in numpy
(``tests.helpers.paper_bar_lengths``) with the readings and offsets multiplied by the
true scale k (rows u_i2ᵀ p = k_i (d_i + d̄0_i) cos γ_i), plus uniform ±0.5 µm noise.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_pattern, simulate_ballbar
from calibration.reports.fit_report import ballbar_report
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.kinematics.eta_slots import DQ_SLOTS, THETA_SLOTS
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, SCALE_LAYOUT
from cpm_model.machines.builtin import BALL_CENTER_MM, default_truth
from tests.helpers import BUILTIN, eta_of, paper_bar_lengths

NOISE_UM = 0.5
_AXES = [0, 1, 3]  # slots of the axis variables in x
_FIT = list(THETA_SLOTS) + list(DQ_SLOTS)  # θ and δq slots


def _campaign(k, seed: int, truth=None, n: int = 32) -> tuple[BallbarMeasurements, object]:
    """The paper's pattern measured on ``truth`` (default: the paper's machine) with scale k."""
    truth = default_truth() if truth is None else truth
    k = np.asarray(k, dtype=float)
    pattern = ballbar_pattern(BUILTIN, BALL_CENTER_MM, n=n, d0_mm=truth.d0_mm)
    exact = paper_bar_lengths(eta_of(truth), pattern.d_mm * k, BALL_CENTER_MM, truth.d0_mm * k)
    rng = np.random.default_rng(seed)
    lengths = exact + rng.uniform(-NOISE_UM, NOISE_UM, exact.shape) * 1e-3
    return BallbarMeasurements(d_mm=pattern.d_mm, length_mm=lengths), truth


def _expected_rms_um(n_poses: int, n_params: int) -> float:
    """E[RMS] of the residuals of a linear fit to uniform ±NOISE_UM noise: σ √((m − p)/m)."""
    return NOISE_UM / math.sqrt(3.0) * math.sqrt((n_poses - n_params) / n_poses)


def _sigma(fit) -> np.ndarray:
    return linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names).std


CASES_PPM = [(50, 50, 50), (-50, -50, -50), (50, -50, 50), (30, -20, 10)]


def test_simulation_applies_the_scale_like_the_reference():
    k = 1 + np.array([50.0, -20.0, 10.0]) * 1e-6
    truth = dataclasses.replace(default_truth(), scale=k)
    meas = simulate_ballbar(truth, noise_um=0.0, machine=BUILTIN)
    ref = paper_bar_lengths(eta_of(truth), meas.d_mm * k, BALL_CENTER_MM, truth.d0_mm * k)
    np.testing.assert_allclose(meas.length_mm, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("ppm", CASES_PPM)
def test_scale_model_recovers_scale_errors(ppm):
    k = 1 + np.array(ppm, dtype=float) * 1e-6
    meas, truth = _campaign(k, seed=3)
    fit = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, center_mm=BALL_CENTER_MM)
    sd = _sigma(fit)
    product = k * np.cos(truth.gamma_rad)  # what lengths identify
    err = fit.scale - product
    assert np.all(np.abs(err) < 3.0 * sd[_AXES]), (err * 1e6, sd[_AXES] * 1e6)
    x_true = SCALE_LAYOUT.from_params(dataclasses.replace(truth, scale=k))
    assert np.all(np.abs(fit.x[_FIT] - x_true[_FIT]) < 3.0 * sd[_FIT])
    expected = _expected_rms_um(fit.n_poses, len(fit.names))
    assert 0.7 * expected < fit.rms_um < 1.3 * expected, (fit.rms_um, expected)
    # no γ invented: the parameters hold the scale, γ = 0, and no bound is active
    np.testing.assert_array_equal(fit.params.gamma_rad, 0.0)
    np.testing.assert_allclose(fit.params.scale, fit.scale, rtol=0, atol=1e-15)
    assert not fit.gamma_at_zero.any()
    report = ballbar_report(fit, accuracy_um=0.5)
    assert report["model"] == "scale" and report["bounds_active"] == []
    for ki, reading in zip(fit.scale, report["scale"]["gamma_interpretation_deg"], strict=True):
        if ki > 1.0:
            assert isinstance(reading, str) and "no gamma" in reading
        else:
            assert reading == pytest.approx(math.degrees(math.acos(ki)), abs=1e-12)


@pytest.mark.parametrize("ppm", [p for p in CASES_PPM if max(p) > 0])
def test_paper_model_fails_on_a_long_axis(ppm):
    """A scale > 1 cannot be fitted with 1 − cos γ ≥ 0: worse RMS or a bound held."""
    k = 1 + np.array(ppm, dtype=float) * 1e-6
    meas, truth = _campaign(k, seed=3)
    scale = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, center_mm=BALL_CENTER_MM)
    paper = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=FIT_LAYOUT, center_mm=BALL_CENTER_MM)
    assert paper.rms_um > 2.0 * scale.rms_um or paper.gamma_at_zero.any()
    assert ballbar_report(paper, accuracy_um=0.5)["bounds_active"] == [
        f"s{i + 1} at 0 (gamma{i + 1} = 0)" for i in np.flatnonzero(paper.gamma_at_zero)
    ]
    # the paper model invents incident angles for the short axes to absorb the long ones
    short = k < 1.0
    if paper.rms_um > 2.0 * scale.rms_um:
        sd = _sigma(scale)
        invented = paper.x[_AXES] - (1.0 - k * np.cos(truth.gamma_rad))
        assert np.any(np.abs(invented[~short]) > 0) or np.any(np.abs(invented) > 3 * sd[_AXES])


def test_short_axes_are_an_incident_angle_for_the_paper_model():
    """k < 1 on every axis: both models fit; the paper's γ_i is acos k_i (exact lead)."""
    k = 1 - np.full(3, 50e-6)
    meas, truth = _campaign(k, seed=3)
    scale = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, center_mm=BALL_CENTER_MM)
    paper = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=FIT_LAYOUT, center_mm=BALL_CENTER_MM)
    assert not paper.gamma_at_zero.any()
    sd = _sigma(scale)
    assert np.all(np.abs(paper.x - scale.x) < 1e-6 * sd)
    np.testing.assert_allclose(np.cos(paper.params.gamma_rad), scale.scale, rtol=0, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_models_agree_without_scale_error(seed):
    """No scale error, incident angles clear of zero: the same θ and δq within σ/10."""
    truth = dataclasses.replace(default_truth(), gamma_rad=np.radians([0.3, 0.2, 0.5]))
    meas, _ = _campaign(np.ones(3), seed=seed, truth=truth)
    scale = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, center_mm=BALL_CENTER_MM)
    paper = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=FIT_LAYOUT, center_mm=BALL_CENTER_MM)
    sd = _sigma(scale)
    assert not paper.gamma_at_zero.any()
    assert np.all(np.abs(scale.x[_FIT] - paper.x[_FIT]) < 0.1 * sd[_FIT])
    assert scale.rms_um == pytest.approx(paper.rms_um, rel=1e-9)
    # the scale model's k_i is the paper's cos γ_i
    np.testing.assert_allclose(scale.scale, np.cos(paper.params.gamma_rad), rtol=0, atol=1e-12)


def test_models_agree_on_the_paper_machine_unless_a_bound_holds():
    """Default truth (γ1 = 0): equal where no bound is active; the bound moves δq by < 2σ."""
    for seed in range(4):
        meas, truth = _campaign(np.ones(3), seed=seed)
        scale = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, center_mm=BALL_CENTER_MM)
        paper = fit_ballbar(meas, d0_mm=truth.d0_mm, layout=FIT_LAYOUT, center_mm=BALL_CENTER_MM)
        sd = _sigma(scale)
        diff = np.abs(scale.x[_FIT] - paper.x[_FIT]) / sd[_FIT]
        if paper.gamma_at_zero.any():
            assert np.all(diff < 2.0)
        else:
            assert np.all(diff < 0.1)


def test_gauss_newton_path_agrees_with_ipopt_on_the_scale_model():
    """> 100 poses: the vectorised Gauss–Newton and IPOPT land on the same point."""
    k = 1 + np.array([30.0, -20.0, 10.0]) * 1e-6
    meas, truth = _campaign(k, seed=5, n=128)
    assert meas.n_poses > 100
    gn = fit_ballbar(
        meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, center_mm=BALL_CENTER_MM
    )  # auto: Gauss–Newton
    ipopt = fit_ballbar(
        meas, d0_mm=truth.d0_mm, layout=SCALE_LAYOUT, solver="ipopt", center_mm=BALL_CENTER_MM
    )
    assert gn.solver == "gauss-newton" and ipopt.solver == "ipopt"
    sd = _sigma(gn)
    assert np.all(np.abs(gn.x - ipopt.x) < 1e-4 * sd), np.abs(gn.x - ipopt.x) / sd
    assert not gn.gamma_at_zero.any() and not ipopt.gamma_at_zero.any()
    assert np.all(np.abs(gn.scale - k * np.cos(truth.gamma_rad)) < 3.0 * sd[_AXES])


def test_scale_model_jacobian_matches_finite_differences():
    k = 1 + np.array([50.0, -50.0, 20.0]) * 1e-6
    meas, truth = _campaign(k, seed=1)
    problem = build_ballbar_problem(meas.n_poses, False, SCALE_LAYOUT)
    x = SCALE_LAYOUT.from_params(dataclasses.replace(truth, scale=k)) * 1.1
    args = (meas.d_mm.T, meas.length_mm, np.array(BALL_CENTER_MM), truth.d0_mm)
    _, J = problem.jacobian(x, *args)
    J = np.array(J)
    steps = np.array([1e-7, 1e-7, 1e-8, 1e-7, 1e-8, 1e-8, 1e-5, 1e-5, 1e-5])
    for j, step in enumerate(steps):
        plus, minus = x.copy(), x.copy()
        plus[j] += step
        minus[j] -= step
        fd = np.array(problem.residual(plus, *args)) - np.array(problem.residual(minus, *args))
        fd = fd.reshape(-1) / (2 * step)
        np.testing.assert_allclose(J[:, j], fd, rtol=1e-5, atol=1e-7 * np.abs(J[:, j]).max())


def test_no_saddle_at_unit_scale():
    """At k = 1 the cost's gradient in the axis variables is non-zero when the data
    have scale errors (γ = 0 is a saddle of the γ model, k = 1 is not one of this)."""
    k = 1 + np.array([50.0, -50.0, 30.0]) * 1e-6
    truth = dataclasses.replace(default_truth(), gamma_rad=np.zeros(3))
    pattern = ballbar_pattern(BUILTIN, BALL_CENTER_MM, d0_mm=truth.d0_mm)
    exact = paper_bar_lengths(eta_of(truth), pattern.d_mm * k, BALL_CENTER_MM, truth.d0_mm * k)
    problem = build_ballbar_problem(len(pattern.d_mm), False, SCALE_LAYOUT)
    args = (pattern.d_mm.T, exact, np.array(BALL_CENTER_MM), truth.d0_mm)
    at_one = SCALE_LAYOUT.from_params(truth)  # k = 1, the true θ and δq
    np.testing.assert_array_equal(at_one[_AXES], 0.0)
    h, J = (np.array(v) for v in problem.jacobian(at_one, *args))
    grad = J.T @ h.reshape(-1)
    at_truth = SCALE_LAYOUT.from_params(dataclasses.replace(truth, scale=k))
    h_true = np.array(problem.residual(at_truth, *args)).reshape(-1)
    assert np.max(np.abs(h_true)) < 1e-9  # the truth fits exactly
    # first order: h ≈ J (x_1 − x_true), so the gradient Jᵀh ≈ JᵀJ (x_1 − x_true) ≠ 0
    predicted = J.T @ (J @ (at_one - at_truth))
    np.testing.assert_allclose(grad[_AXES], predicted[_AXES], rtol=1e-3)
    assert np.all(np.abs(grad[_AXES]) > 1e-3 * np.abs(predicted).max())


def test_scale_is_reported_in_ppm_and_gamma_only_on_request():
    """A lead 20 ppm short: k − 1 = −20 ppm within 3σ; γ = acos k ≈ 0.362° only with the option."""
    from calibration.reports.fit_report import SCALE_GAMMA_SENTENCE, format_summary
    from cpm_model.machines.param_files import params_to_dict

    ppm = np.array([-20.0, 0.0, 0.0])
    k = 1 + ppm * 1e-6
    truth = dataclasses.replace(default_truth(), gamma_rad=np.zeros(3))
    meas, truth = _campaign(k, seed=4, truth=truth)
    fit = fit_ballbar(meas, BALL_CENTER_MM, truth.d0_mm, layout=SCALE_LAYOUT)
    report = ballbar_report(fit, accuracy_um=BUILTIN.ballbar.accuracy_um)
    scale = report["scale"]
    assert scale["scale_ppm"] == scale["k_minus_1_ppm"]  # the old key kept
    sd_ppm = np.asarray(scale["sigma_ppm"])
    assert np.all(np.abs(np.asarray(scale["scale_ppm"]) - ppm) < 3.0 * sd_ppm)
    assert SCALE_GAMMA_SENTENCE in scale["note"]
    text = format_summary(report, params_to_dict(fit.params))
    assert "k - 1 [ppm]" in text and "acos" not in text
    shown = format_summary(report, params_to_dict(fit.params), gamma_reading=True)
    assert SCALE_GAMMA_SENTENCE in shown
    g1 = scale["gamma_interpretation_deg"][0]
    # acos(1 − ε) = √(2ε) (1 + ε/12 + …): 0.3624° for ε = 20 ppm
    assert g1 == pytest.approx(math.degrees(math.sqrt(2 * 20e-6)), rel=2 * sd_ppm[0] / 20 + 1e-5)
    assert f"gamma1 = acos k1 = {g1:.4f} deg" in shown


def test_lead_error_and_cos_gamma_give_the_same_lengths():
    """The paper's eq. 14–15: a lead k with γ = 0 and an exact lead with γ = acos k give
    the same bar lengths (and positions) at every reading."""
    k = 1 - np.array([20e-6, 50e-6, 5e-6])
    truth = default_truth()
    eta_lead = eta_of(dataclasses.replace(truth, gamma_rad=np.zeros(3)))
    eta_gamma = eta_of(dataclasses.replace(truth, gamma_rad=np.arccos(k)))
    d = ballbar_pattern(BUILTIN, BALL_CENTER_MM, d0_mm=truth.d0_mm).d_mm
    lead = paper_bar_lengths(eta_lead, d * k, BALL_CENTER_MM, truth.d0_mm * k)
    gamma = paper_bar_lengths(eta_gamma, d, BALL_CENTER_MM, truth.d0_mm)
    np.testing.assert_allclose(lead, gamma, rtol=0, atol=1e-9)


def test_cli_prints_the_gamma_reading_only_with_the_option(tmp_path, capsys):
    from cpm_cli.main import main

    meas = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--out", str(meas)]) == 0
    capsys.readouterr()
    args = ["calibrate", "ballbar", str(meas)]
    assert main([*args, "--out", str(tmp_path / "a.json")]) == 0
    plain = capsys.readouterr().out
    assert main([*args, "--out", str(tmp_path / "b.json"), "--gamma-reading"]) == 0
    shown = capsys.readouterr().out
    assert "k - 1 [ppm]" in plain and "acos" not in plain
    assert "gamma1 = acos k1" in shown or "no gamma" in shown
    assert "cannot be told apart by any position measurement" in shown
