"""Nominal model (eq. 1): the platform point is the actuator reading plus d̄0."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from cpm_model.kinematics.params import NominalParams

__all__ = ["NominalModel"]


@dataclass(frozen=True)
class NominalModel:
    """p_base_mm = d_mm + d0_mm, vectorised over any leading shape (..., 3)."""

    params: NominalParams

    def forward(self, d_mm: ArrayLike) -> np.ndarray:
        """Actuator readings d_mm (..., 3) → platform point p_base_mm (..., 3)."""
        return np.asarray(d_mm, dtype=float) + self.params.d0_mm

    def inverse(self, p_mm: ArrayLike) -> np.ndarray:
        """Platform point p_base_mm (..., 3) → actuator readings d_mm (..., 3)."""
        return np.asarray(p_mm, dtype=float) - self.params.d0_mm

    def forward_fun(self) -> ca.Function:
        """casadi.Function nominal_fk: d_mm[3] → p_mm[3]."""
        d = ca.SX.sym("d_mm", 3)
        return ca.Function("nominal_fk", [d], [d + ca.DM(self.params.d0_mm)], ["d_mm"], ["p_mm"])

    def inverse_fun(self) -> ca.Function:
        """casadi.Function nominal_ik: p_mm[3] → d_mm[3]."""
        p = ca.SX.sym("p_mm", 3)
        return ca.Function("nominal_ik", [p], [p - ca.DM(self.params.d0_mm)], ["p_mm"], ["d_mm"])
