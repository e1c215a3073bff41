"""Monte Carlo spread against the linearised σ (σ² (JᵀJ)⁻¹)."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.uncertainty.montecarlo import monte_carlo_ballbar
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from tests.helpers import builtin_ballbar_fit, tilted_truth

# The relative standard error of a sample standard deviation is ≈ √((κ − 1)/(4N)) for
# kurtosis κ; the refitted parameters are near-Gaussian (κ ≈ 3), so at N = 1000 it is
# ≈ 2.2 % and the 10 % tolerance is ≈ 4.5 standard errors. N = 1000 takes ~0.3 s
# (batched Gauss–Newton), so the test can afford it.
N = 1000
TOL = 0.10


def test_sigma_agrees_with_monte_carlo_on_the_default_machine():
    fit = builtin_ballbar_fit(default_truth(), seed=0)
    mc = monte_carlo_ballbar(fit, N, seed=1)
    assert np.all(np.abs(mc.ratio_free - 1) < TOL), mc.ratio_free
    # the bounded estimator (1 − cos γ ≥ 0, γ ≈ 0 here) can only scatter less
    assert np.all(mc.ratio_bounded <= mc.ratio_free * (1 + 0.02)), mc.ratio_bounded
    # θ barely correlates with the 1 − cos γ_i (|ρ| < 0.25): unaffected by the bound
    assert np.all(np.abs(mc.ratio_bounded[[2, 4, 5]] - 1) < TOL), mc.ratio_bounded
    assert mc.n_checked == 3 and mc.check_max_rel_diff < 1e-3


def test_sigma_agrees_with_monte_carlo_away_from_the_bound():
    fit = builtin_ballbar_fit(tilted_truth(np.random.default_rng(3), (0.4, 0.6)), seed=2)
    assert not np.any(fit.gamma_at_zero)
    mc = monte_carlo_ballbar(fit, N, seed=2)
    assert np.all(np.abs(mc.ratio_free - 1) < TOL), mc.ratio_free
    assert np.all(np.abs(mc.ratio_bounded - 1) < TOL), mc.ratio_bounded
    np.testing.assert_allclose(mc.std_bounded, mc.std_free, rtol=0.02)


def test_progress_rises_to_the_total_and_leaves_the_result_unchanged():
    fit = builtin_ballbar_fit(default_truth(), seed=0)
    calls = []
    watched = monte_carlo_ballbar(fit, 600, seed=0, progress=lambda d, t: calls.append((d, t)))
    done = [d for d, _ in calls]
    assert calls and all(total == 600 for _, total in calls)
    assert done == sorted(set(done)) and done[0] > 0 and done[-1] == 600
    plain = monte_carlo_ballbar(fit, 600, seed=0)
    assert watched.n_runs == plain.n_runs == 600
    np.testing.assert_array_equal(watched.std_free, plain.std_free)
    np.testing.assert_array_equal(watched.std_bounded, plain.std_bounded)


def test_ipopt_short_of_an_active_bound_does_not_fail_the_check(tmp_path):
    """`cpm simulate ballbar --seed 3`, scale model with δl: on a check dataset IPOPT's
    barrier stops 1.3e-3 σ inside the bound e_3 ≥ 0; Gauss–Newton, on the bound, has
    the lower sum of squares, so the check accepts it and reports the difference."""
    from calibration.campaigns.measurements import read_ballbar_csv
    from cpm_cli.main import main
    from cpm_model.kinematics.fit_layout import LAYOUTS
    from cpm_model.machines.machine_file import default_machine

    path = tmp_path / "bb.csv"
    assert main(["simulate", "ballbar", "--seed", "3", "--out", str(path)]) == 0
    meas = read_ballbar_csv(path, default_machine())
    fit = fit_ballbar(
        meas, fit_length_offset=True, layout=LAYOUTS["scale"], center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    mc = monte_carlo_ballbar(fit, 50, seed=5)
    assert mc.n_checked == 3 and 1e-3 < mc.check_max_rel_diff < 1e-2


def test_a_gauss_newton_refit_short_of_the_minimum_fails_the_check(monkeypatch):
    import calibration.uncertainty.montecarlo as montecarlo
    from cpm_model.core.exceptions import ConvergenceError

    fit = builtin_ballbar_fit(default_truth(), seed=0)
    real_refit = montecarlo._refit

    def stopped_short(fit_, lengths, bounded):
        x = real_refit(fit_, lengths, bounded).copy()
        x[:, 6] += 0.01  # δq_x 10 µm off: far more than 1e-3 σ, a higher sum of squares
        return x

    monkeypatch.setattr(montecarlo, "_refit", stopped_short)
    with pytest.raises(ConvergenceError, match="Gauss–Newton's sum of squares the higher"):
        monte_carlo_ballbar(fit, 10, seed=1)
