"""cpm_model.weight: The machine's weight: the gravity deflection, its map over the stroke box
(kept on disk) and the kinematics with the deflection applied.
"""

from __future__ import annotations

__all__: list[str] = []
