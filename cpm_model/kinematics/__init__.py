"""cpm_model.kinematics: Kinematic models of the 3-PRRR CPM and their parameters: the nominal,
plane and reduced models (numpy and CasADi, same names), the full-chain geometry and its
joint frames, the layout of the parameter vectors and their units in reports.
"""

from __future__ import annotations

__all__: list[str] = []
