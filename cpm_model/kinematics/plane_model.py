"""Plane model (eq. 2–7): each limb holds the platform point on a plane.

Forward kinematics intersects the three planes u_i2ᵀ p = (d_i + d̄0_i) cos γ_i + n_i
(eq. 5); the inverse is eq. 7. The numpy path uses a linear solve; the CasADi path
uses the closed-form intersection (Cramer's rule with cross products), so the two
are independent implementations of the same equations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeAlias, TypeVar

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from cpm_model.kinematics.params import PlaneParams

__all__ = ["PlaneModel", "forward_expr", "inverse_expr"]


_Sym = TypeVar("_Sym", ca.SX, ca.MX)  # the symbolic kind an expression is built in
# what an expression builder takes: a symbol of that kind, or numbers
_In: TypeAlias = _Sym | ca.DM | np.ndarray


def forward_expr(
    normals: _In[_Sym], gamma_rad: _In[_Sym], n_mm: _In[_Sym], d0_mm: _In[_Sym], d_mm: _In[_Sym]
) -> _Sym:
    """CasADi expression of eq. 5: p_mm[3] from symbolic or numeric inputs.

    normals: [3 x 3] rows u_i2; gamma_rad, n_mm, d0_mm, d_mm: 3-vectors.
    """
    normals = ca.SX(normals) if not isinstance(normals, (ca.SX, ca.MX)) else normals  # type: ignore[assignment]
    u1, u2, u3 = (normals[i, :].T for i in range(3))
    rhs = (d_mm + d0_mm) * ca.cos(gamma_rad) + n_mm
    c23, c31, c12 = ca.cross(u2, u3), ca.cross(u3, u1), ca.cross(u1, u2)
    det = ca.dot(u1, c23)
    return (rhs[0] * c23 + rhs[1] * c31 + rhs[2] * c12) / det


def inverse_expr(
    normals: _In[_Sym], gamma_rad: _In[_Sym], n_mm: _In[_Sym], d0_mm: _In[_Sym], p_mm: _In[_Sym]
) -> _Sym:
    """CasADi expression of eq. 7: d_mm[3] from symbolic or numeric inputs."""
    normals = ca.SX(normals) if not isinstance(normals, (ca.SX, ca.MX)) else normals  # type: ignore[assignment]
    return (ca.mtimes(normals, p_mm) - n_mm) / ca.cos(gamma_rad) - d0_mm


@dataclass(frozen=True)
class PlaneModel:
    """Plane-model kinematics in the base frame, vectorised over (..., 3)."""

    params: PlaneParams

    def forward(self, d_mm: ArrayLike) -> np.ndarray:
        """Actuator readings d_mm (..., 3) → platform point p_base_mm (..., 3) (eq. 5)."""
        d = np.asarray(d_mm, dtype=float)
        prm = self.params
        rhs = (d + prm.d0_mm) * np.cos(prm.gamma_rad) + prm.n_mm
        flat = rhs.reshape(-1, 3).T
        return np.linalg.solve(prm.normals, flat).T.reshape(d.shape)

    def inverse(self, p_mm: ArrayLike) -> np.ndarray:
        """Platform point p_base_mm (..., 3) → actuator readings d_mm (..., 3) (eq. 7)."""
        p = np.asarray(p_mm, dtype=float)
        prm = self.params
        return (p @ prm.normals.T - prm.n_mm) / np.cos(prm.gamma_rad) - prm.d0_mm

    def _constants(self) -> tuple[ca.DM, ca.DM, ca.DM, ca.DM]:
        """(normals, gamma_rad, n_mm, d0_mm) as CasADi constants, for the *_expr functions."""
        prm = self.params
        return ca.DM(prm.normals), ca.DM(prm.gamma_rad), ca.DM(prm.n_mm), ca.DM(prm.d0_mm)

    def forward_fun(self) -> ca.Function:
        """casadi.Function plane_fk: d_mm[3] → p_mm[3], parameters as constants."""
        d = ca.SX.sym("d_mm", 3)
        p = forward_expr(*self._constants(), d)
        return ca.Function("plane_fk", [d], [p], ["d_mm"], ["p_mm"])

    def inverse_fun(self) -> ca.Function:
        """casadi.Function plane_ik: p_mm[3] → d_mm[3], parameters as constants."""
        p = ca.SX.sym("p_mm", 3)
        d = inverse_expr(*self._constants(), p)
        return ca.Function("plane_ik", [p], [d], ["p_mm"], ["d_mm"])
