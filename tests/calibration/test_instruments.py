"""Instruments: the registry behind a campaign's file, simulation, fit and report, the
built-in ones against known machines, and a worked example of a new instrument (the one
docs/design.md shows): a plane-mirror laser interferometer defined in this file alone.

The interferometer is set up along the X, Y and Z axes of the reduced frame in turn
(its mirror on the platform); at each pose it reads the platform's displacement along
the beam from where its counter was zeroed, r = e_kᵀ p(d) − z_k. Its fit identifies the
six kinematic parameters of eq. 14 as seen by positions — the factors c_i = k_i cos γ_i
of the readings and the angles θ between the planes — and the three zeros, by
`scipy.optimize.least_squares` on that residual; δq and δl (ball-bar quantities) are
not observed and stay 0.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares

from calibration.campaigns.measurements import POSITION_HEADER, PositionMeasurements
from calibration.campaigns.simulation import positions_mm
from calibration.instruments.registry import (
    INSTRUMENTS,
    Instrument,
    instrument,
    instruments,
    register_instrument,
)
from calibration.position_fits.tracker import Registration
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core import registry as core_registry
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import atomic_write_text
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.param_files import load_params, save_params
from tests.helpers import BUILTIN

# --------------------------------------------------------------------------- the example

HEADER = ("d1_mm", "d2_mm", "d3_mm", "axis", "reading_mm")
"""The interferometer's campaign file: readings, the beam's axis (1 X, 2 Y, 3 Z of the
reduced frame) and the interferometer's reading along it [mm]."""

NAMES = ("c1", "c2", "c3", "theta_x", "theta_y", "theta_z", "zero1", "zero2", "zero3")
"""Fit variables: c_i [1], θ [rad], the zero of each set-up z_k [mm]."""


@dataclass(frozen=True)
class InterferometerMeasurements:
    """d_mm [n x 3] readings; axis [n] the beam's axis (1, 2, 3); reading_mm [n]."""

    d_mm: np.ndarray
    axis: np.ndarray
    reading_mm: np.ndarray

    @property
    def n_poses(self) -> int:
        return int(self.d_mm.shape[0])


@dataclass(frozen=True)
class InterferometerFit:
    """params: c as the scale (γ = 0), θ, the machine's d̄0; x [9] at the fit (NAMES);
    jacobian [n x 9]; residuals_mm [n] (model − measured)."""

    params: ReducedParams
    x: np.ndarray
    jacobian: np.ndarray
    residuals_mm: np.ndarray


def _write(meas, path, machine, force=False) -> Path:
    rows = [",".join(HEADER)]
    for d, k, r in zip(meas.d_mm, meas.axis, meas.reading_mm, strict=True):
        rows.append(",".join([*(repr(float(v)) for v in d), str(int(k)), repr(float(r))]))
    return atomic_write_text(path, "\n".join(rows) + "\n", force=force)


def _read(path, machine) -> InterferometerMeasurements:
    with open(path, newline="", encoding="utf-8") as f:
        rows = list(csv.reader(f))
    if not rows or tuple(rows[0]) != HEADER:
        raise InputError(f"{path}: line 1: expected the header {','.join(HEADER)}")
    try:
        data = np.array([[float(c) for c in row] for row in rows[1:]], dtype=float)
    except ValueError as exc:
        raise InputError(f"{path}: {exc}; expected numbers") from None
    bad = machine.outside_strokes(data[:, :3]).any(axis=1)
    if bad.any() or not np.isin(data[:, 3], (1, 2, 3)).all():
        line = 2 + int(np.flatnonzero(bad | ~np.isin(data[:, 3], (1, 2, 3)))[0])
        raise InputError(f"{path}: line {line}: expected readings in the strokes and axis 1-3")
    return InterferometerMeasurements(data[:, :3], data[:, 3].astype(int), data[:, 4])


def _model_mm(x, meas, d0_mm) -> np.ndarray:
    params = ReducedParams(
        gamma_rad=np.zeros(3), theta_rad=x[3:6], d0_mm=d0_mm, scale=np.asarray(x[:3])
    )
    p = ReducedModel(params).forward(meas.d_mm)
    k = meas.axis - 1
    return p[np.arange(meas.n_poses), k] - np.asarray(x[6:9])[k]


def _simulate(truth, machine, n_per_axis=20, noise_um=0.5, seed=0):
    """n_per_axis poses uniform in the stroke box per beam; the counter zeroed at the
    set-up's first pose; noise uniform in ±noise_um [µm]."""
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 1.0, (3 * n_per_axis, 3)) * np.array(machine.strokes_mm)
    axis = np.repeat([1, 2, 3], n_per_axis)
    p = positions_mm(truth, d)[np.arange(d.shape[0]), axis - 1]
    zero = p[::n_per_axis][axis - 1]
    reading = p - zero + rng.uniform(-noise_um, noise_um, p.shape) * 1e-3
    return InterferometerMeasurements(d, axis, reading)


def _fit(meas, machine) -> InterferometerFit:
    d0 = np.array(machine.d0_mm, dtype=float)
    x0 = np.concatenate([np.ones(3), np.zeros(6)])

    def residual(x):
        return _model_mm(x, meas, d0) - meas.reading_mm

    solution = least_squares(residual, x0, x_scale=[1e-3] * 6 + [1.0] * 3, xtol=1e-15)
    x = solution.x
    params = ReducedParams(gamma_rad=np.zeros(3), theta_rad=x[3:6], d0_mm=d0, scale=x[:3])
    return InterferometerFit(params, x, solution.jac, residual(x))


def _report(fit, machine) -> dict:
    ident = linearised_statistics(fit.jacobian, fit.residuals_mm, NAMES)
    r_um = fit.residuals_mm * 1e3
    return {
        "instrument": "interferometer",
        "frame": "reduced",
        "residuals": {
            "rms_um": float(np.sqrt(np.mean(r_um**2))),
            "max_abs_um": float(np.max(np.abs(r_um))),
        },
        "factors": [float(v) for v in fit.x[:3]],
        "sigma_factors_ppm": [float(v) * 1e6 for v in ident.std[:3]],
        "theta_deg": [float(v) for v in np.degrees(fit.x[3:6])],
        "sigma_theta_deg": [float(v) for v in np.degrees(ident.std[3:6])],
        "zero_mm": [float(v) for v in fit.x[6:9]],
        "flags": [],
    }


INTERFEROMETER = Instrument(
    "interferometer",
    "a plane-mirror laser interferometer along X, Y, Z of the reduced frame in turn",
    HEADER,
    InterferometerMeasurements,
    _read,
    _write,
    _simulate,
    _fit,
    _report,
)


# --------------------------------------------------------------------------- the tests

TRUTH = replace(default_truth(), scale=np.array([1 - 200e-6, 1 - 150e-6, 1 - 80e-6]))
"""A known machine: the paper's (section 5: θ of 0.06-0.13 deg, γ below 0.01 deg) with
lead errors of -200, -150, -80 ppm."""


def test_the_builtin_instruments_are_registered():
    known = instruments()
    assert {"ballbar", "position", "tracker"} <= set(known)
    assert known["ballbar"].header == ("d1_mm", "d2_mm", "d3_mm", "length_mm")
    assert known["position"].header == known["tracker"].header == POSITION_HEADER
    assert known["tracker"].kind is PositionMeasurements


def test_a_new_instrument_is_one_registration_and_recovers_a_known_machine(tmp_path):
    """Through the registry alone: simulate on the paper's machine, write, read, fit,
    report; the fit finds the truth's factors c_i = k_i cos γ_i and angles θ within 5 σ
    of the report (σ linearised from the residual), and its residual is the noise."""
    register_instrument(INTERFEROMETER)
    inst = instrument("interferometer")
    assert inst is INTERFEROMETER
    truth = TRUTH
    noise_um = 0.5
    meas = inst.simulate(truth, BUILTIN, n_per_axis=20, noise_um=noise_um, seed=4)
    back = inst.read(inst.write(meas, tmp_path / "meas.csv", BUILTIN), BUILTIN)
    np.testing.assert_array_equal(back.reading_mm, meas.reading_mm)
    fit = inst.fit(back, BUILTIN)
    report = inst.report(fit, BUILTIN)

    factor_error_ppm = (np.array(report["factors"]) - truth.factors) * 1e6
    assert np.all(np.abs(factor_error_ppm) < 5 * np.array(report["sigma_factors_ppm"]))
    theta_error_deg = np.array(report["theta_deg"]) - np.degrees(truth.theta_rad)
    assert np.all(np.abs(theta_error_deg) < 5 * np.array(report["sigma_theta_deg"]))
    # σ itself is what the noise allows: σ_noise / (RMS spread of the readings, 115 mm) /
    # √(20 poses) ≈ 0.56 ppm on a factor and 5.6e-7 rad = 3.2e-5 deg on an angle
    assert max(report["sigma_factors_ppm"]) < 2.0
    assert max(report["sigma_theta_deg"]) < 1e-4
    # what it finds is far from the nominal start (c = 1, θ = 0) in units of σ
    assert np.all(np.abs(truth.factors - 1) * 1e6 > 50 * np.array(report["sigma_factors_ppm"]))
    assert np.all(np.abs(np.degrees(truth.theta_rad)) > 50 * np.array(report["sigma_theta_deg"]))
    # uniform noise ±a has σ = a/√3; the residual's RMS is σ √((60 − 9)/60) (0.81 to 1.11
    # of it over 30 seeds)
    expected_rms_um = noise_um / 3**0.5 * (51 / 60) ** 0.5
    assert report["residuals"]["rms_um"] == pytest.approx(expected_rms_um, rel=0.25)

    # the identified machine is a parameter file like any other, its report in FIT.json
    path = save_params(fit.params, tmp_path / "FIT.json", report=report, machine=BUILTIN)
    np.testing.assert_allclose(load_params(path, BUILTIN).factors, report["factors"], rtol=1e-15)


def test_the_position_instrument_finds_the_factors_of_a_known_machine(tmp_path):
    inst = instrument("position")
    truth = TRUTH
    meas = inst.simulate(truth, BUILTIN, n=40, noise_um=1.0, seed=2)
    back = inst.read(inst.write(meas, tmp_path / "p.csv", BUILTIN, frame="reduced"), BUILTIN)
    fit = inst.fit(back, BUILTIN)
    report = inst.report(fit, BUILTIN)
    c = np.array([limb.cos_gamma for limb in fit.limbs])
    assert np.max(np.abs(c - truth.factors)) < 1e-5  # σ_c ≈ 1 µm / 115 mm / √40 ≈ 1.4 ppm
    # σ = 1 µm per coordinate: the 3-D residual's RMS is √3 µm (12 of 120 dof spent)
    assert report["residuals"]["rms_um"] == pytest.approx(3**0.5, rel=0.2)


@pytest.mark.slow
def test_the_ballbar_instrument_finds_the_factors_and_angles_of_a_known_machine():
    """The machine's ball-bar campaign (the ball located with the nominal controller)
    fitted and reported through the registry (2 to 7 s: IPOPT's first build and the
    report's cross-validation): k_i and θ within 5 σ of the report, the residual the
    bar's noise (uniform ±accuracy_um: σ = accuracy/√3)."""
    bar = instrument("ballbar")
    fit = bar.fit(bar.simulate(TRUTH, BUILTIN, seed=1), BUILTIN)
    report = bar.report(fit, BUILTIN)
    k_error_ppm = (np.array(report["scale"]["k"]) - TRUTH.factors) * 1e6
    assert np.all(np.abs(k_error_ppm) < 5 * np.array(report["scale"]["sigma_ppm"]))
    theta_error_deg = np.degrees(fit.params.theta_rad - TRUTH.theta_rad)
    assert np.all(np.abs(theta_error_deg) < 5 * np.array(report["sigma"]["theta_deg"]))
    sigma_um = BUILTIN.ballbar.accuracy_um / 3**0.5
    assert report["residuals"]["sigma_um"] == pytest.approx(sigma_um, rel=0.3)


def test_the_tracker_instrument_finds_a_known_registration():
    inst = instrument("tracker")
    truth = TRUTH
    frame = Registration.from_rotation_vector([4.0, -7.0, 25.0], [1200.0, -300.0, 80.0])
    meas = inst.simulate(truth, BUILTIN, registration=frame, n=40, noise_um=1.0, seed=5)
    assert np.max(np.abs(meas.p_mm - positions_mm(truth, meas.d_mm))) > 100.0  # another frame
    fit = inst.fit(meas, BUILTIN)
    report = inst.report(fit, BUILTIN)
    assert np.max(np.abs(fit.registration.rotation - frame.rotation)) < 1e-5
    np.testing.assert_allclose(fit.registration.translation_mm, frame.translation_mm, atol=0.01)
    np.testing.assert_allclose(fit.params.factors, truth.factors, atol=1e-5)
    np.testing.assert_allclose(fit.params.theta_rad, truth.theta_rad, atol=1e-5)
    assert "registration" in report


def test_an_entry_point_adds_an_instrument(monkeypatch):
    other = replace(INTERFEROMETER, name="interferometer_ep")

    class EntryPoint:
        name = "interferometer_ep"

        def load(self):
            return other

    monkeypatch.setattr(core_registry, "entry_points", lambda group: [EntryPoint()])
    with INSTRUMENTS.isolated():
        assert instrument("interferometer_ep") is other
    monkeypatch.undo()
    assert "interferometer_ep" not in instruments()  # the block's registration undone


def test_names_and_parts_are_checked_and_not_taken_twice():
    with pytest.raises(InputError, match="lower-case identifier"):
        replace(INTERFEROMETER, name="Laser Interferometer")
    with pytest.raises(InputError, match="header: expected column names"):
        replace(INTERFEROMETER, header=())
    with pytest.raises(InputError, match="fit: expected a function"):
        replace(INTERFEROMETER, fit=None)
    with pytest.raises(InputError, match="already registered"):
        register_instrument(replace(INTERFEROMETER, name="ballbar"))
    with pytest.raises(InputError, match="unknown 'nope'.*ballbar, position, tracker"):
        instrument("nope")
