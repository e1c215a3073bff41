"""`cpm machine ...` and `--machine FILE` on the commands, through the CLI.

Ground truth: the machine files' own keys (read with tomllib here, not through the
library), the simulated truths the campaigns are made from, and the run without
`--machine` for the embedded default.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from calibration.campaigns.instrument_setup import setup_truth
from cpm_cli.main import main
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.machine_file import default_machine, example_machine_path, load_machine
from tests.helpers import tomllib

MACHINES = example_machine_path("long_strokes").parent  # the example machines cpm ships
EXAMPLES = sorted(MACHINES.glob("*.toml"))
CORPUS = Path(__file__).resolve().parents[1] / "bad_inputs" / "corpus"


def _run(capsys, *argv) -> tuple[int, str, str]:
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line_error(err: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    return lines[0]


def test_example_machines_exist():
    assert len(EXAMPLES) >= 3


def test_init_check_show_round_trip(tmp_path, capsys):
    path = tmp_path / "m.toml"
    code, out, _ = _run(capsys, "machine", "init", "--out", path)
    assert code == 0 and str(path) in out
    assert load_machine(path) == default_machine()
    raw = tomllib.loads(path.read_text())
    assert raw["strokes_mm"] == [400.0, 400.0, 300.0]
    assert raw["d0_mm"] == [225.0, 226.8, -680.0]

    code, out, _ = _run(capsys, "machine", "check", path)
    assert code == 0 and "assembles over the whole stroke box" in out
    code, out, _ = _run(capsys, "machine", "check", path, "--json")
    report = json.loads(out)
    assert code == 0 and report["assembles"] is True and report["frame"] == "base"
    assert report["strokes_mm"] == raw["strokes_mm"]
    assert report["fingerprint"] == default_machine().fingerprint()

    code, out, _ = _run(capsys, "machine", "show", path)
    assert code == 0 and "cpm-prototype" in out and default_machine().fingerprint() in out

    before = path.read_bytes()
    code, _, err = _run(capsys, "machine", "init", "--out", path)
    assert code == 2 and str(path) in _one_line_error(err)
    assert path.read_bytes() == before
    assert _run(capsys, "machine", "init", "--out", path, "--force")[0] == 0


def test_check_refuses_an_unreachable_corner_naming_it(capsys):
    code, out, err = _run(capsys, "machine", "check", CORPUS / "machine_corner_unreachable.toml")
    line = _one_line_error(err)
    assert code == 2
    assert "limb[3]" in line and "d_mm = (400, 400, 0)" in line
    assert "DOES NOT ASSEMBLE" in out


@pytest.mark.parametrize(
    ("name", "key"),
    [
        ("machine_missing_key.toml", "limb[2]"),
        ("machine_not_unit_axis.toml", "axis"),
        ("machine_negative_stroke.toml", "strokes_mm"),
        ("machine_zero_link.toml", "link_lengths_mm"),
        ("machine_link_too_short.toml", "link_lengths_mm"),
    ],
)
def test_bad_machine_files_are_one_line_errors_naming_the_key(capsys, name, key):
    for argv in (("machine", "check"), ("machine", "show")):
        code, out, err = _run(capsys, *argv, CORPUS / name)
        line = _one_line_error(err)
        assert code == 2 and out == "" and name in line and key in line


def test_a_bad_machine_file_is_refused_by_a_command_before_writing(tmp_path, capsys):
    out = tmp_path / "bb.csv"
    code, _, err = _run(
        capsys,
        "simulate",
        "ballbar",
        "--machine",
        CORPUS / "machine_zero_link.toml",
        "--out",
        out,
    )
    assert code == 2 and "link_lengths_mm" in _one_line_error(err)
    assert not out.exists()


def test_draw_writes_a_png_and_refuses_a_reading_outside_the_strokes(tmp_path, capsys):
    png = tmp_path / "m.png"
    code, _, _ = _run(
        capsys,
        "machine",
        "draw",
        MACHINES / "long_strokes.toml",
        "--out",
        png,
        "--reading",
        "450,0,10",
    )
    assert code == 0 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, _, err = _run(
        capsys, "machine", "draw", MACHINES / "long_strokes.toml", "--out", tmp_path / "x.png",
        "--reading", "550,0,10",
    )  # fmt: skip
    assert code == 2 and "outside the stroke box" in _one_line_error(err)
    assert not (tmp_path / "x.png").exists()


def _numbers(summary: dict) -> dict:
    """summary.json without its timings."""
    return {k: v for k, v in summary.items() if k != "elapsed_s"}


def _without_times(obj):
    if isinstance(obj, dict):
        return {
            k: _without_times(v)
            for k, v in obj.items()
            if not (k.startswith("time") or k in ("seconds", "elapsed_s"))
        }
    if isinstance(obj, list):
        return [_without_times(v) for v in obj]
    return obj


@pytest.mark.slow  # two full `cpm reproduce` runs; CI runs it
def test_reproduce_with_the_initialised_machine_equals_the_default(tmp_path, capsys):
    machine = tmp_path / "m.toml"
    assert _run(capsys, "machine", "init", "--out", machine)[0] == 0
    a, b = tmp_path / "a", tmp_path / "b"
    code_a, out_a, _ = _run(capsys, "reproduce", "--out", a, "--verify-samples", "40")
    code_b, out_b, _ = _run(
        capsys, "reproduce", "--machine", machine, "--out", b, "--verify-samples", "40"
    )
    assert code_a == code_b == 0
    assert out_a.splitlines()[:-1] == out_b.splitlines()[:-1]  # the last line: the folder
    assert (a / "ballbar.csv").read_bytes() == (b / "ballbar.csv").read_bytes()
    fit_a, fit_b = (json.loads((d / "fit.json").read_text()) for d in (a, b))
    assert "machine" not in fit_a and "machine" not in fit_b
    assert _without_times(fit_a) == _without_times(fit_b)
    sum_a, sum_b = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    # the machine's record says where it was read: the built-in one, or the file
    assert (sum_a["machine"].pop("source"), sum_b["machine"].pop("source")) == (
        "<built-in default>",
        str(machine),
    )
    assert _numbers(sum_a) == _numbers(sum_b)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_urdf_joint_limits_are_the_machine_strokes(tmp_path, capsys, path):
    strokes_mm = tomllib.loads(path.read_text())["strokes_mm"]
    code, _, _ = _run(capsys, "urdf", "--machine", path, "--out", tmp_path)
    assert code == 0
    root = etree.parse(str(tmp_path / "cpm.urdf")).getroot()
    limits = [
        (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
        for j in root.iter("joint")
        if j.get("type") == "prismatic"
    ]
    expected = [(0.0, s / 1000.0) for s in strokes_mm]
    np.testing.assert_allclose(limits, expected, rtol=0, atol=1e-15)
    mjcf = etree.parse(str(tmp_path / "cpm.mjcf.xml")).getroot()
    slides = [j for j in mjcf.iter("joint") if j.get("type") == "slide"]
    ranges = [tuple(float(v) for v in j.get("range").split()) for j in slides]
    expected = [(0.0, s / 1000.0) for s in strokes_mm]
    np.testing.assert_allclose(ranges, expected, rtol=0, atol=1e-15)


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda p: p.stem)
def test_simulated_campaign_calibrates_back_to_its_truth(tmp_path, capsys, path):
    spec = load_machine(path)
    meas, fit = tmp_path / "bb.csv", tmp_path / "fit.json"
    code, _, err = _run(
        capsys, "simulate", "ballbar", "--machine", path, "--out", meas, "--seed", 3
    )
    assert code == 0, err
    first = meas.read_text().splitlines()[0]
    assert first.startswith("# machine: ") and spec.fingerprint() in first
    code, _, err = _run(capsys, "calibrate", "ballbar", meas, "--machine", path, "--out", fit)
    assert code == 0, err
    result = json.loads(fit.read_text())
    assert result["machine"] == {"name": spec.name, "fingerprint": spec.fingerprint()}
    assert result["d0_mm"] == list(spec.d0_mm)
    # what `simulate` used: the paper's errors on the machine's d̄0, the fixed ball located
    # with the nominal controller at the machine's pivot (--pivot setup)
    truth = setup_truth(replace(default_truth(), d0_mm=spec.d0_mm), None, spec.ballbar.pivot_mm)
    sigma = result["report"]["sigma"]
    theta_err = np.array(result["theta_deg"]) - np.degrees(truth.theta_rad)
    dq_err = np.array(result["dq_mm"]) - truth.dq_mm
    assert np.all(np.abs(theta_err) <= 3.0 * np.array(sigma["theta_deg"]))
    assert np.all(np.abs(dq_err) <= 3.0 * np.array(sigma["dq_mm"]))
    # the result is accepted for its machine, refused for the built-in one
    assert _run(capsys, "fk", "--params", fit, "--machine", path, "10", "10", "10")[0] == 0
    code, _, err = _run(capsys, "fk", "--params", fit, "10", "10", "10")
    line = _one_line_error(err)
    assert code == 2 and str(fit) in line and spec.name in line and "--machine" in line


def _long_campaign(tmp_path, capsys) -> Path:
    meas = tmp_path / "long.csv"
    path = MACHINES / "long_strokes.toml"
    assert _run(capsys, "simulate", "ballbar", "--machine", path, "--out", meas)[0] == 0
    d_mm = np.loadtxt(meas, delimiter=",", skiprows=2)[:, :3]
    assert np.any(d_mm > [400.0, 400.0, 300.0])  # outside the built-in strokes
    return meas


def test_a_long_stroke_campaign_is_refused_without_its_machine(tmp_path, capsys):
    meas = _long_campaign(tmp_path, capsys)
    out = tmp_path / "fit.json"
    code, _, err = _run(capsys, "calibrate", "ballbar", meas, "--out", out)
    line = _one_line_error(err)
    assert code == 2 and f"{meas}: line 1: machine" in line and "long-stroke-cpm" in line
    other = MACHINES / "flipped_elbow.toml"
    code, _, err = _run(capsys, "calibrate", "ballbar", meas, "--machine", other, "--out", out)
    line = _one_line_error(err)
    assert code == 2 and "flipped-elbow-cpm" in line and "long-stroke-cpm" in line
    assert not out.exists()


def test_a_campaign_without_a_record_is_checked_against_the_strokes(tmp_path, capsys):
    meas = _long_campaign(tmp_path, capsys)
    bare = tmp_path / "bare.csv"
    bare.write_text("\n".join(meas.read_text().splitlines()[1:]) + "\n")
    out = tmp_path / "fit.json"
    code, _, err = _run(capsys, "calibrate", "ballbar", bare, "--out", out)
    assert code == 2 and "outside the stroke [0, " in _one_line_error(err)
    path = MACHINES / "long_strokes.toml"
    code, _, err = _run(capsys, "calibrate", "ballbar", bare, "--machine", path, "--out", out)
    assert code == 0, err


def test_line_numbers_count_the_record_line(tmp_path, capsys):
    meas = _long_campaign(tmp_path, capsys)
    lines = meas.read_text().splitlines()
    lines[3] = "1,2,x,150"
    meas.write_text("\n".join(lines) + "\n")
    path = MACHINES / "long_strokes.toml"
    code, _, err = _run(
        capsys, "calibrate", "ballbar", meas, "--machine", path, "--out", tmp_path / "f.json"
    )
    assert code == 2 and "line 4: column d3_mm: 'x' is not a number" in _one_line_error(err)


def test_default_machine_outputs_carry_no_record(tmp_path, capsys):
    meas, fit = tmp_path / "bb.csv", tmp_path / "fit.json"
    assert _run(capsys, "simulate", "ballbar", "--out", meas)[0] == 0
    assert meas.read_text().splitlines()[0] == "d1_mm,d2_mm,d3_mm,length_mm"
    assert _run(capsys, "calibrate", "ballbar", meas, "--out", fit)[0] == 0
    assert "machine" not in json.loads(fit.read_text())
    # a file without a record is accepted for any machine
    other = MACHINES / "long_strokes.toml"
    assert _run(capsys, "fk", "--params", fit, "--machine", other, "1", "2", "3")[0] == 0


def test_fk_and_ik_check_the_machine_strokes(tmp_path, capsys):
    path = MACHINES / "long_strokes.toml"
    params = tmp_path / "nominal.json"
    params.write_text(
        json.dumps({"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0]})
    )
    code, out, _ = _run(capsys, "fk", "--params", params, "--machine", path, "450", "10", "10")
    spec = load_machine(path)
    assert code == 0
    # a missing d0_mm is the machine's d̄0: nominal p = d + d̄0
    assert json.loads(out)["p_mm"] == pytest.approx(np.add([450, 10, 10], spec.d0_mm).tolist())
    code, _, err = _run(capsys, "fk", "--params", params, "--machine", path, "550", "10", "10")
    assert code == 2 and "d1 = 550 mm, outside the stroke [0, 500] mm" in _one_line_error(err)
    code, _, err = _run(capsys, "ik", "--params", params, "--machine", path, "0", "0", "0")
    assert code == 2 and "outside the stroke [0, 500] mm" in _one_line_error(err)
    # without --machine: no range check, as before
    assert _run(capsys, "fk", "--params", params, "550", "10", "10")[0] == 0


def test_linuxcnc_limits_are_the_machine_strokes(tmp_path, capsys):
    path = MACHINES / "long_strokes.toml"
    params = tmp_path / "nominal.json"
    params.write_text(
        json.dumps({"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0]})
    )
    out = tmp_path / "lc"
    assert _run(capsys, "codegen", "--target", "linuxcnc", "--params", params, "--machine", path,
                "--out", out)[0] == 0  # fmt: skip
    ini = next(out.glob("*.ini")).read_text()
    joints = [block.split("\n[")[0] for block in ini.split("[JOINT_")[1:]]
    strokes = load_machine(path).strokes_mm
    assert len(joints) == 3
    for block, stroke in zip(joints, strokes, strict=True):
        values = dict(line.split(" = ", 1) for line in block.splitlines() if " = " in line)
        assert float(values["MIN_LIMIT"]) == 0.0
        assert float(values["MAX_LIMIT"]) == pytest.approx(stroke)
