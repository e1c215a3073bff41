"""The gravity-aware ball-bar fit and the gravity-signature test against simulated machines
with known parameters and a known deflection: recovery within 3σ, the box error of the
weightless fit, the flag on an absorbed load and its false-alarm rate."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.ballbar_fits.gravity_signature import (
    gravity_signature_test,
    signature_deflections_mm,
)
from calibration.ballbar_fits.loaded_fit import fit_ballbar_loaded, length_correction_mm
from calibration.campaigns.instrument_setup import setup_truth, simulate_located_campaign
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.machine_file import default_machine

MACHINE = default_machine()
BB = MACHINE.ballbar
CAMPAIGN = dict(center_mm=BB.pivot_mm, radii_mm=BB.lengths_mm, n=BB.poses, noise_um=BB.accuracy_um)


def _field_mm(d_mm) -> np.ndarray:
    """A smooth sag field [n x 3] mm (not a kinematic error: quadratic in d), ~0.3 mm."""
    u = np.asarray(d_mm, dtype=float) / np.array(MACHINE.strokes_mm)
    z = -0.15 - 0.1 * u[:, 0] * u[:, 1] - 0.08 * u[:, 2] ** 2 - 0.05 * u[:, 0] ** 2
    x = 0.03 * u[:, 1] * u[:, 2] - 0.02 * u[:, 0]
    y = -0.04 * u[:, 0] * u[:, 2] + 0.01 * u[:, 1] ** 2
    return np.column_stack([x, y, z])


def _located_truth(truth, deflection):
    """The truth with the ball where the (deflected) platform put it at q̄."""
    located = setup_truth(truth, None, BB.pivot_mm)
    d_q = np.asarray(BB.pivot_mm) - np.asarray(truth.d0_mm)
    sag = np.zeros(3) if deflection is None else deflection(d_q[None, :])[0]
    return dataclasses.replace(located, dq_mm=np.asarray(located.dq_mm) + sag)


def _box_error_um(predicted, actual) -> float:
    """Largest |p_pred − p_act| [µm] over the stroke-box corners and centre, after the
    least-squares rigid motion (the frames of two reduced models)."""
    from scipy.spatial.transform import Rotation

    pc, ac = predicted.mean(axis=0), actual.mean(axis=0)
    rot, _ = Rotation.align_vectors(actual - ac, predicted - pc)
    return float(np.linalg.norm(rot.apply(predicted - pc) + ac - actual, axis=1).max() * 1e3)


def _box_readings() -> np.ndarray:
    axes = [np.linspace(0.0, s, 3) for s in MACHINE.strokes_mm]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_length_correction_is_the_bar_change_of_the_deflection():
    truth = default_truth()
    d = np.array([[100.0, 50.0, 20.0], [300.0, 350.0, 250.0]])
    sag = _field_mm(d)
    q = np.asarray(BB.pivot_mm) + truth.dq_mm
    p = ReducedModel(truth).forward(d)
    expected = np.linalg.norm(p + sag - q, axis=1) - np.linalg.norm(p - q, axis=1)
    assert np.allclose(length_correction_mm(truth, d, BB.pivot_mm, sag), expected, atol=1e-15)


def test_loaded_fit_recovers_the_weightless_kinematics_within_3_sigma():
    truth = default_truth()
    meas = simulate_located_campaign(truth, MACHINE, seed=3, deflection=_field_mm, **CAMPAIGN)
    loaded = fit_ballbar_loaded(
        meas, BB.pivot_mm, MACHINE.d0_mm, _field_mm(meas.d_mm), layout=SCALE_LAYOUT
    )
    fit = loaded.fit
    stats = linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names)
    x_true = SCALE_LAYOUT.from_params(_located_truth(truth, _field_mm))
    assert np.all(np.abs(fit.x - x_true) < 3.0 * stats.std)
    assert fit.rms_um < BB.accuracy_um  # the noise only: uniform ±0.5 µm has RMS 0.29
    assert loaded.rounds >= 2 and loaded.factor == 1.0
    # the kinematic-only fit of the same campaign absorbs the field: biased beyond 3σ
    plain = fit_ballbar(meas, center_mm=BB.pivot_mm, d0_mm=MACHINE.d0_mm, layout=SCALE_LAYOUT)
    plain_std = linearised_statistics(plain.jacobian, plain.residuals_mm, plain.names).std
    assert np.any(np.abs(plain.x - x_true) > 3.0 * plain_std)


def test_signature_flags_an_absorbed_load_and_stays_quiet_without_one():
    truth = default_truth()
    loaded = simulate_located_campaign(truth, MACHINE, seed=5, deflection=_field_mm, **CAMPAIGN)
    weightless = simulate_located_campaign(truth, MACHINE, seed=5, **CAMPAIGN)
    # the load shapes: the field itself and two unrelated smooth shapes
    d = loaded.d_mm
    u = d / np.array(MACHINE.strokes_mm)
    other = np.stack([np.column_stack([u[:, 2] ** 2, 0 * u[:, 0], u[:, 0]]) * 0.1] * 2, -1)
    other[..., 1] = np.column_stack([0 * u[:, 0], u[:, 1] * u[:, 0], 0 * u[:, 0]]) * 0.1
    shapes = np.concatenate([_field_mm(d)[..., None], other], axis=-1)
    for meas, flagged in ((loaded, True), (weightless, False)):
        fit = fit_ballbar(meas, center_mm=BB.pivot_mm, d0_mm=MACHINE.d0_mm, layout=SCALE_LAYOUT)
        test = gravity_signature_test(fit, MACHINE, shapes, declared=True)
        assert test.flagged is flagged, test.sentence()
        assert test.rank == 3


def test_loaded_fit_refuses_a_deflection_of_the_wrong_shape():
    meas = simulate_located_campaign(default_truth(), MACHINE, seed=0, **CAMPAIGN)
    with pytest.raises(InputError, match="deflection_mm: expected finite"):
        fit_ballbar_loaded(meas, BB.pivot_mm, MACHINE.d0_mm, np.zeros((3, 3)))


# ----------------------------------------------------------------- the compliant machine
def _compliant_case():
    """The 30 N case: the built-in machine, 5e4 N·m/rad bearings, links rigid, 30 N at P."""
    from cpm_model.machines.loads import machine_loads
    from cpm_model.weight.deflection import gravity_deflection

    table = {"bearing_Nm_per_rad": 5.0e4, "bearing_source": "preloaded pair class"}
    machine = dataclasses.replace(MACHINE, stiffness_table=json.dumps(table))
    loads = machine_loads(machine, payload_kg=30.0 / 9.80665, bodies=False)

    def sag(d_mm):
        return np.asarray(gravity_deflection(machine, d_mm, loads=loads).position_mm)

    return machine, sag


@pytest.mark.slow
def test_thirty_newton_case_gravity_aware_fit_reaches_the_weightless_floor():
    machine, sag = _compliant_case()
    truth = default_truth()
    loaded = simulate_located_campaign(truth, machine, seed=0, deflection=sag, **CAMPAIGN)
    weightless = simulate_located_campaign(truth, machine, seed=0, **CAMPAIGN)
    fits = {
        "kinematic": fit_ballbar(
            loaded, center_mm=BB.pivot_mm, d0_mm=MACHINE.d0_mm, layout=SCALE_LAYOUT
        ),
        "gravity": fit_ballbar_loaded(
            loaded, BB.pivot_mm, MACHINE.d0_mm, sag(loaded.d_mm), layout=SCALE_LAYOUT
        ).fit,
        "weightless": fit_ballbar(
            weightless, center_mm=BB.pivot_mm, d0_mm=MACHINE.d0_mm, layout=SCALE_LAYOUT
        ),
    }
    box = _box_readings()
    true_p, box_sag = ReducedModel(truth).forward(box), sag(box)
    err = {
        # the loaded machine against the controller's model of it
        "kinematic": _box_error_um(
            ReducedModel(fits["kinematic"].params).forward(box), true_p + box_sag
        ),
        "gravity": _box_error_um(
            ReducedModel(fits["gravity"].params).forward(box) + box_sag, true_p + box_sag
        ),
        "weightless": _box_error_um(ReducedModel(fits["weightless"].params).forward(box), true_p),
    }
    assert err["gravity"] <= 2.0 * err["weightless"], err
    assert err["kinematic"] > 10.0 * err["weightless"], err
    # the kinematic-only fit looks perfect: its residual is within twice the instrument's
    assert fits["kinematic"].rms_um < 2 * BB.accuracy_um
    flag = gravity_signature_test(fits["kinematic"], machine)
    assert flag.flagged, flag.sentence()
    assert not gravity_signature_test(fits["gravity"], machine).flagged


@pytest.mark.slow
def test_signature_false_alarm_rate_on_weightless_campaigns():
    """≥ 200 weightless campaigns: the F test at α = 1 % flags at most 5 % of them."""
    truth = default_truth()
    shapes = None
    flagged = 0
    runs = 200
    for seed in range(runs):
        meas = simulate_located_campaign(truth, MACHINE, seed=seed, **CAMPAIGN)
        fit = fit_ballbar(meas, center_mm=BB.pivot_mm, d0_mm=MACHINE.d0_mm, layout=SCALE_LAYOUT)
        if shapes is None:  # the poses are the same in every campaign
            shapes, declared, what = signature_deflections_mm(MACHINE, meas.d_mm)
        flagged += gravity_signature_test(fit, MACHINE, shapes, declared=declared).flagged
    assert flagged / runs <= 0.05


@pytest.mark.slow
def test_budget_monte_carlo_with_the_deflection_fitted_matches_the_weightless_runs():
    """Same draws with and without the sag: the gravity-aware refits of the loaded runs
    are the weightless refits (within 0.1 σ); the kinematic-only refits are not."""
    from analysis.accuracy.error_budget import budget_monte_carlo, default_error_budget

    truth = default_truth()
    common = dict(n_runs=12, seed=4, circle_points=0, layout=SCALE_LAYOUT)
    weightless = budget_monte_carlo(default_error_budget(), truth, MACHINE, **common)
    sag = _field_mm(weightless_poses := _budget_poses(truth))
    aware = budget_monte_carlo(
        default_error_budget(), truth, MACHINE, deflection_mm=sag, gravity_fit=True, **common
    )
    plain = budget_monte_carlo(default_error_budget(), truth, MACHINE, deflection_mm=sag, **common)
    assert weightless_poses.shape == (BB.poses, 3)
    sigma = np.asarray(weightless.sigma_instrument)
    # the correction is taken at each run's own fit (as a real fit does), not at the
    # truth: the fits differ by |δ| · (fit − truth direction) ≈ 0.1 µm, below 0.1 σ
    gap = np.abs(np.asarray(aware.x) - np.asarray(weightless.x)).max(axis=0)
    assert np.all(gap < 0.1 * sigma), gap / sigma
    assert np.any(np.abs(np.asarray(plain.x) - np.asarray(weightless.x)).max(axis=0) > 3 * sigma)


def _budget_poses(truth) -> np.ndarray:
    """The poses of the budget Monte Carlo's default campaign (the machine's pattern)."""
    from calibration.campaigns.simulation import ballbar_pattern

    return ballbar_pattern(MACHINE, BB.pivot_mm, None, None, d0_mm=truth.d0_mm).d_mm
