"""Compliant equilibrium of a twisted 3-PRRR (paper, section 6: internal torques).

Every revolute joint J gets two bending DOF θ_J1, θ_J2 about axes perpendicular
to it (`twist_urdf.generate_compliant_urdf`), each with stiffness k [N·m/rad].
At fixed actuator readings the equilibrium minimises the elastic energy

    E = ½ Σ_j k_j θ_j²   [J]

over the 9 passive angles and the 18 bending angles, subject to the exact 6D
closure of both loops (`closure="exact"`, 12 equality constraints: the rotation
part of ᴬR_B − I and the translation ᴬp_B, expressed in `length_unit`), solved
with IPOPT on the CasADi chain of `UrdfChain`. Joint reaction torques are
τ_j = k_j θ_j [N·m].

Alternatively (`closure=ClosureSpring(...)`) the welds are springs too, with
energy ½ (k_t ‖v‖² + k_r ‖ω‖²) per pair, (v, ω) = log6(ᴬM_B): as k/k_r → ∞ the
bending vanishes and the passive angles tend to the rigid least-squares point of
`twist_rigid` with the characteristic length L = √(k_r / k_t).

Scaling law: with every k_j multiplied by s the constrained minimiser does not
change (geometry independent of k); energy and torques scale by s.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import casadi as ca
import numpy as np

from .chain import UrdfChain
from .checks import bounded_float, check_fields, frozen_vector, read_only
from .errors import ConvergenceError, InputError
from .machine import STROKES_MM
from .twist_closure import closure_log6_expr, rotation_vector_small_expr
from .twist_geometry import TwistGeometry
from .twist_rigid import RigidTwistModel
from .twist_urdf import BENDING_JOINTS, generate_compliant_urdf
from .units import MM_PER_M, m_to_mm, mm_to_m
from .urdf_gen import CLOSURE_PAIRS, MOTOR_JOINTS, PASSIVE_JOINTS

__all__ = [
    "ClosureSpring",
    "CompliantSolution",
    "CompliantTwistModel",
    "DEFAULT_BENDING_STIFFNESS_NM_PER_RAD",
]

DEFAULT_BENDING_STIFFNESS_NM_PER_RAD = 5.0e4
"""Default bending (tilt) stiffness of a revolute joint [N·m/rad]: the order of a
preloaded angular-contact bearing pair of a ~1 m machine (1e4–1e5 N·m/rad)."""

_K_REF = 1.0e4  # fixed objective scale [N·m/rad], independent of the model's k
_LENGTH_UNITS = {"mm": MM_PER_M, "m": 1.0}
_STALL_CLOSURE = 1e-12  # closure left [length_unit, rad] accepted when IPOPT stalls


@dataclass(frozen=True)
class ClosureSpring:
    """Compliant welds: translational k_t [N/m] and rotational k_r [N·m/rad]."""

    translational_N_per_m: float
    rotational_Nm_per_rad: float

    def __post_init__(self) -> None:
        positive = partial(bounded_float, low=0.0, strict=True)
        check_fields(self, translational_N_per_m=positive, rotational_Nm_per_rad=positive)

    @property
    def length_scale_mm(self) -> float:
        """Characteristic length L = √(k_r / k_t) [mm]."""
        return float(m_to_mm(np.sqrt(self.rotational_Nm_per_rad / self.translational_N_per_m)))


@dataclass(frozen=True)
class CompliantSolution:
    """Compliant equilibrium at one actuator reading (base frame).

    d_mm: readings [3]. platform_position_mm: P [3] [mm].
    platform_rotation_rad: rotation vector of the platform (parasitic rotation) [3].
    passive_rad: [9] in PASSIVE_JOINTS order. bending_rad: [18] in BENDING_JOINTS order.
    joint_torque_Nm: [18] reaction torques k θ [N·m] (same order).
    energy_J: ½ Σ k θ² (+ weld springs) [J]. closure_mm / closure_rad: largest
    closure translation / rotation left [mm, rad] (≈ 0 with exact closure).
    iterations: IPOPT iterations.
    """

    d_mm: np.ndarray
    platform_position_mm: np.ndarray
    platform_rotation_rad: np.ndarray
    passive_rad: np.ndarray
    bending_rad: np.ndarray
    joint_torque_Nm: np.ndarray
    energy_J: float
    closure_mm: float
    closure_rad: float
    iterations: int

    @property
    def max_joint_torque_Nm(self) -> float:
        """Largest bending moment of a joint, |(τ_J1, τ_J2)| over the nine joints [N·m]."""
        pairs = self.joint_torque_Nm.reshape(9, 2)
        return float(np.max(np.linalg.norm(pairs, axis=1)))


def _stiffness(value) -> np.ndarray:
    try:
        k = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"stiffness: expected N·m/rad numbers, got {value!r}") from None
    if k.size == 1:
        k = np.full(len(BENDING_JOINTS), float(k[0]))
    if k.shape != (len(BENDING_JOINTS),) or not np.all(np.isfinite(k)) or np.any(k <= 0):
        raise InputError(
            f"stiffness: expected one or {len(BENDING_JOINTS)} finite values > 0 N·m/rad, "
            f"got {np.asarray(value).tolist()}"
        )
    return k


class CompliantTwistModel:
    """Compliant twisted chain (module docstring).

    stiffness_Nm_per_rad: one value or [18] (BENDING_JOINTS order), > 0.
    closure: "exact" or a `ClosureSpring`. length_unit: "mm" or "m", the unit of
    the translation constraints inside the NLP (results do not depend on it).
    """

    def __init__(
        self,
        tg: TwistGeometry,
        stiffness_Nm_per_rad=DEFAULT_BENDING_STIFFNESS_NM_PER_RAD,
        closure="exact",
        length_unit: str = "mm",
    ) -> None:
        if not isinstance(tg, TwistGeometry):
            raise InputError(f"expected a TwistGeometry, got {type(tg).__name__}")
        if length_unit not in _LENGTH_UNITS:
            raise InputError(f"length_unit: expected 'mm' or 'm', got {length_unit!r}")
        if not (closure == "exact" or isinstance(closure, ClosureSpring)):
            raise InputError(f"closure: expected 'exact' or a ClosureSpring, got {closure!r}")
        self.twist = tg
        self.stiffness_Nm_per_rad = read_only(_stiffness(stiffness_Nm_per_rad))
        self.closure = closure
        self.length_unit = length_unit
        self.rigid = RigidTwistModel(tg)
        text = generate_compliant_urdf(tg, STROKES_MM)  # limits do not enter the model
        self.chain = UrdfChain.from_string(text, "<compliant URDF>")
        self._build()

    def _build(self) -> None:
        chain = self.chain
        names = chain.joint_names
        passive = [names.index(j) for j in PASSIVE_JOINTS]
        bending = [names.index(j) for j in BENDING_JOINTS]
        motor = [names.index(j) for j in MOTOR_JOINTS]
        x = ca.SX.sym("x", len(passive) + len(bending))
        d_m = ca.SX.sym("d_m", 3)
        q = [None] * chain.nq
        for k, i in enumerate(passive + bending):
            q[i] = x[k]
        for k, i in enumerate(motor):
            q[i] = d_m[k]
        q = ca.vertcat(*q)
        theta = x[len(passive) :]
        k = ca.DM(self.stiffness_Nm_per_rad)
        energy = 0.5 * ca.dot(k * theta, theta)
        log6 = closure_log6_expr(chain, q)
        unit = _LENGTH_UNITS[self.length_unit]
        g = []
        for a_name, b_name in CLOSURE_PAIRS:
            t_a, t_b = chain.placement_expr(q, a_name), chain.placement_expr(q, b_name)
            rel_rot = ca.mtimes(t_a[:3, :3].T, t_b[:3, :3])
            g.append(unit * ca.mtimes(t_a[:3, :3].T, t_b[:3, 3] - t_a[:3, 3]))
            g.append(
                0.5
                * ca.vertcat(
                    rel_rot[2, 1] - rel_rot[1, 2],
                    rel_rot[0, 2] - rel_rot[2, 0],
                    rel_rot[1, 0] - rel_rot[0, 1],
                )
            )
        g = ca.vertcat(*g)
        if isinstance(self.closure, ClosureSpring):
            kt, kr = self.closure.translational_N_per_m, self.closure.rotational_Nm_per_rad
            w = ca.DM(np.tile([kt] * 3 + [kr] * 3, 2))
            energy = energy + 0.5 * ca.dot(w * log6, log6)
            nlp = {"x": x, "p": d_m, "f": energy / _K_REF * 1e6}
        else:
            nlp = {"x": x, "p": d_m, "f": energy / _K_REF * 1e6, "g": g}
        opts = {
            "ipopt.print_level": 0,
            "print_time": False,
            "ipopt.tol": 1e-14,
            "ipopt.acceptable_tol": 1e-11,
            "ipopt.constr_viol_tol": 1e-14,
            "ipopt.max_iter": 300,
            "ipopt.sb": "yes",
        }
        self._nlp = ca.nlpsol("compliant_twist", "ipopt", nlp, opts)
        platform = chain.placement_expr(q, "platform")
        self._eval = ca.Function(
            "compliant_eval",
            [x, d_m],
            [energy, platform[:3, 3], rotation_vector_small_expr(platform[:3, :3]), log6],
        )
        self._energy_fun = ca.Function("compliant_energy", [x, d_m], [energy])
        self._g_fun = ca.Function("compliant_closure", [x, d_m], [g])
        self._n_passive = len(passive)

    def energy_J(self, passive_rad, bending_rad, d_mm) -> float:
        """Elastic energy [J] at the given angles (closure not enforced)."""
        x = np.concatenate([np.asarray(passive_rad, float), np.asarray(bending_rad, float)])
        return float(self._energy_fun(x, mm_to_m(np.asarray(d_mm, dtype=float))))

    def closure_error(self, passive_rad, bending_rad, d_mm) -> np.ndarray:
        """[12] exact-closure constraint values (translation in `length_unit`, rad)."""
        x = np.concatenate([np.asarray(passive_rad, float), np.asarray(bending_rad, float)])
        return np.array(self._g_fun(x, mm_to_m(np.asarray(d_mm, dtype=float)))).reshape(-1)

    def solve(self, d_mm, passive_init=None) -> CompliantSolution:
        """Equilibrium at readings d_mm [mm]; start: the rigid least-squares point
        (Pinocchio, L = 1000 mm) with zero bending, unless `passive_init` [9]."""
        d = frozen_vector(d_mm, 3, "d_mm")
        if passive_init is None:
            passive_init = self.rigid.pinocchio(d).passive_rad
        x0 = np.concatenate([np.asarray(passive_init, float), np.zeros(len(BENDING_JOINTS))])
        d_m = mm_to_m(d)
        bounds = {} if isinstance(self.closure, ClosureSpring) else {"lbg": 0.0, "ubg": 0.0}
        sol = self._nlp(x0=x0, p=d_m, **bounds)
        stats = self._nlp.stats()
        x = np.array(sol["x"]).reshape(-1)
        energy, pos_m, rot, log6 = (np.array(v).reshape(-1) for v in self._eval(x, d_m))
        pairs = log6.reshape(2, 6)
        status = stats["return_status"]
        tiny_step = status == "Search_Direction_Becomes_Too_Small" and (
            isinstance(self.closure, ClosureSpring)
            or float(np.abs(np.array(self._g_fun(x, d_m))).max()) < _STALL_CLOSURE
        )
        if not (stats["success"] or status == "Solved_To_Acceptable_Level" or tiny_step):
            raise ConvergenceError(
                f"compliant twist equilibrium (IPOPT) failed at d_mm = {d.tolist()}: {status}"
            )
        theta = x[self._n_passive :]
        return CompliantSolution(
            d_mm=read_only(d),
            platform_position_mm=read_only(m_to_mm(pos_m)),
            platform_rotation_rad=read_only(rot),
            passive_rad=read_only(x[: self._n_passive]),
            bending_rad=read_only(theta),
            joint_torque_Nm=read_only(self.stiffness_Nm_per_rad * theta),
            energy_J=float(energy[0]),
            closure_mm=float(np.abs(m_to_mm(pairs[:, :3])).max()),
            closure_rad=float(np.abs(pairs[:, 3:]).max()),
            iterations=int(stats["iter_count"]),
        )
