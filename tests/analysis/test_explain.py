"""The search for set-up, centring and non-kinematic errors behind 534 → 128 µm."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.reproduction.explain import SCENARIOS, explanation_search, required_offsets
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


@pytest.fixture(scope="module")
def offsets():
    return required_offsets(BUILTIN, step_um=1.0)


def test_required_offsets_obey_the_triangle_bound(offsets):
    """A pivot offset |e| reads between |e| − K and |e| + K + |e|²/R, K the kinematic part."""
    out = offsets
    k = out["before_centred_um"]
    need = out["offset_for_534_before_um"]
    assert 534 - k - 1.0 <= need <= 534 + k + 1.0
    assert out["offset_for_128_after_um"] == pytest.approx(128, abs=out["after_centred_um"] + 1.5)
    assert np.isclose(out["paper_ball_in_plane_offset_um"], 832.1, atol=0.1)


def test_centring_offsets_alone_reproduce_both_figures(offsets):
    """At the required offsets the test reads the paper's figures (first reaching, 1 µm steps)."""
    assert 534.0 <= offsets["before_at_offset_um"] <= 534.0 + 2.0
    assert 128.0 <= offsets["after_at_offset_um"] <= 128.0 + 2.0


def test_paragraph_states_the_computed_numbers_as_a_search_result(search, offsets):
    from analysis.reproduction.explain import explanation_paragraph

    text = explanation_paragraph(search, offsets)
    n = len(search.rows)
    assert f"found {len(search.reproducing)} of {n} that reproduce both figures" in text
    assert "finite grid" in text and "excludes nothing" in text
    need_b = f"{offsets['offset_for_534_before_um']:.0f} µm in the plane before"
    need_a = f"{offsets['offset_for_128_after_um']:.0f} µm after reads"
    assert "Centring alone suffices" in text and need_b in text and need_a in text
    reads = f"{offsets['before_at_offset_um']:.0f} µm and {offsets['after_at_offset_um']:.0f} µm"
    assert reads + " about the pivot" in text
    assert "does not report enough to decide" in text
    assert f"{offsets['paper_ball_in_plane_offset_um']:.0f} µm off-centre" in text


def test_paragraph_does_not_claim_sufficiency_when_the_offsets_miss(search, offsets):
    from analysis.reproduction.explain import explanation_paragraph

    missed = dict(offsets, before_at_offset_um=0.5 * offsets["before_at_offset_um"])
    assert "Centring alone suffices" not in explanation_paragraph(search, missed)
