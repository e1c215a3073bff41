"""calibration: measurement simulation and parameter identification of the CPM.

Ball-bar (eq. 15-17, IPOPT) and full-position (eq. 10-13, closed form / SVD; or in a
laser tracker's own frame, registration fitted) calibration, simulated campaigns,
measurement CSV files, identifiability reports and a Monte Carlo check of the
linearised uncertainty.

The names below load their submodule on first use (PEP 562), so importing
one submodule does not load the others.
"""

from __future__ import annotations

from cpm_model._lazy import lazy_exports

__all__ = [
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
    "TrackerFit",
    "ballbar_lengths_mm",
    "ballbar_pattern",
    "ballbar_report",
    "build_ballbar_problem",
    "fit_ballbar",
    "fit_position",
    "fit_tracker_position",
    "format_summary",
    "gauss_newton",
    "gauss_newton_campaign",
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
    "tracker_report",
    "write_ballbar_csv",
    "write_position_csv",
]

_SOURCES = {
    "BALLBAR_HEADER": "measurements",
    "BallbarFit": "ballbar",
    "BallbarMeasurements": "measurements",
    "BallbarPattern": "simulate",
    "BallbarProblem": "ballbar_problem",
    "FIT_NAMES": "ballbar_problem",
    "Identifiability": "identifiability",
    "LimbFit": "position",
    "MonteCarloResult": "montecarlo",
    "POSITION_HEADER": "measurements",
    "PositionFit": "position",
    "PositionMeasurements": "measurements",
    "TrackerFit": "tracker",
    "ballbar_lengths_mm": "simulate",
    "ballbar_pattern": "simulate",
    "ballbar_report": "report",
    "build_ballbar_problem": "ballbar_problem",
    "fit_ballbar": "ballbar",
    "fit_position": "position",
    "fit_tracker_position": "tracker",
    "format_summary": "report",
    "gauss_newton": "_gauss_newton",
    "gauss_newton_campaign": "_gauss_newton",
    "limb_closed_form": "position",
    "limb_least_squares": "position",
    "linearised_statistics": "identifiability",
    "monte_carlo_ballbar": "montecarlo",
    "observability_indices": "identifiability",
    "position_report": "report",
    "positions_mm": "simulate",
    "read_ballbar_csv": "measurements",
    "read_position_csv": "measurements",
    "simulate_ballbar": "simulate",
    "simulate_position": "simulate",
    "tracker_report": "tracker_report",
    "write_ballbar_csv": "measurements",
    "write_position_csv": "measurements",
}
"""Public name → the submodule that defines it."""


__getattr__, __dir__ = lazy_exports(__name__, _SOURCES)
