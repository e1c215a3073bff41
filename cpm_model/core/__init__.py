"""cpm_model.core: Foundations shared by every package: the library's exceptions, argument
checks, the guarded input and output files, JSON-ready values, units at the Pinocchio
boundary, CasADi functions compiled to C, Markdown tables, the name-keyed registries of
the extension points.
"""

from __future__ import annotations

__all__: list[str] = []
