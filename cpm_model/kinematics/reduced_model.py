"""Reduced model (eq. 14–16): six kinematic parameters in the reduced frame.

β′ = [γ1, γ2, θz, γ3, θx, θy] fixes the plane normals (section 4.2) and n_i = 0.
For ball-bar use the fixed-ball centre is q̄ + δq and the bar offset δl (eq. 15),
so η = [β′ (6), δq (3), δl (1)] is the 10-vector of the ball-bar identification
(its layout: :mod:`cpm_model.kinematics.fit_layout`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TypeAlias, TypeVar, cast

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from cpm_model.kinematics import plane_model as plane
from cpm_model.kinematics.eta_slots import (
    beta_gamma,
    beta_theta,
    eta_beta,
    eta_dl,
    eta_dq,
    eta_from_params,
)
from cpm_model.kinematics.params import PlaneParams, ReducedParams

__all__ = [
    "ReducedModel",
    "bar_length_expr",
    "forward_expr",
    "inverse_expr",
    "normals_expr",
]


_Sym = TypeVar("_Sym", ca.SX, ca.MX)  # the symbolic kind an expression is built in
# what an expression builder takes: a symbol of that kind, or numbers
_In: TypeAlias = _Sym | ca.DM | np.ndarray


def normals_expr(theta_x: _In[_Sym], theta_y: _In[_Sym], theta_z: _In[_Sym]) -> _Sym:
    """CasADi [3 x 3] rows u_i2 of the reduced frame from (θx, θy, θz) [rad]."""
    zero = cast(_Sym, ca.SX(0) if not isinstance(theta_x, ca.MX) else ca.MX(0))
    one = zero + 1
    return ca.vertcat(
        ca.horzcat(one, zero, zero),
        ca.horzcat(-ca.sin(theta_z), ca.cos(theta_z), zero),
        ca.horzcat(
            ca.cos(theta_x) * ca.sin(theta_y), -ca.sin(theta_x), ca.cos(theta_x) * ca.cos(theta_y)
        ),
    )


def _plane_of_beta(beta_rad: _In[_Sym]) -> tuple[_Sym, _In[_Sym]]:
    """(normals [3 x 3], γ [3]) of β′ (eq. 14 order), CasADi."""
    theta = beta_theta(beta_rad)
    return normals_expr(theta[0], theta[1], theta[2]), beta_gamma(beta_rad)


def forward_expr(
    beta_rad: _In[_Sym], d0_mm: _In[_Sym], d_mm: _In[_Sym], scale: _In[_Sym] | None = None
) -> _Sym:
    """CasADi p_reduced_mm[3] from β′[6] (eq. 14 order) and actuator readings d_mm[3].

    scale: per-axis reading scale k [3] (default 1): the plane rows become
    u_i2ᵀ p = k_i (d_i + d̄0_i) cos γ_i, i.e. the plane model at readings k d, offsets k d̄0.
    """
    normals, gamma = _plane_of_beta(beta_rad)
    if scale is not None:
        d0_mm, d_mm = d0_mm * scale, d_mm * scale
    return plane.forward_expr(normals, gamma, ca.DM.zeros(3), d0_mm, d_mm)


def inverse_expr(
    beta_rad: _In[_Sym], d0_mm: _In[_Sym], p_mm: _In[_Sym], scale: _In[_Sym] | None = None
) -> _Sym:
    """CasADi actuator readings d_mm[3] from β′[6] (eq. 14 order) and p_reduced_mm[3]
    (scale k [3] as in forward_expr, default 1)."""
    normals, gamma = _plane_of_beta(beta_rad)
    if scale is None:
        return plane.inverse_expr(normals, gamma, ca.DM.zeros(3), d0_mm, p_mm)
    return plane.inverse_expr(normals, gamma, ca.DM.zeros(3), d0_mm * scale, p_mm) / scale


def bar_length_expr(
    eta: _In[_Sym],
    d0_mm: _In[_Sym],
    ball_nominal_mm: _In[_Sym],
    d_mm: _In[_Sym],
    scale: _In[_Sym] | None = None,
) -> _Sym:
    """CasADi model bar length l = ‖p(d; β′, k) − (q̄ + δq)‖ − δl [mm] (eq. 15)."""
    p = forward_expr(eta_beta(eta), d0_mm, d_mm, scale)
    return ca.norm_2(p - (ball_nominal_mm + eta_dq(eta))) - eta_dl(eta)


@dataclass(frozen=True)
class ReducedModel:
    """Reduced-model kinematics in the reduced frame, vectorised over (..., 3)."""

    params: ReducedParams

    @property
    def eta(self) -> np.ndarray:
        """η = [β′ (rad), δq (mm), δl (mm)], 10 values."""
        return eta_from_params(self.params)

    @cached_property
    def _plane(self) -> plane.PlaneModel:
        """The plane model (n_i = 0) at scaled readings k d and offsets k d̄0, built once."""
        prm = self.params
        return plane.PlaneModel(
            PlaneParams(
                normals=prm.normals,
                gamma_rad=prm.gamma_rad,
                n_mm=np.zeros(3),
                d0_mm=prm.d0_mm * prm.scale,
            )
        )

    def forward(self, d_mm: ArrayLike) -> np.ndarray:
        """Actuator readings d_mm (..., 3) → platform point p_reduced_mm (..., 3)."""
        return self._plane.forward(np.asarray(d_mm, dtype=float) * self.params.scale)

    def inverse(self, p_mm: ArrayLike) -> np.ndarray:
        """Platform point p_reduced_mm (..., 3) → actuator readings d_mm (..., 3)."""
        return self._plane.inverse(p_mm) / self.params.scale

    def bar_length(self, d_mm: ArrayLike, ball_nominal_mm: ArrayLike) -> np.ndarray:
        """Ball-bar length l_mm (...) for readings d_mm (..., 3), eq. 15.

        ball_nominal_mm is q̄ in the reduced frame; the model's δq and δl apply.
        """
        prm = self.params
        p = self.forward(d_mm)
        centre = np.asarray(ball_nominal_mm, dtype=float) + prm.dq_mm
        return np.linalg.norm(p - centre, axis=-1) - prm.dl_mm

    @property
    def _scale_dm(self) -> ca.DM | None:
        """The scale k as a CasADi constant, or None when k = 1 (expressions unchanged)."""
        return ca.DM(self.params.scale) if self.params.has_scale else None

    def forward_fun(self) -> ca.Function:
        """casadi.Function reduced_fk: d_mm[3] → p_mm[3], parameters as constants."""
        d = ca.SX.sym("d_mm", 3)
        prm = self.params
        p = forward_expr(ca.DM(prm.beta_rad), ca.DM(prm.d0_mm), d, self._scale_dm)
        return ca.Function("reduced_fk", [d], [p], ["d_mm"], ["p_mm"])

    def inverse_fun(self) -> ca.Function:
        """casadi.Function reduced_ik: p_mm[3] → d_mm[3], parameters as constants."""
        p = ca.SX.sym("p_mm", 3)
        prm = self.params
        d = inverse_expr(ca.DM(prm.beta_rad), ca.DM(prm.d0_mm), p, self._scale_dm)
        return ca.Function("reduced_ik", [p], [d], ["p_mm"], ["d_mm"])

    def bar_length_fun(self, ball_nominal_mm: ArrayLike) -> ca.Function:
        """casadi.Function reduced_bar_length: d_mm[3] → l_mm, parameters as constants."""
        d = ca.SX.sym("d_mm", 3)
        length = bar_length_expr(
            ca.DM(self.eta),
            ca.DM(self.params.d0_mm),
            ca.DM(np.asarray(ball_nominal_mm)),
            d,
            self._scale_dm,
        )
        return ca.Function("reduced_bar_length", [d], [length], ["d_mm"], ["l_mm"])
