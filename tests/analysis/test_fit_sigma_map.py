"""Predicted position accuracy of a ball-bar fit: two routes and a Monte Carlo check."""

from __future__ import annotations

import numpy as np

from analysis.accuracy.workspace_map import fit_position_covariance_mm2, fit_sigma_map
from calibration.ballbar_fits.batch import fit_ballbar_batch
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.simulation import ballbar_lengths_mm, simulate_ballbar
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, STROKES_MM, default_truth
from tests.helpers import BUILTIN, eta_position_covariance_mm2, random_readings

TILTED = ReducedParams(
    gamma_rad=np.radians([0.3, 0.2, 0.5]),
    theta_rad=np.radians([-0.06, 0.13, 0.11]),
    d0_mm=D0_MM,
    dq_mm=(0.1, -0.2, 1.0),
)
NOISE_SIGMA_MM = 0.5e-3 / np.sqrt(3.0)  # QC10 ±0.5 µm uniform


def _jtj_covariance(fit) -> np.ndarray:
    return NOISE_SIGMA_MM**2 * np.linalg.inv(fit.jacobian.T @ fit.jacobian)


def test_fit_route_equals_the_eta_route_where_gamma_is_clearly_non_zero(rng):
    fit = fit_ballbar(
        simulate_ballbar(TILTED, seed=3, machine=BUILTIN), center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    cov_x = _jtj_covariance(fit)
    # η = [γ1, γ2, θz, γ3, θx, θy, δq, δl] from x = [s1, s2, θz, s3, θx, θy, δq]:
    # dγ/ds = 1 / sin γ (γ = arccos(1 − s)), identity elsewhere.
    gamma = np.arccos(1.0 - fit.x[[0, 1, 3]])
    t = np.eye(10, 9)
    for slot, g in zip((0, 1, 3), gamma, strict=True):
        t[slot, slot] = 1.0 / np.sin(g)
    cov_eta = t @ cov_x @ t.T
    d = random_readings(rng, 25)
    via_eta = eta_position_covariance_mm2(fit.params, cov_eta, d)
    via_x = fit_position_covariance_mm2(fit.x, cov_x, D0_MM, d)
    np.testing.assert_allclose(via_x, via_eta, rtol=1e-6, atol=1e-16)


def test_predicted_sigma_matches_the_monte_carlo_spread(rng):
    """400 simulated campaigns refitted: spread of p(d) vs Σ_p; sampling error ≈ 3.5 %."""
    base = fit_ballbar(
        simulate_ballbar(TILTED, seed=0, machine=BUILTIN), center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    d_meas = base.measurements.d_mm
    true_lengths = ballbar_lengths_mm(TILTED, d_meas, BALL_CENTER_MM)
    noise = np.random.default_rng(7).uniform(-0.5e-3, 0.5e-3, (400, d_meas.shape[0]))
    batch = fit_ballbar_batch(
        d_meas, true_lengths[None, :] + noise, x0=base.x, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    assert batch.converged.all()
    held_out = random_readings(rng, 6)
    p_true = ReducedModel(TILTED).forward(held_out)
    errors = np.stack(
        [ReducedModel(FIT_LAYOUT.to_params(x, D0_MM)).forward(held_out) - p_true for x in batch.x]
    )
    empirical = np.sqrt(np.mean(np.sum(errors**2, axis=-1), axis=0))
    cov_p = fit_position_covariance_mm2(base.x, _jtj_covariance(base), D0_MM, held_out)
    predicted = np.sqrt(np.trace(cov_p, axis1=-2, axis2=-1))
    np.testing.assert_allclose(empirical, predicted, rtol=0.08)


def test_sigma_map_of_the_paper_campaign_is_finite_and_small():
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )  # default truth: γ1 at its bound
    workspace = fit_sigma_map(fit, spacing_mm=50.0, strokes_mm=STROKES_MM, d0_mm=D0_MM)
    assert np.all(np.isfinite(workspace.value_um))
    assert 0.0 < workspace.value_um.max() < 5.0


def test_displacement_covariance_is_the_difference_of_the_jacobians(rng):
    fit = fit_ballbar(
        simulate_ballbar(TILTED, seed=5, machine=BUILTIN), center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    cov_x = _jtj_covariance(fit)
    d, ref = random_readings(rng, 4), np.array([200.0, 200.0, 150.0])
    rel = fit_position_covariance_mm2(fit.x, cov_x, D0_MM, d, reference_d_mm=ref)
    # Var(p(d) − p(ref)) = Var p(d) + Var p(ref) − 2 Cov(p(d), p(ref)); by finite
    # differences of the model: J(d) − J(ref) from central differences in x.
    h = 1e-7
    jac = np.zeros((4, 3, fit.x.size))
    for k in range(fit.x.size):
        e = np.zeros(fit.x.size)
        e[k] = h
        plus = ReducedModel(FIT_LAYOUT.to_params(fit.x + e, D0_MM)).forward(np.vstack([d, ref]))
        minus = ReducedModel(FIT_LAYOUT.to_params(fit.x - e, D0_MM)).forward(np.vstack([d, ref]))
        diff = (plus - minus) / (2 * h)
        jac[:, :, k] = diff[:4] - diff[4]
    expected = np.einsum("nij,jk,nlk->nil", jac, cov_x, jac)
    np.testing.assert_allclose(rel, expected, rtol=1e-5, atol=1e-14)
