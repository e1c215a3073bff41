"""cpm_model.verification: Checks of a machine and of the models against independent
implementations: plane model vs Pinocchio's closed loop, the machine check, plausibility limits,
MuJoCo, Pinocchio statics.
"""

from __future__ import annotations

__all__: list[str] = []
