"""The straightness-transfer summary: its figures follow the closed-chain response and
its sentence states them."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.error_studies.guide_transfer import (
    straightness_transfer,
    straightness_transfer_sentence,
)
from cpm_model.core.exceptions import InputError
from cpm_model.machines.machine_file import default_machine
from cpm_model.machines.stiffness import ChainStiffness


@pytest.fixture(scope="module")
def result():
    return straightness_transfer(default_machine(), ChainStiffness(5e4, "test"), grid=2)


def test_transfer_cases_and_their_bounds(result):
    assert result["grid_points"] == 8 and len(result["cases"]) == 6
    for c in result["cases"]:
        assert c["lateral_only_max_um_per_um"] < 1e-9  # absorbed by the revolute joints
        assert 0.0 < c["after_affine_max_um_per_um"] <= c["max_um_per_um"] + 1e-12
        assert max(c["max_per_axis_um_per_um"]) <= c["max_um_per_um"] + 1e-12
    budget = [(c["guide"], c["bow_along"]) for c in result["cases"] if c["budget_model_um_per_um"]]
    assert budget == [(1, "Y"), (2, "Z"), (3, "X")]


def test_uniform_bearing_value_does_not_matter(result):
    stiffer = straightness_transfer(default_machine(), ChainStiffness(5e6, "test"), grid=2)
    for a, b in zip(result["cases"], stiffer["cases"], strict=True):
        assert a["max_um_per_um"] == pytest.approx(b["max_um_per_um"], rel=1e-6)


def test_sentence_states_the_computed_figures(result):
    text = straightness_transfer_sentence(result)
    values = [c["max_um_per_um"] for c in result["cases"]]
    assert f"up to {min(values):.2g}–{max(values):.2g} µm" in text
    assert f"{result['grid_points']} readings" in text and "lateral offset alone" in text
    assert np.isfinite(values).all()


def test_bad_inputs():
    with pytest.raises(InputError, match="grid"):
        straightness_transfer(default_machine(), ChainStiffness(5e4, "t"), grid=1)
    with pytest.raises(InputError, match="machine"):
        straightness_transfer("default", ChainStiffness(5e4, "t"))
