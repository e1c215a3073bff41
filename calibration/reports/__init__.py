"""calibration.reports: Fit reports: the report object of FIT.json and its text summary, with
its thermal and tracker sections.
"""

from __future__ import annotations

__all__: list[str] = []
