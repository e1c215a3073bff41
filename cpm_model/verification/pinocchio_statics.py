"""Static deflection under gravity of the compliant chain, computed with Pinocchio.

A second implementation of the gravity equilibrium, independent of the CasADi chain
of `cpm_model.joint_errors.compliance`: it works on the robot description instead, the tree
URDF of `urdf_gen.generate_urdf` with two bending revolute DOF after each of the nine
revolute joints (axes b_x, b_y of `cpm_model.kinematics.joint_frames`, at the joint's point,
turning with it), closed by the two 6-D loops of `urdf_gen.CLOSURE_PAIRS`.

Model. The prismatic joints are fixed at the readings (rigid actuators and guides);
each of the 18 bending DOF is a rotational spring of stiffness k [N·m/rad]; the nine
passive revolute angles are free; the platform and the links are rigid. Loads: the
URDF inertials (masses and centres of mass of every body, from the machine's
material and sections) and a payload point mass at a point of the platform frame
(origin at P, axes parallel to the base at home), under a gravity vector in the base
frame. At readings d the equilibrium minimises

    E(x) = ½ k Σ θ² + V(q)   [J],   V = −Σ m gᵀc (Pinocchio's potential energy)

over the 27 free coordinates x (passive angles and θ) subject to the closure
c(x) = log6(ᴬM_B) = 0 of both pairs (12 equations, Pinocchio frame placements). It is
solved by Newton steps on the KKT conditions

    ∇V + kθ + Jᵀλ = 0,   c = 0

(∇V = Pinocchio's generalized gravity, its derivative from Pinocchio, J the exact
derivative of log6 from the frame Jacobians; the curvature of the constraints,
Σ λ_i ∇²c_i, by central differences of Jᵀλ), from the rigid closed-loop assembly at
the same readings, which is the equilibrium without gravity (θ = 0, λ = 0). The
deflection is the loaded minus the unloaded platform placement at the same readings.

Reactions. −Jᵀλ is the generalized force of the closure; the wrench the platform
receives at closure frame B of pair k is −Jlog6(ᴬM_B)ᵀλ_k (frame B) and limb k's end
the opposite. The force each actuator exerts on its slider along the joint axis
[N] is the prismatic component of ∇V + Jᵀλ (by the envelope theorem, ∂E*/∂q_P at the
equilibrium energy E*); the base reaction is the wrench transmitted by the three
prismatic joints (Pinocchio's RNEA with the closure wrenches as external forces).

Units: readings, positions and deflections in mm, angles in rad, moments in N·m,
forces in N; metres only inside, converted by `cpm_model.core.units`. Frame: ``base``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.units import MM_PER_M, mm_to_m
from cpm_model.core.validation import bounded_float, frozen_rows, point_mm, read_only, vector3
from cpm_model.descriptions.generation import (
    CLOSURE_PAIRS,
    MOTOR_JOINTS,
    PASSIVE_JOINTS,
    generate_urdf,
)
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.kinematics.joint_frames import joint_frames
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "PinocchioStatics",
    "StaticDeflection",
    "StaticEquilibrium",
    "pinocchio_deflection_mm",
]

_STATIONARITY_TOL = 1e-11
"""Convergence: max |∇V + kθ + Jᵀλ| ≤ tol · (largest of |∇V| and 1 N·m) [N·m or N]."""
_CLOSURE_TOL_M = 1e-14
"""Convergence: max |c| ≤ this [m or rad] (~100x the float64 floor of a 1 m chain)."""
_MAX_ITERATIONS = 30
_FD_STEP_RAD = 1e-6  # central-difference step of the constraint curvature [rad]
_RIGID_TOL = 1e-14  # rigid assembly: max |c| [m or rad]
_RIGID_DAMPING = 1e-12
_MAX_STEP_RAD = 0.2


@dataclass(frozen=True)
class StaticEquilibrium:
    """One equilibrium at readings d_mm [3, mm].

    q: Pinocchio configuration [nq] (prismatic joints in m, revolute in rad).
    multipliers: λ [12] of the closure log6(ᴬM_B) = (v [m], ω [rad]) per pair.
    platform_mm: P [3, base frame, mm]; platform_rotation: [3 x 3] platform
    orientation in the base frame. bending_rad: [9 x 2] θ (b_x, b_y) of
    `urdf_gen.PASSIVE_JOINTS`. energy_J: E at the equilibrium [J].
    actuator_force_N: [3] force each actuator exerts on its slider along its axis
    [N]. base_force_N: [3] total force the base exerts on the moving chain through
    the prismatic joints (base frame) [N]. iterations: Newton steps taken.
    stationarity: max |∇V + kθ + Jᵀλ| over the free coordinates [N·m];
    closure: max |c| [m or rad].
    """

    d_mm: np.ndarray
    q: np.ndarray
    multipliers: np.ndarray
    platform_mm: np.ndarray
    platform_rotation: np.ndarray
    bending_rad: np.ndarray
    energy_J: float
    actuator_force_N: np.ndarray
    base_force_N: np.ndarray
    iterations: int
    stationarity: float
    closure: float


@dataclass(frozen=True)
class StaticDeflection:
    """Deflection under gravity at n readings (loaded minus unloaded equilibrium).

    d_mm: [n x 3] readings [mm]. position_mm: [n x 3] displacement of the platform
    point P [mm, base frame]. rotation_rad: [n x 3] rotation vector of the platform,
    log3(R_loaded R_unloadedᵀ) [rad, base frame]. bending_rad: [n x 9 x 2] bending
    angles θ (b_x, b_y) of the revolute joints `urdf_gen.PASSIVE_JOINTS` [rad];
    moment_Nm: [n x 9 x 2] the moments k θ they carry [N·m]. actuator_force_N:
    [n x 3] force of each actuator on its slider along its axis under the load [N]
    (the unloaded chain needs none). base_force_N: [n x 3] force of the base on the
    moving chain [N, base frame] (the total weight, reversed). bearing_Nm_per_rad,
    payload_kg, payload_com_mm (platform frame), gravity_m_s2 (base frame): the
    inputs. total_mass_kg: the moving mass plus the payload [kg].
    """

    d_mm: np.ndarray
    position_mm: np.ndarray
    rotation_rad: np.ndarray
    bending_rad: np.ndarray
    moment_Nm: np.ndarray
    actuator_force_N: np.ndarray
    base_force_N: np.ndarray
    bearing_Nm_per_rad: float
    payload_kg: float
    payload_com_mm: np.ndarray
    gravity_m_s2: np.ndarray
    total_mass_kg: float


def _bending_axes(geometry: FullGeometry) -> dict[str, tuple[ArrayLike, ArrayLike]]:
    frames = joint_frames(geometry)
    return {joint: (frames[joint].b_x, frames[joint].b_y) for joint in PASSIVE_JOINTS}


class PinocchioStatics:
    """The compliant chain of the machine with its loads, as a Pinocchio model.

    bearing_Nm_per_rad: stiffness k of every bending DOF [N·m/rad, > 0];
    payload_kg [≥ 0] at payload_com_mm [mm, platform frame]; gravity_m_s2 [3, base
    frame, m/s²]. Holds preallocated Pinocchio data: one object per thread.
    """

    def __init__(
        self,
        machine: object,  # a MachineSpec (checked); so typed for the API pages' links
        *,
        bearing_Nm_per_rad: float,
        payload_kg: float = 0.0,
        payload_com_mm: ArrayLike = (0.0, 0.0, 0.0),
        gravity_m_s2: ArrayLike = (0.0, 0.0, -9.80665),
    ) -> None:
        if not isinstance(machine, MachineSpec):
            raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
        self.bearing_Nm_per_rad = bounded_float(
            bearing_Nm_per_rad, "bearing_Nm_per_rad", 0.0, strict=True
        )
        self.payload_kg = bounded_float(payload_kg, "payload_kg", 0.0)
        self.payload_com_mm = point_mm(payload_com_mm, "payload_com_mm")
        self.gravity_m_s2 = vector3(gravity_m_s2, "gravity_m_s2")
        geometry = machine.geometry()
        urdf = generate_urdf(geometry, machine=machine, bending_axes=_bending_axes(geometry))
        model = pin.buildModelFromXML(urdf)
        platform = model.frames[model.getFrameId("platform")]
        if self.payload_kg > 0.0:
            payload = pin.Inertia(
                self.payload_kg, np.asarray(mm_to_m(self.payload_com_mm)), np.zeros((3, 3))
            )
            model.appendBodyToJoint(platform.parentJoint, payload, platform.placement)
        model.gravity = pin.Motion(np.asarray(self.gravity_m_s2), np.zeros(3))
        self.model = model
        self._data = model.createData()
        self._platform_id = model.getFrameId("platform")
        self._pairs = tuple((model.getFrameId(a), model.getFrameId(b)) for a, b in CLOSURE_PAIRS)
        idx = {model.names[j]: model.joints[j].idx_q for j in range(1, model.njoints)}
        self._motor = np.array([idx[name] for name in MOTOR_JOINTS])
        self._passive = np.array([idx[name] for name in PASSIVE_JOINTS])
        self._bend = np.array([idx[f"{name}_bend{k}"] for name in PASSIVE_JOINTS for k in (1, 2)])
        self._free = np.concatenate([self._passive, self._bend])
        self._stiff = np.zeros(model.nv)
        self._stiff[self._bend] = self.bearing_Nm_per_rad
        self.total_mass_kg = float(sum(inertia.mass for inertia in model.inertias[1:]))

    # ------------------------------------------------------------ pieces
    @property
    def free_indices(self) -> np.ndarray:
        """Indices in q (= in v) of the 27 free coordinates: the nine passive angles
        (`urdf_gen.PASSIVE_JOINTS`), then the 18 bending angles (b_x, b_y per joint)."""
        return self._free.copy()

    @property
    def stiffness(self) -> np.ndarray:
        """Spring stiffness of every coordinate [nv, N·m/rad]: k on the bending DOF, 0
        elsewhere."""
        return self._stiff.copy()

    def platform_placement(self, q: np.ndarray) -> pin.SE3:
        """Placement of the platform frame (at P) in the base frame at q (metres)."""
        pin.framesForwardKinematics(self.model, self._data, q)
        return self._data.oMf[self._platform_id].copy()

    def configuration(self, d_mm: ArrayLike, q: ArrayLike | None = None) -> np.ndarray:
        """q with the prismatic joints at the readings d_mm [mm] (scale 1: q_P = d)."""
        out = pin.neutral(self.model) if q is None else np.array(q, dtype=float)
        out[self._motor] = mm_to_m(vector3(d_mm, "d_mm"))
        return out

    def energy_J(self, q: np.ndarray) -> float:
        """E(q) = ½ k Σ θ² + V(q) [J]."""
        theta = np.asarray(q)[self._bend]
        elastic = 0.5 * self.bearing_Nm_per_rad * float(theta @ theta)
        return elastic + float(pin.computePotentialEnergy(self.model, self._data, q))

    def closure(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(c [12], ∂c/∂q [12 x nv]): per pair log6(ᴬM_B) = (v [m], ω [rad]) and its
        exact derivative Jlog6(ᴬM_B) (J_B − Ad(ᴮM_A) J_A), frame Jacobians LOCAL."""
        model, data = self.model, self._data
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        c = np.zeros(6 * len(self._pairs))
        jac = np.zeros((c.size, model.nv))
        for k, (fa, fb) in enumerate(self._pairs):
            a_m_b = data.oMf[fa].actInv(data.oMf[fb])
            local = pin.ReferenceFrame.LOCAL
            j_a = pin.getFrameJacobian(model, data, fa, local)
            j_b = pin.getFrameJacobian(model, data, fb, local)
            c[6 * k : 6 * k + 6] = pin.log6(a_m_b).vector
            jac[6 * k : 6 * k + 6] = pin.Jlog6(a_m_b) @ (j_b - a_m_b.toActionMatrixInverse() @ j_a)
        return c, jac

    def gradient(self, q: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """∇V + kθ + Jᵀλ [nv] (N·m for revolute, N for prismatic coordinates)."""
        _, jac = self.closure(q)
        g = pin.computeGeneralizedGravity(self.model, self._data, q)
        return g + self._stiff * q + jac.T @ lam

    def closure_wrenches(self, q: np.ndarray, lam: np.ndarray) -> list[pin.Force]:
        """External forces (LOCAL joint frames) of the closure on the tree: per pair
        the wrench on B is −Jlog6ᵀλ (frame B), on A its opposite."""
        model, data = self.model, self._data
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        fext = [pin.Force.Zero() for _ in range(model.njoints)]
        for k, (fa, fb) in enumerate(self._pairs):
            a_m_b = data.oMf[fa].actInv(data.oMf[fb])
            w_b = pin.Force(-pin.Jlog6(a_m_b).T @ lam[6 * k : 6 * k + 6])
            for frame_id, w in ((fb, w_b), (fa, -a_m_b.act(w_b))):
                frame = model.frames[frame_id]
                fext[frame.parentJoint] += frame.placement.act(w)
        return fext

    def base_force_N(self, q: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Force [3, N, base frame] the base exerts on the chain through the three
        prismatic joints, with the closure wrenches of λ (RNEA at rest)."""
        model, data = self.model, self._data
        pin.rnea(
            model, data, q, np.zeros(model.nv), np.zeros(model.nv), self.closure_wrenches(q, lam)
        )
        total = np.zeros(3)
        for name in MOTOR_JOINTS:
            j = model.getJointId(name)
            total += data.oMi[j].act(data.f[j]).linear
        return total

    # ------------------------------------------------------------ solves
    def assemble(self, d_mm: ArrayLike, q_init: ArrayLike | None = None) -> np.ndarray:
        """The rigid closed-loop assembly at d_mm (θ = 0; damped Gauss-Newton on the
        nine passive angles): the equilibrium without gravity."""
        q = self.configuration(d_mm, q_init)
        q[self._bend] = 0.0
        for _ in range(_MAX_ITERATIONS):
            c, jac = self.closure(q)
            if float(np.abs(c).max()) <= _RIGID_TOL:
                return q
            jp = jac[:, self._passive]
            step = np.linalg.solve(
                jp.T @ jp + _RIGID_DAMPING * np.eye(jp.shape[1]) * (1 + c @ c), jp.T @ c
            )
            biggest = float(np.abs(step).max())
            if biggest > _MAX_STEP_RAD:
                step *= _MAX_STEP_RAD / biggest
            q[self._passive] -= step
        raise ConvergenceError(
            f"rigid assembly did not converge for d_mm = {np.asarray(d_mm).tolist()}: "
            f"closure {float(np.abs(c).max()):.3g} after {_MAX_ITERATIONS} iterations"
        )

    def _hessian(self, q: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """∂(∇V + kθ + Jᵀλ)/∂x [27 x 27] over the free coordinates: Pinocchio's
        gravity derivative, k, and the constraint curvature by central differences."""
        model, data, free = self.model, self._data, self._free
        dg = pin.computeGeneralizedGravityDerivatives(model, data, q)
        h = dg[np.ix_(free, free)] + np.diag(self._stiff[free])
        for col, i in enumerate(free):
            qp, qm = q.copy(), q.copy()
            qp[i] += _FD_STEP_RAD
            qm[i] -= _FD_STEP_RAD
            jp = self.closure(qp)[1][:, free]
            jm = self.closure(qm)[1][:, free]
            h[:, col] += (jp - jm).T @ lam / (2.0 * _FD_STEP_RAD)
        return 0.5 * (h + h.T)

    def equilibrium(self, d_mm: ArrayLike, q_init: ArrayLike | None = None) -> StaticEquilibrium:
        """The loaded equilibrium at readings d_mm [mm] (Newton on the KKT conditions
        from the rigid assembly, or from q_init's passive and bending angles)."""
        d = vector3(d_mm, "d_mm")
        if q_init is None:
            q = self.assemble(d)
        else:
            q = self.configuration(d, self._check_q(q_init))
        free, n_free = self._free, self._free.size
        lam = np.zeros(6 * len(self._pairs))
        model, data = self.model, self._data
        scale = 1.0
        for iteration in range(_MAX_ITERATIONS + 1):
            c, jac = self.closure(q)
            g = pin.computeGeneralizedGravity(model, data, q)
            scale = max(1.0, float(np.abs(g[free]).max()))
            grad = (g + self._stiff * q + jac.T @ lam)[free]
            stat, clos = float(np.abs(grad).max()), float(np.abs(c).max())
            if stat <= _STATIONARITY_TOL * scale and clos <= _CLOSURE_TOL_M:
                break
            if iteration == _MAX_ITERATIONS:
                raise ConvergenceError(
                    f"gravity equilibrium did not converge for d_mm = {d.tolist()}: "
                    f"stationarity {stat:.3g} N·m, closure {clos:.3g} after "
                    f"{_MAX_ITERATIONS} Newton steps"
                )
            a = jac[:, free]
            kkt = np.block([[self._hessian(q, lam), a.T], [a, np.zeros((c.size, c.size))]])
            step = np.linalg.lstsq(kkt, -np.concatenate([grad, c]), rcond=1e-14)[0]
            q[free] += step[:n_free]
            lam = lam + step[n_free:]
        placement = pin.updateFramePlacement(model, data, self._platform_id)
        g = pin.computeGeneralizedGravity(model, data, q)
        force = (g + jac.T @ lam)[self._motor]  # what the actuators supply
        return StaticEquilibrium(
            d_mm=d,
            q=read_only(q),
            multipliers=read_only(lam),
            platform_mm=read_only(placement.translation * MM_PER_M),
            platform_rotation=read_only(placement.rotation),
            bending_rad=read_only(q[self._bend].reshape(9, 2)),
            energy_J=self.energy_J(q),
            actuator_force_N=read_only(force),
            base_force_N=read_only(self.base_force_N(q, lam)),
            iterations=iteration,
            stationarity=stat,
            closure=clos,
        )

    def _check_q(self, q_init: ArrayLike) -> np.ndarray:
        q = np.array(q_init, dtype=float)
        if q.shape != (self.model.nq,) or not np.all(np.isfinite(q)):
            raise InputError(f"q_init: expected {self.model.nq} finite numbers")
        return q


def pinocchio_deflection_mm(
    machine: MachineSpec,
    d_rows_mm: ArrayLike,
    *,
    bearing_Nm_per_rad: float,
    payload_kg: float = 0.0,
    payload_com_mm: ArrayLike = (0.0, 0.0, 0.0),
    gravity_m_s2: ArrayLike = (0.0, 0.0, -9.80665),
) -> StaticDeflection:
    """Platform deflection under gravity at each row of readings d_rows_mm [n x 3, mm].

    The loaded equilibrium of the compliant chain (module docstring: rigid actuators,
    guides, links and platform; 18 bending springs of bearing_Nm_per_rad [N·m/rad];
    the URDF's masses plus payload_kg at payload_com_mm [mm, platform frame] under
    gravity_m_s2 [m/s², base frame]) minus the unloaded one (the rigid assembly) at
    the same readings. Raises ConvergenceError where a solve does not converge.
    """
    statics = PinocchioStatics(
        machine,
        bearing_Nm_per_rad=bearing_Nm_per_rad,
        payload_kg=payload_kg,
        payload_com_mm=payload_com_mm,
        gravity_m_s2=gravity_m_s2,
    )
    rows = frozen_rows(d_rows_mm, "d_rows_mm")
    n = rows.shape[0]
    position, rotation = np.zeros((n, 3)), np.zeros((n, 3))
    bending = np.zeros((n, 9, 2))
    actuator, base = np.zeros((n, 3)), np.zeros((n, 3))
    q_prev = None
    for r, d in enumerate(rows):
        rigid = statics.assemble(d, q_prev)
        unloaded = statics.platform_placement(rigid)
        start = np.array(rigid)
        if q_prev is not None:  # warm start: the previous row's bending angles
            start[statics.free_indices[9:]] = q_prev[statics.free_indices[9:]]
        eq = statics.equilibrium(d, q_init=start)
        position[r] = eq.platform_mm - unloaded.translation * MM_PER_M
        rotation[r] = pin.log3(eq.platform_rotation @ unloaded.rotation.T)
        bending[r] = eq.bending_rad
        actuator[r] = eq.actuator_force_N
        base[r] = eq.base_force_N
        q_prev = np.array(eq.q)
    return StaticDeflection(
        d_mm=rows,
        position_mm=read_only(position),
        rotation_rad=read_only(rotation),
        bending_rad=read_only(bending),
        moment_Nm=read_only(statics.bearing_Nm_per_rad * bending),
        actuator_force_N=read_only(actuator),
        base_force_N=read_only(base),
        bearing_Nm_per_rad=statics.bearing_Nm_per_rad,
        payload_kg=statics.payload_kg,
        payload_com_mm=statics.payload_com_mm,
        gravity_m_s2=statics.gravity_m_s2,
        total_mass_kg=statics.total_mass_kg,
    )
