"""`cpm reproduce` on the default machine: files, figures and the key results."""

from __future__ import annotations

import json
import re

import numpy as np
import pytest

from analysis.reproduce import OUTPUT_FILES, PAPER_AFTER_UM, PAPER_BEFORE_UM
from calibration.measurements import BALLBAR_HEADER
from cpm_cli.main import main
from cpm_model.machine import CIRCLE_RADIUS_MM, PAPER_BETA_DEG, PAPER_DQ_MM
from tests.helpers import analytic_radial_um, reduced_circle_matrix


@pytest.fixture(scope="module")
def out_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro") / "report"
    assert main(["reproduce", "--out", str(out), "--verify-samples", "100"]) == 0
    return out


def test_writes_its_listed_files_and_the_reports_link_every_figure(out_dir):
    names = {p.name for p in out_dir.iterdir()}
    assert names == set(OUTPUT_FILES)  # the listing the overwrite check relies on
    md = (out_dir / "report.md").read_text()
    html = (out_dir / "report.html").read_text()
    linked_md = set(re.findall(r"\]\(([^)]+)\)", md))
    linked_html = set(re.findall(r"(?:src|href)='([^']+)'", html))
    figures = {n for n in names if n.endswith(".png")}
    assert linked_md == linked_html == figures
    for png in figures:
        assert (out_dir / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"{PAPER_BEFORE_UM:.0f}" in md and f"{PAPER_AFTER_UM:.0f}" in md
    assert "<table>" in html
    header = (out_dir / "ballbar.csv").read_text().splitlines()[0]
    assert header == ",".join(BALLBAR_HEADER)
    for name in ("fit.json", "summary.json"):
        assert isinstance(json.loads((out_dir / name).read_text()), dict)


def test_identified_parameters_match_the_simulated_truth(out_dir):
    fit = json.loads((out_dir / "fit.json").read_text())
    theta = fit["theta_deg"]  # θx, θy, θz
    paper_theta = [PAPER_BETA_DEG[4], PAPER_BETA_DEG[5], PAPER_BETA_DEG[2]]
    np.testing.assert_allclose(theta, paper_theta, atol=0.002)
    np.testing.assert_allclose(fit["dq_mm"], PAPER_DQ_MM, atol=0.005)


def test_before_is_the_kinematic_prediction_and_after_is_below_1um(out_dir):
    summary = json.loads((out_dir / "summary.json").read_text())
    # the default truth under the nominal controller: the affine trace, in closed form
    phi_rad = 2.0 * np.pi * np.arange(360) / 360
    exact_um, _ = analytic_radial_um(reduced_circle_matrix(), "XY", phi_rad, CIRCLE_RADIUS_MM)
    before_um = summary["circle_xy_before"]["max_abs_radial_error_um"]
    assert before_um == pytest.approx(np.max(np.abs(exact_um)), abs=1e-6)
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
