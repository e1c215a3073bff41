"""`cpm fk` / `cpm ik`: JSON output against the models' equations; exit codes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.kinematics.params import reduced_normals
from cpm_model.machines.builtin import D0_MM, default_truth
from cpm_model.machines.param_files import save_params
from tests.refusals import one_error_line


@pytest.fixture
def truth_file(tmp_path):
    return str(save_params(default_truth(), tmp_path / "truth.json"))


def test_fk_solves_the_plane_equations(truth_file, capsys):
    assert main(["fk", "--params", truth_file, "10", "20", "30"]) == 0
    p = np.array(json.loads(capsys.readouterr().out)["p_mm"])
    truth = default_truth()
    rhs = (np.array([10.0, 20.0, 30.0]) + np.array(D0_MM)) * np.cos(truth.gamma_rad)
    np.testing.assert_allclose(reduced_normals(truth.theta_rad) @ p, rhs, atol=1e-10)


def test_ik_inverts_fk(truth_file, capsys):
    main(["fk", "--params", truth_file, "100", "-5", "250"])
    p = json.loads(capsys.readouterr().out)["p_mm"]
    assert main(["ik", "--params", truth_file, *map(str, p)]) == 0
    d = json.loads(capsys.readouterr().out)["d_mm"]
    np.testing.assert_allclose(d, [100, -5, 250], atol=1e-10)


BAD_PARAMETER_FILES = [
    ("[1, 2]", "JSON object"),
    ('{"model": "reduced", "theta_deg": [0, 0, 0]}', "json: gamma_deg"),
    ('{"model": "reduced", "gamma_deg": [0, "a", 0], "theta_deg": [0, 0, 0]}', "json: gamma_deg"),
    ('{"model": "serial"}', "json: model: expected"),
    ("not json", "not valid JSON"),
]
"""(file content, a fragment of the one-line error) of parameter files every command refuses."""


@pytest.mark.parametrize("content, fragment", BAD_PARAMETER_FILES)
def test_bad_parameter_file_exits_2_with_one_line(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.json"
    path.write_text(content)
    assert main(["fk", "--params", str(path), "1", "2", "3"]) == 2
    one_error_line(capsys, fragment, str(path))


def test_bad_numbers_exit_2(truth_file, capsys):
    assert main(["fk", "--params", truth_file, "1", "x", "3"]) == 2
    assert "invalid float" in capsys.readouterr().err
    assert main(["ik", "--params", truth_file, "1", "nan", "3"]) == 2
    assert "finite" in capsys.readouterr().err
