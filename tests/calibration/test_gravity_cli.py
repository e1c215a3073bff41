"""`cpm simulate|calibrate --gravity` end to end (in-process): a loaded machine file, the
flag on a kinematic-only fit, the gravity-aware fit, and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.machine_file import default_machine_toml, load_machine
from cpm_model.machines.param_files import load_params
from tests.refusals import one_error_line

LOADED = (
    '\n[payload]\nmass_kg = 3.0591486\ncom_mm = [0.0, 0.0, 0.0]\nsource = "30 N test load"\n'
    '\n[stiffness]\nbearing_Nm_per_rad = 5.0e4\nbearing_source = "preloaded pair class"\n'
)


@pytest.fixture
def loaded_machine(tmp_path):
    path = tmp_path / "loaded.toml"
    path.write_text(default_machine_toml() + LOADED)
    return path


def test_gravity_on_a_rigid_machine_is_refused_with_the_file_named(tmp_path, capsys):
    out = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--gravity", "--out", str(out)]) == 2
    line = one_error_line(capsys)
    assert "declares no [stiffness]" in line and "<built-in default>" in line
    assert not out.exists()


def test_payload_options_need_gravity(tmp_path, capsys):
    out = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--payload-kg", "2", "--out", str(out)]) == 2
    assert "--payload-kg: applies with --gravity" in one_error_line(capsys)
    assert main(["simulate", "ballbar", "--gravity", "--payload-kg", "-1", "--out", str(out)]) == 2
    assert "payload mass >= 0 kg" in one_error_line(capsys)
    assert not out.exists()


@pytest.mark.slow
def test_loaded_campaign_kinematic_fit_is_flagged_and_the_gravity_fit_is_not(
    tmp_path, capsys, loaded_machine
):
    meas, plain, aware = (tmp_path / n for n in ("g.csv", "plain.json", "aware.json"))
    machine = ["--machine", str(loaded_machine)]
    assert main(["simulate", "ballbar", "--gravity", *machine, "--out", str(meas)]) == 0
    out = capsys.readouterr().out
    assert "gravity: platform deflection" in out and "base frame" in out
    assert main(["calibrate", "ballbar", str(meas), *machine, "--out", str(plain)]) == 0
    err = capsys.readouterr().err
    assert "gravity signature" in err and "a load the fit does not model?" in err
    report = json.loads(plain.read_text())["report"]
    assert report["gravity_signature"]["flagged"] is True
    command = ["calibrate", "ballbar", str(meas), *machine, "--gravity", "--out", str(aware)]
    assert main(command) == 0
    captured = capsys.readouterr()
    assert "gravity signature" not in captured.err
    report = json.loads(aware.read_text())["report"]
    assert report["gravity_signature"]["flagged"] is False
    assert "bearings 50000 N*m/rad" in report["gravity"]["assumptions"]
    assert report["gravity"]["compliance_factor"] == {
        "value": 1.0,
        "fitted": False,
        "sigma": None,
        "correlation": {},
    }
    # the gravity-aware fit is the weightless machine: its box prediction is that of a
    # fit of the same campaign without weight (the simulation's truth, the paper's)
    spec = load_machine(loaded_machine)
    fit = load_params(aware, machine=spec)
    from cpm_model.machines.builtin import default_truth

    truth = default_truth()
    d = np.array([[0.0, 0.0, 0.0], [400.0, 400.0, 300.0], [200.0, 200.0, 150.0]])
    moved = ReducedModel(fit).forward(d) - ReducedModel(truth).forward(d)
    spread = moved - moved.mean(axis=0)  # frames of two reduced models: up to a shift
    assert np.abs(spread).max() < 5e-3
