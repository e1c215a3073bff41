"""`cpm circle-test` end to end, in process."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.param_files import params_to_dict, save_params
from tests.helpers import analytic_radial_um, reduced_circle_matrix
from tests.refusals import one_error_line

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
FILES = ("metrics.json", "trace.csv", "polar.png")
KEYS = (
    "max_abs_radial_error_um",
    "circular_deviation_G_um",
    "bidirectional_G_um",
    "hysteresis_H_um",
    "squareness_um_per_m",
)


@pytest.fixture
def truth_file(tmp_path):
    return str(save_params(default_truth(), tmp_path / "truth.json"))


@pytest.fixture
def fit_file(tmp_path):
    # a calibration result: a parameter file plus a "report"
    obj = params_to_dict(default_truth(), report={"rms_um": 0.4})
    path = tmp_path / "fit.json"
    path.write_text(json.dumps(obj))
    return str(path)


def test_writes_the_three_files(tmp_path, truth_file, capsys):
    out = tmp_path / "new" / "run"
    assert main(["circle-test", "--truth", truth_file, "--out", str(out), "--points", "120"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    metrics = json.loads((out / "metrics.json").read_text())
    for key in KEYS:
        assert isinstance(metrics[key], float)
    assert set(metrics["per_direction"]) == {"ccw", "cw"}
    assert "squareness_um" in metrics["diagnostics"]
    assert metrics["inputs"]["controller"] == "nominal"
    comment, *rows = list(csv.reader((out / "trace.csv").open()))
    assert comment[0].startswith("# frame: base")  # the nominal controller's commands
    assert rows[0] == ["angle_deg", "direction", "radial_error_um", "x_mm", "y_mm", "z_mm"]
    assert len(rows) == 1 + 240
    # the default truth under the nominal controller: the affine trace, in closed form
    angle_rad = np.radians([float(r[0]) for r in rows[1:]])
    exact_um, _ = analytic_radial_um(reduced_circle_matrix(), "XY", angle_rad)
    np.testing.assert_allclose([float(r[2]) for r in rows[1:]], exact_um, atol=1e-3)
    peak_um = np.max(np.abs(exact_um))
    assert metrics["max_abs_radial_error_um"] == pytest.approx(peak_um, abs=1e-6)
    assert (out / "polar.png").read_bytes()[:8] == PNG_MAGIC
    printed = capsys.readouterr().out
    assert f"max |radial error| {peak_um:.1f} um" in printed


def test_compensated_controller_and_error_sources(tmp_path, truth_file, fit_file):
    out = tmp_path / "after"
    args = ["circle-test", "--truth", truth_file, "--controller", fit_file, "--out", str(out)]
    assert main(args + ["--points", "90"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["max_abs_radial_error_um"] < 0.01
    args += ["--force", "--backlash-um", "6", "--servo-lag-um", "4", "--plane", "yz"]
    assert main(args + ["--radius", "140", "--center=430,430,-530"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["plane"] == "YZ"
    assert metrics["inputs"]["error_sources"]["backlash_um"] == [6.0, 6.0, 6.0]
    assert metrics["inputs"]["error_sources"]["servo_following_error_um"] == [0.0, 4.0, 0.0]
    # CCW − CW ≈ b_Y sgn(sin φ) cos φ − b_Z sgn(cos φ) sin φ + e sin 2φ (first order)
    phi = np.linspace(0.0, 2 * np.pi, 100_001)
    diff = 6 * np.sign(np.sin(phi)) * np.cos(phi) - 6 * np.sign(np.cos(phi)) * np.sin(phi)
    expected_h = np.max(np.abs(diff + 4.0 * np.sin(2 * phi)))  # 6.25 µm
    assert 0.97 * expected_h < metrics["hysteresis_H_um"] < 1.01 * expected_h
    assert metrics["diagnostics"]["servo_mismatch_um"] == pytest.approx(4.0, rel=0.1)


def test_existing_outputs_are_refused_without_force(tmp_path, truth_file, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "trace.csv").write_text("keep me\n")
    assert main(["circle-test", "--truth", truth_file, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "trace.csv" in err[0] and "--force" in err[0]
    assert sorted(p.name for p in out.iterdir()) == ["trace.csv"]
    assert (out / "trace.csv").read_text() == "keep me\n"
    assert main(["circle-test", "--truth", truth_file, "--out", str(out), "--force"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--plane", "XZ"], "--plane"),
        (["--radius", "-5"], "--radius"),
        (["--radius", "nan"], "--radius"),
        (["--center", "430,430"], "--center"),
        (["--center", "a,b,c"], "--center"),
        (["--center", "1,2,inf"], "--center"),
        (["--points", "3"], "--points"),
        (["--points", "many"], "--points"),
        (["--backlash-um", "-1"], "--backlash-um"),
        (["--backlash-um", "1,2"], "--backlash-um"),
        (["--servo-lag-um", "x"], "--servo-lag-um"),
        (["--radius", "300"], "point 0 at 0.000 deg"),
        (["--plane", "YZ", "--center", "430,430,-400"], "outside the stroke"),
        (["--controller", "missing.json"], "missing.json"),
    ],
)
def test_bad_input_exits_2_with_one_line_and_writes_nothing(
    tmp_path, truth_file, capsys, extra, fragment
):
    out = tmp_path / "out"
    assert main(["circle-test", "--truth", truth_file, "--out", str(out), *extra]) == 2
    one_error_line(capsys, fragment)
    assert not out.exists()


def test_bad_truth_file_and_out_that_is_a_file(tmp_path, truth_file, capsys):
    bad = tmp_path / "bad.json"
    bad.write_text('{"model": "serial"}')
    assert main(["circle-test", "--truth", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert str(bad) in capsys.readouterr().err
    not_dir = tmp_path / "file"
    not_dir.write_text("x")
    assert main(["circle-test", "--truth", truth_file, "--out", str(not_dir)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()
