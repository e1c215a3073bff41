"""`cpm twist-study`: files, JSON contract, bad input.

The study runs on the error-model framework with the shipped twist.toml; the figures
themselves are checked against independent references in the framework's tests
(tests/cpm_model/test_axis_reference.py, test_compliance_reference.py).

The end-to-end study (several minutes on two cores) is marked `slow`: CI runs it with
`pytest -m slow`; the default run deselects it.
"""

from __future__ import annotations

import json

import pytest

from cpm_cli.main import main
from cpm_model.error_model import example_error_model_path

ERROR_MODELS = example_error_model_path("twist").parent  # the error models cpm ships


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
