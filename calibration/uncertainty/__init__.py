"""calibration.uncertainty: Uncertainty of a calibration: identifiability, Monte Carlo check,
cross-validation, the GUM budget.
"""

from __future__ import annotations

__all__: list[str] = []
