"""The package's public API: an explicit, sorted __all__ that resolves."""

from __future__ import annotations

import importlib

import calibration

MODULES = (
    "ballbar",
    "ballbar_problem",
    "identifiability",
    "measurements",
    "montecarlo",
    "position",
    "report",
    "simulate",
)


def test_package_all_is_sorted_and_resolves():
    assert list(calibration.__all__) == sorted(calibration.__all__)
    for name in calibration.__all__:
        assert getattr(calibration, name) is not None


def test_package_api_is_pinned():
    assert calibration.__all__ == [
        "BALLBAR_HEADER",
        "BallbarFit",
        "BallbarMeasurements",
        "BallbarPattern",
        "BallbarProblem",
        "FIT_NAMES",
        "Identifiability",
        "LimbFit",
        "MonteCarloResult",
        "POSITION_HEADER",
        "PositionFit",
        "PositionMeasurements",
        "ballbar_lengths_mm",
        "ballbar_pattern",
        "ballbar_report",
        "build_ballbar_problem",
        "fit_ballbar",
        "fit_position",
        "format_summary",
        "gauss_newton",
        "limb_closed_form",
        "limb_least_squares",
        "linearised_statistics",
        "monte_carlo_ballbar",
        "observability_indices",
        "position_report",
        "positions_mm",
        "read_ballbar_csv",
        "read_position_csv",
        "simulate_ballbar",
        "simulate_position",
        "write_ballbar_csv",
        "write_position_csv",
    ]


def test_every_module_has_a_sorted_all():
    for name in MODULES:
        module = importlib.import_module(f"calibration.{name}")
        assert list(module.__all__) == sorted(module.__all__), name
        for item in module.__all__:
            assert hasattr(module, item), (name, item)
