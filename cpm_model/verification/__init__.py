"""cpm_model.verification: The models against independent implementations: the plane model
against Pinocchio's closed loop, the MJCF in MuJoCo, the gravity deflection against
Pinocchio statics.
"""

from __future__ import annotations

__all__: list[str] = []
