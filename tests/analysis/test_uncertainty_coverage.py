"""An error budget as declared terms, the compensated circle's sensitivity, and the
coverage of the report's 95 % intervals over simulated campaigns."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from analysis.accuracy.error_budget import (
    BudgetDraw,
    ErrorBudget,
    budget_lengths_mm,
    budget_measurements,
    budget_monte_carlo,
    default_error_budget,
)
from analysis.accuracy.uncertainty_coverage import budget_terms, coverage_95
from analysis.circle_tests.simulation import CircleSpec, run_circle_test
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.instrument_setup import setup_truth
from calibration.campaigns.simulation import ballbar_pattern
from calibration.uncertainty.budget import BudgetInputs, _circle_sensitivity, uncertainty_budget
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import default_truth
from tests.helpers import BUILTIN

_BB = BUILTIN.ballbar
_CENTRE = np.asarray(_BB.pivot_mm)


def _budget():
    return dataclasses.replace(default_error_budget(), noise_um=_BB.accuracy_um)


_TRUTH = setup_truth(default_truth(), None, _CENTRE)


@pytest.mark.parametrize(
    "straightness_um", [0.0, pytest.param(3.0, marks=pytest.mark.slow)]
)  # the guides' bows through the chain take ~2 s to compute
def test_budget_terms_add_up_to_the_budgets_lengths(straightness_um):
    budget = dataclasses.replace(_budget(), straightness_um=(straightness_um,) * 3)
    d = ballbar_pattern(BUILTIN).d_mm
    start = _CENTRE - _TRUTH.d0_mm
    terms = {t.name: t for t in budget_terms(budget, _TRUTH, BUILTIN, d, _CENTRE, start)}
    phase = np.array([0.4, 2.0, -1.1])
    sign = np.array([1.0, -1.0, -1.0])
    draw = BudgetDraw(periodic_phase_rad=phase, straightness_sign=sign)
    exact = budget_lengths_mm(_TRUTH, budget, d, _CENTRE, BUILTIN, start, draw)
    exact = exact - budget_lengths_mm(_TRUTH, ErrorBudget(), d, _CENTRE, BUILTIN, start)
    summed = terms["backlash"].vectors_mm[0] + terms["thermal_drift"].vectors_mm[0]
    if straightness_um:
        summed = summed + sign @ terms["straightness"].vectors_mm
    for i in range(3):
        v = terms[f"periodic{i + 1}"].vectors_mm
        summed = summed + np.cos(phase[i]) * v[0] + np.sin(phase[i]) * v[1]
    # the budget's sources add to first order: within 1 % of the largest length error
    assert np.max(np.abs(summed - exact)) < 0.01 * np.max(np.abs(exact))
    expected = {"backlash": "fixed", "thermal_drift": "fixed", "straightness": "sign"}
    expected.update({f"periodic{i}": "phase" for i in (1, 2, 3)})
    if not straightness_um:
        del expected["straightness"]
    assert {t.name: t.distribution for t in terms.values()} == expected


def test_circle_sensitivity_matches_the_circular_test():
    x = SCALE_LAYOUT.from_params(_TRUTH)
    R = _circle_sensitivity(SCALE_LAYOUT, x, _TRUTH.d0_mm, 150.0, _CENTRE)
    dx = np.zeros(x.size)
    dx[[0, 2, 3, 4]] = [20e-6, np.radians(0.002), -30e-6, np.radians(-0.003)]
    truth = ReducedModel(_TRUTH)
    ctrl = ReducedModel(SCALE_LAYOUT.to_params(x + dx, _TRUTH.d0_mm))
    spec = CircleSpec(radius_mm=150.0, center_mm=_CENTRE, plane="XY", points=R.shape[0])
    test = run_circle_test(truth, ctrl, spec, machine=BUILTIN)
    # CCW samples the angles 2 pi j / N from 0, as the sensitivity does
    np.testing.assert_allclose(test.ccw.radial_um, (R @ dx) * 1e3, atol=2e-3)


def _coverage(n_runs: int, seed: int):
    budget = _budget()
    meas, _ = budget_measurements(budget, default_truth(), BUILTIN, seed=seed)
    fit = fit_ballbar(meas, center_mm=_CENTRE, d0_mm=BUILTIN.d0_mm, layout=SCALE_LAYOUT)
    terms = budget_terms(budget, fit.params, BUILTIN, meas.d_mm, _CENTRE, _CENTRE - fit.d0_mm)
    report_budget = uncertainty_budget(fit, BudgetInputs(_BB.accuracy_um, systematic_terms=terms))
    bmc = budget_monte_carlo(
        budget,
        fit.params,
        BUILTIN,
        n_runs=n_runs,
        seed=seed + 1,
        d_mm=meas.d_mm,
        locate_pivot=False,
        layout=SCALE_LAYOUT,
        circle_points=0,
    )
    return coverage_95(bmc, report_budget)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 5])
def test_default_budget_intervals_cover_93_to_97_percent(seed):
    coverage = _coverage(2000, seed)
    assert coverage.n_runs == 2000
    # every parameter: 93–97 % (the binomial sd of 2000 runs is 0.5 %)
    assert np.all((coverage.coverage >= 0.93) & (coverage.coverage <= 0.97)), coverage.to_dict()
    # the residual-based white-noise interval does not: the budget's errors are
    # correlated across poses and mostly absorbed by the parameters
    assert np.min(coverage.coverage_white) < 0.5
