"""analysis.reproduction: The paper's experiment end to end (`cpm reproduce`), the explanation of
its figures, Markdown report tables.
"""

from __future__ import annotations

__all__: list[str] = []
