"""Visiting order and repeats: the 0.5 K drift of DESIGN fact 18 against the simulation.

Ground truth: campaigns simulated under the error budget's thermal term alone
(11.5 ppm/K per screw, 0.5 K linear over the campaign, pose j of n read at time j/n)
plus the instrument noise, each calibrated with the scale model; the bias is the mean
of 200 refits minus the simulated machine, σ the residual-based σ a report states.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.accuracy.error_budget import (
    budget_lengths_mm,
    budget_measurements,
    budget_monte_carlo,
)
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.simulation import ballbar_pattern
from calibration.plans.pose_order import order_indices, repeat_drift, visiting_rows
from calibration.reports.fit_report import ballbar_report
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.builtin import default_truth
from tests.helpers import BUILTIN, budget_without_mechanics

_DRIFT = budget_without_mechanics()
_K3 = SCALE_LAYOUT.axis_slots[2]


def test_orders_are_permutations_and_repeats_sit_at_start_middle_end():
    assert order_indices(8, "interleaved").tolist() == [0, 4, 2, 6, 1, 5, 3, 7]
    assert sorted(order_indices(13, "random", seed=4).tolist()) == list(range(13))
    d = ballbar_pattern(BUILTIN).d_mm
    rows = visiting_rows(d, "interleaved", repeats=3)
    assert rows.size == 38 and sorted(set(rows.tolist())) == list(range(32))
    ref = rows[:3]
    assert rows[-3:].tolist() == ref.tolist() and rows[3 + 14 : 3 + 17].tolist() == ref.tolist()
    norms = np.linalg.norm(d, axis=1)
    assert norms[ref].min() >= np.delete(norms, ref).max()  # the largest readings
    with pytest.raises(InputError, match="order"):
        order_indices(4, "zigzag")
    with pytest.raises(InputError, match="repeats"):
        visiting_rows(d[:4], "spiral", repeats=3)


def _drift_monte_carlo(order: str, repeats: int = 0):
    truth = default_truth()
    d = ballbar_pattern(BUILTIN, d0_mm=truth.d0_mm, order=order, repeats=repeats).d_mm
    return budget_monte_carlo(
        _DRIFT, truth, BUILTIN, n_runs=200, seed=0, d_mm=d, layout=SCALE_LAYOUT, circle_points=0
    )


def _k3_bias_over_sigma(mc) -> float:
    # k = 1 - v: the bias of k is minus that of v
    return float(-mc.bias[_K3] / mc.sigma_residual[_K3])


def test_half_kelvin_drift_biases_k3_in_the_spiral_not_in_the_balanced_order():
    assert _k3_bias_over_sigma(_drift_monte_carlo("spiral")) > 3.0  # DESIGN fact 18
    for repeats in (0, 3):
        mc = _drift_monte_carlo("balanced", repeats)
        assert abs(_k3_bias_over_sigma(mc)) < 1.0
        # what is left is the mid-campaign scale, kappa dT t_mean on every axis (t = j / n
        # averages to (n + 1) / 2n): the order-dependent part is below 0.2 sigma
        slots = list(SCALE_LAYOUT.axis_slots)
        t_mean = 0.5 + 0.5 / (32 + 2 * repeats)
        expect = _DRIFT.thermal_ppm_per_K * 1e-6 * _DRIFT.thermal_delta_K * t_mean
        assert np.all(np.abs(-mc.bias[slots] - expect) < 0.2 * mc.sigma_residual[slots])


def test_repeats_estimate_the_simulated_drift_and_flag_it():
    truth = default_truth()
    meas, located = budget_measurements(_DRIFT, truth, BUILTIN, order="balanced", repeats=3)
    sigma = BUILTIN.ballbar.accuracy_um / math.sqrt(3.0)
    drift = repeat_drift(meas.d_mm, meas.length_mm, sigma)
    assert drift is not None and len(drift.rows) == 3
    # ground truth: the noise-free lengths of the same rows under the same drift
    exact = budget_lengths_mm(
        located,
        _DRIFT,
        meas.d_mm,
        BUILTIN.ballbar.pivot_mm,
        BUILTIN,
        start_mm=np.asarray(BUILTIN.ballbar.pivot_mm) - truth.d0_mm,
    )
    true_change = np.array([(exact[r[-1]] - exact[r[0]]) * 1e3 for r in drift.rows])
    # two readings of uniform noise ±a differ by at most 2a
    assert np.all(np.abs(drift.change_um - true_change) <= 2 * BUILTIN.ballbar.accuracy_um)
    assert np.all(np.abs(true_change) > 1.0) and drift.flagged
    fit = fit_ballbar(meas, BUILTIN.ballbar.pivot_mm, BUILTIN.d0_mm, layout=SCALE_LAYOUT)
    report = ballbar_report(fit, accuracy_um=BUILTIN.ballbar.accuracy_um)
    assert report["drift"]["flagged"] and any(f.startswith("drift:") for f in report["flags"])


def test_no_drift_no_flag():
    cold = budget_without_mechanics(thermal_delta_K=0.0)
    flagged = []
    for seed in range(10):
        meas, _ = budget_measurements(cold, default_truth(), BUILTIN, seed=seed, repeats=3)
        drift = repeat_drift(meas.d_mm, meas.length_mm, BUILTIN.ballbar.accuracy_um / 3**0.5)
        flagged.append(drift.flagged)
    assert sum(flagged) <= 1  # chi2 > 1 + 3 sqrt(2/N): rare under noise alone
    meas, _ = budget_measurements(cold, default_truth(), BUILTIN)
    assert repeat_drift(meas.d_mm, meas.length_mm, 0.3) is None


def test_cli_plan_and_simulate_write_the_visiting_order(tmp_path, capsys):
    import json

    from calibration.campaigns.measurements import read_ballbar_csv, read_position_csv
    from cpm_cli.main import main

    poses = tmp_path / "poses.csv"
    argv = ["plan", "ballbar", "--candidates", "200", "--repeats", "2", "--out", str(poses)]
    assert main(argv) == 0
    plan = read_position_csv(poses, machine=BUILTIN)
    assert plan.n_poses == 36 and len(np.unique(plan.d_mm, axis=0)) == 32
    visit = json.loads(poses.with_suffix(".json").read_text())["visiting_order"]
    assert visit["order"] == "balanced" and visit["pose_of_row"][:2] == visit["pose_of_row"][-2:]
    meas = tmp_path / "meas.csv"
    argv = ["simulate", "ballbar", "--order", "interleaved", "--repeats", "2", "--out", str(meas)]
    assert main(argv) == 0
    assert read_ballbar_csv(meas, BUILTIN).n_poses == 36
    fit = tmp_path / "fit.json"
    assert main(["calibrate", "ballbar", str(meas), "--out", str(fit)]) == 0
    assert "drift: 2 repeated readings" in capsys.readouterr().out
    drift = json.loads(fit.read_text())["report"]["drift"]
    assert drift["repeated_readings"] == 2 and not drift["flagged"]  # no drift simulated
    assert main(["simulate", "ballbar", "--repeats", "31", "--out", str(tmp_path / "x.csv")]) == 2
    assert "--repeats" in capsys.readouterr().err


def test_thermal_drift_columns_against_finite_differences():
    """w_i: the bar lengths' change per unit strain of screw i on the nominal machine."""
    from calibration.campaigns.simulation import ballbar_lengths_mm
    from calibration.plans.pose_order import thermal_drift_columns
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT

    d0 = np.asarray(BUILTIN.d0_mm)
    nominal = FIT_LAYOUT.to_params(np.zeros(9), d0)
    d = ballbar_pattern(BUILTIN).d_mm
    pivot = BUILTIN.ballbar.pivot_mm
    w = thermal_drift_columns(d, pivot, d0)
    eps = 1e-6
    for i in range(3):  # central differences (a bar across axis i: zero first order)
        up, down = d.copy(), d.copy()
        up[:, i] *= 1.0 + eps
        down[:, i] *= 1.0 - eps
        fd = ballbar_lengths_mm(nominal, up, pivot) - ballbar_lengths_mm(nominal, down, pivot)
        assert fd / (2 * eps) == pytest.approx(w[:, i], rel=1e-6, abs=1e-6)
