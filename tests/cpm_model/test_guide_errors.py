"""Guide errors through the closed chain: the carriage map against the chain's own
carriage rotation about the slider, lateral offsets absorbed exactly, the first-order
response against finite differences of the nonlinear compliant equilibrium, the bow
against its formula, and the split of the stress-free term against `responses`."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.joint_errors.guide_errors import (
    GuideResponse,
    GuideStraightness,
    carriage_placement_map,
    guide_error_model,
    next_axis_directions,
)
from cpm_model.joint_errors.model import parse_error_model
from cpm_model.kinematics.joint_frames import joint_frames
from cpm_model.machines.machine_file import default_machine
from cpm_model.machines.stiffness import ChainStiffness

SF_MM = (50.0, 80.0, 40.0)


@pytest.fixture(scope="module")
def machine():
    return default_machine()


@pytest.fixture(scope="module")
def geometry(machine):
    return machine.geometry()


@pytest.fixture(scope="module")
def response(geometry):
    return GuideResponse(geometry, ChainStiffness(5e4, "test bearing", stress_free_mm=SF_MM))


def _ends(chain, q, d, e, guides=None):
    ends = chain.limb_ends_expr(ca.DM(q), ca.DM(d), ca.DM(e), None, guides)
    return [(np.asarray(ca.evalf(r)), np.asarray(ca.evalf(p)).ravel()) for r, p in ends]


def test_carriage_map_is_the_rotation_about_the_slider_point(geometry):
    """Placement of A = M g against the chain's carriage rotations about b_x, b_y
    through the slider point (`ErrorChain.limb_ends_expr` guides): equal to first order."""
    chain = ErrorChain(geometry, guide_error_model())
    m = carriage_placement_map(geometry)
    rng = np.random.default_rng(3)
    q, d = rng.uniform(-0.3, 0.3, 9), rng.uniform(0.0, 300.0, 3)
    direction = rng.uniform(-1, 1, 12)
    direction[[0, 1, 4, 5, 8, 9]] = 0.0  # rotations only: the guides slots have no lateral
    gaps = []
    for eps in (1e-5, 2e-5):
        g = eps * direction
        guides = np.zeros(12)
        for i in range(3):
            guides[4 * i + 1 : 4 * i + 3] = g[4 * i + 2 : 4 * i + 4]
        via_map = _ends(chain, q, d, m @ g)
        via_guides = _ends(chain, q, d, np.zeros(18), ca.DM(guides))
        gaps.append(
            max(
                max(np.abs(ra - rb).max() * 1e3, np.abs(pa - pb).max())
                for (ra, pa), (rb, pb) in zip(via_map, via_guides, strict=True)
            )
        )
    assert 1e-12 < gaps[0] < 1e-6  # mm: second order in 1e-5 rad times ~1 m
    assert gaps[1] == pytest.approx(4 * gaps[0], rel=0.05)  # the remainder is quadratic


def test_lateral_offsets_of_the_carriages_do_not_reach_the_platform(response, geometry):
    """The revolute axes are parallel to the guide: a lateral carriage offset is a
    motion the limb provides, exactly (nonlinear equilibrium) and to first order."""
    c, m = response.compliant, response.placement_map
    rng = np.random.default_rng(5)
    g = np.zeros(12)
    for i in range(3):
        g[4 * i : 4 * i + 2] = rng.uniform(-0.01, 0.01, 2)  # 10 µm
    for d in rng.uniform(0.0, 1.0, (2, 3)) * np.array(default_machine().strokes_mm):
        p0 = c.solve(d).platform_position_mm
        moved = c.solve(d, m @ g, welds=c.weld_offsets(m @ g)).platform_position_mm
        assert np.abs(moved - p0).max() < 1e-9
        first, at_sf = response.matrices(d[None, :])[0]
        assert np.abs(first @ g).max() < 1e-12 and np.abs(at_sf @ g).max() < 1e-12


def test_first_order_response_matches_finite_differences(response, machine, geometry):
    c, m = response.compliant, response.placement_map
    bow = GuideStraightness([3.0, -2.0, 4.0], machine.strokes_mm, next_axis_directions(geometry))
    d = np.array([[300.0, 120.0, 200.0], [20.0, 390.0, 10.0]])
    first = response.displacement_mm(bow, d)
    g_sf = bow.carriage_errors(geometry, SF_MM)[0]

    def platform(h, dk):
        g = h * bow.carriage_errors(geometry, dk)[0]
        return c.solve(dk, m @ g, welds=c.weld_offsets(m @ (h * g_sf))).platform_position_mm

    for dk, lin in zip(d, first, strict=True):
        fd = (platform(1.0, dk) - platform(-1.0, dk)) / 2.0
        assert np.abs(lin).max() > 1e-3  # the bow does reach the platform (µm level)
        np.testing.assert_allclose(lin, fd, rtol=1e-6, atol=1e-9)


def test_split_responses_sum_to_the_constant_error_response(geometry):
    model = parse_error_model('[[errors]]\njoints = "limb*_[AMB]"\nparams = ["axis"]\n')
    c = CompliantErrorChain(
        ErrorChain(geometry, model), ChainStiffness(5e4, "t", stress_free_mm=SF_MM)
    )
    d = np.array([[100.0, 250.0, 60.0]])
    (at_d, at_sf), whole = c.split_responses(d)[0], c.responses(d)[0]
    np.testing.assert_allclose(at_d.position_mm + at_sf.position_mm, whole.position_mm, atol=1e-12)
    assert np.abs(at_sf.position_mm).max() > 1e-3  # the stress-free term is not empty


def test_bow_follows_its_formula(machine, geometry):
    strokes = np.array(machine.strokes_mm)
    bow = GuideStraightness([2.0, 0.0, 0.0], strokes, next_axis_directions(geometry))
    d = np.array([[0.0, 0, 0], [strokes[0] / 2, 0, 0], [strokes[0], 0, 0]])
    offset, slope = bow.bow_mm(d)
    np.testing.assert_allclose(offset[:, 0], [0.0, 2e-3, 0.0], atol=1e-15)
    np.testing.assert_allclose(slope[:, 0], np.array([1, 0, -1]) * 8e-3 / strokes[0], atol=1e-18)
    g = bow.carriage_errors(geometry, d)
    f = joint_frames(geometry)["limb1_P"]
    n = next_axis_directions(geometry)[0]
    lateral = g[:, 0:1] * f.b_x + g[:, 1:2] * f.b_y
    rotation = g[:, 2:3] * f.b_x + g[:, 3:4] * f.b_y
    np.testing.assert_allclose(lateral, offset[:, :1] * n, atol=1e-15)
    np.testing.assert_allclose(rotation, slope[:, :1] * np.cross(f.axis, n), atol=1e-18)
    # the carriage turns with the rail: its rotation takes the axis to the tangent
    np.testing.assert_allclose(np.cross(rotation, f.axis), slope[:, :1] * n, atol=1e-18)


def test_bad_inputs(machine, geometry):
    n = next_axis_directions(geometry)
    with pytest.raises(InputError, match="strokes_mm"):
        GuideStraightness([1, 1, 1], [400, 0, 300], n)
    with pytest.raises(InputError, match="directions"):
        GuideStraightness([1, 1, 1], machine.strokes_mm, 2 * n)
    along = GuideStraightness([1, 1, 1], machine.strokes_mm, np.eye(3))
    with pytest.raises(InputError, match=r"directions\[0\]"):
        along.carriage_errors(geometry, [[0.0, 0.0, 0.0]])
    with pytest.raises(InputError, match="stiffness"):
        GuideResponse(geometry, 5e4)
