"""Compliant equilibrium of the error chain against finite differences, the rigid chain,
the scaling law, section tables and the twist model's own compliant IPOPT solve."""

from __future__ import annotations

import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.joint_errors.model import error_model, parse_error_model
from cpm_model.kinematics.joint_frames import axis_angles, joint_frames
from cpm_model.machines.builtin import nominal_geometry
from cpm_model.machines.stiffness import (
    LINK_END_FACTOR,
    MATERIALS,
    ChainStiffness,
    LinkSection,
    Material,
    parse_stiffness,
)

CENTRE_MM = (200.0, 200.0, 150.0)
TWIST = parse_error_model('[[errors]]\njoints = "limb*_[AMB]"\nparams = ["axis"]\n')


def _aluminium(width_mm=40.0, depth_mm=40.0, wall_mm=0.0, bearing=5e4, sf=(0, 0, 0)):
    return ChainStiffness(
        bearing,
        "test bearing",
        Material("aluminium", *MATERIALS["aluminium"]),
        LinkSection("rectangular", width_mm, depth_mm, wall_mm),
        stress_free_mm=sf,
    )


@pytest.fixture(scope="module")
def geometry():
    return nominal_geometry()


@pytest.fixture(scope="module")
def full_chain(geometry):
    return ErrorChain(geometry, error_model("all"))


@pytest.fixture(scope="module")
def axis_chain(geometry):
    return ErrorChain(geometry, TWIST)


def test_axis_angles_invert_rotations_about_b_x_then_b_y(geometry, rng):
    from cpm_model.kinematics.geometry import rotate_about

    frames = joint_frames(geometry)
    for joint in ("limb1_A", "limb2_M", "limb3_B", "limb1_P"):
        f = frames[joint]
        twist, tilt = rng.uniform(-0.3, 0.3, 2)
        axis = rotate_about(rotate_about(f.axis, f.b_x, twist), f.b_y, tilt)
        assert axis_angles(f, axis) == pytest.approx((twist, tilt), abs=1e-12)


def test_first_order_response_equals_finite_differences(full_chain, rng):
    model = CompliantErrorChain(full_chain, _aluminium(sf=CENTRE_MM))
    d = np.array([350.0, 100.0, 250.0])
    r = model.response(d)
    h = 1e-6
    binding = [full_chain.model.labels.index(n) for n in ("limb2_A.twist", "limb1_B.tilt")]
    for k in [*binding, *rng.choice(full_chain.n_errors, 3, replace=False)]:
        e = np.zeros(full_chain.n_errors)
        e[k] = h
        plus, minus = model.solve(d, e), model.solve(d, -e)
        fd = (plus.platform_position_mm - minus.platform_position_mm) / (2 * h)
        np.testing.assert_allclose(r.position_mm[:, k], fd, atol=1e-6)
        fr = (plus.platform_rotation_rad - minus.platform_rotation_rad) / (2 * h)
        np.testing.assert_allclose(r.rotation_rad[:, k], fr, atol=1e-9)
        fm = (plus.joint_moment_Nm - minus.joint_moment_Nm) / (2 * h)
        np.testing.assert_allclose(
            r.joint_moment_Nm[:, :, k], fm, atol=1e-4 * max(1, abs(fm).max())
        )
    assert np.abs(r.joint_moment_Nm[:, :, binding]).max() > 100.0  # binding: moments


def test_uniform_stiffness_scaling_law(axis_chain):
    e = np.radians(0.01) * np.ones(len(TWIST))
    d = [300.0, 150.0, 280.0]
    soft = CompliantErrorChain(axis_chain, ChainStiffness(1e3, "a")).solve(d, e)
    stiff = CompliantErrorChain(axis_chain, ChainStiffness(5e4, "b")).solve(d, e)
    np.testing.assert_allclose(soft.platform_position_mm, stiff.platform_position_mm, atol=1e-10)
    np.testing.assert_allclose(soft.bending_rad, stiff.bending_rad, atol=1e-14)
    np.testing.assert_allclose(stiff.joint_moment_Nm, 50.0 * soft.joint_moment_Nm, rtol=1e-8)
    # with link compliance the joint/link ratio changes the answer
    mixed = CompliantErrorChain(axis_chain, _aluminium()).solve(d, e)
    assert np.abs(mixed.platform_position_mm - stiff.platform_position_mm).max() > 1e-4


def test_zero_errors_are_exact_and_stress_free(full_chain, geometry):
    from cpm_model.kinematics.plane_model import PlaneModel

    model = CompliantErrorChain(full_chain, _aluminium(sf=CENTRE_MM))
    plane = PlaneModel(geometry.plane_params())
    for d in ([0.0, 0.0, 0.0], [400.0, 400.0, 300.0], [123.0, 321.0, 77.0]):
        s = model.solve(d)
        np.testing.assert_allclose(s.platform_position_mm, plane.forward(np.array(d)), atol=1e-9)
        assert np.abs(s.joint_moment_Nm).max() < 1e-9
        assert np.abs(s.platform_rotation_rad).max() < 1e-13


def test_compatible_errors_move_the_platform_rigidly_without_moments(full_chain):
    model = CompliantErrorChain(full_chain, _aluminium(sf=CENTRE_MM))
    e = np.zeros(full_chain.n_errors)
    for label, value in (("limb1_P.d0", 0.2), ("limb2_A.offset_y", 0.1), ("limb3_P.dir_x", 1e-3)):
        e[full_chain.model.labels.index(label)] = value
    d = [250.0, 60.0, 210.0]
    s = model.solve(d, e)
    rigid = full_chain.assemble(d, e)
    assert rigid.residual_mm < 1e-9
    np.testing.assert_allclose(s.platform_position_mm, rigid.platform_position_mm, atol=1e-8)
    assert np.abs(s.joint_moment_Nm).max() < 1e-6


def test_chain_is_stress_free_at_the_stress_free_pose(full_chain, rng):
    model = CompliantErrorChain(full_chain, _aluminium(sf=CENTRE_MM))
    e = rng.normal(0.0, 1e-4, full_chain.n_errors)
    at_sf, elsewhere = model.solve(CENTRE_MM, e), model.solve([20.0, 380.0, 10.0], e)
    assert np.abs(at_sf.joint_moment_Nm).max() < 1e-7
    assert elsewhere.max_joint_moment_Nm > 1e-2


def test_section_constants_against_tables():
    square = LinkSection("rectangular", 40.0, 40.0)
    assert square.bending_I_mm4 == pytest.approx(40.0**4 / 12.0)
    assert square.torsion_J_mm4 == pytest.approx(0.1406 * 40.0**4, rel=2e-3)  # Roark, square
    thin = LinkSection("round", 100.0, 100.0, 1.0)
    r, t = 49.5, 1.0  # mid-wall radius: thin tube I ≈ π r³ t, J ≈ 2π r³ t
    assert thin.bending_I_mm4 == pytest.approx(np.pi * r**3 * t, rel=1e-3)
    assert thin.torsion_J_mm4 == pytest.approx(2 * np.pi * r**3 * t, rel=1e-3)
    box = LinkSection("rectangular", 100.0, 100.0, 1.0)
    assert box.torsion_J_mm4 == pytest.approx(99.0**3 * 1.0, rel=1e-9)  # Bredt, square tube


def test_joint_stiffness_is_the_series_of_bearing_and_link_ends(geometry):
    link = _aluminium(bearing=1e15)
    k = link.joint_matrices(geometry)
    length = float(np.linalg.norm(geometry.limbs[0].link1_mm))
    bend, tors = link.link_springs_Nm_per_rad(length)
    e_mod, nu = MATERIALS["aluminium"][:2]
    assert bend == pytest.approx(LINK_END_FACTOR * e_mod * 1e9 * 40**4 / 12 * 1e-12 / 0.373)
    assert np.sort(np.linalg.eigvalsh(k[0])) == pytest.approx(np.sort([bend, tors]), rel=1e-9)
    # M joint: the ends of both (equal-length) links in series: compliances add
    assert np.trace(np.linalg.inv(k[1])) == pytest.approx(2 / bend + 2 / tors, rel=1e-9)
    factored = ChainStiffness(5e4, "u", bearing_factors=(("limb*_A", 4.0),))
    k_f = factored.joint_matrices(geometry)
    np.testing.assert_allclose(k_f[[0, 3, 6]], np.tile(2e5 * np.eye(2), (3, 1, 1)))
    np.testing.assert_allclose(k_f[[1, 2, 4, 5, 7, 8]], np.tile(5e4 * np.eye(2), (6, 1, 1)))
    assert not factored.uniform
    uniform = ChainStiffness(5e4, "u").joint_matrices(geometry)
    np.testing.assert_allclose(uniform, np.tile(5e4 * np.eye(2), (9, 1, 1)))


def test_stiffness_table_parsing():
    table = {
        "bearing_Nm_per_rad": 5e4,
        "bearing_source": "catalogue",
        "stress_free_mm": [200, 200, 150],
        "links": {"material": "steel", "shape": "round", "diameter_mm": 30.0},
    }
    s = parse_stiffness(table)
    assert s.material.E_GPa == 210.0 and s.section.width_mm == 30.0
    assert s.stress_free_mm.tolist() == [200, 200, 150]
    from cpm_model.machines.machine_file import default_machine

    machine = default_machine()
    tube = parse_stiffness({**table, "links": {"from_machine": True}}, "m", machine)
    assert tube.material.E_GPa == machine.material.youngs_modulus_gpa
    assert tube.section.bending_I_mm4 == pytest.approx(machine.sections.link_second_moment_mm4)
    guided = parse_stiffness({**table, "guides": {"guide_Nm_per_rad": 1e5, "source": "rail"}})
    assert [slot for slot, _ in guided.guide_slots()] == [1, 2, 3, 5, 6, 7, 9, 10, 11]
    ratio = parse_stiffness({**table, "bearing_factors": {"limb*_A": 4}})
    assert ratio.bearing_of("limb2_A") == 2e5 and ratio.bearing_of("limb2_M") == 5e4
    for bad, message in (
        ({**table, "bearing_factors": {"limb*_Q": 4}}, "matches no revolute joint"),
        (
            {**table, "bearing_factors": {"limb*_A": 0}},
            r"\['limb\*_A'\]: expected a number >= 1e-06",
        ),
        ({**table, "guides": {"guide_Nm_per_rad": 1e5}}, "source"),
        ({**table, "links": {"from_machine": True}}, "needs a machine"),
        ({"bearing_Nm_per_rad": 5e4}, "bearing_source"),
        ({**table, "bogus": 1}, r"\[stiffness\]\.bogus: unknown key \(expected one of bearing"),
        ({**table, "links": {"E_GPa": 70, "shape": "round", "diameter_mm": 3}}, "source"),
        ({**table, "links": {"material": "steel", "shape": "hex"}}, "shape"),
        ({**table, "bearing_Nm_per_rad": -1.0}, "bearing_Nm_per_rad: expected a number >= 0.001"),
    ):
        with pytest.raises(InputError, match=message):
            parse_stiffness(bad)


@pytest.mark.slow
def test_guides_and_actuators_finite_differences_and_rigid_limit(full_chain):
    soft = _aluminium(sf=CENTRE_MM).with_values(
        actuator_N_per_um=50.0, guide_Nm_per_rad=2e4, guide_source="test"
    )
    model = CompliantErrorChain(full_chain, soft)
    d = np.array([50.0, 330.0, 120.0])
    k = full_chain.model.labels.index("limb2_A.twist")
    e = np.zeros(full_chain.n_errors)
    e[k] = h = 1e-6
    plus, minus = model.solve(d, e), model.solve(d, -e)
    fd = (plus.platform_position_mm - minus.platform_position_mm) / (2 * h)
    np.testing.assert_allclose(model.response(d).position_mm[:, k], fd, atol=1e-6)
    e[k] = np.radians(0.01)
    loaded = model.solve(d, e)
    assert np.abs(loaded.guide_moment_Nm).max() > 1e-3
    assert np.abs(loaded.actuator_force_N).max() > 1e-5  # mostly moments, small forces
    stiff = _aluminium(sf=CENTRE_MM).with_values(
        actuator_N_per_um=1e9, guide_Nm_per_rad=1e13, guide_source="test"
    )
    rigid = CompliantErrorChain(full_chain, _aluminium(sf=CENTRE_MM)).solve(d, e)
    limit = CompliantErrorChain(full_chain, stiff).solve(d, e)
    np.testing.assert_allclose(limit.platform_position_mm, rigid.platform_position_mm, atol=1e-7)
    assert np.abs(loaded.platform_position_mm - rigid.platform_position_mm).max() > 1e-4


def test_compliant_chain_is_built_once_per_content(geometry):
    from cpm_model.joint_errors.compliance import compliant_chain

    stiffness = ChainStiffness(5e4, "test bearing")
    first = compliant_chain(geometry, TWIST, stiffness)
    again = compliant_chain(geometry, TWIST, ChainStiffness(5e4, "test bearing"))  # equal content
    assert again is first
    other = compliant_chain(geometry, TWIST, stiffness.with_values(bearing_Nm_per_rad=1e5))
    assert other is not first and other.stiffness.bearing_Nm_per_rad == 1e5
