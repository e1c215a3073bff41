"""Calibration with the extended compliant model: the truth's own model recovers its
parameters within σ; the compliance and mis-specification sections of `errors study`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.error_studies.compliance_study import run_compliance_study
from analysis.error_studies.misspecification import (
    CompliantTruth,
    FitAssumptions,
    _true_combinations,
    fit_extended,
    pattern_vector,
    run_misspecification,
    with_tilt,
    without_tilt,
)
from analysis.error_studies.parallelism_fit import twist_truth
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_pattern
from cpm_cli.main import main
from cpm_model.joint_errors.model import error_model, parse_error_model
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM
from cpm_model.machines.machine_file import example_machine_path
from cpm_model.machines.stiffness import ChainStiffness
from tests.helpers import BUILTIN, tomllib

LONG = example_machine_path("long_strokes")
TWIST_TEXT = '[[errors]]\njoints = "limb*_[MB]"\nparams = ["twist"]\n'
STIFFNESS_TEXT = (
    "[stiffness]\nbearing_Nm_per_rad = {k}\n"
    'bearing_source = "uniform, as the twist model"\nstress_free_mm = [0, 0, 0]\n'
)


@pytest.fixture(scope="module")
def twist():
    return parse_error_model(TWIST_TEXT, "twist.toml")


@pytest.mark.slow
def test_truth_model_recovers_its_parameters_within_sigma(twist):
    assumptions = FitAssumptions("uniform", twist, ChainStiffness(5e4, "u"), (0.0, 0.0, 0.0))
    truth = CompliantTruth(assumptions, pattern_vector(twist), twist_truth(BUILTIN))
    d = ballbar_pattern(BUILTIN).d_mm
    exact = BallbarMeasurements(d, truth.lengths_mm(d))
    rng = np.random.default_rng(7)
    noisy = BallbarMeasurements(d, exact.length_mm + rng.uniform(-0.5, 0.5, len(d)) * 1e-3)
    x_true = FIT_LAYOUT.from_params(truth.base.reduced, fit_length_offset=False)
    sigma = 0.5 / np.sqrt(3.0)
    centre, d0 = np.array(BALL_CENTER_MM), np.array(D0_MM)
    for meas, limit in ((exact, 0.5), (noisy, 4.0)):
        fit = fit_extended(meas, assumptions, sigma, centre, d0, BUILTIN)
        assert fit.basis.shape[1] == len(twist)  # every twist combination is seen
        z = np.concatenate(
            [
                (fit.x - x_true) / fit.x_sigma,
                (fit.c - _true_combinations(fit, truth, twist)) / fit.c_sigma,
            ]
        )
        assert np.nanmax(np.abs(z)) < limit
    assert fit.rms_um < 0.5  # the noise level, not the twist signal
    plane_only = fit_extended(exact, assumptions, sigma, centre, d0, BUILTIN, errors=False)
    with_errors = fit_extended(exact, assumptions, sigma, centre, d0, BUILTIN)
    assert plane_only.rms_um > 10 * with_errors.rms_um


def test_tilt_model_variants(twist):
    tilted = with_tilt(twist)
    assert len(tilted) == 12 and {p.name for p in tilted.parameters} == {"twist", "tilt"}
    assert without_tilt(tilted).labels == twist.labels
    assert with_tilt(tilted) is None and without_tilt(twist) is None


@pytest.mark.slow
def test_compliance_section_obeys_the_uniform_scaling_law(twist):
    machine = BUILTIN
    soft = run_compliance_study(machine, twist, ChainStiffness(1e3, "a"), grid=2)
    stiff = run_compliance_study(machine, twist, ChainStiffness(5e4, "b"), grid=2)
    a, b = soft["cases"][0], stiff["cases"][0]
    assert a["stiffness"] == "declared" and a["max_displacement_um"] > 10.0
    assert a["max_displacement_um"] == pytest.approx(b["max_displacement_um"], rel=1e-9)
    assert b["max_joint_moment_Nm"] == pytest.approx(50 * a["max_joint_moment_Nm"], rel=1e-7)
    assert {c["stress_free"] for c in stiff["cases"]} == {"declared", "centre"}
    assert len(stiff["per_parameter"]) == len(twist)


def test_misspec_needs_a_stiffness(tmp_path, capsys):
    code = main(["errors", "study", "--errors", "all", "--misspec", "--out", str(tmp_path / "o")])
    assert code == 2
    assert "[stiffness]" in capsys.readouterr().err


@pytest.mark.slow
def test_errors_study_adds_compliance_and_misspecification(tmp_path, capsys):
    path = tmp_path / "twist.toml"
    path.write_text(TWIST_TEXT + STIFFNESS_TEXT.format(k=5e4))
    out = tmp_path / "out"
    code = main(
        ["errors", "study", "--errors", str(path), "--grid", "2", "--misspec", "--json"]
        + ["--out", str(out)]
    )
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    plain = run_misspecification(BUILTIN, error_model(str(path)), ChainStiffness(5e4, "u"), grid=2)
    assert {"compatible_platform_rank", "identifiable_rank", "points"} <= set(record)
    cases = {c["case"]: c for c in record["misspecification"]["cases"]}
    assert cases["as the truth"]["max_abs_bias_sigma"] < 1.0
    assert cases["tilt in the truth, absent from the fit"]["max_abs_bias_sigma"] > 3.0
    assert cases["as the truth"]["rms_um"] == pytest.approx(
        {c["case"]: c for c in plain["cases"]}["as the truth"]["rms_um"], rel=1e-6
    )
    text = (out / "report.md").read_text()
    assert "## Compliance" in text and "mis-specification" in text


def test_stress_free_pose_outside_the_strokes_is_refused(tmp_path, capsys):
    path = tmp_path / "twist.toml"
    path.write_text(TWIST_TEXT + STIFFNESS_TEXT.format(k=5e4))
    code = main(
        ["errors", "study", "--errors", str(path), "--grid", "2", "--stress-free-mm", "0,0,900"]
        + ["--out", str(tmp_path / "o")]
    )
    assert code == 2
    assert "stroke box" in capsys.readouterr().err


@pytest.mark.slow
def test_misspecification_on_another_machine_is_that_machines(tmp_path, capsys):
    """errors study --misspec --machine: the truth, the campaign and the noise are the
    machine file's (read here with tomllib); its own model recovers the truth within σ."""
    spec = tomllib.loads(LONG.read_text())
    bb = spec["ballbar"]
    path = tmp_path / "twist.toml"
    path.write_text(TWIST_TEXT + STIFFNESS_TEXT.format(k=5e4))
    out = tmp_path / "out"
    argv = ["errors", "study", "--errors", str(path), "--machine", str(LONG), "--grid", "2"]
    assert main([*argv, "--misspec", "--json", "--out", str(out)]) == 0
    mis = json.loads(capsys.readouterr().out)["misspecification"]
    assert mis["truth"]["machine"]["name"] == spec["name"]
    assert mis["truth"]["machine"]["strokes_mm"] == spec["strokes_mm"]
    assert mis["poses"] == bb["poses"] and mis["noise_um"] == bb["accuracy_um"]
    lo, hi = np.array(mis["readings_min_mm"]), np.array(mis["readings_max_mm"])
    centre = np.array(bb["pivot_mm"]) - np.array(spec["d0_mm"])  # pivot in readings
    reach = max(bb["lengths_mm"])
    assert np.all(lo >= 0.0) and np.all(hi <= spec["strokes_mm"]) and hi[0] > 400.0
    assert np.all(lo >= centre - [reach, reach, 0.0]) and np.all(hi <= centre + reach)
    cases = {c["case"]: c for c in mis["cases"]}
    sigma_um = bb["accuracy_um"] / np.sqrt(3.0)
    own = cases["as the truth"]
    assert own["fitted_combinations"] == 6 and own["rms_um"] < 0.5 * sigma_um
    assert own["noisy_max_abs_z"] < 4.0
    assert cases["plane model only"]["rms_um"] > max(2 * sigma_um, 10 * own["rms_um"])
    assert cases["tilt in the truth, absent from the fit"]["max_abs_bias_sigma"] > 3.0
    text = (out / "report.md").read_text()
    assert f"machine {spec['name']!r}" in text and "strokes 500 × 500 × 400 mm" in text
