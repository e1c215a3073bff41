"""cpm_model.weight: The machine's weight: the loads of its bodies and payload, the gravity
deflection, its map over the stroke box and the kinematics with the deflection applied.
"""

from __future__ import annotations

__all__: list[str] = []
