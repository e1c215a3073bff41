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
    "BALLBAR_HEADER": "campaigns.measurements",
    "BallbarFit": "ballbar_fits.fit",
    "BallbarMeasurements": "campaigns.measurements",
    "BallbarPattern": "campaigns.simulation",
    "BallbarProblem": "ballbar_fits.problem",
    "FIT_NAMES": "ballbar_fits.problem",
    "Identifiability": "statistics.identifiability",
    "LimbFit": "position_fits.fit",
    "MonteCarloResult": "uncertainty.montecarlo",
    "POSITION_HEADER": "campaigns.measurements",
    "PositionFit": "position_fits.fit",
    "PositionMeasurements": "campaigns.measurements",
    "TrackerFit": "position_fits.tracker",
    "ballbar_lengths_mm": "campaigns.simulation",
    "ballbar_pattern": "campaigns.simulation",
    "ballbar_report": "reports.fit_report",
    "build_ballbar_problem": "ballbar_fits.problem",
    "fit_ballbar": "ballbar_fits.fit",
    "fit_position": "position_fits.fit",
    "fit_tracker_position": "position_fits.tracker",
    "format_summary": "reports.fit_report",
    "gauss_newton": "ballbar_fits._gauss_newton",
    "gauss_newton_campaign": "ballbar_fits._gauss_newton",
    "limb_closed_form": "position_fits.fit",
    "limb_least_squares": "position_fits.fit",
    "linearised_statistics": "statistics.identifiability",
    "monte_carlo_ballbar": "uncertainty.montecarlo",
    "observability_indices": "statistics.identifiability",
    "position_report": "reports.fit_report",
    "positions_mm": "campaigns.simulation",
    "read_ballbar_csv": "campaigns.measurements",
    "read_position_csv": "campaigns.measurements",
    "simulate_ballbar": "campaigns.simulation",
    "simulate_position": "campaigns.simulation",
    "tracker_report": "reports.tracker_report",
    "write_ballbar_csv": "campaigns.measurements",
    "write_position_csv": "campaigns.measurements",
}
"""Public name → the submodule that defines it."""


__getattr__, __dir__ = lazy_exports(__name__, _SOURCES)
