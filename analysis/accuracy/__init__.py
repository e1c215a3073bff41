"""analysis.accuracy: Accuracy of a calibrated machine: workspace error maps, the error budget
of a campaign and the coverage of its uncertainty.
"""

from __future__ import annotations

__all__: list[str] = []
