"""Ball-bar calibration with twist angles on the error-model framework
(analysis.error_studies.parallelism_fit)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.error_studies.parallelism_fit import (
    TwistResponse,
    bearings_only,
    calibrate_ballbar_twist,
    error_vector,
    extended_residual,
    fit_ballbar_twist,
    true_fit_vector,
    twist_combinations,
    twist_response,
    twist_truth,
)
from analysis.error_studies.parallelism_study import DEFAULT_MODEL_PATH
from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_pattern
from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.model import load_error_model
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from cpm_model.machines.stiffness import load_stiffness
from tests.helpers import BUILTIN

pytestmark = pytest.mark.slow  # compliant campaigns: about a minute of CPU; CI runs them

TAU_RAD = np.radians(0.05 * np.array([0.6, -1.0, 0.8, 0.4, -0.6, 1.0]))
NOISE_SIGMA_UM = 0.5 / np.sqrt(3.0)  # QC10: uniform in ±0.5 µm


@pytest.fixture(scope="module")
def model():
    return load_error_model(DEFAULT_MODEL_PATH)


@pytest.fixture(scope="module")
def stiffness():
    return load_stiffness(DEFAULT_MODEL_PATH, BUILTIN)


@pytest.fixture(scope="module")
def bearings(stiffness):
    return bearings_only(stiffness)


@pytest.fixture(scope="module")
def truth():
    return twist_truth(BUILTIN)


@pytest.fixture(scope="module")
def few_poses_mm():
    return ballbar_pattern(BUILTIN).d_mm[::5]


@pytest.fixture(scope="module")
def response(truth, few_poses_mm, model, bearings):
    return twist_response(truth.geometry, few_poses_mm, model, bearings)


@pytest.fixture(scope="module")
def campaign(truth, model, bearings):
    d = ballbar_pattern(BUILTIN).d_mm
    meas = truth.simulate(d, model, error_vector(model, twist=TAU_RAD), bearings, seed=3)
    fit, response = calibrate_ballbar_twist(meas, model, bearings, BUILTIN)
    return meas, fit, response


def _fake_response(d_mm, seed=0):
    g = np.random.default_rng(seed).normal(0.0, 100.0, (len(d_mm), 3, 6))
    return TwistResponse(d_mm, g, tuple(f"t{k}" for k in range(6)))


def test_truth_geometry_reduces_to_default_truth(truth, model, bearings):
    ref = default_truth()
    assert np.allclose(np.abs(truth.reduced.beta_rad), np.abs(ref.beta_rad), atol=1e-12)
    assert np.allclose(truth.reduced.dq_mm, ref.dq_mm, atol=1e-9)
    d = ballbar_pattern(BUILTIN).d_mm
    lengths = truth.bar_lengths_mm(d, model, np.zeros(len(model)), bearings)
    assert np.abs(lengths - ReducedModel(ref).bar_length(d, BALL_CENTER_MM)).max() < 1e-9


def test_zero_twist_equals_standard_model_exactly(truth, model, bearings):
    d = ballbar_pattern(BUILTIN).d_mm
    meas = truth.simulate(d, model, np.zeros(len(model)), bearings, seed=0)
    x = true_fit_vector(truth) + 1e-4
    h, jac = extended_residual(x, np.zeros(6), meas, _fake_response(d), BALL_CENTER_MM, D0_MM)
    problem = build_ballbar_problem(len(d))
    h0, j0 = problem.jacobian(x, d.T, meas.length_mm, np.array(BALL_CENTER_MM), np.array(D0_MM))
    assert np.array_equal(h, np.array(h0).reshape(-1))
    assert np.array_equal(jac[:, :9], np.array(j0))


def test_linear_twist_term_matches_compliant_model(truth, response, few_poses_mm, model, bearings):
    """G τ is the first-order term of the nonlinear compliant equilibrium: it equals the
    odd part ½(p(τ) − p(−τ)) up to third-order terms (≲ |τ|² relative), and what it
    leaves (the even, second-order part) is below the ball-bar noise σ."""

    def positions(tau_rad):
        return truth.positions_mm(few_poses_mm, model, error_vector(model, twist=tau_rad), bearings)

    p_plus, p_minus = positions(TAU_RAD), positions(-TAU_RAD)
    p0 = PlaneModel(truth.geometry.plane_params()).forward(few_poses_mm)
    linear = response.displacement_mm(TAU_RAD)
    signal_mm = np.abs(linear).max()
    assert signal_mm * 1e3 > 50.0  # the twist signal itself is large
    odd_error_mm = np.abs(0.5 * (p_plus - p_minus) - linear).max()
    assert odd_error_mm < 10.0 * np.abs(TAU_RAD).max() ** 2 * signal_mm
    assert np.abs(p_plus - p0 - linear).max() * 1e3 < NOISE_SIGMA_UM


def test_independent_of_uniform_stiffness_but_not_of_the_links(
    truth, response, model, bearings, stiffness
):
    d = response.d_mm[:2]
    g1 = response.g_mm_per_rad[:2]
    scaled = bearings.with_values(bearing_Nm_per_rad=10 * bearings.bearing_Nm_per_rad)
    g10 = twist_response(truth.geometry, d, model, scaled).g_mm_per_rad
    links = stiffness.with_values(stress_free_mm=np.zeros(3))
    g_links = twist_response(truth.geometry, d, model, links).g_mm_per_rad
    assert np.abs(g10 - g1).max() < 1e-6 * np.abs(g1).max()
    assert np.abs(g_links - g1).max() > 1e-2 * np.abs(g1).max()


def test_recovery_within_4_sigma(campaign):
    _, fit, _ = campaign
    assert fit.fitted.all()  # all six combinations observable on 32 poses
    assert np.all(fit.combinations.sigma_deg < 0.005)
    z_c = (fit.coefficient_rad - fit.project(TAU_RAD)) / fit.coefficient_sigma_rad
    z_t = (fit.twist_rad - TAU_RAD) / fit.twist_sigma_rad
    assert np.abs(z_c).max() < 4.0
    assert np.abs(z_t).max() < 4.0


def test_fit_reduces_residual_to_noise_level(campaign):
    _, fit, _ = campaign
    assert fit.standard_rms_um > 5.0  # the 9-parameter model cannot absorb the twists
    assert fit.rms_um < 1.15 * NOISE_SIGMA_UM


def test_combinations_are_orthonormal_and_ordered(campaign):
    meas, fit, response = campaign
    _, jac = extended_residual(fit.x, fit.twist_rad, meas, response, BALL_CENTER_MM, D0_MM)
    combos = twist_combinations(jac, NOISE_SIGMA_UM)
    v = combos.vectors
    assert np.allclose(v.T @ v, np.eye(6), atol=1e-12)
    assert np.all(np.diff(combos.sigma_deg) >= 0)


def test_bad_inputs(truth, model, bearings):
    d = ballbar_pattern(BUILTIN).d_mm
    meas = BallbarMeasurements(d, truth.bar_lengths_mm(d, model, np.zeros(len(model)), bearings))
    with pytest.raises(InputError, match="other readings"):
        fit_ballbar_twist(meas, _fake_response(d + 1.0), BALL_CENTER_MM, D0_MM, NOISE_SIGMA_UM)
    with pytest.raises(InputError, match="twist_rad: expected 6 numbers"):
        extended_residual(np.zeros(9), np.zeros(5), meas, _fake_response(d), BALL_CENTER_MM, D0_MM)
    with pytest.raises(InputError, match="FullGeometry"):
        twist_response("geometry", d, model, bearings)
    with pytest.raises(InputError, match="no offset_x"):
        twist_response(truth.geometry, d, model, bearings, name="offset_x")
    with pytest.raises(InputError, match="passes"):
        calibrate_ballbar_twist(meas, model, bearings, BUILTIN, passes=0)
    with pytest.raises(InputError, match="MachineSpec"):
        calibrate_ballbar_twist(meas, model, bearings, "machine.toml")
    with pytest.raises(InputError, match=r"\[n x \(9 \+ m\)\]"):
        twist_combinations(np.zeros((32, 9)), NOISE_SIGMA_UM)
    with pytest.raises(InputError, match="noise_sigma_um"):
        twist_combinations(np.zeros((32, 15)), 0.0)
