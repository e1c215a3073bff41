"""CasADi closure equations of the CPM tree (URDF → `UrdfChain`), metres and radians.

For a closure pair (A, B) the error is log6(ᴬM_B) = (v [m], ω [rad]), the same
quantity Pinocchio's `FrameAnchorConstraintModel` returns (so the CasADi and the
Pinocchio routes minimise the same function). log6 is written with its Taylor
series in θ = |ω| (the exact formula is 0/0 at θ = 0, where the CPM lives):
terms to θ⁴, truncation error < θ⁶ (< 1e-12 relative for θ ≤ 0.01 rad, far above
any closure rotation of this error model).
"""

from __future__ import annotations

import casadi as ca

from .chain import UrdfChain
from .urdf_gen import CLOSURE_PAIRS

__all__ = ["closure_log6_expr", "log6_small_expr", "rotation_vector_small_expr"]


def _theta_sq(rot):
    """θ² of a rotation matrix from c = 1 − cos θ = (3 − tr R)/2 (series)."""
    c = (3.0 - (rot[0, 0] + rot[1, 1] + rot[2, 2])) / 2.0
    return 2.0 * c + c**2 / 3.0 + 8.0 * c**3 / 45.0


def rotation_vector_small_expr(rot):
    """log3(R) = θ n [rad] of a 3×3 rotation (series, small θ)."""
    t2 = _theta_sq(rot)
    return (1.0 + t2 / 6.0 + 7.0 * t2**2 / 360.0) * ca.inv_skew(rot)  # sin θ n


def log6_small_expr(transform):
    """log6 of a 4×4 placement = (v, ω) as in Pinocchio, series in θ (small θ)."""
    rot = transform[:3, :3]
    omega = rotation_vector_small_expr(rot)
    t2 = _theta_sq(rot)
    w = ca.skew(omega)
    alpha = 1.0 / 12.0 + t2 / 720.0 + t2**2 / 30240.0
    v_inv = ca.SX.eye(3) - 0.5 * w + alpha * ca.mtimes(w, w)
    return ca.vertcat(ca.mtimes(v_inv, transform[:3, 3]), omega)


def closure_log6_expr(chain: UrdfChain, q):
    """[12] closure error of the two pairs: log6(ᴬM_B) = (v [m], ω [rad]) each."""
    out = []
    for a_name, b_name in CLOSURE_PAIRS:
        t_a = chain.placement_expr(q, a_name)
        t_b = chain.placement_expr(q, b_name)
        rot_a, p_a = t_a[:3, :3], t_a[:3, 3]
        rel = ca.SX.eye(4)
        rel[:3, :3] = ca.mtimes(rot_a.T, t_b[:3, :3])
        rel[:3, 3] = ca.mtimes(rot_a.T, t_b[:3, 3] - p_a)
        out.append(log6_small_expr(rel))
    return ca.vertcat(*out)
