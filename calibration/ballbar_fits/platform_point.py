"""The platform point of the reduced model in the fit variables of a `FitLayout`
(CasADi), the expression the ball-bar residuals of `calibration.ballbar_fits.problem`
and the linear terms of `calibration.ballbar_fits.lsq` are differentiated from."""

from __future__ import annotations

from typing import TypeAlias, TypeVar

import casadi as ca
import numpy as np

from cpm_model.kinematics import plane_model as plane
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, FitLayout
from cpm_model.kinematics.reduced_model import normals_expr

__all__ = ["position_expr"]

_Sym = TypeVar("_Sym", ca.SX, ca.MX)  # the symbolic kind of the fit variables
# what an expression builder takes: a symbol of that kind, or numbers
_In: TypeAlias = _Sym | ca.DM | np.ndarray


def position_expr(
    x: _Sym,
    d_mm: _In[_Sym],
    d0_mm: _In[_Sym],
    layout: FitLayout = FIT_LAYOUT,
) -> _Sym:
    """p_reduced_mm [3] at fit variables x (axis variables, θ; the rest unused), readings
    d_mm [3], in the given layout."""
    c = layout.factors(x)
    theta = layout.theta_rad(x)
    normals = normals_expr(theta[0], theta[1], theta[2])
    zero = ca.DM.zeros(3)
    # plane.forward_expr applies rhs = (d + d̄0) cos γ + n; passing γ = 0, n = 0,
    # d̄0 = 0 and d = (d + d̄0) ⊙ c gives rhs_i = (d_i + d̄0_i) c_i.
    return plane.forward_expr(normals, zero, zero, zero, (d_mm + d0_mm) * c)
