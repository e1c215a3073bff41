"""cpm_model.descriptions: Robot descriptions of a machine: tree URDF + loop YAML and MJCF
generated from the geometry, their loading and validation, the Pinocchio closed loop on them
and the URDF tree's kinematics in CasADi.
"""

from __future__ import annotations

__all__: list[str] = []
