"""`cpm campaign program`: the G-code that visits a plan's poses.

Ground truth: the plan's own readings (written by `cpm plan`), the paper's inverse
kinematics written out here (eq. 1 for the nominal controller, eq. 7 with the
normals of section 4.2 for a calibrated reduced one), and the machine's strokes
read from its fields. The program is read back by a small rs274ngc parser below
that shares nothing with the writer.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from calibration.campaigns.measurements import PositionMeasurements
from calibration.campaigns.program import (
    ProgramSpec,
    approach_direction,
    campaign_program,
)
from cpm_cli.main import main
from cpm_model.core.exceptions import InputError
from cpm_model.machines.param_files import save_params
from tests.helpers import BUILTIN, paper_normals, random_reduced
from tests.refusals import one_error_line

_WORD = re.compile(r"([A-Z])\s*([+-]?[0-9.]+)")


def _parse(text: str) -> list[tuple]:
    """The program as events: ("move", xyz, feed), ("index", q), ("dwell", s), ("end",)."""
    events, feed = [], None
    for raw in text.splitlines():
        line = re.sub(r"\([^)]*\)", "", raw).split(";")[0].strip().upper()
        if not line:
            continue
        words = dict(_WORD.findall(line))
        if line.startswith("G1 "):
            feed = float(words["F"]) if "F" in words else feed
            events.append(("move", np.array([float(words[a]) for a in "XYZ"]), feed))
        elif line.startswith("M68"):
            assert words["E"] == "0", raw
            events.append(("index", float(words["Q"])))
        elif line.startswith("G4"):
            events.append(("dwell", float(words["P"])))
        elif line == "M2":
            events.append(("end",))
    return events


def _poses(events) -> list[dict]:
    """Per pose: its approach and pose points, index and dwell, checked to come in the
    order move, move, settling wait, index k, dwell, index 0."""
    from calibration.campaigns.program import SETTLE_S

    assert events[0] == ("index", 0.0) and events[-1] == ("end",)
    body, out = events[1:-1], []
    assert len(body) % 6 == 0
    for k in range(len(body) // 6):
        a, p, w, q, g, z = body[6 * k : 6 * k + 6]
        assert a[0] == "move" and p[0] == "move" and g[0] == "dwell"
        assert w == ("dwell", SETTLE_S)  # before the index: the log never sees the way in
        assert q == ("index", float(k + 1)) and z == ("index", 0.0)
        out.append({"approach": a[1], "pose": p[1], "feed": p[2], "dwell": g[1]})
    return out


@pytest.fixture(scope="module")
def plan_csv(tmp_path_factory):
    folder = tmp_path_factory.mktemp("plan")
    path = folder / "poses.csv"
    assert (
        main(["plan", "ballbar", "--out", str(path), "--candidates", "200", "--starts", "1"]) == 0
    )
    return path


def _plan_readings(path) -> np.ndarray:
    rows = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    assert rows[0] == "d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm"
    return np.array([[float(v) for v in r.split(",")[:3]] for r in rows[1:]])


def _strokes_ok(d: np.ndarray) -> bool:
    return bool(np.all(d >= -1e-9) and np.all(d <= np.array(BUILTIN.strokes_mm) + 1e-9))


def test_nominal_program_commands_the_plan_readings(plan_csv, tmp_path, capsys):
    out = tmp_path / "campaign.ngc"
    argv = ["campaign", "program", "--poses", plan_csv, "--out", out, "--dwell-s", "3.5"]
    argv += ["--approach-mm", "0.75", "--approach-dir=-z", "--feed-mm-min", "600"]
    assert main([str(a) for a in argv]) == 0
    assert "32 poses" in capsys.readouterr().out
    readings = _plan_readings(plan_csv)
    poses = _poses(_parse(out.read_text()))
    assert len(poses) == len(readings) == 32
    d0 = np.array(BUILTIN.d0_mm)
    for pose, d in zip(poses, readings, strict=True):
        np.testing.assert_allclose(pose["pose"] - d0, d, rtol=0, atol=1e-6)  # eq. 1
        np.testing.assert_allclose(pose["pose"] - pose["approach"], [0, 0, -0.75], atol=1e-6)
        assert pose["dwell"] == 3.5 and pose["feed"] == 600.0
        assert _strokes_ok(pose["approach"] - d0)


def test_calibrated_program_commands_the_plan_readings(plan_csv, tmp_path, rng):
    params = random_reduced(rng, angle_deg=0.3, dq_mm=1.0)
    fit = save_params(params, tmp_path / "fit.json")
    out = tmp_path / "campaign.ngc"
    argv = ["campaign", "program", "--poses", plan_csv, "--out", out, "--params", fit]
    argv += ["--approach-mm", "0.9", "--approach-dir", "1,1,0"]
    assert main([str(a) for a in argv]) == 0
    text = out.read_text()
    assert "world frame: reduced" in text
    g, t = params.gamma_rad, params.theta_rad
    normals = paper_normals(t[0], t[1], t[2])

    def inverse(p):  # eq. 7 with n_i = 0 and the normals of section 4.2
        return normals @ p / np.cos(g) - params.d0_mm

    u = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0)
    for pose, d in zip(_poses(_parse(text)), _plan_readings(plan_csv), strict=True):
        np.testing.assert_allclose(inverse(pose["pose"]), d, rtol=0, atol=1e-6)
        np.testing.assert_allclose(pose["pose"] - pose["approach"], 0.9 * u, atol=1e-6)
        assert _strokes_ok(inverse(pose["approach"]))


def test_calibrated_program_without_a_parameter_file_name(rng):
    # campaign_program(params=...) without params_source ended in a TypeError
    params = random_reduced(rng, angle_deg=0.3, dq_mm=1.0)
    d = np.array([[100.0, 100.0, 100.0], [150.0, 120.0, 110.0], [120.0, 140.0, 150.0]])
    poses = PositionMeasurements(d_mm=d, p_mm=d + BUILTIN.d0_mm)
    spec = ProgramSpec(dwell_s=1.0, approach_mm=0.5, approach_dir=[0, 0, 1], feed_mm_min=500)
    program = campaign_program(poses, BUILTIN, spec, params=params)
    assert "calibrated reduced kinematics of parameters given in code" in program.text
    g, t = params.gamma_rad, params.theta_rad
    normals = paper_normals(t[0], t[1], t[2])
    for pose, dk in zip(_poses(_parse(program.text)), d, strict=True):  # eq. 7, n_i = 0
        np.testing.assert_allclose(normals @ pose["pose"] / np.cos(g) - params.d0_mm, dk, atol=1e-6)


def test_an_approach_outside_the_strokes_is_refused_with_its_pose():
    top = BUILTIN.strokes_mm[2]
    d = np.array([[100.0, 100.0, 100.0], [150.0, 120.0, 110.0], [120.0, 140.0, top - 0.2]])
    poses = PositionMeasurements(d_mm=d, p_mm=d + BUILTIN.d0_mm)
    spec = ProgramSpec(dwell_s=1.0, approach_mm=0.5, approach_dir=[0, 0, -1], feed_mm_min=500)
    with pytest.raises(InputError, match=r"plan\.csv: pose 3: its approach point .* d3 = "):
        campaign_program(poses, BUILTIN, spec, source="plan.csv")
    # the same pose approached from above the other way fits
    spec_up = ProgramSpec(dwell_s=1.0, approach_mm=0.5, approach_dir=[0, 0, 1], feed_mm_min=500)
    assert campaign_program(poses, BUILTIN, spec_up).n_poses == 3


def test_cli_refusals_are_one_line_and_write_nothing(plan_csv, tmp_path, capsys):
    out = tmp_path / "c.ngc"
    base = ["campaign", "program", "--poses", str(plan_csv), "--out", str(out)]
    assert main([*base, "--approach-mm", "200"]) == 2
    one_error_line(capsys, "poses.csv: pose ", "approach point", "outside the stroke")
    assert main([*base, "--approach-dir", "w"]) == 2
    one_error_line(capsys, "approach direction", "'w'")
    assert main([*base, "--dwell-s", "0"]) == 2
    one_error_line(capsys, "--dwell-s")
    shifted = tmp_path / "other.csv"  # a plan for another d0: x differs from d1 + d0_1
    lines = plan_csv.read_text().splitlines()
    row = lines[4].split(",")
    row[3] = repr(float(row[3]) + 2.0)
    shifted.write_text("\n".join([*lines[:4], ",".join(row), *lines[5:]]) + "\n")
    assert main(["campaign", "program", "--poses", str(shifted), "--out", str(out)]) == 2
    one_error_line(capsys, "other.csv: pose 3", "differ from d + d0")
    assert not out.exists()


@pytest.mark.parametrize(
    ("text", "expected"),
    [("-z", [0, 0, -1]), ("+X", [1, 0, 0]), ("y", [0, 1, 0]), ("0,3,-4", [0, 0.6, -0.8])],
)
def test_approach_direction(text, expected):
    np.testing.assert_allclose(approach_direction(text), expected, atol=1e-15)


def test_program_of_a_machine_file_records_it(tmp_path, capsys):
    from cpm_model.machines.machine_file import example_machine_path, load_machine

    path = example_machine_path("long_strokes")
    machine = load_machine(path)
    plan = tmp_path / "poses.csv"
    argv = ["plan", "ballbar", "--out", plan, "--candidates", "200", "--starts", "1"]
    assert main([str(a) for a in [*argv, "--machine", path]]) == 0
    out = tmp_path / "c.ngc"
    argv = ["campaign", "program", "--poses", plan, "--out", out, "--machine", path]
    assert main([str(a) for a in argv]) == 0
    text = out.read_text()
    assert f"fingerprint {machine.fingerprint()}" in text
    d0 = np.array(machine.d0_mm)
    strokes = np.array(machine.strokes_mm)
    for pose, d in zip(_poses(_parse(text)), _plan_readings(plan), strict=True):
        np.testing.assert_allclose(pose["pose"] - d0, d, rtol=0, atol=1e-6)
        assert np.all(pose["approach"] - d0 >= 0) and np.all(pose["approach"] - d0 <= strokes)
    # the built-in machine's plan is not this machine's
    capsys.readouterr()
    other = tmp_path / "builtin.csv"
    assert (
        main(["plan", "ballbar", "--out", str(other), "--candidates", "200", "--starts", "1"]) == 0
    )
    capsys.readouterr()
    argv = ["campaign", "program", "--poses", other, "--out", tmp_path / "x.ngc", "--machine", path]
    assert main([str(a) for a in argv]) == 2
    one_error_line(capsys, "builtin.csv")
