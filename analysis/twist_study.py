"""The twist-angle study: rigid binding, compliant error, ball-bar observability.

All twists of a sweep value T are equal (τ_ij = T for the six twists); the
machine is stress-free at home (d = 0, a corner of the stroke box), so binding
and error grow with the distance from home. Positions in the base frame [mm].

Observability (first order, at the default simulated truth): bar lengths
l_j = ‖p(d_j) − q̄‖ of the paper's 32-pose pattern; Jacobian columns for
η = [β′ (6), δq (3)] from the reduced model (CasADi, exact) and for the six
twists by central differences through the compliant model (the compliant
equilibrium is linear in small twists: the study checks it).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from calibration.simulate import ballbar_pattern
from cpm_model.errors import InputError
from cpm_model.fit_layout import BETA_SLOTS, DQ_SLOTS, ETA_NAMES, eta_from_params
from cpm_model.machine import (
    BALL_CENTER_MM,
    BALLBAR_ACCURACY_UM,
    default_truth,
    nominal_geometry,
    stroke_box_mm,
)
from cpm_model.plane import PlaneModel
from cpm_model.reduced import bar_length_expr
from cpm_model.twist_compliant import DEFAULT_BENDING_STIFFNESS_NM_PER_RAD, CompliantTwistModel
from cpm_model.twist_geometry import MAX_TWIST_RAD, TwistGeometry, twist_from_deg
from cpm_model.twist_rigid import DEFAULT_LENGTH_SCALE_MM, RigidTwistModel

from .twist_calibration import run_twist_calibration_study

__all__ = [
    "PAPER_RESIDUAL_UM",
    "TwistStudy",
    "run_twist_study",
    "workspace_grid_mm",
]

PAPER_RESIDUAL_UM = 128.0
"""Max kinematic error the paper reports after calibration [µm] (section 6)."""

_FD_TWIST_DEG = 0.01


@dataclass(frozen=True)
class TwistStudy:
    """Everything `cpm twist-study` reports (JSON-ready dict in `summary`),
    plus arrays for the figures."""

    summary: dict
    grid_d_mm: np.ndarray
    rigid_map_mm: np.ndarray  # [n_grid] at the largest twist
    compliant_map_mm: np.ndarray  # [n_grid] at the largest twist
    sweep_twist_deg: np.ndarray
    sweep_rigid_mm: np.ndarray
    sweep_position_mm: np.ndarray
    sweep_torque_Nm: np.ndarray
    twist_singular_values_um: np.ndarray = field(default_factory=lambda: np.zeros(0))


def workspace_grid_mm(n_xy: int, n_z: int) -> np.ndarray:
    """Readings on a regular grid of the stroke box: [n_xy² n_z x 3] [mm]."""
    lo, hi = stroke_box_mm()
    axes = [np.linspace(lo[i], hi[i], n) for i, n in enumerate((n_xy, n_xy, n_z))]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.reshape(-1) for m in mesh])


def _check(max_twist_deg: float, stiffness: float) -> tuple[float, float]:
    t, k = float(max_twist_deg), float(stiffness)
    if not np.isfinite(t) or t <= 0 or t > np.degrees(MAX_TWIST_RAD):
        raise InputError(
            f"--max-twist-deg: expected 0 < T <= {np.degrees(MAX_TWIST_RAD):g} deg, got {t}"
        )
    if not np.isfinite(k) or k <= 0:
        raise InputError(f"--stiffness: expected a stiffness > 0 N·m/rad, got {k}")
    return t, k


def _sweep_point(geometry, twist_deg, stiffness, grid, plane_p, check_every):
    tg = twist_from_deg(geometry, twist_deg)
    rigid = RigidTwistModel(tg)
    compliant = CompliantTwistModel(tg, stiffness)
    res, pos, torque, rot, agree = [], [], [], [], 0.0
    for j, d in enumerate(grid):
        r = rigid.pinocchio(d)
        res.append(r.residual_mm)
        if j % check_every == 0:
            c = rigid.casadi(d, passive_init=r.passive_rad)
            agree = max(agree, abs(c.residual_mm - r.residual_mm))
        s = compliant.solve(d, passive_init=r.passive_rad)
        pos.append(float(np.linalg.norm(s.platform_position_mm - plane_p[j])))
        torque.append(s.max_joint_torque_Nm)
        rot.append(float(np.linalg.norm(s.platform_rotation_rad)))
    return np.array(res), np.array(pos), np.array(torque), np.array(rot), agree


def _twist_response_mm(geometry, stiffness, d_mm: np.ndarray) -> np.ndarray:
    """∂p/∂τ: [n x 3 x 6] [mm/rad], central differences of the compliant model."""
    h = np.radians(_FD_TWIST_DEG)
    out = np.zeros((len(d_mm), 3, 6))
    for col in range(6):
        shots = []
        for sign in (1.0, -1.0):
            tw = np.zeros(6)
            tw[col] = sign * h
            model = CompliantTwistModel(TwistGeometry(geometry, tw.reshape(3, 2)), stiffness)
            shots.append(np.array([model.solve(d).platform_position_mm for d in d_mm]))
        out[:, :, col] = (shots[0] - shots[1]) / (2 * h)
    return out


def _model_jacobian_mm(d_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bar lengths [n] and ∂l/∂[β′ (rad), δq (mm)] [n x 9] at the default truth."""
    truth = default_truth()
    eta = ca.SX.sym("eta", len(ETA_NAMES))
    d = ca.SX.sym("d", 3)
    lexpr = bar_length_expr(eta, ca.DM(truth.d0_mm), ca.DM(BALL_CENTER_MM), d)
    columns = [*BETA_SLOTS, *DQ_SLOTS]
    fun = ca.Function("l", [eta, d], [lexpr, ca.jacobian(lexpr, eta)[:, columns]])
    e0 = eta_from_params(truth)
    rows = [fun(e0, di) for di in d_mm]
    lengths = np.array([float(r[0]) for r in rows])
    return lengths, np.vstack([np.array(r[1]).reshape(1, -1) for r in rows])


def _observability(geometry, stiffness, plausible_deg: float) -> tuple[dict, np.ndarray]:
    pattern = ballbar_pattern()
    d_mm = pattern.d_mm
    _, j_model = _model_jacobian_mm(d_mm)
    plane = PlaneModel(geometry.plane_params())
    p = plane.forward(d_mm)
    n_hat = (p - np.array(BALL_CENTER_MM)) / np.linalg.norm(
        p - np.array(BALL_CENTER_MM), axis=1, keepdims=True
    )
    dp = _twist_response_mm(geometry, stiffness, d_mm)  # [n x 3 x 6]
    j_tw = np.einsum("ni,nik->nk", n_hat, dp)  # ∂l/∂τ [mm/rad]
    scale = np.radians(plausible_deg)
    # extended Jacobian, columns scaled to plausible sizes (0.05 deg; δq 0.05 mm)
    col_scale = np.concatenate([np.full(6, scale), np.full(3, 0.05), np.full(6, scale)])
    j_ext = np.hstack([j_model, j_tw]) * col_scale
    sv_ext = np.linalg.svd(j_ext, compute_uv=False)
    u, s, _ = np.linalg.svd(j_model, full_matrices=False)
    q = u[:, s > 1e-9 * s.max()]
    j_perp = j_tw - q @ (q.T @ j_tw)
    sv_perp = np.linalg.svd(j_perp * scale, compute_uv=False)
    noise_mm = BALLBAR_ACCURACY_UM * 1e-3
    # worst case over the vertices of the box |τ| ≤ plausible (linear model)
    signs = np.array([[(v >> b) & 1 for b in range(6)] for v in range(64)]) * 2.0 - 1.0
    raw = np.abs(j_tw @ (signs.T * scale)).max(axis=0)
    left = np.abs(j_perp @ (signs.T * scale)).max(axis=0)
    share = np.linalg.norm(j_perp @ (signs.T * scale), axis=0) / np.maximum(
        np.linalg.norm(j_tw @ (signs.T * scale), axis=0), 1e-300
    )
    dp_max = np.linalg.norm(np.einsum("nik,kv->niv", dp, signs.T * scale), axis=1).max()
    uniform = np.ones(6) * scale
    return {
        "plausible_twist_deg": plausible_deg,
        "poses": int(len(d_mm)),
        "noise_um": BALLBAR_ACCURACY_UM,
        "extended_singular_values_um": (sv_ext * 1e3).tolist(),
        "twist_singular_values_after_fit_um": (sv_perp * 1e3).tolist(),
        "observable_twist_combinations": int(np.sum(sv_perp > noise_mm)),
        "bar_signal_max_um": float(raw.max() * 1e3),
        "bar_residual_after_fit_max_um": float(left.max() * 1e3),
        "uniform_bar_residual_after_fit_max_um": float(np.abs(j_perp @ uniform).max() * 1e3),
        "unabsorbed_share_min": float(share.min()),
        "unabsorbed_share_max": float(share.max()),
        "pattern_position_change_max_um": float(dp_max * 1e3),
    }, sv_perp * 1e3


def run_twist_study(
    max_twist_deg: float = 0.05,
    stiffness_Nm_per_rad: float = DEFAULT_BENDING_STIFFNESS_NM_PER_RAD,
    quick: bool = False,
) -> TwistStudy:
    """Run the study (see module docstring); `quick` uses a coarser grid."""
    t_max, k = _check(max_twist_deg, stiffness_Nm_per_rad)
    start = time.perf_counter()
    geometry = nominal_geometry()
    grid = workspace_grid_mm(3, 3) if quick else workspace_grid_mm(5, 4)
    plane_p = PlaneModel(geometry.plane_params()).forward(grid)
    res0, pos0, tq0, _, agree0 = _sweep_point(geometry, 0.0, k, grid, plane_p, 1)
    twists = t_max * np.array([0.2, 0.4, 0.6, 0.8, 1.0])
    sweep, rig, pos, tq, maps = [], [], [], [], None
    for t in twists:
        r, p, tau, rot, agree = _sweep_point(geometry, t, k, grid, plane_p, 4)
        rig.append(r.max())
        pos.append(p.max())
        tq.append(tau.max())
        maps = (r, p)
        sweep.append(
            {
                "twist_deg": float(t),
                "rigid_closure_residual_mm": float(r.max()),
                "rigid_closure_residual_mean_mm": float(r.mean()),
                "compliant_max_position_error_mm": float(p.max()),
                "max_joint_torque_Nm": float(tau.max()),
                "max_platform_rotation_deg": float(np.degrees(rot.max())),
                "pinocchio_casadi_max_difference_mm": float(agree),
            }
        )
    rig, pos, tq = np.array(rig), np.array(pos), np.array(tq)
    obs, sv = _observability(geometry, k, t_max)
    summary = {
        "max_twist_deg": t_max,
        "stiffness_Nm_per_rad": k,
        "twist_pattern": "all six twists equal (A-M about link A->M, M-B about link M->B)",
        "length_scale_mm": DEFAULT_LENGTH_SCALE_MM,
        "grid_points": int(len(grid)),
        "zero_twist": {
            "max_position_error_mm": float(pos0.max()),
            "rigid_closure_residual_mm": float(res0.max()),
            "max_joint_torque_Nm": float(tq0.max()),
            "pinocchio_casadi_max_difference_mm": float(agree0),
        },
        "sweep": sweep,
        "per_0_01_deg": {
            "rigid_closure_residual_mm": float(np.polyfit(twists, rig, 1)[0] * 0.01),
            "compliant_max_position_error_mm": float(np.polyfit(twists, pos, 1)[0] * 0.01),
            "max_joint_torque_Nm": float(np.polyfit(twists, tq, 1)[0] * 0.01),
            "linearity_max_relative_deviation": float(
                np.max(np.abs(pos / twists / (pos[-1] / twists[-1]) - 1.0))
            ),
        },
        "observability": obs,
        "paper_residual_um": PAPER_RESIDUAL_UM,
        "calibration_with_twist": run_twist_calibration_study(
            t_max, k, pose_counts=(32,) if quick else (32, 96)
        ),
    }
    summary["elapsed_s"] = round(time.perf_counter() - start, 2)
    return TwistStudy(
        summary=summary,
        grid_d_mm=grid,
        rigid_map_mm=maps[0],
        compliant_map_mm=maps[1],
        sweep_twist_deg=twists,
        sweep_rigid_mm=rig,
        sweep_position_mm=pos,
        sweep_torque_Nm=tq,
        twist_singular_values_um=sv,
    )
