"""Reference implementations used by several tests (not part of the library)."""

from __future__ import annotations

import casadi as ca
import numpy as np

from cpm_model.fit_layout import ETA_NAMES
from cpm_model.machine import D0_MM
from cpm_model.params import ReducedParams
from cpm_model.reduced import ReducedModel, forward_expr

__all__ = [
    "eta_jacobian_fun",
    "eta_position_covariance_mm2",
    "eta_position_sigma_mm",
]


def eta_jacobian_fun(d0_mm=D0_MM) -> ca.Function:
    """casadi.Function (eta[10], d_mm[3]) → ∂p/∂η [3 x 10] of the reduced forward model.

    η in ETA_NAMES order and units (rad for β′, mm for δq, δl); reduced frame, mm.
    """
    eta = ca.SX.sym("eta", len(ETA_NAMES))
    d = ca.SX.sym("d_mm", 3)
    p = forward_expr(eta[0:6], ca.DM(np.asarray(d0_mm, dtype=float)), d)
    return ca.Function("p_eta_jacobian", [eta, d], [ca.jacobian(p, eta)])


def eta_position_covariance_mm2(params: ReducedParams, cov_eta, d_mm) -> np.ndarray:
    """Σ_p = J Σ_η Jᵀ [mm²], shape (..., 3, 3), from a 6x6 (β′) or 10x10 (η) Σ_η."""
    n = len(ETA_NAMES)
    cov = np.zeros((n, n))
    block = np.asarray(cov_eta, dtype=float)
    cov[: block.shape[0], : block.shape[1]] = block
    d = np.asarray(d_mm, dtype=float)
    flat = d.reshape(-1, 3)
    eta = ReducedModel(params).eta
    jac = np.array(eta_jacobian_fun(params.d0_mm).map(flat.shape[0])(ca.DM(eta), ca.DM(flat.T)))
    jac = jac.reshape(3, flat.shape[0], n).transpose(1, 0, 2)
    cov_p = np.einsum("nij,jk,nlk->nil", jac, cov, jac)
    return cov_p.reshape(d.shape[:-1] + (3, 3))


def eta_position_sigma_mm(params: ReducedParams, cov_eta, d_mm) -> np.ndarray:
    """Per-axis standard deviation σ_p (..., 3) [mm], see eta_position_covariance_mm2."""
    cov_p = eta_position_covariance_mm2(params, cov_eta, d_mm)
    return np.sqrt(np.clip(np.diagonal(cov_p, axis1=-2, axis2=-1), 0.0, None))
