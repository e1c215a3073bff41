"""Shared test helpers: random machines and readings, and independent reference models.

The references here are written from the paper's equations with numpy and share no
code with the library: the reduced normals of section 4.2, the ball-bar lengths of
eq. 15 (eq. 5 solved with numpy), and the affine circular-test trace of a plane
model, p_act − c_act = A (p_cmd − c_cmd) with A = N_t⁻¹ C_t C_c⁻¹ N_c
(N: rows u_i2, C = diag cos γ; truth t, controller c).
"""

from __future__ import annotations

import sys

import casadi as ca
import numpy as np
from scipy.optimize import least_squares

from cpm_model.kinematics.eta_slots import ETA_NAMES
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel, forward_expr
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, PAPER_BETA_DEG, STROKES_MM
from cpm_model.machines.machine_file import default_machine

__all__ = [
    "BUILTIN",
    "budget_without_mechanics",
    "builtin_ballbar_fit",
    "eta_jacobian_fun",
    "eta_position_covariance_mm2",
    "eta_position_sigma_mm",
    "analytic_radial_um",
    "reduced_circle_matrix",
    "eta_of",
    "paper_bar_lengths",
    "paper_ballbar_lsq",
    "paper_normals",
    "plane_linear_parts",
    "random_plane",
    "random_readings",
    "random_reduced",
    "tilted_truth",
    "tomllib",
]

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

_PLANE_AXES = {"XY": (0, 1), "YZ": (1, 2), "ZX": (2, 0)}

BUILTIN = default_machine()
"""The built-in machine (the tests that use the prototype pass it explicitly)."""


def budget_without_mechanics(**changes):
    """The default error budget with no backlash, periodic error or straightness (zeros,
    per axis): its thermal drift and instrument noise only; `changes` replace further
    fields (e.g. ``thermal_delta_K=0.0`` for noise alone)."""
    import dataclasses

    from analysis.accuracy.error_budget import default_error_budget

    zero = np.zeros(3)
    return dataclasses.replace(
        default_error_budget(),
        backlash_um=zero,
        periodic_amplitude_um=zero,
        straightness_um=zero,
        **changes,
    )


# ----------------------------------------------------------------- random machines


def random_plane(rng: np.random.Generator, angle_deg: float = 0.5, n_mm: float = 2.0):
    """A plane model with axes tilted ≤ angle_deg from X, Y, Z and offsets ≤ n_mm."""
    normals = np.eye(3) + rng.uniform(-1, 1, (3, 3)) * np.radians(angle_deg)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return PlaneParams(
        normals=normals,
        gamma_rad=rng.uniform(-1, 1, 3) * np.radians(angle_deg),
        n_mm=rng.uniform(-n_mm, n_mm, 3),
        d0_mm=D0_MM,
    )


def random_reduced(rng: np.random.Generator, angle_deg: float = 0.5, dq_mm: float = 2.0):
    """A reduced parameter set with angles ≤ angle_deg, δq ≤ dq_mm, δl ≤ 0.1 mm."""
    return ReducedParams(
        gamma_rad=rng.uniform(-1, 1, 3) * np.radians(angle_deg),
        theta_rad=rng.uniform(-1, 1, 3) * np.radians(angle_deg),
        d0_mm=D0_MM,
        dq_mm=rng.uniform(-dq_mm, dq_mm, 3),
        dl_mm=float(rng.uniform(-0.1, 0.1)),
    )


def random_readings(rng: np.random.Generator, n: int) -> np.ndarray:
    """n actuator readings uniform over the stroke box [mm]."""
    return rng.uniform(0.0, 1.0, (n, 3)) * np.array(STROKES_MM)


def tilted_truth(rng: np.random.Generator, gamma_deg=(0.2, 0.5), dq_mm=(1.0, 2.0)):
    """A reduced machine with |γ_i| in gamma_deg (random signs), |θ| ≤ 0.2°, |δq_k| in dq_mm."""
    signs = rng.choice([-1.0, 1.0], 6)
    return ReducedParams(
        gamma_rad=np.radians(rng.uniform(*gamma_deg, 3) * signs[:3]),
        theta_rad=np.radians(rng.uniform(-0.2, 0.2, 3)),
        d0_mm=D0_MM,
        dq_mm=rng.uniform(*dq_mm, 3) * signs[3:],
    )


def builtin_ballbar_fit(truth: ReducedParams, seed: int):
    """The library's ball-bar fit (its centre and d0) of a campaign simulated on the
    built-in machine from ``truth`` with noise ``seed``."""
    from calibration.ballbar_fits.fit import fit_ballbar
    from calibration.campaigns.simulation import simulate_ballbar

    meas = simulate_ballbar(truth, seed=seed, machine=BUILTIN)
    return fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)


# ----------------------------------------------------------------- the paper's equations


def paper_normals(theta_x: float, theta_y: float, theta_z: float) -> np.ndarray:
    """Rows u12, u22, u32 of section 4.2, written out from the paper."""
    return np.array(
        [
            [1.0, 0.0, 0.0],
            [-np.sin(theta_z), np.cos(theta_z), 0.0],
            [
                np.cos(theta_x) * np.sin(theta_y),
                -np.sin(theta_x),
                np.cos(theta_x) * np.cos(theta_y),
            ],
        ]
    )


def paper_bar_lengths(eta, d_mm, center_mm=BALL_CENTER_MM, d0_mm=D0_MM) -> np.ndarray:
    """Eq. 15 with η = [γ1, γ2, θz, γ3, θx, θy, δq (3), δl] (rad, mm): l_j [mm]."""
    eta = np.asarray(eta, dtype=float)
    g1, g2, tz, g3, tx, ty = eta[:6]
    dq = eta[6:9]
    dl = eta[9] if eta.size > 9 else 0.0
    normals = paper_normals(tx, ty, tz)
    rhs = (np.asarray(d_mm) + np.asarray(d0_mm)) * np.cos([g1, g2, g3])
    p = np.linalg.solve(normals, rhs.T).T
    return np.linalg.norm(p - (np.asarray(center_mm) + dq), axis=1) - dl


def paper_ballbar_lsq(meas, eta0):
    """scipy least_squares of eq. 16 in the paper's η (see paper_bar_lengths) from
    `eta0`: Levenberg-Marquardt, 3-point Jacobian, tolerances 1e-15; residuals in mm."""
    return least_squares(
        lambda e: paper_bar_lengths(e, meas.d_mm) - meas.length_mm,
        eta0,
        jac="3-point",
        method="lm",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
    )


def eta_of(params: ReducedParams, with_dl: bool = False) -> np.ndarray:
    """η of a parameter set with |γ| (the sign of γ is not identifiable)."""
    b = np.array(params.beta_rad)
    b[[0, 1, 3]] = np.abs(b[[0, 1, 3]])
    out = [*b, *params.dq_mm]
    if with_dl:
        out.append(params.dl_mm)
    return np.array(out)


# ----------------------------------------------------------------- circular test


def plane_linear_parts(normals, gamma_rad) -> tuple[np.ndarray, np.ndarray]:
    """(forward linear part N⁻¹ C, inverse linear part C⁻¹ N) of a plane model."""
    c = np.diag(np.cos(gamma_rad))
    return np.linalg.solve(normals, c), np.linalg.solve(c, normals)


def reduced_circle_matrix(beta_deg=PAPER_BETA_DEG) -> np.ndarray:
    """A of a reduced truth β′ = [γ1, γ2, θz, γ3, θx, θy] [deg] under the nominal
    controller (whose inverse linear part is the identity); default the paper's result."""
    g1, g2, tz, g3, tx, ty = np.radians(beta_deg)
    forward, _ = plane_linear_parts(paper_normals(tx, ty, tz), [g1, g2, g3])
    return forward


def analytic_radial_um(a_mat, plane: str, phi_rad, radius_mm: float = 150.0):
    """(exact, first-order) radial error [µm] at angles phi_rad of a circle of radius
    radius_mm in `plane` ("XY", "YZ", "ZX") mapped by A: R (‖A u‖ − 1) and R uᵀ(A − I)u."""
    phi = np.asarray(phi_rad, dtype=float)
    a, b = _PLANE_AXES[plane]
    u = np.zeros(phi.shape + (3,))
    u[..., a], u[..., b] = np.cos(phi), np.sin(phi)
    exact = radius_mm * (np.linalg.norm(u @ np.asarray(a_mat).T, axis=-1) - 1.0) * 1000.0
    e = np.asarray(a_mat) - np.eye(3)
    first = radius_mm * np.einsum("ni,ij,nj->n", u.reshape(-1, 3), e, u.reshape(-1, 3)) * 1000.0
    return exact, first.reshape(phi.shape)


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
