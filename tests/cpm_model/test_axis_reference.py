"""Axis errors relative to the previous axis, the closure metric options of the error
chain, and robot descriptions with per-joint axes.

Ground truth: axes built here with scipy rotations (Denavit–Hartenberg twist about the
common normal), Pinocchio's closed loop on a URDF and an MJCF generated with those
axes (its log6 closure error and its least-squares assembly), the plane model.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from cpm_model.core.exceptions import InputError
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.descriptions.generation import generate_loop_yaml, generate_mjcf, generate_urdf
from cpm_model.descriptions.loading import parse_closed_loop_model
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.model import error_model, parse_error_model
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.builtin import STROKES_MM, nominal_geometry

AXES_PREVIOUS = (
    'axis_reference = "previous"\n[[errors]]\njoints = "limb*_[MB]"\nparams = ["axis"]\n'
)
READINGS = [(120.0, 310.0, 40.0), (400.0, 400.0, 300.0), (250.0, 30.0, 220.0)]


def _rotate(axis, about, angle):
    return Rotation.from_rotvec(angle * about / np.linalg.norm(about)).apply(np.array(axis))


def _dh_axes(geometry, values) -> dict[str, np.ndarray]:
    """{joint: axis} of M and B: (twist, tilt) of each rotate the previous actual axis a'
    about the arriving link made perpendicular to a' (twist), then about a' × that
    (tilt). values: [3 x 2 x 2] per limb, joint (M, B), (twist, tilt) [rad]."""
    out = {}
    for i, limb in enumerate(geometry.limbs):
        axis = np.asarray(limb.revolute_axis, dtype=float)
        for j, (name, link) in enumerate((("M", limb.link1_mm), ("B", limb.link2_mm))):
            b_x = np.asarray(link) - np.dot(link, axis) * axis
            b_x /= np.linalg.norm(b_x)
            b_y = np.cross(axis, b_x)
            twist, tilt = values[i, j]
            axis = _rotate(_rotate(axis, b_x, twist), b_y, tilt)
            out[f"limb{i + 1}_{name}"] = axis
    return out


def _pinocchio_solver(geometry, axes, route="urdf"):
    if route == "mjcf":
        return ClosedLoopSolver.from_mjcf(generate_mjcf(geometry, STROKES_MM, joint_axes=axes))
    urdf = generate_urdf(geometry, STROKES_MM, joint_axes=axes)
    return ClosedLoopSolver(parse_closed_loop_model(urdf, generate_loop_yaml(geometry)))


@pytest.fixture(scope="module")
def geometry():
    return nominal_geometry()


@pytest.fixture(scope="module")
def model():
    return parse_error_model(AXES_PREVIOUS, "axes.toml")


@pytest.fixture(scope="module")
def values(rng_module):
    return rng_module.uniform(-1e-3, 1e-3, size=(3, 2, 2))


@pytest.fixture(scope="module")
def rng_module():
    return np.random.default_rng(11)


def test_file_key_and_presets(model):
    assert model.axis_reference == "previous" and len(model) == 12
    assert error_model("all").axis_reference == "home"
    assert len(error_model("all")) == 45 and len(error_model("all+placement")) == 129
    with pytest.raises(InputError, match="axis_reference"):
        parse_error_model(AXES_PREVIOUS.replace('"previous"', '"parent"'), "bad.toml")


def test_zero_errors_are_the_plane_model_exactly(geometry, model):
    chain = ErrorChain(geometry, model, rotation_scale_mm=1000.0, closure_points="limb_ends")
    plane = PlaneModel(geometry.plane_params())
    for d in READINGS:
        sol = chain.assemble(d)
        assert sol.residual_mm < 1e-10
        assert np.abs(sol.platform_position_mm - plane.forward(np.array(d))).max() < 1e-9


def test_joint_axes_are_the_dh_axes(geometry, model, values):
    chain = ErrorChain(geometry, model)
    axes = chain.joint_axes(values.reshape(-1))
    for joint, axis in _dh_axes(geometry, values).items():
        np.testing.assert_allclose(axes[joint], axis, rtol=0, atol=1e-15)
    for i, limb in enumerate(geometry.limbs, start=1):
        np.testing.assert_allclose(axes[f"limb{i}_A"], limb.revolute_axis, rtol=0, atol=1e-15)
        np.testing.assert_allclose(axes[f"limb{i}_P"], limb.prismatic_axis, rtol=0, atol=1e-15)


def test_closure_residual_is_pinocchio_log6_of_the_generated_urdf(geometry, model, values, rng):
    """At arbitrary passive angles: per pair, |translation| of ᴬM_B equals the chain's
    limb-end gap and sin|ω| the norm of its rotation rows / L (both exact)."""
    axes = _dh_axes(geometry, values)
    solver = _pinocchio_solver(geometry, axes)
    chain = ErrorChain(geometry, model, rotation_scale_mm=1000.0, closure_points="limb_ends")
    e = values.reshape(-1)  # chain order: limb, joint (M, B), (twist, tilt)
    for d in READINGS:
        q_passive = chain.assemble(d, e).q + rng.normal(scale=2e-3, size=9)
        r = chain.residual(q_passive, d, e).reshape(2, 6)
        q = solver.configuration(d)
        q[solver.passive_q_indices] = q_passive
        err = solver.closure_error(q).reshape(2, 6)
        for k in range(2):
            a_m_b = pin.exp6(pin.Motion(err[k]))
            gap_mm = np.linalg.norm(a_m_b.translation) * 1e3
            assert np.linalg.norm(r[k, :3]) == pytest.approx(gap_mm, rel=1e-10, abs=1e-12)
            sin_angle = np.sin(np.linalg.norm(err[k, 3:]))
            assert np.linalg.norm(r[k, 3:]) / 1000.0 == pytest.approx(sin_angle, rel=1e-9)


@pytest.mark.parametrize("route", ["urdf", "mjcf"])
def test_least_squares_assembly_matches_pinocchio(geometry, model, values, route):
    """The chain's least-squares assembly (L = 1000 mm, limb ends) is the Pinocchio
    closed-loop solver's damped least-squares point: residual and platform position."""
    scaled = values * 0.5
    solver = _pinocchio_solver(geometry, _dh_axes(geometry, scaled), route)
    chain = ErrorChain(geometry, model, rotation_scale_mm=1000.0, closure_points="limb_ends")
    for d in READINGS:
        ours = chain.assemble(d, scaled.reshape(-1))
        pin_sol = solver.solve(d, check=False, max_iterations=200)
        err = solver.closure_error(pin_sol.q).reshape(2, 6)
        pin_res_mm = 1e3 * np.sqrt(np.sum(err**2))  # (v [m], ω [rad]) with 1 m ≙ 1 rad
        assert ours.residual_mm > 1e-3  # the chain binds
        assert ours.residual_mm == pytest.approx(pin_res_mm, rel=1e-6)
        p = pin_sol.platform_position_mm
        assert np.abs(ours.platform_position_mm - p).max() < 1e-6 * ours.residual_mm + 1e-9


def test_home_and_previous_references_differ_only_through_the_previous_axis(geometry, values):
    """Errors of B alone are the same in both references (B's previous axis is then the
    home axis); errors of M alone are not (with "previous", B follows the actual M)."""
    home = ErrorChain(geometry, parse_error_model(AXES_PREVIOUS.replace("previous", "home")))
    prev = ErrorChain(geometry, parse_error_model(AXES_PREVIOUS))
    d = READINGS[1]
    e = values.reshape(-1) * np.tile([0, 0, 1, 1], 3)
    assert home.assemble(d, e).residual_mm == pytest.approx(
        prev.assemble(d, e).residual_mm, rel=1e-12
    )
    e = values.reshape(-1) * np.tile([1, 1, 0, 0], 3)
    a, b = home.assemble(d, e), prev.assemble(d, e)
    assert abs(a.residual_mm - b.residual_mm) > 1e-3 * a.residual_mm


def test_generator_axes_default_and_bad_input(geometry):
    u2 = geometry.limbs[0].revolute_axis
    assert generate_urdf(geometry, STROKES_MM, joint_axes={"limb1_M": u2}) == generate_urdf(
        geometry, STROKES_MM
    )
    assert generate_mjcf(geometry, STROKES_MM, joint_axes={}) == generate_mjcf(geometry, STROKES_MM)
    for bad, needle in (
        ({"limb4_M": u2}, "unknown joint"),
        ({"limb1_M": [1.0, 1.0, 0.0]}, "unit vector"),
        ({"limb1_M": [np.nan, 0.0, 1.0]}, "finite"),
        ([("limb1_M", u2)], "mapping"),
    ):
        with pytest.raises(InputError, match=needle):
            generate_urdf(geometry, STROKES_MM, joint_axes=bad)
    for bad in (0.0, -1.0, np.inf):
        with pytest.raises(InputError, match="rotation_scale_mm"):
            ErrorChain(geometry, error_model("all"), rotation_scale_mm=bad)
    with pytest.raises(InputError, match="closure_points"):
        ErrorChain(geometry, error_model("all"), closure_points="B")


def test_generated_urdf_carries_the_axes_pinocchio_sees(geometry, values):
    """Pinocchio's world Jacobian column of a joint at home is the axis given to the
    generator (URDF and MJCF)."""
    axes = _dh_axes(geometry, values)
    urdf = pin.buildModelFromXML(generate_urdf(geometry, STROKES_MM, joint_axes=axes))
    mjcf = _pinocchio_solver(geometry, axes, "mjcf").model
    for model in (urdf, mjcf):
        data = model.createData()
        pin.computeJointJacobians(model, data, pin.neutral(model))
        for joint, axis in axes.items():
            jid = model.getJointId(joint)
            column = pin.getJointJacobian(model, data, jid, pin.WORLD)[:, model.joints[jid].idx_v]
            np.testing.assert_allclose(column[3:], axis, rtol=0, atol=1e-15)


def test_least_squares_point_is_stationary_and_linear_in_the_error(geometry, model, values):
    """Finite differences of Pinocchio's weighted closure cost vanish at the chain's
    least-squares point; the residual is linear in the error size (first order)."""
    chain = ErrorChain(geometry, model, rotation_scale_mm=1000.0, closure_points="limb_ends")
    solver = _pinocchio_solver(geometry, _dh_axes(geometry, values))
    d = READINGS[1]
    sol = chain.assemble(d, values.reshape(-1))

    def cost(passive):
        q = solver.configuration(d)
        q[solver.passive_q_indices] = passive
        r = 1e3 * solver.closure_error(q)
        return float(r @ r)

    h = 1e-6
    for v in np.eye(9):
        grad = (cost(sol.q + h * v) - cost(sol.q - h * v)) / (2 * h)
        assert abs(grad) < 1e-6 * cost(sol.q) / h
    half = chain.assemble(d, 0.5 * values.reshape(-1)).residual_mm
    assert sol.residual_mm / half == pytest.approx(2.0, rel=1e-2)
