"""calibration.plans: Planning ball-bar campaigns: optimal design, the planned poses and their
visiting order, the proof by simulation and the plan's report.
"""

from __future__ import annotations

__all__: list[str] = []
