"""calibration.instruments: The instruments of a calibration campaign as one registry: each its
campaign file, its simulation, its fit and its report (ball bar, position, laser tracker in its
own frame, and those of the ``cpm.instruments`` entry points).
"""

from __future__ import annotations

__all__: list[str] = []
