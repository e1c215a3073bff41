"""Uncertainty budget: the linear propagation against a Monte Carlo of the same linear
model (an independent least-squares solve), against refits of perturbed campaigns,
the drift against a known drift, k against Student's t."""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.instrument_setup import setup_truth, simulate_located_campaign
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_lengths_mm
from calibration.uncertainty.budget import (
    CONTRIBUTIONS,
    BudgetInputs,
    SystematicTerm,
    student_t_975,
    uncertainty_budget,
)
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.builtin import default_truth
from tests.helpers import BUILTIN

_BB = BUILTIN.ballbar


def _campaign(noise_um: float, seed: int, repeats: int = 0) -> BallbarMeasurements:
    """The machine's pattern, _BB.poses rows in all (repeated rows included: one problem
    size, compiled once)."""
    return simulate_located_campaign(
        default_truth(),
        BUILTIN,
        center_mm=_BB.pivot_mm,
        radii_mm=_BB.lengths_mm,
        n=_BB.poses - 2 * repeats,
        noise_um=noise_um,
        seed=seed,
        repeats=repeats,
    )


def _fit(meas: BallbarMeasurements):
    return fit_ballbar(meas, center_mm=_BB.pivot_mm, d0_mm=BUILTIN.d0_mm, layout=SCALE_LAYOUT)


@pytest.fixture(scope="module")
def fitted():
    meas = _campaign(_BB.accuracy_um, seed=1)
    return meas, _fit(meas)


def _u(budget, name: str) -> np.ndarray:
    (c,) = [c for c in budget.contributions if c.name == name]
    return np.sqrt(np.diag(c.covariance))


def test_declared_terms_match_a_monte_carlo_of_the_linear_model(fitted):
    _, fit = fitted
    rng = np.random.default_rng(7)
    m = fit.n_poses
    sign = SystematicTerm("sign", rng.normal(0.0, 1e-3, (2, m)), "sign")
    phase = SystematicTerm("phase", rng.normal(0.0, 1e-3, (2, m)), "phase")
    fixed = SystematicTerm("fixed", rng.normal(0.0, 1e-3, (1, m)), "fixed")
    budget = uncertainty_budget(
        fit, BudgetInputs(_BB.accuracy_um, systematic_terms=(sign, phase, fixed))
    )
    n = 6000
    signs = rng.choice([-1.0, 1.0], (n, 2))
    phi = rng.uniform(0.0, 2.0 * np.pi, n)
    white = rng.standard_normal((n, m)) * budget.sigma_white_mm

    q, r = np.linalg.qr(fit.jacobian)

    def solve(dl):  # the linearised fit by QR, independently of the budget's J⁺
        return np.linalg.solve(r, q.T @ np.atleast_2d(dl).T).T

    dx_sign = solve(signs @ sign.vectors_mm)
    dx_phase = solve(np.column_stack([np.cos(phi), np.sin(phi)]) @ phase.vectors_mm)
    # sampling: the std of a std of 6000 draws is < 1.5 % for these distributions
    np.testing.assert_allclose(_u(budget, "sign"), dx_sign.std(axis=0), rtol=0.05)
    np.testing.assert_allclose(_u(budget, "phase"), dx_phase.std(axis=0), rtol=0.05)
    np.testing.assert_allclose(budget.correction, -solve(fixed.vectors_mm)[0], rtol=1e-6)
    np.testing.assert_allclose(_u(budget, "fixed"), 0.0)  # known: a correction, no spread
    total = np.abs(dx_sign + dx_phase + solve(white))
    np.testing.assert_allclose(budget.U95, np.quantile(total, 0.95, axis=0), rtol=0.05)


def test_temperature_contribution_is_the_refit_of_strained_screws(fitted):
    meas, fit = fitted
    alpha, u_t = np.array([11.5, 23.0, 11.5]), 2.0
    budget = uncertainty_budget(
        fit,
        BudgetInputs(_BB.accuracy_um, temperature_uncertainty_K=u_t, thermal_alpha_ppm_per_K=alpha),
    )
    # ground truth: the same campaign read with every screw strained by alpha * u_T
    placed = setup_truth(default_truth(), None, _BB.pivot_mm)
    d = meas.d_mm
    strained = d * (1.0 + alpha * 1e-6 * u_t)
    change = ballbar_lengths_mm(placed, strained, _BB.pivot_mm) - ballbar_lengths_mm(
        placed, d, _BB.pivot_mm
    )
    refit = _fit(BallbarMeasurements(d_mm=d, length_mm=meas.length_mm + change))
    np.testing.assert_allclose(
        _u(budget, "temperature_measurement"), np.abs(refit.x - fit.x), rtol=0.02, atol=1e-9
    )
    no_model = uncertainty_budget(fit, BudgetInputs(0.5, temperature_uncertainty_K=u_t))
    reasons = {c.name: c.reason for c in no_model.contributions}
    assert reasons["temperature_measurement"] == "no thermal model"


def test_centring_moves_dq_only():
    meas = _campaign(0.0, seed=2)
    eps_mm = np.array([0.004, -0.003, 0.002])
    placed = setup_truth(default_truth(), None, _BB.pivot_mm)
    moved = ballbar_lengths_mm(
        setup_truth(default_truth(), None, _BB.pivot_mm, eps_mm * 1e3), meas.d_mm, _BB.pivot_mm
    )
    base = _fit(BallbarMeasurements(d_mm=meas.d_mm, length_mm=meas.length_mm))
    shifted = _fit(BallbarMeasurements(d_mm=meas.d_mm, length_mm=moved))
    dq = [k for k, name in enumerate(base.names) if name.startswith("dq")]
    rest = [k for k in range(len(base.names)) if k not in dq]
    # the ground truth of the budget's claim: a moved ball is a change of δq exactly
    np.testing.assert_allclose(shifted.x[dq] - base.x[dq], eps_mm, atol=1e-8)
    np.testing.assert_allclose(shifted.x[rest], base.x[rest], atol=1e-9)
    assert np.allclose(placed.d0_mm, BUILTIN.d0_mm)
    budget = uncertainty_budget(base, BudgetInputs(0.5, centring_uncertainty_um=(1.0, 2.0, 3.0)))
    u = _u(budget, "centring")
    np.testing.assert_allclose(u[dq], [1e-3, 2e-3, 3e-3])
    np.testing.assert_array_equal(u[rest], 0.0)


def test_drift_contribution_is_the_bias_of_a_known_drift():
    meas = _campaign(0.001, seed=3, repeats=3)
    placed = setup_truth(default_truth(), None, _BB.pivot_mm)
    m = meas.n_poses
    strain = 6e-6 * np.arange(1, m + 1) / m  # a common strain linear in row time
    lengths = ballbar_lengths_mm(placed, meas.d_mm * (1.0 + strain[:, None]), _BB.pivot_mm)
    drifted = BallbarMeasurements(d_mm=meas.d_mm, length_mm=lengths)
    fit = _fit(drifted)
    budget = uncertainty_budget(fit, BudgetInputs(0.001))  # the drift: from fit's repeats
    error = fit.x - SCALE_LAYOUT.from_params(placed)
    # the contribution is the size of the bias the drift caused (ε̂ ≈ ε, u(ε̂) small)
    np.testing.assert_allclose(_u(budget, "drift"), np.abs(error), rtol=0.05)
    assert "ppm" in [c.how for c in budget.contributions if c.name == "drift"][0]


def test_white_noise_k_is_student_t_and_reasons_are_stated(fitted):
    from scipy.stats import t as student  # here: scipy.stats takes ~0.9 s to import

    _, fit = fitted
    budget = uncertainty_budget(fit, BudgetInputs(_BB.accuracy_um))
    dof = fit.n_poses - len(fit.names)
    np.testing.assert_allclose(budget.k, student.ppf(0.975, dof), rtol=1e-10)
    sigma = math.sqrt(float(fit.residuals_mm @ fit.residuals_mm) / dof)
    np.testing.assert_allclose(
        budget.u_c,
        sigma * np.sqrt(np.diag(np.linalg.inv(fit.jacobian.T @ fit.jacobian))),
        rtol=1e-6,
    )
    reasons = {c.name: c.reason for c in budget.contributions}
    assert [c.name for c in budget.contributions] == list(CONTRIBUTIONS)
    assert reasons == {
        "instrument": None,
        "residual_non_kinematic": None,
        "bar_calibration": "not given",
        "centring": "not given",
        "temperature_measurement": "no thermal model",
        "drift": "no repeated poses",
    }


def test_bad_declared_terms_are_refused(fitted):
    _, fit = fitted
    with pytest.raises(InputError, match="backlash: 3 rows, the fit has 32"):
        backlash = SystematicTerm("backlash", np.ones((1, 3)), "fixed")
        uncertainty_budget(fit, BudgetInputs(0.5, systematic_terms=(backlash,)))
    with pytest.raises(InputError, match="periodic1: a phase term needs 2 vectors"):
        SystematicTerm("periodic1", np.ones((3, 32)), "phase")


def test_budget_inputs_are_checked():
    inputs = BudgetInputs(0.5, bar_lengths_mm=[100, 150], centring_uncertainty_um=2.0)
    assert inputs.bar_lengths_mm == (100.0, 150.0)
    np.testing.assert_array_equal(inputs.centring_uncertainty_um, [2.0, 2.0, 2.0])  # every axis
    for bad, match in (
        ({"accuracy_um": -1.0}, "accuracy_um: expected a finite noise level >= 0"),
        ({"bar_lengths_mm": (100.0, 0.0)}, "bar_lengths_mm: expected values > 0 mm"),
        ({"bar_uncertainty_um": -0.1}, "bar_uncertainty_um: expected a finite number >= 0"),
        ({"centring_uncertainty_um": (1.0, -2.0, 3.0)}, "centring_uncertainty_um: expected"),
        ({"centring_uncertainty_um": (1.0, 2.0)}, "centring_uncertainty_um: expected 3 numbers"),
        ({"temperature_uncertainty_K": math.nan}, "temperature_uncertainty_K: expected a finite"),
        ({"thermal_alpha_ppm_per_K": (11.5, 11.5)}, "thermal_alpha_ppm_per_K: expected 3"),
        ({"systematic_terms": ("backlash",)}, "systematic_terms: expected SystematicTerm"),
    ):
        with pytest.raises(InputError, match=match):
            BudgetInputs(**{"accuracy_um": 0.5, **bad})


def test_student_quantile_matches_scipy():
    from scipy.stats import t as student

    nu = np.concatenate([np.linspace(1.0, 30.0, 59), np.geomspace(30.0, 1e8, 30), [np.inf]])
    np.testing.assert_allclose(student_t_975(nu), student.ppf(0.975, nu), atol=1e-9)
