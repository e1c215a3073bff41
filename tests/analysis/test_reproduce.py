"""`cpm reproduce` on the default machine: files, figures and the key results, the
paper's signed γ, the centring diagnostics, the set-up variant and the 534 → 128 µm
argument, against the paper's equations and the first-order centring term."""

from __future__ import annotations

import contextlib
import io
import json
import re
from pathlib import Path

import numpy as np
import pytest

from analysis.reproduction.pipeline import OUTPUT_FILES, PAPER_AFTER_UM, PAPER_BEFORE_UM
from calibration.campaigns.measurements import BALLBAR_HEADER
from cpm_cli.main import main
from cpm_model.machines.builtin import (
    BALL_CENTER_MM,
    CIRCLE_RADIUS_MM,
    D0_MM,
    PAPER_BETA_DEG,
    PAPER_DQ_MM,
    default_truth,
)
from tests.helpers import analytic_radial_um, eta_of, paper_normals, reduced_circle_matrix


def _paper_forward_mm(params, d_mm) -> np.ndarray:
    eta = eta_of(params)
    normals = paper_normals(eta[4], eta[5], eta[2])
    rhs = (np.asarray(d_mm) + np.asarray(params.d0_mm)) * np.cos(eta[[0, 1, 3]])
    return np.linalg.solve(normals, rhs)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """(stdout, summary.json, folder) of a default `cpm reproduce`, run once for the module."""
    out = tmp_path_factory.mktemp("repro") / "report"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(["reproduce", "--out", str(out), "--verify-samples", "20"]) == 0
    return buffer.getvalue(), json.loads((out / "summary.json").read_text()), out


@pytest.fixture(scope="module")
def out_dir(default_run):
    return default_run[2]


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


def test_paper_column_prints_the_signed_gamma_and_its_magnitude(default_run):
    stdout, _, out = default_run
    rows = {line.split()[0]: line.split() for line in stdout.splitlines() if "[deg]" in line}
    assert rows["γ2"][2:4] == ["-0.001", "0.001"]
    assert rows["γ3"][2:4] == ["-0.006", "0.006"]
    assert rows["θz"][2] == "+0.113"  # θ: the signed value only
    md = (out / "report.md").read_text()
    assert "| γ2 [deg] | -0.001 | 0.001 |" in md


def test_default_pivot_has_no_centring_and_the_drop_is_bounded(default_run):
    _, summary, _ = default_run
    for name in ("before", "after"):
        assert summary["centring"][name]["centring_contribution_max_abs_um"] == 0.0
    assert summary["centring"]["placement"]["pivot"] == "controller"
    # the kinematic correction: the analytic before trace minus an after trace below 1 µm
    phi_rad = 2.0 * np.pi * np.arange(360) / 360
    exact_um, _ = analytic_radial_um(reduced_circle_matrix(), "XY", phi_rad, CIRCLE_RADIUS_MM)
    correction = summary["kinematic_correction_max_um"]
    after = summary["circle_xy_after"]["max_abs_radial_error_um"]
    assert abs(correction - np.max(np.abs(exact_um))) <= after + 1e-6
    before = summary["circle_xy_before"]["max_abs_radial_error_um"]
    assert before - after <= correction + 1e-9 < 534.0 - 128.0


def test_setup_variant_stays_in_range_and_identifies_the_located_ball(default_run):
    _, summary, _ = default_run
    sv = summary["setup_variant"]
    assert sv["max_abs_length_deviation_mm"] < sv["bar_range_mm"] == 1.0
    truth = default_truth()
    landing = _paper_forward_mm(truth, np.array(BALL_CENTER_MM) - np.array(D0_MM))
    np.testing.assert_allclose(sv["located_ball_mm"], landing, atol=1e-9)
    assert np.max(np.abs(sv["fit"]["dq_error_um"])) < 5.0
    assert sv["circle_xy_after"]["max_abs_radial_error_um"] < 1.0
    assert sv["circle_xy_before"]["centring_contribution_max_abs_um"] < 1e-6


def test_paper_ball_offset_is_where_the_nominal_controller_lands(default_run):
    _, summary, out = default_run
    truth = default_truth()
    landing = _paper_forward_mm(truth, np.array(BALL_CENTER_MM) - np.array(D0_MM))
    offset_um = (np.array(BALL_CENTER_MM) + PAPER_DQ_MM - landing) * 1e3
    pb = summary["paper_ball_pivot"]["before"]
    np.testing.assert_allclose(pb["in_plane_offset_um"], offset_um[:2], atol=1e-6)
    # first order: the centring term peaks at the in-plane offset
    assert pb["centring_contribution_max_abs_um"] == pytest.approx(
        np.hypot(*offset_um[:2]), rel=0.05
    )
    md = (out / "report.md").read_text()
    assert f"{np.hypot(*offset_um[:2]):.0f} µm off the ball" in md


def _leaves(obj, path=""):
    if isinstance(obj, dict):
        for key, value in obj.items():
            yield from _leaves(value, f"{path}.{key}")
    elif isinstance(obj, list):
        for k, value in enumerate(obj):
            yield from _leaves(value, f"{path}[{k}]")
    else:
        yield path, obj


def test_the_builtin_machine_gives_the_results_of_cpm_before_the_machine_object(default_run):
    """Every figure of summary.json equals what cpm wrote before the machine became one
    object (the data file), except the verification (20 samples here, 500 there), the
    fit's solver time and the new record of the machine."""
    recorded = json.loads(
        (Path(__file__).parent / "data" / "reproduce_builtin_summary_dd240e6.json").read_text()
    )
    before = dict(_leaves(recorded["summary"]))
    now = dict(_leaves(default_run[1]))
    assert now.pop(".machine.name") == "cpm-prototype" and now.pop(".machine.frame") == "base"
    compared = {k for k in before if not k.startswith(".verify.")}
    assert compared <= set(now), sorted(compared - set(now))
    for key in sorted(compared):
        if isinstance(before[key], float):
            # abs: figures that are zero but for rounding (e.g. an ISO centre offset of
            # 1e-12 µm) move by ~1e-11 with any change of the solvers' floating-point order
            assert now[key] == pytest.approx(before[key], rel=1e-9, abs=1e-9), key
        else:
            assert now[key] == before[key], key
    assert now[".verify.passed"] is True
