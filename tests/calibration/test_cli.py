"""`cpm simulate` / `cpm calibrate` end to end (in-process), exit codes, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.campaigns.instrument_setup import setup_truth
from cpm_cli.main import main
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.builtin import (
    BALL_CENTER_MM,
    D0_MM,
    PAPER_BETA_DEG,
    PAPER_DQ_MM,
    default_truth,
)
from cpm_model.machines.param_files import load_params, save_params
from tests.calibration.test_measurements import BALLBAR_CASES, POSITION_CASES
from tests.helpers import BUILTIN
from tests.refusals import one_error_line


def test_ballbar_simulate_then_calibrate(tmp_path, capsys):
    meas, fit = tmp_path / "m.csv", tmp_path / "fit.json"
    assert main(["simulate", "ballbar", "--out", str(meas)]) == 0
    assert "32 ball-bar poses" in capsys.readouterr().out
    assert main(["calibrate", "ballbar", str(meas), "--out", str(fit)]) == 0
    out = capsys.readouterr().out
    assert "ballbar calibration" in out and "RMS" in out and "theta [deg]" in out
    params = load_params(fit, machine=BUILTIN)
    assert isinstance(params, ReducedParams)
    theta_true = np.radians(np.array(PAPER_BETA_DEG)[[4, 5, 2]])
    assert np.all(np.abs(np.degrees(params.theta_rad - theta_true)) < 0.002)
    # the default campaign locates the ball with the nominal controller (--pivot setup)
    located = setup_truth(default_truth(), controller=None, center_mm=BALL_CENTER_MM).dq_mm
    assert np.all(np.abs(params.dq_mm - located) < 5e-3)
    assert np.all(np.abs(params.dq_mm - PAPER_DQ_MM) > 1e-2)  # not the paper's ball
    report = json.loads(fit.read_text())["report"]
    assert report["method"] == "ballbar" and report["residuals"]["rms_um"] < 0.5


@pytest.mark.slow
def test_ballbar_calibrate_with_monte_carlo_and_length_offset(tmp_path, capsys):
    meas, fit = tmp_path / "m.csv", tmp_path / "fit.json"
    main(["simulate", "ballbar", "--out", str(meas), "--seed", "3"])
    args = ["calibrate", "ballbar", str(meas), "--out", str(fit), "--monte-carlo", "300"]
    assert main([*args, "--fit-length-offset", "--seed", "5"]) == 0
    assert "Monte Carlo (300 runs" in capsys.readouterr().out
    report = json.loads(fit.read_text())["report"]
    assert report["monte_carlo"]["n_runs"] == 300 and report["n_parameters"] == 10
    assert len(report["monte_carlo"]["ratio_free"]) == 10


def test_position_simulate_then_calibrate_exact(tmp_path, capsys):
    normals = np.eye(3) + np.array([[0, 2e-3, -1e-3], [1e-3, 0, 3e-3], [-2e-3, 1e-3, 0]])
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    truth = PlaneParams(normals, np.radians([0.3, 0.4, 0.5]), [0.5, -0.2, 0.1], D0_MM)
    truth_file = save_params(truth, tmp_path / "truth.json")
    meas, fit = tmp_path / "p.csv", tmp_path / "fit.json"
    argv = ["simulate", "position", "--truth", str(truth_file), "--noise-um", "0", "--n", "40"]
    assert main([*argv, "--out", str(meas)]) == 0
    assert main(["calibrate", "position", str(meas), "--out", str(fit)]) == 0
    assert "position calibration" in capsys.readouterr().out
    params = load_params(fit, machine=BUILTIN)
    np.testing.assert_allclose(params.normals, truth.normals, atol=1e-9)
    np.testing.assert_allclose(params.gamma_rad, truth.gamma_rad, atol=1e-9)
    np.testing.assert_allclose(params.n_mm, truth.n_mm, atol=1e-9)


def test_position_closed_form_without_redundancy(tmp_path, capsys):
    meas, fit = tmp_path / "p.csv", tmp_path / "fit.json"
    assert main(["simulate", "position", "--n", "4", "--noise-um", "0", "--out", str(meas)]) == 0
    assert main(["calibrate", "position", str(meas), "--out", str(fit)]) == 0
    out = capsys.readouterr().out
    assert "closed-form" in out and "no redundancy" in out
    report = json.loads(fit.read_text())["report"]
    assert report["residuals"]["sigma_um"] is None
    assert report["sigma"]["limbs"][0]["n_mm"] is None


@pytest.mark.parametrize(
    "method, content, fragment",
    [("ballbar", *case) for case in BALLBAR_CASES[:14]]
    + [("position", *case) for case in POSITION_CASES],
)
def test_bad_csv_exits_2_and_writes_nothing(tmp_path, capsys, method, content, fragment):
    bad, out = tmp_path / "bad.csv", tmp_path / "fit.json"
    bad.write_text(content)
    assert main(["calibrate", method, str(bad), "--out", str(out)]) == 2
    one_error_line(capsys, str(bad), fragment)
    assert not out.exists()


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--center", "1,2"], "--center: expected three comma-separated numbers"),
        (["--center", "a,b,c"], "--center"),
        (["--radii=-100,150"], "--radii: expected positive radii"),
        (["--radii", "-100,150"], "--radii"),  # argparse: "-100,150" looks like an option
        (["--radii", "5,150"], "radii: expected finite hemisphere radii >= 10"),
        (["--noise-um", "-1"], "--noise-um"),
        (["--n", "0"], "--n: expected a positive integer"),
        (["--n", "-3"], "--n"),
        (["--center", "430,430,-480"], "outside the stroke"),
        (["--seed=-1"], "--seed: expected an integer >= 0"),
        (["--truth", "missing.json"], "missing.json: file not found"),
    ],
)
def test_bad_simulate_arguments_exit_2(tmp_path, capsys, extra, fragment):
    out = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--out", str(out), *extra]) == 2
    one_error_line(capsys, fragment)
    assert not out.exists()


def test_bad_calibrate_arguments_exit_2(tmp_path, capsys):
    meas, out = tmp_path / "m.csv", tmp_path / "fit.json"
    main(["simulate", "ballbar", "--out", str(meas)])
    capsys.readouterr()
    assert main(["calibrate", "ballbar", str(meas), "--out", str(out), "--center", "1,2"]) == 2
    one_error_line(capsys, "--center")
    assert main(["calibrate", "ballbar", str(meas), "--out", str(out), "--monte-carlo", "1"]) == 2
    one_error_line(capsys, "--monte-carlo")
    assert main(["simulate", "position", "--out", str(out), "--noise-um", "-2"]) == 2
    one_error_line(capsys, "--noise-um")
    assert not out.exists()


def test_existing_output_needs_force(tmp_path, capsys):
    meas, out = tmp_path / "m.csv", tmp_path / "fit.json"
    main(["simulate", "ballbar", "--out", str(meas)])
    capsys.readouterr()
    out.write_text("keep")
    assert main(["calibrate", "ballbar", str(meas), "--out", str(out)]) == 2
    one_error_line(capsys, "exists; pass --force")
    assert out.read_text() == "keep"
    assert main(["simulate", "ballbar", "--out", str(meas)]) == 2
    assert main(["calibrate", "ballbar", str(meas), "--out", str(out), "--force"]) == 0
    assert "report" in json.loads(out.read_text())


def test_data_that_do_not_fit_exit_3_and_write_nothing(tmp_path, capsys):
    meas, out = tmp_path / "m.csv", tmp_path / "fit.json"
    main(["simulate", "ballbar", "--out", str(meas)])
    lines = meas.read_text().splitlines()
    rows = [",".join([*r.split(",")[:3], str(2 * float(r.split(",")[3]))]) for r in lines[1:]]
    meas.write_text("\n".join([lines[0], *rows]) + "\n")
    capsys.readouterr()
    assert main(["calibrate", "ballbar", str(meas), "--out", str(out)]) == 2  # bar's range
    one_error_line(capsys, "row 1", "outside the bar's range")
    wide = ["--widen-range-mm", "200"]  # past the range check: the fit itself fails
    assert main(["calibrate", "ballbar", str(meas), "--out", str(out), *wide]) == 3
    one_error_line(capsys, "not converged", "sanity bound")
    assert not out.exists()
