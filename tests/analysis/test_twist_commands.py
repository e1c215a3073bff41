"""`cpm twist-study`: files, JSON contract, bad input.

The study runs on the error-model framework with the shipped twist.toml; the figures
themselves are checked against independent references in the framework's tests
(tests/cpm_model/test_axis_reference.py, test_compliance_reference.py).

The end-to-end study (several minutes on two cores) is marked `slow`: CI runs it with
`pytest -m slow`; the default run deselects it. On another machine
(cpm_model/machines/long_strokes.toml) the ground truth is the machine file itself, read
here with tomllib: its strokes, ball-bar pivot, bar lengths, poses and accuracy, and the
twists the campaign was simulated with.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.joint_errors.model import example_error_model_path
from cpm_model.machines.machine_file import example_machine_path, load_machine
from tests.helpers import tomllib

ERROR_MODELS = example_error_model_path("twist").parent  # the error models cpm ships
LONG = example_machine_path("long_strokes")
TWIST_FRACTIONS = (0.6, -1.0, 0.8, 0.4, -0.6, 1.0)  # the study's twist pattern × T


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("twist")
    assert main(["twist-study", "--quick", "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_files_and_contract(study_dir):
    names = {p.name for p in study_dir.iterdir()}
    assert {"twist.json", "twist.md", "twist_sweep.png", "twist_map.png"} <= names
    assert not any(n.endswith(".tmp") for n in names)
    data = json.loads((study_dir / "twist.json").read_text())
    assert data["zero_twist"]["max_position_error_mm"] < 1e-9
    sweep = [r for r in data["sweep"] if r["twist_deg"] > 0]
    assert len(sweep) >= 4
    for key in (
        "rigid_closure_residual_mm",
        "compliant_max_position_error_mm",
        "max_joint_torque_Nm",
    ):
        values = [r[key] for r in sweep]
        assert all(v > 0 for v in values) and values == sorted(values)
    tilt = [r for r in data["tilt"]["sweep"] if r["twist_deg"] > 0]
    values = [r["rigid_closure_residual_mm"] for r in tilt]
    assert len(tilt) >= 4 and all(v > 0 for v in values) and values == sorted(values)
    assert data["error_model"]["axis_reference"] == "previous"
    assert data["observability"]["fit_variables"][:2] == ["s1", "s2"]
    poses = data["sensitivity"]["stress_free_pose"]["twist"]
    assert poses["box_centre"]["stress_free_mm"] == [200.0, 200.0, 150.0]
    assert data["stiffness"]["bearings_only"]["bearing_source"]
    assert (study_dir / "twist_sweep.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (study_dir / "twist.md").read_text()
    assert "Conclusions" in text and "In-plane tilt" in text


@pytest.mark.slow
def test_refuses_its_own_output_without_force(study_dir, capsys):
    before = {p.name: p.read_bytes() for p in study_dir.iterdir()}
    assert main(["twist-study", "--quick", "--out", str(study_dir)]) == 2
    assert "exists" in capsys.readouterr().err
    assert {p.name: p.read_bytes() for p in study_dir.iterdir()} == before


@pytest.mark.parametrize("name", ["twist.json", "twist.md"])
def test_refuses_an_existing_output_before_the_study(tmp_path, capsys, name):
    (tmp_path / name).write_text("keep\n")
    assert main(["twist-study", "--quick", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "exists" in err and name in err
    assert [p.name for p in tmp_path.iterdir()] == [name]
    assert (tmp_path / name).read_text() == "keep\n"


@pytest.mark.parametrize(
    "args",
    [
        ["--stiffness", "-1"],
        ["--max-twist-deg", "-0.01"],
        ["--max-twist-deg", "5"],
        ["--errors", str(ERROR_MODELS / "revolute_parallelism.toml")],  # no [stiffness]
        ["--errors", "no_such_model.toml"],
    ],
)
def test_bad_input_exit_2(tmp_path, capsys, args):
    assert main(["twist-study", *args, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error" in err
    assert not (tmp_path / "x").exists()


@pytest.fixture(scope="module")
def long_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("twist_long")
    assert main(["twist-study", "--quick", "--machine", str(LONG), "--out", str(out)]) == 0
    return out


@pytest.mark.slow
def test_study_on_another_machine_is_that_machines(long_dir):
    """twist-study --machine: the grid, the campaign and the instrument are the machine
    file's, and the calibration with twist recovers the simulated twists within σ."""
    spec = tomllib.loads(LONG.read_text())
    strokes = np.array(spec["strokes_mm"])
    bb = spec["ballbar"]
    data = json.loads((long_dir / "twist.json").read_text())
    assert data["machine"]["name"] == spec["name"]
    assert data["machine"]["fingerprint"] == load_machine(LONG).fingerprint()
    assert data["machine"]["strokes_mm"] == spec["strokes_mm"]
    poses = data["sensitivity"]["stress_free_pose"]["twist"]
    assert poses["far_corner"]["stress_free_mm"] == spec["strokes_mm"]
    assert poses["box_centre"]["stress_free_mm"] == (strokes / 2).tolist()
    assert data["zero_twist"]["max_position_error_mm"] < 1e-9
    obs = data["observability"]
    assert obs["poses"] == bb["poses"] and obs["noise_um"] == bb["accuracy_um"]
    cal = data["calibration_with_twist"]
    assert cal["noise_um"] == bb["accuracy_um"]
    campaign = cal["campaigns"][0]
    assert campaign["poses"] == bb["poses"]
    # readings: upper hemispheres of radius <= the longest bar about the pivot, d = p - d0,
    # inside this machine's strokes and beyond the built-in 400 mm X stroke
    lo, hi = np.array(campaign["readings_min_mm"]), np.array(campaign["readings_max_mm"])
    centre = np.array(bb["pivot_mm"]) - np.array(spec["d0_mm"])
    reach = max(bb["lengths_mm"])
    assert np.all(lo >= 0.0) and np.all(hi <= strokes)
    assert np.all(lo >= centre - [reach, reach, 0.0]) and np.all(hi <= centre + reach)
    assert hi[0] > 400.0
    true_deg = 0.05 * np.array(TWIST_FRACTIONS)  # --max-twist-deg default
    np.testing.assert_allclose(campaign["twist_true_deg"], true_deg, rtol=1e-12)
    z = (np.array(campaign["twist_fitted_deg"]) - true_deg) / campaign["twist_sigma_deg"]
    assert np.abs(z).max() < 4.0
    noise_sigma_um = bb["accuracy_um"] / np.sqrt(3.0)
    assert campaign["standard_rms_um"] > 5.0  # the twists are in the bars
    assert campaign["extended_rms_um"] < 1.15 * noise_sigma_um
    text = (long_dir / "twist.md").read_text()
    assert f"Machine: {spec['name']!r}" in text and data["machine"]["fingerprint"] in text
    assert "strokes 500 × 500 × 400 mm" in text and "[0, 500] × [0, 500] × [0, 400] mm" in text


def test_campaign_outside_the_strokes_names_the_keys(tmp_path, capsys):
    """A [ballbar] pivot whose hemispheres leave the strokes: exit 2 before the study."""
    text = LONG.read_text().replace(
        "pivot_mm = [510.0, 500.0, -560.0]", "pivot_mm = [510, 500, -400]"
    )
    assert "-400" in text
    path = tmp_path / "high_pivot.toml"
    path.write_text(text)
    code = main(["twist-study", "--quick", "--machine", str(path), "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "[ballbar] pivot_mm" in err and "outside the stroke [0, 400] mm" in err
    assert not (tmp_path / "o").exists()
