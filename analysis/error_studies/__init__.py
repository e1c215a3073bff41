"""analysis.error_studies: Studies of per-joint error models: rigid compatibility and
identifiability, compatible modes, compliance, guide transfer, the parallelism (twist and in-
plane tilt) study and its calibration, mis-specification.
"""

from __future__ import annotations

__all__: list[str] = []
