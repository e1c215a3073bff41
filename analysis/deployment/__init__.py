"""analysis.deployment: Deployment of a calibration: C code generation, controller targets, the
LinuxCNC component and its HAL log, robot-description export.
"""

from __future__ import annotations

__all__: list[str] = []
