"""calibration.statistics: Least-squares statistics shared by the fits and their reports:
linearised covariance, correlation, observability, Schur combinations.
"""

from __future__ import annotations

__all__: list[str] = []
