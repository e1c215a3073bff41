"""Error budget: each source's effect on a reading, the TOML file, the Monte Carlo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.accuracy.error_budget import (
    BudgetDraw,
    ErrorBudget,
    budget_lengths_mm,
    budget_measurements,
    budget_monte_carlo,
    campaign_sequence,
    carriage_mm,
    cartesian_straightness_mm,
    default_error_budget,
    error_budget_toml,
    read_error_budget,
    straightness_mm,
)
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.instrument_setup import setup_truth
from calibration.campaigns.simulation import ballbar_lengths_mm, ballbar_pattern
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, STROKES_MM, default_truth
from tests.helpers import BUILTIN
from tests.refusals import file_refusal

_START = np.zeros(3)


def test_backlash_after_a_reversal_is_b():
    b_um = 4.0
    budget = ErrorBudget(backlash_um=(b_um, 0.0, 0.0))
    d = np.array([[10.0, 5.0, 5.0], [20.0, 6.0, 6.0], [10.0, 7.0, 7.0]])
    carriage = carriage_mm(budget, d, _START)
    # reading 10 mm approached upwards (pose 1), then downwards (pose 3)
    assert carriage[2, 0] - carriage[0, 0] == pytest.approx(b_um * 1e-3, abs=1e-12)
    assert carriage[0, 0] == pytest.approx(10.0 - b_um / 2e3, abs=1e-12)
    np.testing.assert_allclose(carriage[:, 1:], d[:, 1:], atol=0)


def test_unidirectional_approach_makes_backlash_a_constant_offset():
    budget = ErrorBudget(backlash_um=(2.0, 4.0, 6.0), approach="unidirectional")
    d = ballbar_pattern(BUILTIN).d_mm
    carriage = carriage_mm(budget, d, d[0])
    np.testing.assert_allclose(carriage - d, np.tile([-1e-3, -2e-3, -3e-3], (d.shape[0], 1)))
    path, index = campaign_sequence(d, d[0], "unidirectional")
    np.testing.assert_array_equal(path[index], d)


def test_periodic_error_at_a_known_phase():
    budget = ErrorBudget(periodic_amplitude_um=(3.0, 2.0, 1.0), periodic_pitch_mm=(10, 5, 4))
    phase = np.array([0.3, 1.0, -2.0])
    d = np.array([[1.25, 7.0, 3.0], [2.5, 1.0, 9.0]])
    error = carriage_mm(budget, d, _START, BudgetDraw(phase, (1, 1, 1))) - d
    expected = (
        budget.periodic_amplitude_um
        * 1e-3
        * np.sin(2 * np.pi * d / budget.periodic_pitch_mm + phase)
    )
    np.testing.assert_allclose(error, expected, atol=1e-13)


def test_the_bows_reach_the_platform_through_the_closed_chain():
    """The budget's term is the sum of one-guide responses with their signs; the
    chain's response to all three bows at once (GuideResponse, finite-difference
    checked in tests/cpm_model/test_guide_errors.py) is the same by linearity; and a
    bow moves the platform more than on a serial Cartesian machine."""
    from cpm_model.joint_errors.guide_errors import (
        GuideResponse,
        GuideStraightness,
        next_axis_directions,
    )
    from cpm_model.machines.stiffness import ChainStiffness

    budget = ErrorBudget(straightness_um=(3.0, 2.0, 1.0))
    sign = np.array([-1.0, 1.0, 1.0])
    d = np.array([[200.0, 200.0, 150.0], [50.0, 350.0, 280.0], [0.0, 0.0, 0.0]])
    ours = straightness_mm(budget, d, BUILTIN, BudgetDraw((0, 0, 0), sign))
    geometry = BUILTIN.geometry()
    bows = GuideStraightness(
        np.array([-3.0, 2.0, 1.0]), BUILTIN.strokes_mm, next_axis_directions(geometry)
    )
    direct = GuideResponse(geometry, ChainStiffness(1e5, "other value")).displacement_mm(
        bows, d, np.zeros(3)
    )
    np.testing.assert_allclose(ours, direct, rtol=1e-6, atol=1e-12)
    cartesian = cartesian_straightness_mm(budget, d, STROKES_MM, BudgetDraw((0, 0, 0), sign))
    assert np.linalg.norm(ours[0]) > 1.5 * np.linalg.norm(cartesian[0])  # 1.9x at mid-stroke
    assert not np.any(straightness_mm(ErrorBudget(), d, BUILTIN))


def test_thermal_drift_is_linear_in_time():
    budget = ErrorBudget(thermal_ppm_per_K=(11.5, 23.0, 0.0), thermal_delta_K=2.0)
    d = np.tile([200.0, 100.0, 50.0], (4, 1))  # the same reading, read 4 times
    error = carriage_mm(budget, d, _START) - d
    per_pose = d[0] * np.array([11.5, 23.0, 0.0]) * 1e-6 * 2.0 / 4  # t_j = j / n
    np.testing.assert_allclose(error, np.arange(1, 5)[:, None] * per_pose, atol=1e-15)


def test_straightness_bow_is_zero_at_the_ends_and_sag_at_mid_stroke():
    budget = ErrorBudget(straightness_um=(3.0, 2.0, 1.0))
    mid = np.array(STROKES_MM) / 2
    sign = (-1.0, 1.0, 1.0)
    shift = cartesian_straightness_mm(budget, mid, STROKES_MM, BudgetDraw((0, 0, 0), sign))
    # X guide's bow along Y, Y's along Z, Z's along X
    np.testing.assert_allclose(shift, [1e-3, -3e-3, 2e-3], atol=1e-15)
    np.testing.assert_allclose(
        cartesian_straightness_mm(budget, np.zeros(3), strokes_mm=STROKES_MM), 0.0, atol=0
    )
    np.testing.assert_allclose(
        cartesian_straightness_mm(budget, np.array(STROKES_MM), strokes_mm=STROKES_MM),
        0.0,
        atol=1e-18,
    )


def test_zero_budget_lengths_are_the_kinematic_lengths():
    truth = setup_truth(default_truth(), controller=None, center_mm=BALL_CENTER_MM)
    d = ballbar_pattern(BUILTIN).d_mm
    np.testing.assert_allclose(
        budget_lengths_mm(
            truth, ErrorBudget(noise_um=0.0), d, center_mm=BALL_CENTER_MM, machine=BUILTIN
        ),
        ballbar_lengths_mm(truth, d, BALL_CENTER_MM),
        atol=1e-12,
    )


def test_toml_round_trip(tmp_path):
    path = tmp_path / "budget.toml"
    path.write_text(error_budget_toml(default_error_budget()))
    assert read_error_budget(path).to_dict() == default_error_budget().to_dict()


@pytest.mark.parametrize(
    "content, message",
    [
        ("backlash_um = [1.0, 2.0]\n", "backlash_um: expected 3 numbers in um, got 2"),
        (
            "backlash = [1.0, 2.0, 3.0]\n",
            "budget.toml: backlash: unknown key (expected one of backlash_um,",
        ),
        ('noise_um = "half"\n', "noise_um: expected a number"),
        (
            "straightness_um = [1.0, -2.0, 3.0]\n",
            "straightness_um[1]: expected a number >= 0 um, got -2",
        ),
    ],
)
def test_bad_toml_is_refused(tmp_path, content, message):
    assert message in file_refusal(read_error_budget, tmp_path / "budget.toml", content)


def _pinv_at_truth(truth, d):
    m = d.shape[0]
    problem = build_ballbar_problem(m, False)
    x = FIT_LAYOUT.from_params(truth, False)
    _, jac = problem.jacobian(x, d.T, np.zeros(m), np.array(BALL_CENTER_MM), truth.d0_mm)
    return np.linalg.pinv(np.array(jac))


def test_deterministic_bias_equals_linear_propagation():
    """Backlash + thermal only: every run's error is pinv(J) δl (a second computation)."""
    budget = ErrorBudget(
        backlash_um=(3.0, 2.0, 4.0), thermal_ppm_per_K=(11.5,) * 3, thermal_delta_K=1.0, noise_um=0
    )
    mc = budget_monte_carlo(
        budget, n_runs=2, bounded=False, circle_points=0, truth=default_truth(), machine=BUILTIN
    )
    truth = mc.truth
    d = ballbar_pattern(BUILTIN).d_mm
    delta = budget_lengths_mm(
        truth,
        budget,
        d,
        start_mm=np.array(BALL_CENTER_MM) - truth.d0_mm,
        center_mm=BALL_CENTER_MM,
        machine=BUILTIN,
    )
    delta = delta - ballbar_lengths_mm(truth, d, BALL_CENTER_MM)
    pinv = _pinv_at_truth(truth, d)
    predicted = pinv @ delta
    sigma = 0.5e-3 / math.sqrt(3.0) * np.linalg.norm(pinv, axis=1)  # instrument-only σ
    np.testing.assert_allclose(mc.bias / sigma, predicted / sigma, atol=0.02)
    assert np.max(np.abs(mc.bias / sigma)) > 1.0  # the budget matters at this size


def test_zero_budget_gives_instrument_only_results():
    """Instrument noise only, free fit: spread = linearised σ, no bias (statistical bounds)."""
    n_runs = 400
    mc = budget_monte_carlo(
        ErrorBudget(),
        n_runs=n_runs,
        bounded=False,
        circle_points=0,
        truth=default_truth(),
        machine=BUILTIN,
    )
    ratio = mc.std / mc.sigma_instrument
    assert np.all(np.abs(ratio - 1.0) < 0.15), ratio
    assert np.all(np.abs(mc.bias) < 4.0 * mc.sigma_instrument / math.sqrt(n_runs))
    np.testing.assert_allclose(mc.sigma_residual / mc.sigma_instrument, 1.0, atol=0.05)


def test_fast_path_matches_ipopt_on_full_simulations():
    """Batch Gauss–Newton refits equal IPOPT fits of the same simulated campaigns."""
    budget = default_error_budget()
    for seed in (0, 1, 2):
        mc = budget_monte_carlo(
            budget, n_runs=2, seed=seed, circle_points=0, truth=default_truth(), machine=BUILTIN
        )
        meas, truth = budget_measurements(budget, seed=seed, truth=default_truth(), machine=BUILTIN)
        fit = fit_ballbar(meas, d0_mm=truth.d0_mm, center_mm=BALL_CENTER_MM)
        np.testing.assert_allclose((fit.x - mc.x[0]) / mc.sigma_instrument, 0.0, atol=1e-3)


def test_budget_spread_matches_linear_propagation():
    """Random sources: the refits' spread equals pinv(J) applied to the simulated δl."""
    budget = default_error_budget()
    mc = budget_monte_carlo(
        budget,
        n_runs=300,
        seed=5,
        bounded=False,
        circle_points=0,
        truth=default_truth(),
        machine=BUILTIN,
    )
    d = ballbar_pattern(BUILTIN).d_mm
    pinv = _pinv_at_truth(mc.truth, d)
    exact = ballbar_lengths_mm(mc.truth, d, BALL_CENTER_MM)
    rng = np.random.default_rng(11)
    start = np.array(BALL_CENTER_MM) - mc.truth.d0_mm
    errors = []
    for _ in range(300):
        draw = BudgetDraw(rng.uniform(0, 2 * np.pi, 3), rng.choice([-1.0, 1.0], 3))
        noise = rng.uniform(-0.5e-3, 0.5e-3, d.shape[0])
        lengths = (
            budget_lengths_mm(
                mc.truth,
                budget,
                d,
                start_mm=start,
                draw=draw,
                center_mm=BALL_CENTER_MM,
                machine=BUILTIN,
            )
            + noise
        )
        errors.append(pinv @ (lengths - exact))
    errors = np.array(errors)
    # independent draws: std within ~4 standard errors (≈ 4 %) plus nonlinearity
    np.testing.assert_allclose(mc.std / errors.std(axis=0, ddof=1), 1.0, atol=0.2)
    se = np.sqrt(mc.std**2 / 300 + errors.std(axis=0) ** 2 / 300)
    assert np.all(np.abs(mc.bias - errors.mean(axis=0)) < 4.5 * se)


def test_default_budget_campaign_stays_in_the_bar_range():
    from calibration.campaigns.instrument_setup import BallbarInstrument

    for seed in range(5):
        meas, _ = budget_measurements(
            default_error_budget(), seed=seed, truth=default_truth(), machine=BUILTIN
        )
        BallbarInstrument.of(BUILTIN).check(meas)


def test_circle_sources_carry_the_budget():
    sources = default_error_budget().circle_sources()
    np.testing.assert_array_equal(sources.backlash.backlash_um, [2.0, 2.0, 2.0])
    np.testing.assert_array_equal(sources.cyclic.amplitude_um, [3.0, 3.0, 3.0])


def test_monte_carlo_about_a_fitted_machine_keeps_its_pivot_and_poses():
    """locate_pivot=False with a file's readings: the truth's δq and the given poses are used."""
    meas, _ = budget_measurements(
        default_error_budget(), seed=0, truth=default_truth(), machine=BUILTIN
    )
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    mc = budget_monte_carlo(
        default_error_budget(),
        truth=fit.params,
        n_runs=20,
        d_mm=meas.d_mm[::-1],
        locate_pivot=False,
        circle_points=0,
        machine=BUILTIN,
    )
    np.testing.assert_array_equal(mc.truth.dq_mm, fit.params.dq_mm)
    np.testing.assert_allclose(mc.x_true[6:9], fit.params.dq_mm)
    with pytest.raises(InputError, match="d_mm"):
        budget_monte_carlo(
            default_error_budget(),
            default_truth(),
            BUILTIN,
            n_runs=2,
            d_mm=np.zeros((4, 2)),
            circle_points=0,
        )
