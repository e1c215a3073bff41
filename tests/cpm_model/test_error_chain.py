"""The symbolic error chain against the plane model, Pinocchio and finite differences."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from analysis.error_studies.rigid_study import (
    first_order_binding_mm,
    nonlinear_check,
    perturbed_geometry,
)
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.model import error_model, parse_error_model
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.machine_file import default_machine

TOL_MM = 1e-9


@pytest.fixture(scope="module")
def machine():
    return default_machine()


@pytest.fixture(scope="module")
def tilted(machine):
    return perturbed_geometry(machine, seed=3)


def _poses(rng, machine, n):
    return rng.uniform(0.0, 1.0, size=(n, 3)) * np.array(machine.strokes_mm)


def test_zero_errors_equal_plane_model_and_pinocchio(machine, tilted, rng):
    for geometry in (machine.geometry(), tilted):
        chain = ErrorChain(geometry, error_model("all"))
        plane = PlaneModel(geometry.plane_params())
        pin_solver = ClosedLoopSolver.from_geometry(geometry, machine.strokes_mm)
        for d in [np.array(machine.strokes_mm), *_poses(rng, machine, 4)]:
            sol = chain.assemble(d)
            assert sol.residual_mm < 1e-10
            assert np.max(np.abs(sol.platform_position_mm - plane.forward(d))) < TOL_MM
            pin_p = pin_solver.solve(d).platform_position_mm
            assert np.max(np.abs(sol.platform_position_mm - pin_p)) < TOL_MM
            assert np.max(np.abs(sol.platform_rotation - np.eye(3))) < 1e-12


def test_jacobians_match_finite_differences(tilted, rng):
    model = error_model("all+placement")
    chain = ErrorChain(tilted, model)
    d = np.array([120.0, 250.0, 80.0])
    q = chain.assemble(d).q + rng.normal(scale=1e-3, size=9)
    e = rng.normal(scale=1e-4, size=len(model))
    jac = chain.jacobians(q, d, e)
    h = 1e-6
    fd_q = np.column_stack(
        [
            (chain.residual(q + h * v, d, e) - chain.residual(q - h * v, d, e)) / (2 * h)
            for v in np.eye(9)
        ]
    )
    fd_e = np.column_stack(
        [
            (chain.residual(q, d, e + h * v) - chain.residual(q, d, e - h * v)) / (2 * h)
            for v in np.eye(len(model))
        ]
    )
    assert np.max(np.abs(jac["J_q"] - fd_q)) < 1e-5
    assert np.max(np.abs(jac["J_e"] - fd_e)) < 1e-5


def test_reading_offset_is_absorbed_by_the_plane_offset(tilted):
    """δd0 of limb 2 closes the chain exactly and shifts n_2 by δd0 cos γ_2 (eq. 3)."""
    model = parse_error_model('[[errors]]\njoints = "limb2_P"\nparams = ["d0"]\n')
    chain = ErrorChain(tilted, model)
    limbs = list(tilted.limbs)
    limbs[1] = replace(limbs[1], d0_error_mm=limbs[1].d0_error_mm + 0.5)
    rail = limbs[1].rail_point_mm - 0.5 * limbs[1].prismatic_axis  # same home slider
    limbs[1] = replace(limbs[1], rail_point_mm=rail)
    plane = PlaneModel(FullGeometry(limbs=tuple(limbs)).plane_params())
    for d in ([0.0, 0.0, 0.0], [400.0, 10.0, 300.0], [200.0, 380.0, 150.0]):
        sol = chain.assemble(d, [0.5])
        assert sol.residual_mm < 1e-10
        # the reading offset moves the slider by +0.5 mm along u1 at every reading
        shifted = plane.forward(np.array(d) + 0.5 * np.eye(3)[1])
        assert np.max(np.abs(sol.platform_position_mm - shifted)) < TOL_MM


def test_prismatic_direction_error_equals_a_tilted_rail(tilted):
    """dir_x of limb 1 = a rail along the rotated u1 through the home slider point."""
    model = parse_error_model('[[errors]]\njoints = "limb1_P"\nparams = ["dir_x"]\n')
    chain = ErrorChain(tilted, model)
    angle = np.radians(0.2)
    frame = chain.frames["limb1_P"]
    u1 = np.cos(angle) * frame.axis - np.sin(angle) * frame.b_y  # rotation about b_x
    limb = tilted.limbs[0]
    rail = limb.slider_mm(0.0) - (limb.d0_mm + limb.d0_error_mm) * u1
    limbs = (replace(limb, prismatic_axis=u1, rail_point_mm=rail), *tilted.limbs[1:])
    plane = PlaneModel(FullGeometry(limbs=limbs).plane_params())
    for d in ([300.0, 0.0, 0.0], [400.0, 400.0, 300.0]):
        sol = chain.assemble(d, [angle])
        assert sol.residual_mm < 1e-10
        assert np.max(np.abs(sol.platform_position_mm - plane.forward(d))) < TOL_MM


def test_compatible_and_binding_errors_first_order_and_nonlinear(tilted, machine):
    model = parse_error_model(
        '[[errors]]\njoints = "limb3_P"\nparams = ["d0"]\n'
        '[[errors]]\njoints = "limb1_A"\nparams = ["tilt"]\n'
    )
    poses = np.array([[0.0, 0.0, 0.0], [400.0, 0.0, 300.0], [0.0, 400.0, 150.0]])
    tilt, offset = np.eye(2)  # chain order: limb1_A before limb3_P
    assert first_order_binding_mm(tilted, model, offset, poses) < 1e-10
    assert first_order_binding_mm(tilted, model, tilt, poses) > 1.0  # mm per rad
    size = np.radians(0.01)
    free = nonlinear_check(tilted, model, offset, [0.01, 0.02], poses)
    bound = nonlinear_check(tilted, model, tilt, [size, 2 * size], poses)
    assert max(free) < 1e-10
    assert bound[0] > 1e-4  # mm: a 0.01 deg in-plane tilt cannot be assembled
    assert bound[1] / bound[0] == pytest.approx(2.0, rel=0.02)  # first order in its size


def test_path_solver_matches_pinocchio_along_a_path(tilted):
    from cpm_model.joint_errors.chain import PathSolver

    chain = ErrorChain(tilted, error_model("all"))
    angle = np.linspace(0.0, 2 * np.pi, 12, endpoint=False)
    path = np.array([200.0, 200.0, 150.0]) + np.column_stack(
        [150 * np.cos(angle), 150 * np.sin(angle), 50 * np.sin(angle)]
    )
    q, residual = PathSolver(chain, len(path), compiled=False)(chain.assemble(path[0]).q, path)
    assert np.max(residual) < 1e-9
    pin_solver = ClosedLoopSolver.from_geometry(tilted, default_machine().strokes_mm)
    for d, qk in zip(path, q, strict=True):
        pin_p = pin_solver.solve(d).platform_position_mm
        assert np.max(np.abs(chain.platform_mm(qk, d) - pin_p)) < TOL_MM
