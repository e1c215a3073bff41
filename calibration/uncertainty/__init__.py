"""calibration.uncertainty: Uncertainty of a calibration: whether a campaign can identify the
parameters (checks before a fit), the Monte Carlo check, cross-validation, the GUM budget.
"""

from __future__ import annotations

__all__: list[str] = []
