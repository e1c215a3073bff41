"""cpm_model.joint_errors: Per-joint error models of the full chain: the error parameters and
their file, the symbolic closed chain, its compliant equilibrium, the guide errors.
"""

from __future__ import annotations

__all__: list[str] = []
