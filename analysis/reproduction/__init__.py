"""analysis.reproduction: The paper's experiment end to end (`cpm reproduce`) and the
explanation of its figures.
"""

from __future__ import annotations

__all__: list[str] = []
