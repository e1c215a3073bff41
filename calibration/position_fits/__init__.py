"""calibration.position_fits: Full-position calibration: each limb's plane from measured
points, in the base frame or in a laser tracker's own frame.
"""

from __future__ import annotations

__all__: list[str] = []
