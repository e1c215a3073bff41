"""calibration.campaigns: Measurement campaigns: the CSV files and their optional columns, the
ball-bar instrument and its set-up, simulated campaigns, thermal correction of the readings,
campaigns run by a controller (program, log merge), instrument imports, fast checks of large
campaigns.
"""

from __future__ import annotations

__all__: list[str] = []
