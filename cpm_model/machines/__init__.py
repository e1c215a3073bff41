"""cpm_model.machines: The machine object: a machine file read into a `MachineSpec`, the
built-in machine and the example files, its bodies (shapes, weights and payload), its
stiffness table, the machine check, plausibility limits and the parameter files written for
it.
"""

from __future__ import annotations

__all__: list[str] = []
