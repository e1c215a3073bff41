"""analysis.drawings: Drawings of a machine at a reading (PNG)."""

from __future__ import annotations

__all__: list[str] = []
