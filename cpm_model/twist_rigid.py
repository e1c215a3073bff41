"""Rigid analysis of a twisted 3-PRRR: the least-squares closure residual.

With twisted axes the 12 closure equations (two 6D welds) cannot all be met by
the nine passive joints at fixed actuator readings (paper, section 3). This
module finds the passive angles minimising the weighted closure residual

    c(q) = Σ_pairs ‖v_k‖² + L² ‖ω_k‖²,   (v_k, ω_k) = log6(ᴬM_B) of pair k,

v in mm, ω in rad, L = `length_scale_mm` the characteristic length that trades
translation against rotation (default 1000 mm: 1 mrad ≙ 1 mm, which is also the
metric of `ClosedLoopSolver`, whose damped least squares works in m and rad).
The reported residual is √c [mm] at the minimum. Two independent routes:

* `pinocchio`: Gauss-Newton on Pinocchio's closure error and Jacobian
  (`ClosedLoopSolver.closure_error/closure_jacobian`) with the weights above;
  for L = 1000 mm it is `ClosedLoopSolver.solve(check=False)`'s problem;
* `casadi`: IPOPT on the symbolic chain of `UrdfChain` (log6 by series).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .chain import UrdfChain
from .checks import read_only
from .closed_loop import ClosedLoopSolver
from .errors import ConvergenceError, InputError
from .machine import STROKES_MM
from .robot_files import parse_closed_loop_model
from .twist_closure import closure_log6_expr
from .twist_geometry import TwistGeometry
from .twist_urdf import generate_twist_urdf
from .units import MM_PER_M, m_to_mm, mm_to_m
from .urdf_gen import MOTOR_JOINTS, PASSIVE_JOINTS, generate_loop_yaml

__all__ = ["DEFAULT_LENGTH_SCALE_MM", "RigidClosure", "RigidTwistModel"]

DEFAULT_LENGTH_SCALE_MM = 1000.0
"""Characteristic length L weighting rotation against translation [mm/rad]."""

_GN_MAX_ITER = 60
_GN_GRAD_TOL = 1e-13


@dataclass(frozen=True)
class RigidClosure:
    """Least-squares closure of the rigid twisted chain at one actuator reading.

    d_mm: readings [3]. passive_rad: the nine passive angles [rad] in PASSIVE_JOINTS
    order. error: [12] per pair (v [mm], ω [rad]) at the minimum.
    residual_mm: √(Σ ‖v‖² + L² ‖ω‖²) [mm]. length_scale_mm: L.
    max_translation_mm / max_rotation_rad: largest |v| / |ω| components.
    iterations: solver iterations. route: "pinocchio" or "casadi".
    """

    d_mm: np.ndarray
    passive_rad: np.ndarray
    error: np.ndarray
    residual_mm: float
    length_scale_mm: float
    max_translation_mm: float
    max_rotation_rad: float
    iterations: int
    route: str


def _weights_m(length_scale_mm: float) -> np.ndarray:
    """Per-row weights turning (v [m], ω [rad]) into mm-equivalent residuals."""
    row = np.array([MM_PER_M] * 3 + [length_scale_mm] * 3)
    return np.tile(row, 2)


class RigidTwistModel:
    """The twisted rigid chain with both least-squares routes (see module docstring).

    length_scale_mm: L > 0 [mm]. Build once per geometry; `pinocchio(d_mm)` and
    `casadi(d_mm)` solve one reading each.
    """

    def __init__(self, tg: TwistGeometry, length_scale_mm: float = DEFAULT_LENGTH_SCALE_MM) -> None:
        if not isinstance(tg, TwistGeometry):
            raise InputError(f"expected a TwistGeometry, got {type(tg).__name__}")
        scale = float(length_scale_mm)
        if not np.isfinite(scale) or scale <= 0:
            raise InputError(f"length_scale_mm: expected > 0 mm, got {length_scale_mm!r}")
        self.twist = tg
        self.length_scale_mm = scale
        urdf = generate_twist_urdf(tg, STROKES_MM)  # joint limits only: the solve ignores them
        loop = parse_closed_loop_model(
            urdf, generate_loop_yaml(tg.geometry), "<twisted URDF>", "<loop YAML>"
        )
        self.solver = ClosedLoopSolver(loop)
        self.chain = UrdfChain.from_string(urdf, "<twisted URDF>")
        self._w = _weights_m(scale)
        self._nlp = None

    # ------------------------------------------------------------ Pinocchio
    def _pin_q(self, d_mm, passive) -> np.ndarray:
        q = self.solver.configuration(d_mm)
        q[self.solver.passive_q_indices] = passive
        return q

    def pinocchio(self, d_mm, passive_init=None) -> RigidClosure:
        """Weighted Gauss-Newton on Pinocchio's closure error (route "pinocchio")."""
        solver, w = self.solver, self._w
        idx = solver.passive_q_indices
        if passive_init is None:
            passive_init = solver.solve(d_mm, check=False).q[idx]
        q = self._pin_q(d_mm, passive_init)
        it = 0
        while it < _GN_MAX_ITER:
            it += 1
            r = w * solver.closure_error(q)
            jac = w[:, None] * solver.closure_jacobian(q)[:, idx]
            step, *_ = np.linalg.lstsq(jac, r, rcond=None)
            q[idx] -= step
            if float(np.max(np.abs(jac.T @ r))) <= _GN_GRAD_TOL * max(1.0, float(r @ r)):
                break
            if float(np.max(np.abs(step))) < 1e-15:
                break
        err = solver.closure_error(q)
        return self._result(d_mm, q[idx], err, it, "pinocchio")

    # ------------------------------------------------------------ CasADi
    def _build_nlp(self):
        chain = self.chain
        names = chain.joint_names
        passive = [names.index(j) for j in PASSIVE_JOINTS]
        motor = [names.index(j) for j in MOTOR_JOINTS]
        x = ca.SX.sym("passive_rad", len(passive))
        d_m = ca.SX.sym("d_m", 3)
        q = [None] * chain.nq
        for k, i in enumerate(passive):
            q[i] = x[k]
        for k, i in enumerate(motor):
            q[i] = d_m[k]
        err = closure_log6_expr(chain, ca.vertcat(*q))
        r = ca.DM(self._w) * err
        nlp = {"x": x, "p": d_m, "f": 0.5 * ca.dot(r, r)}
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.tol": 1e-14,
            "ipopt.acceptable_tol": 1e-12,
            "ipopt.max_iter": 200,
            "ipopt.sb": "yes",
        }
        self._nlp = ca.nlpsol("rigid_twist_ls", "ipopt", nlp, opts)
        self._err_fun = ca.Function("closure_err", [x, d_m], [err])

    def casadi(self, d_mm, passive_init=None) -> RigidClosure:
        """IPOPT on the symbolic chain (route "casadi"); start: Pinocchio's
        `solve(check=False)` point unless `passive_init` [9] is given."""
        if self._nlp is None:
            self._build_nlp()
        if passive_init is None:
            idx = self.solver.passive_q_indices
            passive_init = self.solver.solve(d_mm, check=False).q[idx]
        d_m = mm_to_m(np.asarray(d_mm, dtype=float))
        sol = self._nlp(x0=np.asarray(passive_init, dtype=float), p=d_m)
        stats = self._nlp.stats()
        if not stats["success"] and stats["return_status"] not in (
            "Solved_To_Acceptable_Level",
            "Search_Direction_Becomes_Too_Small",
        ):
            raise ConvergenceError(
                f"rigid twist least squares (IPOPT) failed at d_mm = {list(d_mm)}: "
                f"{stats['return_status']}"
            )
        x = np.array(sol["x"]).reshape(-1)
        err = np.array(self._err_fun(x, d_m)).reshape(-1)
        return self._result(d_mm, x, err, int(stats["iter_count"]), "casadi")

    # ------------------------------------------------------------ result
    def _result(self, d_mm, passive, err, iterations, route) -> RigidClosure:
        pairs = np.asarray(err, dtype=float).reshape(2, 6)
        v_mm = m_to_mm(pairs[:, :3])
        omega = pairs[:, 3:]
        out = np.hstack([v_mm, omega]).reshape(-1)
        res = float(np.sqrt(np.sum(v_mm**2) + self.length_scale_mm**2 * np.sum(omega**2)))
        return RigidClosure(
            d_mm=read_only(np.asarray(d_mm, dtype=float)),
            passive_rad=read_only(passive),
            error=read_only(out),
            residual_mm=res,
            length_scale_mm=self.length_scale_mm,
            max_translation_mm=float(np.abs(v_mm).max()),
            max_rotation_rad=float(np.abs(omega).max()),
            iterations=int(iterations),
            route=route,
        )
