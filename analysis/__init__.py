"""analysis: circular tests, error maps, the twist study, exports, code generation, reports."""

from __future__ import annotations

__all__: list[str] = []
