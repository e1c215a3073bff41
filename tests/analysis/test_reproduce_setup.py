"""`cpm reproduce`: the paper's signed γ, the centring diagnostics, the set-up variant and
the 534 → 128 µm argument, against the paper's equations and the first-order centring term."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
import pytest

from analysis.explain import (
    BACKLASH_GRID_UM,
    METRICS,
    PERIODIC_GRID_UM,
    SCENARIOS,
    SERVO_GRID_UM,
)
from cpm_cli.main import main
from cpm_model.machine import BALL_CENTER_MM, CIRCLE_RADIUS_MM, D0_MM, PAPER_DQ_MM, default_truth
from tests.helpers import analytic_radial_um, eta_of, paper_normals, reduced_circle_matrix


def _paper_forward_mm(params, d_mm) -> np.ndarray:
    eta = eta_of(params)
    normals = paper_normals(eta[4], eta[5], eta[2])
    rhs = (np.asarray(d_mm) + np.asarray(params.d0_mm)) * np.cos(eta[[0, 1, 3]])
    return np.linalg.solve(normals, rhs)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """(stdout, summary.json, folder) of a default `cpm reproduce`."""
    out = tmp_path_factory.mktemp("repro") / "r"
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        assert main(["reproduce", "--out", str(out), "--verify-samples", "20"]) == 0
    return buffer.getvalue(), json.loads((out / "summary.json").read_text()), out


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


def test_pivot_offset_shows_in_both_tests(tmp_path, capsys):
    out = tmp_path / "r"
    argv = ["reproduce", "--out", str(out), "--verify-samples", "20"]
    assert main([*argv, "--pivot-offset-um", "0,25,0"]) == 0
    assert "centring before (pivot controller): contribution max 25.0 um" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    for name in ("before", "after"):
        c = summary["centring"][name]
        np.testing.assert_allclose(c["in_plane_offset_um"], [0.0, 25.0], atol=1e-6)
        assert c["centring_contribution_max_abs_um"] == pytest.approx(25.0, abs=0.1)


@pytest.mark.slow
def test_explain_adds_the_search_to_the_report(tmp_path):
    out = tmp_path / "r"
    argv = ["reproduce", "--out", str(out), "--verify-samples", "20", "--explain"]
    assert main(argv) == 0
    search = json.loads((out / "summary.json").read_text())["explanation_search"]
    grid = len(SCENARIOS) * len(METRICS)
    grid *= len(BACKLASH_GRID_UM) * len(SERVO_GRID_UM) * len(PERIODIC_GRID_UM)
    assert search["summary"]["combinations"] == grid and len(search["best"]) == 10
    best = search["best"][0]
    # the reported miss is the larger relative miss of the two figures
    miss = max(abs(best["before_um"] / 534.0 - 1.0), abs(best["after_um"] / 128.0 - 1.0))
    assert best["worst_relative_miss"] == pytest.approx(miss, rel=1e-12)
    md = (out / "report.md").read_text()
    assert "### Search" in md and search["paragraph"] in md
