"""Bias and RMS error of the Monte Carlo about the fitted machine."""

from __future__ import annotations

import numpy as np

from calibration.uncertainty.montecarlo import monte_carlo_ballbar
from cpm_model.machines.builtin import default_truth
from tests.helpers import builtin_ballbar_fit, tilted_truth

N = 1000


def test_no_bias_and_rms_equals_sigma_away_from_the_bound():
    """Bounds inactive: the estimator is unbiased to statistical precision, RMS ≈ σ."""
    fit = builtin_ballbar_fit(tilted_truth(np.random.default_rng(3), (0.4, 0.6)), seed=2)
    mc = monte_carlo_ballbar(fit, N, seed=4)
    assert np.all(np.abs(mc.bias_bounded) < 4.5 * mc.sigma_linear / np.sqrt(N)), mc.bias_bounded
    assert np.all(np.abs(mc.rms_error_bounded / mc.sigma_linear - 1) < 0.10)


def test_bound_at_zero_gamma_biases_one_minus_cos_gamma():
    """γ ≈ 0 (default machine): truncating 1 − cos γ at 0 biases s_i upwards."""
    fit = builtin_ballbar_fit(default_truth(), seed=0)
    mc = monte_carlo_ballbar(fit, N, seed=1)
    slots = [0, 1, 3]
    assert np.all(mc.bias_bounded[slots] > 4.5 * mc.std_bounded[slots] / np.sqrt(N))
    assert np.all(mc.rms_error_bounded >= mc.std_bounded * np.sqrt((N - 1) / N) - 1e-15)
