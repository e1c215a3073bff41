"""cpm_model.machines: The machine object: a machine file read into a `MachineSpec`, the built-in
machine, the example machine files, and the machine's stiffness table.
"""

from __future__ import annotations

__all__: list[str] = []
