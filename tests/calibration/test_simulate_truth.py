"""`cpm simulate truth`: the simulated true machine a user passes to --truth.

Ground truth: the paper's identified result of section 5 (PAPER_BETA_DEG and PAPER_DQ_MM,
read as numbers here), the machine file's own d0 (read with tomllib), the documented
uniform bounds of the random machines, and the closed-form affine circle trace of a
reduced truth under the nominal controller (tests.helpers).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.builtin import (
    PAPER_BETA_DEG,
    PAPER_DQ_MM,
    RANDOM_TRUTH_ANGLE_DEG,
    RANDOM_TRUTH_DQ_MM,
    default_truth,
    random_truth,
)
from cpm_model.machines.machine_file import load_example_machine
from cpm_model.machines.param_files import load_params
from cpm_model.machines.plausibility import params_findings
from tests.helpers import BUILTIN, analytic_radial_um, reduced_circle_matrix, tomllib
from tests.refusals import one_error_line


def _write(tmp_path, name, *extra) -> tuple[Path, str]:
    path = tmp_path / name
    assert main(["simulate", "truth", "--out", str(path), *map(str, extra)]) == 0
    return path, name


def _beta_deg(params: ReducedParams) -> np.ndarray:
    """β′ = [γ1, γ2, θz, γ3, θx, θy] [deg], in the paper's order."""
    g, t = np.degrees(params.gamma_rad), np.degrees(params.theta_rad)
    return np.array([g[0], g[1], t[2], g[2], t[0], t[1]])


def test_the_default_is_the_papers_result_and_drives_a_circle_test(tmp_path, capsys):
    path, _ = _write(tmp_path, "truth.json")
    truth = load_params(path, machine=BUILTIN)
    assert isinstance(truth, ReducedParams)
    np.testing.assert_allclose(_beta_deg(truth), PAPER_BETA_DEG, atol=1e-12)
    np.testing.assert_allclose(truth.dq_mm, PAPER_DQ_MM, atol=1e-12)
    assert truth.dl_mm == 0.0 and np.all(truth.scale == 1.0)
    reference = default_truth()
    for name in ("gamma_rad", "theta_rad", "d0_mm", "dq_mm", "scale"):
        np.testing.assert_allclose(getattr(truth, name), getattr(reference, name), atol=1e-15)
    assert "paper" in capsys.readouterr().out
    # the file is a --truth: the circle test's trace is the paper's affine trace
    out = tmp_path / "circle"
    assert main(["circle-test", "--truth", str(path), "--out", str(out), "--points", "90"]) == 0
    _, _, *rows = list(csv.reader((out / "trace.csv").open()))
    angle_rad = np.radians([float(r[0]) for r in rows])
    exact_um, _ = analytic_radial_um(reduced_circle_matrix(), "XY", angle_rad)
    np.testing.assert_allclose([float(r[2]) for r in rows], exact_um, atol=1e-3)


def test_a_seed_draws_a_reproducible_plausible_machine_in_the_documented_bounds(tmp_path):
    first = load_params(_write(tmp_path, "a.json", "--seed", 7)[0], machine=BUILTIN)
    again = load_params(_write(tmp_path, "b.json", "--seed", 7)[0], machine=BUILTIN)
    other = load_params(_write(tmp_path, "c.json", "--seed", 8)[0], machine=BUILTIN)
    for name in ("gamma_rad", "theta_rad", "dq_mm"):
        np.testing.assert_array_equal(getattr(first, name), getattr(again, name))
        assert np.all(getattr(first, name) != getattr(other, name))
    assert json.loads((tmp_path / "a.json").read_text())["report"]["seed"] == 7
    bound = np.radians(RANDOM_TRUTH_ANGLE_DEG)
    draws = [random_truth(seed, (225.0, 226.8, -680.0)) for seed in range(200)]
    angles = np.array([np.r_[t.gamma_rad, t.theta_rad] for t in draws])
    dq = np.array([t.dq_mm for t in draws])
    assert np.all(np.abs(angles) <= bound) and np.all(np.abs(dq) <= RANDOM_TRUTH_DQ_MM)
    # uniform: 1200 angles spread over the whole interval (mean 0, sd bound/sqrt 3)
    assert abs(angles.mean()) < 0.1 * bound
    assert angles.std() == pytest.approx(bound / np.sqrt(3), rel=0.1)
    assert dq.std() == pytest.approx(RANDOM_TRUTH_DQ_MM / np.sqrt(3), rel=0.1)
    assert all(t.dl_mm == 0.0 and np.all(t.scale == 1.0) for t in draws)
    assert all(not params_findings(t) for t in draws)  # nothing implausible


def test_a_machine_file_gives_its_d0_and_is_recorded(tmp_path):
    machine = load_example_machine("unequal_links")
    raw_d0 = tomllib.loads(Path(machine.source).read_text())["d0_mm"]
    for extra in ((), ("--seed", 3)):
        path, _ = _write(tmp_path, f"t{len(extra)}.json", "--machine", machine.source, *extra)
        truth = load_params(path, machine)
        np.testing.assert_array_equal(truth.d0_mm, raw_d0)
        assert json.loads(path.read_text())["machine"]["name"] == machine.name
    default = load_params(tmp_path / "t0.json", machine)
    np.testing.assert_allclose(_beta_deg(default), PAPER_BETA_DEG, atol=1e-12)


def test_an_existing_file_and_the_machine_file_are_never_overwritten(tmp_path, capsys):
    path, _ = _write(tmp_path, "truth.json")
    before = path.read_bytes()
    capsys.readouterr()
    assert main(["simulate", "truth", "--seed", "1", "--out", str(path)]) == 2
    one_error_line(capsys, str(path), "--force")
    assert path.read_bytes() == before
    assert main(["simulate", "truth", "--seed", "1", "--out", str(path), "--force"]) == 0
    assert path.read_bytes() != before
    machine = tmp_path / "m.toml"
    assert main(["machine", "init", "--out", str(machine)]) == 0
    text = machine.read_text()
    args = ["simulate", "truth", "--machine", str(machine), "--out", str(machine), "--force"]
    capsys.readouterr()
    assert main(args) == 2
    one_error_line(capsys, "input")
    assert machine.read_text() == text
    assert main(["simulate", "truth", "--seed", "-1", "--out", str(tmp_path / "x.json")]) == 2
    one_error_line(capsys, "--seed")
    assert not (tmp_path / "x.json").exists()
