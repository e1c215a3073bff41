"""The built-in full-chain vs plane-model verification."""

from __future__ import annotations

import json

import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.verification.plane_vs_closed_loop import TOLERANCE_MM, VerifyReport, verify
from tests.helpers import BUILTIN


def test_verify_200_samples_meets_the_tolerance():
    report = verify(samples=200, strokes_mm=BUILTIN.strokes_mm, designs=BUILTIN.designs())
    assert isinstance(report, VerifyReport)
    assert report.samples == 200 and report.geometries == 10
    assert report.failures == 0 and report.mjcf_failures == 0
    assert report.max_position_error_mm <= TOLERANCE_MM == 1e-9
    assert report.mjcf_samples == 200
    assert report.mjcf_max_position_error_mm <= TOLERANCE_MM
    assert report.max_platform_rotation_rad <= 1e-12
    assert 1 <= report.max_iterations <= 50
    assert report.passed
    data = report.to_dict()
    assert json.loads(json.dumps(data)) == data
    assert {"samples", "max_position_error_mm", "elapsed_s", "mjcf_samples"} <= set(data)


def test_verify_partial_last_geometry_and_mjcf_subset():
    report = verify(
        samples=25,
        seed=3,
        poses_per_geometry=10,
        mjcf_every=4,
        strokes_mm=BUILTIN.strokes_mm,
        designs=BUILTIN.designs(),
    )
    assert report.samples == 25 and report.geometries == 3
    assert report.mjcf_samples == 7  # poses 0, 4, ..., 24
    assert report.passed


@pytest.mark.parametrize(
    "kwargs", [{"samples": 0}, {"poses_per_geometry": 0}, {"mjcf_every": -1}, {"samples": 2.5}]
)
def test_verify_rejects_bad_counts(kwargs):
    with pytest.raises(InputError):
        verify(**kwargs, strokes_mm=BUILTIN.strokes_mm, designs=BUILTIN.designs())


def test_cli_verify_json_has_the_contract_keys(capsys):
    from cpm_cli.main import main

    assert main(["verify", "--samples", "40", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    keys = {"samples", "max_position_error_mm", "max_platform_rotation_rad", "max_iterations"}
    assert keys | {"failures"} <= set(data)
    assert data["samples"] == 40 and data["failures"] == 0
    assert data["max_position_error_mm"] <= 1e-9


def test_cli_verify_fails_when_the_tolerance_is_not_met(capsys):
    from cpm_cli.main import main

    assert main(["verify", "--samples", "20", "--tolerance-mm", "1e-30"]) == 1
    assert "FAIL" in capsys.readouterr().out
    assert main(["verify", "--samples", "0"]) == 2
