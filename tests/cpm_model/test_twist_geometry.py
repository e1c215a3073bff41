"""Twist geometry and robot descriptions: zero twist closes on the plane model, axes tilted
as stated."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from cpm_model.chain import UrdfChain
from cpm_model.closed_loop import ClosedLoopSolver
from cpm_model.errors import InputError
from cpm_model.geometry import assemble, perturb_design
from cpm_model.machine import STROKES_MM, default_designs, nominal_geometry
from cpm_model.plane import PlaneModel
from cpm_model.robot_files import parse_closed_loop_model
from cpm_model.twist_closure import log6_small_expr
from cpm_model.twist_geometry import TwistGeometry, twist_from_deg
from cpm_model.twist_urdf import (
    BENDING_JOINTS,
    bending_axes,
    generate_compliant_urdf,
    generate_twist_mjcf,
    generate_twist_urdf,
)
from cpm_model.urdf_gen import generate_loop_yaml, generate_urdf


@pytest.fixture(scope="module")
def geometry():
    return nominal_geometry()


@pytest.mark.parametrize("seed", [None, 4])
def test_zero_twist_descriptions_close_on_the_plane_model(seed):
    """Without twist the descriptions are the rigid chain: the closed-loop platform
    position equals the plane model of the same geometry (exact for parallel axes)."""
    rng = np.random.default_rng(seed)
    geometry = (
        nominal_geometry()
        if seed is None
        else assemble([perturb_design(d, rng) for d in default_designs()])
    )
    zero = TwistGeometry(geometry, np.zeros((3, 2)))
    for i in range(3):
        for axis in zero.joint_axes(i):
            assert np.array_equal(axis, geometry.limbs[i].revolute_axis)
    loop = parse_closed_loop_model(
        generate_twist_urdf(zero, STROKES_MM), generate_loop_yaml(geometry)
    )
    solvers = (
        ClosedLoopSolver(loop),
        ClosedLoopSolver.from_mjcf(generate_twist_mjcf(zero, STROKES_MM)),
    )
    plane = PlaneModel(geometry.plane_params())
    readings = rng.uniform(0.0, 1.0, (8, 3)) * np.array(STROKES_MM)
    for solver in solvers:
        for d in readings:
            p_mm = solver.solve(d).platform_position_mm
            np.testing.assert_allclose(p_mm, plane.forward(d), rtol=0, atol=1e-9)


def test_twist_angles_between_adjacent_axes(geometry):
    rng = np.random.default_rng(3)
    tw = rng.uniform(-1e-3, 1e-3, size=(3, 2))
    tg = TwistGeometry(geometry, tw)
    for i in range(3):
        a, m, b = tg.joint_axes(i)
        e1, e2 = tg.twist_directions(i)
        # signed angle about the stated direction
        assert np.arctan2(np.cross(a, m) @ e1, a @ m) == pytest.approx(tw[i, 0], abs=1e-15)
        assert np.arctan2(np.cross(m, b) @ e2, m @ b) == pytest.approx(tw[i, 1], abs=1e-15)
        assert abs(e1 @ a) < 1e-15 and abs(e2 @ m) < 1e-15


def test_twisted_urdf_axes_and_unchanged_home(geometry):
    tg = twist_from_deg(geometry, 0.05)
    urdf = generate_twist_urdf(tg, STROKES_MM)
    model = pin.buildModelFromXML(urdf)
    chain = UrdfChain.from_string(urdf)
    nominal = UrdfChain.from_string(generate_urdf(geometry, STROKES_MM))
    q0 = np.zeros(chain.nq)
    for link in ("platform", "closedloop2_A", "closedloop3_B"):
        assert np.allclose(chain.placement(q0, link), nominal.placement(q0, link), atol=1e-15)
    data = model.createData()
    pin.computeJointJacobians(model, data, pin.neutral(model))
    for limb, joint in ((1, "limb2_B"), (2, "limb3_M")):
        jid = model.getJointId(joint)
        column = pin.getJointJacobian(model, data, jid, pin.WORLD)[:, model.joints[jid].idx_v]
        expected = tg.joint_axes(limb)[2 if joint.endswith("_B") else 1]
        np.testing.assert_allclose(column[3:], expected, atol=1e-15)
    assert repr(float(tg.joint_axes(1)[2][0])) in urdf


def test_compliant_urdf_structure(geometry):
    tg = twist_from_deg(geometry, 0.02)
    text = generate_compliant_urdf(tg, STROKES_MM)
    chain = UrdfChain.from_string(text)
    assert chain.nq == 30 and set(BENDING_JOINTS) <= set(chain.joint_names)
    rigid = UrdfChain.from_string(generate_twist_urdf(tg, STROKES_MM))
    model = pin.buildModelFromXML(text)
    assert model.nq == 30
    q_rigid = np.random.default_rng(0).uniform(-0.3, 0.3, rigid.nq)
    q = np.zeros(chain.nq)
    for name, value in zip(rigid.joint_names, q_rigid, strict=True):
        q[chain.joint_names.index(name)] = value
    # zero bending: the same tree FK as the rigid twisted chain
    assert np.allclose(chain.placement(q, "platform"), rigid.placement(q_rigid, "platform"))
    for joint, (b1, b2) in bending_axes(tg).items():
        limb, j = int(joint[4]) - 1, "AMB".index(joint[-1])
        a = tg.joint_axes(limb)[j]
        assert abs(a @ b1) < 1e-14 and abs(a @ b2) < 1e-14 and abs(b1 @ b2) < 1e-14


def test_log6_series_matches_pinocchio():
    rng = np.random.default_rng(1)
    t = ca.SX.sym("t", 4, 4)
    fun = ca.Function("log6", [t], [log6_small_expr(t)])
    for _ in range(20):
        m = pin.exp6(pin.Motion(np.concatenate([rng.normal(0, 0.5, 3), rng.normal(0, 3e-3, 3)])))
        expected = pin.log6(m).vector
        got = np.array(fun(m.homogeneous)).reshape(-1)
        assert np.allclose(got, expected, rtol=0, atol=1e-12)  # m, rad: 1e-9 mm


@pytest.mark.parametrize("bad", [np.full((3, 2), np.radians(2.0)), np.zeros(6), [[np.nan] * 2] * 3])
def test_bad_twist_is_input_error(geometry, bad):
    with pytest.raises(InputError):
        TwistGeometry(geometry, bad)
