"""cpm_model.kinematics: Kinematic models of the 3-PRRR CPM and their parameters: the nominal,
plane and reduced models (numpy and CasADi, same names), the full-chain geometry, the Pinocchio
closed loop, the parameter vectors' layout and the parameter files.
"""

from __future__ import annotations

__all__: list[str] = []
