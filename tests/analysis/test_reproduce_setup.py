"""`cpm reproduce` with the ball-bar pivot off the controller's and with --explain: the
centring diagnostics in both tests and the explanation search."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpm_cli.main import main


@pytest.mark.slow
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
    from analysis.reproduction.explain import (
        BACKLASH_GRID_UM,
        METRICS,
        PERIODIC_GRID_UM,
        SCENARIOS,
        SERVO_GRID_UM,
    )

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
