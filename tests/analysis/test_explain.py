"""The search for set-up, centring and non-kinematic errors behind 534 → 128 µm."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.explain import SCENARIOS, explanation_search, required_offsets
from tests.helpers import BUILTIN


@pytest.fixture(scope="module")
def search():
    return explanation_search(
        BUILTIN, backlash_um=(0.0, 20.0), servo_um=(0.0, 40.0), periodic_um=(0.0,)
    )


def _row(search, scenario, metric, b=0.0, e=0.0):
    (row,) = [
        r
        for r in search.rows
        if r["scenario"] == scenario
        and r["metric"] == metric
        and r["backlash_um"] == b
        and r["servo_mismatch_um"] == e
        and r["periodic_um"] == 0.0
    ]
    return row


def test_kinematics_alone_give_the_known_figures(search):
    centred = _row(search, "recentred", "about_pivot")
    assert centred["before_um"] == pytest.approx(148.6, abs=0.1)  # pure kinematics
    assert centred["after_um"] < 1.0  # calibrated with ±0.5 µm noise
    paper = _row(search, "paper_ball_q", "about_pivot")
    assert paper["before_um"] == pytest.approx(909, abs=1.0)


def test_errors_present_before_and_after_cannot_drop_more_than_the_kinematic_part(search):
    """Re-centred tests: before − after ≤ the kinematic correction (+ its residual)."""
    kinematic = _row(search, "recentred", "about_pivot")["before_um"]
    for row in search.rows:
        if row["scenario"] == "recentred" and row["metric"] != "bidirectional_G":
            assert row["drop_um"] <= kinematic + 1.0, row


def test_no_combination_of_the_grid_reproduces_the_paper(search):
    assert search.reproducing == ()
    assert len(search.rows) == len(SCENARIOS) * 3 * 4
    assert search.best(1)[0]["worst_relative_miss"] > search.tolerance


def test_required_offsets_obey_the_triangle_bound():
    """A pivot offset |e| reads between |e| − K and |e| + K + |e|²/R, K the kinematic part."""
    out = required_offsets(BUILTIN, step_um=1.0)
    k = out["before_centred_um"]
    need = out["offset_for_534_before_um"]
    assert 534 - k - 1.0 <= need <= 534 + k + 1.0
    assert out["offset_for_128_after_um"] == pytest.approx(128, abs=out["after_centred_um"] + 1.5)
    assert np.isclose(out["paper_ball_in_plane_offset_um"], 832.1, atol=0.1)


def test_paragraph_states_the_numbers(search):
    from analysis.explain import explanation_paragraph

    offsets = {
        "before_centred_um": 148.6,
        "after_centred_um": 0.15,
        "paper_ball_in_plane_offset_um": 832.1,
        "offset_for_534_before_um": 460.0,
        "offset_for_128_after_um": 130.0,
    }
    text = explanation_paragraph(search, offsets)
    assert "0 reproduce both figures" in text and "832 µm" in text and "460 µm" in text
