"""`cpm reproduce` on the default machine: files, figures and the key results."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.machine import PAPER_BETA_DEG, PAPER_DQ_MM


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "report"
    assert main(["reproduce", "--out", str(out), "--verify-samples", "100"]) == 0
    return out


def test_writes_the_report_and_figures(out_dir):
    names = sorted(p.name for p in out_dir.iterdir())
    assert names == [
        "ballbar.csv",
        "fit.json",
        "polar_after.png",
        "polar_before.png",
        "report.html",
        "report.md",
        "summary.json",
        "workspace_error.png",
    ]
    for png in ("polar_before.png", "polar_after.png", "workspace_error.png"):
        assert (out_dir / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (out_dir / "report.md").read_text()
    assert "534" in md and "128" in md and "polar_before.png" in md
    assert "<table>" in (out_dir / "report.html").read_text()


def test_identified_parameters_match_the_simulated_truth(out_dir):
    fit = json.loads((out_dir / "fit.json").read_text())
    theta = fit["theta_deg"]  # θx, θy, θz
    paper_theta = [PAPER_BETA_DEG[4], PAPER_BETA_DEG[5], PAPER_BETA_DEG[2]]
    np.testing.assert_allclose(theta, paper_theta, atol=0.002)
    np.testing.assert_allclose(fit["dq_mm"], PAPER_DQ_MM, atol=0.005)


def test_before_is_the_kinematic_prediction_and_after_is_below_1um(out_dir):
    summary = json.loads((out_dir / "summary.json").read_text())
    # DESIGN.md §6 item 9: 148.6 µm predicted for the default truth (XY, R = 150 mm).
    assert summary["circle_xy_before"]["max_abs_radial_error_um"] == pytest.approx(148.6, abs=0.1)
    assert summary["circle_xy_after"]["max_abs_radial_error_um"] <= 1.0
    assert summary["verify"]["passed"]
    workspace = summary["workspace_max_error_um"]
    assert workspace["after"] <= 1.0 < 100.0 < workspace["before"]
    assert 0.0 < workspace["predicted_sigma_after"] < 5.0


def test_refuses_to_overwrite(out_dir, capsys):
    before = (out_dir / "report.md").read_text()
    assert main(["reproduce", "--out", str(out_dir), "--verify-samples", "10"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (out_dir / "report.md").read_text() == before
