"""The compliant equilibrium of the error chain against an independent reference:
Pinocchio's closed loop on a URDF generated with the actual (twisted, tilted) axes and
two bending joints after every revolute joint, the energy ½ θᵀKθ made stationary on
the exact closure by a numpy SQP (KKT steps with Pinocchio's log6 Jacobians)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.descriptions.generation import PASSIVE_JOINTS, generate_loop_yaml, generate_urdf
from cpm_model.descriptions.loading import parse_closed_loop_model
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.joint_errors.model import parse_error_model
from cpm_model.kinematics.joint_frames import joint_frames
from cpm_model.machines.builtin import STROKES_MM, nominal_geometry
from cpm_model.machines.stiffness import MATERIALS, ChainStiffness, LinkSection, Material

MODEL = parse_error_model(
    'axis_reference = "previous"\n[[errors]]\njoints = "limb*_[MB]"\nparams = ["axis"]\n'
)
READINGS = [(400.0, 400.0, 300.0), (100.0, 300.0, 50.0)]
STIFFNESS = {
    "bearings": ChainStiffness(5e4, "test bearing"),
    "links": ChainStiffness(
        5e4,
        "test bearing",
        Material("aluminium", *MATERIALS["aluminium"]),
        LinkSection("rectangular", 40.0, 40.0, 0.0),
    ),
}


class _PinocchioCompliance:
    """Equilibrium of the bending URDF: min ½ θᵀKθ subject to log6(ᴬM_B) = 0."""

    def __init__(self, geometry, axes, k_joints):
        frames = joint_frames(geometry)
        bends = {j: (frames[j].b_x, frames[j].b_y) for j in PASSIVE_JOINTS}
        urdf = generate_urdf(geometry, STROKES_MM, joint_axes=axes, bending_axes=bends)
        loop = parse_closed_loop_model(urdf, generate_loop_yaml(geometry))
        self.model, self.data = loop.model, loop.model.createData()
        self.pairs = [(cm, cm.createData()) for cm in loop.constraints]
        names = [*PASSIVE_JOINTS, *(f"{j}_bend{k}" for j in PASSIVE_JOINTS for k in (1, 2))]
        self.idx = np.array([self.model.joints[self.model.getJointId(n)].idx_q for n in names])
        self.motor = np.array(
            [self.model.joints[self.model.getJointId(f"limb{i}_P")].idx_q for i in (1, 2, 3)]
        )
        self.k = np.zeros((27, 27))
        for j in range(9):
            self.k[9 + 2 * j : 11 + 2 * j, 9 + 2 * j : 11 + 2 * j] = k_joints[j]
        rigid = generate_urdf(geometry, STROKES_MM, joint_axes=axes)
        self.rigid = ClosedLoopSolver(parse_closed_loop_model(rigid, generate_loop_yaml(geometry)))
        self.platform = self.model.getFrameId("platform")

    def _closure(self, q):
        pin.computeJointJacobians(self.model, self.data, q)
        rows, jac = [], []
        for cm, cd in self.pairs:
            cm.calc(self.model, self.data, cd)
            rows.append(cd.constraint_position_error.copy())
            a_m_b = cd.c1Mc2
            left = pin.Jlog6(a_m_b) @ a_m_b.toActionMatrixInverse()
            jac.append(left @ cm.jacobian(self.model, self.data, cd))
        return np.concatenate(rows), np.vstack(jac)[:, self.idx]  # nv = nq here

    def solve(self, d_mm):
        start = self.rigid.solve(d_mm, check=False, max_iterations=200)
        x = np.concatenate([start.q[self.rigid.passive_q_indices], np.zeros(18)])
        q = pin.neutral(self.model)
        q[self.motor] = np.asarray(d_mm) * 1e-3
        for _ in range(60):
            q[self.idx] = x
            c, a = self._closure(q)
            kkt = np.block([[self.k, a.T], [a, np.zeros((12, 12))]])
            step = np.linalg.solve(kkt, -np.concatenate([self.k @ x, c]))[:27]
            x = x + step
            if np.abs(step).max() < 1e-15:
                break
        q[self.idx] = x
        c, _ = self._closure(q)
        assert np.abs(c).max() < 1e-13
        pin.framesForwardKinematics(self.model, self.data, q)
        p_mm = self.data.oMf[self.platform].translation * 1e3
        moments = (self.k @ x)[9:].reshape(9, 2)
        return p_mm, moments


@pytest.mark.parametrize("case", sorted(STIFFNESS))
def test_equilibrium_matches_pinocchio_on_the_bending_urdf(case):
    geometry = nominal_geometry()
    rng = np.random.default_rng(5)
    e = np.radians(0.01) * rng.uniform(-1.0, 1.0, len(MODEL))
    chain = ErrorChain(geometry, MODEL)
    ours = CompliantErrorChain(chain, STIFFNESS[case])
    ref = _PinocchioCompliance(
        geometry, chain.joint_axes(e), STIFFNESS[case].joint_matrices(geometry)
    )
    for d in READINGS:
        s = ours.solve(d, e)
        p_mm, moments = ref.solve(d)
        assert np.linalg.norm(s.displacement_mm) > 0.01  # a real signal (≥ 10 µm)
        np.testing.assert_allclose(s.platform_position_mm, p_mm, rtol=0, atol=1e-9)
        np.testing.assert_allclose(s.joint_moment_Nm, moments, rtol=1e-7, atol=1e-9)
