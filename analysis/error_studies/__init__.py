"""analysis.error_studies: Studies of per-joint error models: rigid compatibility and
identifiability, compatible modes, compliance, guide transfer, the parallelism study (twist
and in-plane tilt of the revolute axes) and its calibration, mis-specification.
"""

from __future__ import annotations

__all__: list[str] = []
