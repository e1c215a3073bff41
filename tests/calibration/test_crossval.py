"""Cross-validation: white-noise expectation of least-squares leave-out, structure detected.

Ground truth: simulated campaigns of a known machine. For least squares with noise
variance σ², E[fit MS] = σ² (m − p) / m and the prediction error of a held-out pose
has E[e²] = σ² (1 + leverage), leverage = J_j (J_tᵀ J_t)⁻¹ J_jᵀ on the training rows
(exact for a linear model; the reduced model is linear to O(noise / lengths) about
the fit). The sample means over S campaigns are compared with these within 4
standard errors of the mean (S independent campaigns: the CLT; a 4-SE band is
missed by chance with probability 6e-5).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from analysis.accuracy.error_budget import budget_measurements
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_lengths_mm, ballbar_pattern, simulate_position
from calibration.position_fits.fit import fit_position
from calibration.reports.fit_report import CROSS_VALIDATION_LIMIT, ballbar_report, position_report
from calibration.uncertainty.crossval import (
    cross_validate_ballbar,
    cross_validate_batch,
    cross_validate_position,
    expected_ratio,
    interleaved_folds,
)
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.builtin import default_truth
from tests.helpers import BUILTIN, budget_without_mechanics

_NOISE_UM = 0.5  # uniform ±0.5 µm: σ² = a² / 3
_PIVOT = BUILTIN.ballbar.pivot_mm


def test_folds_are_interleaved_by_pose_index():
    folds = interleaved_folds(10, 3)
    assert [f.tolist() for f in folds] == [[0, 3, 6, 9], [1, 4, 7], [2, 5, 8]]
    assert sorted(np.concatenate(interleaved_folds(32, 8)).tolist()) == list(range(32))
    with pytest.raises(InputError, match="k: 11 folds for 10 poses"):
        interleaved_folds(10, 11)


def _noisy_campaigns(n_runs: int, seed: int):
    truth = default_truth()
    pattern = ballbar_pattern(BUILTIN, d0_mm=truth.d0_mm)
    exact = ballbar_lengths_mm(truth, pattern.d_mm, _PIVOT)
    rng = np.random.default_rng(seed)
    noise = rng.uniform(-_NOISE_UM, _NOISE_UM, (n_runs, exact.size)) * 1e-3
    return truth, pattern.d_mm, exact + noise


@pytest.mark.slow
def test_white_noise_prediction_matches_least_squares_leave_out():
    """Over 300 campaigns: mean fit MS and mean prediction MS against σ²(m − p)/m and
    σ²(1 + mean leverage) within 4 standard errors."""
    truth, d, lengths = _noisy_campaigns(300, seed=11)
    cv = cross_validate_batch(d, lengths, _PIVOT, truth.d0_mm, SCALE_LAYOUT, k=8)
    assert cv.converged.all()
    m, p = d.shape[0], 9
    sigma2 = _NOISE_UM**2 / 3.0
    fit = fit_ballbar(BallbarMeasurements(d, lengths[0]), _PIVOT, truth.d0_mm, layout=SCALE_LAYOUT)
    ratio = expected_ratio(fit.jacobian, interleaved_folds(m, 8))
    expect_fit = sigma2 * (m - p) / m
    expect_pred = expect_fit * ratio**2  # = σ² (1 + mean leverage)
    for values, expect in ((cv.fit_ms_um2, expect_fit), (cv.prediction_ms_um2, expect_pred)):
        se = values.std(ddof=1) / math.sqrt(values.size)
        assert abs(values.mean() - expect) < 4.0 * se, (values.mean(), expect, se)
    # the leave-out penalty is more than the fit's √(m / (m − p)) alone
    assert ratio > math.sqrt(m / (m - p))


def test_batch_path_equals_the_report_path():
    """Batch Gauss–Newton (compiled engine) and the report's solve_lsq give one answer."""
    truth, d, lengths = _noisy_campaigns(1, seed=3)
    batch = cross_validate_batch(d, lengths, _PIVOT, truth.d0_mm, SCALE_LAYOUT, k=8)
    fit = fit_ballbar(BallbarMeasurements(d, lengths[0]), _PIVOT, truth.d0_mm, layout=SCALE_LAYOUT)
    cv = cross_validate_ballbar(fit, 8)
    assert cv.fit_rms_um == pytest.approx(math.sqrt(batch.fit_ms_um2[0]), rel=1e-6)
    assert cv.prediction_rms_um == pytest.approx(math.sqrt(batch.prediction_ms_um2[0]), rel=1e-6)


def _budget_ratios(budget, seeds) -> np.ndarray:
    """ratio / white-noise expectation of simulated default campaigns under `budget`."""
    out = []
    for seed in seeds:
        meas, _ = budget_measurements(budget, default_truth(), BUILTIN, seed=seed)
        fit = fit_ballbar(meas, _PIVOT, BUILTIN.d0_mm, layout=SCALE_LAYOUT)
        cv = cross_validate_ballbar(fit)
        out.append(cv.ratio / cv.expected_ratio)
    return np.array(out)


def test_unmodelled_guide_bow_raises_the_ratio():
    """A 10 µm guide bow (the error budget's straightness term; not in the reduced
    model) lifts the ratio above its white-noise expectation on every seed; noise alone
    stays near it."""
    noise_only = budget_without_mechanics(thermal_delta_K=0.0)
    bowed = dataclasses.replace(noise_only, straightness_um=np.full(3, 10.0))
    seeds = range(6)
    plain, bow = _budget_ratios(noise_only, seeds), _budget_ratios(bowed, seeds)
    assert abs(plain.mean() - 1.0) < 0.1
    assert bow.mean() > 1.25 and np.all(bow > plain)


def test_reports_carry_the_section():
    truth, d, lengths = _noisy_campaigns(1, seed=0)
    fit = fit_ballbar(BallbarMeasurements(d, lengths[0]), _PIVOT, truth.d0_mm, layout=SCALE_LAYOUT)
    report = json.loads(json.dumps(ballbar_report(fit, accuracy_um=0.5), allow_nan=False))
    cv = report["cross_validation"]
    assert cv["k"] == 8 and "interleaved" in cv["folds"]
    assert cv["fit_rms_um"] == pytest.approx(fit.rms_um)
    assert cv["ratio"] == pytest.approx(cv["prediction_rms_um"] / fit.rms_um)
    assert cv["ratio"] < CROSS_VALIDATION_LIMIT * cv["expected_ratio_white_noise"]
    assert not any("cross-validation" in f for f in report["flags"])
    # 11 poses for 9 parameters: no redundant training set
    small = fit_ballbar(
        BallbarMeasurements(d[:11], lengths[0, :11]), _PIVOT, truth.d0_mm, layout=SCALE_LAYOUT
    )
    assert ballbar_report(small, accuracy_um=0.5)["cross_validation"]["k"] is None


def test_position_cross_validation_noise_free_and_noisy():
    truth = default_truth()
    exact = simulate_position(truth, BUILTIN, n=40, noise_um=0.0)
    cv = cross_validate_position(fit_position(exact, truth.d0_mm))
    assert cv.k == 8 and cv.prediction_rms_um < 1e-6
    noisy = simulate_position(truth, BUILTIN, n=40, noise_um=10.0, seed=2)
    report = position_report(fit_position(noisy, truth.d0_mm))
    section = report["cross_validation"]
    assert section["prediction_rms_um"] > section["fit_rms_um"] > 5.0


def test_position_white_noise_ratio_near_its_expectation():
    """40 campaigns of 50 poses, Gaussian 10 µm: √(mean prediction MS / mean fit MS)
    within 5 % of the plane-residual expectation (approximate for 3-D errors: measured
    1.3 % low over 100 campaigns)."""
    truth = default_truth()
    pred, fit_ms, expected = [], [], []
    for seed in range(40):
        meas = simulate_position(truth, BUILTIN, n=50, noise_um=10.0, seed=seed)
        cv = cross_validate_position(fit_position(meas, truth.d0_mm))
        pred.append(cv.prediction_rms_um**2)
        fit_ms.append(cv.fit_rms_um**2)
        expected.append(cv.expected_ratio)
    ratio = math.sqrt(np.mean(pred) / np.mean(fit_ms))
    assert ratio == pytest.approx(np.mean(expected), rel=0.05)
