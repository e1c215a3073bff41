"""calibration.campaigns: Measurement campaigns: the CSV files and their optional columns, the
instrument and its set-up, simulated campaigns, thermal correction of the readings, campaigns
run by a controller (program, log merge) and instrument imports, checks before a fit.
"""

from __future__ import annotations

__all__: list[str] = []
