"""analysis.circle_tests: Circular (ball-bar) tests: simulated through a controller into a
truth, their metrics, the pivot's centring, non-kinematic error sources, figures.
"""

from __future__ import annotations

__all__: list[str] = []
