"""Closed-loop solver against the plane model (eq. 3–5), yourdfpy and finite differences.

No expected number here comes from the solver itself: P is checked against the plane
model of the same geometry, tree FK against yourdfpy, the Jacobian against central
differences of the closure error, the paper's claims against a second geometry.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.units import m_to_mm
from cpm_model.descriptions.closed_loop import ClosedLoopSolution, ClosedLoopSolver
from cpm_model.descriptions.generation import CLOSURE_PAIRS, generate_mjcf, write_robot_files
from cpm_model.kinematics.geometry import assemble, perturb_design, rotate_about
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.builtin import STROKES_MM, default_designs, nominal_geometry
from tests.helpers import random_readings

REPO = Path(__file__).resolve().parents[2]
TOL_MM = 1e-9


def _perturbed_designs(seed: int):
    rng = np.random.default_rng(seed)
    return [perturb_design(d, rng) for d in default_designs()]


def _geometry(seed):
    return nominal_geometry() if seed is None else assemble(_perturbed_designs(seed))


def _grid(n: int) -> np.ndarray:
    axes = [np.linspace(0.0, s, n) for s in STROKES_MM]
    return np.array(list(itertools.product(*axes)))


@pytest.fixture(scope="module")
def nominal_solver() -> ClosedLoopSolver:
    return ClosedLoopSolver.from_files(REPO / "urdf" / "cpm.urdf", REPO / "urdf" / "cpm.yaml")


def test_home_needs_no_iteration_and_is_the_geometry_home(nominal_solver):
    sol = nominal_solver.solve([0.0, 0.0, 0.0])
    assert isinstance(sol, ClosedLoopSolution)
    assert sol.converged and sol.iterations == 0
    np.testing.assert_allclose(
        sol.platform_position_mm, nominal_geometry().home_platform_mm, atol=TOL_MM
    )
    assert not sol.q.flags.writeable and not sol.platform_position_mm.flags.writeable


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_solve_matches_plane_model_on_perturbed_geometries(rng, seed):
    geometry = _geometry(seed)
    solver = ClosedLoopSolver.from_geometry(geometry, STROKES_MM)
    plane = PlaneModel(geometry.plane_params())
    q = None
    for d in random_readings(rng, 40):
        sol = solver.solve(d, q_init=q)
        q = sol.q
        assert sol.converged and sol.residual_mm <= solver.tol_mm
        assert sol.residual_rad <= solver.tol_rad
        np.testing.assert_allclose(sol.platform_position_mm, plane.forward(d), rtol=0, atol=TOL_MM)
        np.testing.assert_allclose(sol.platform_rotation, np.eye(3), rtol=0, atol=1e-12)
        np.testing.assert_array_equal(sol.d_mm, d)


def test_closure_jacobian_matches_finite_differences(rng):
    solver = ClosedLoopSolver.from_geometry(_geometry(7), STROKES_MM)
    for _ in range(3):
        q = solver.solve(random_readings(rng, 1)[0]).q + rng.normal(scale=0.05, size=12)
        jac = solver.closure_jacobian(q)
        assert jac.shape == (12, 12)
        h = 1e-6
        fd = np.empty_like(jac)
        for j in range(12):
            dq = np.zeros(12)
            dq[j] = h
            fd[:, j] = (solver.closure_error(q + dq) - solver.closure_error(q - dq)) / (2 * h)
        np.testing.assert_allclose(jac, fd, rtol=0, atol=1e-8)


def test_closure_jacobian_is_jlog6_times_the_relative_twist_jacobian(rng):
    # The earlier formula, Jlog6(ᴬM_B) · Ad(ᴮM_A) · (Pinocchio's constraint Jacobian),
    # on its own Pinocchio data: the solver's Jlog6(ᴬM_B⁻¹) route gives the same matrix.
    solver = ClosedLoopSolver.from_geometry(_geometry(9), STROKES_MM)
    model, data = solver.model, solver.model.createData()
    pairs = [(cm, cm.createData()) for cm in solver.loop.constraints]
    for _ in range(3):
        q = rng.normal(scale=0.3, size=12)
        pin.computeJointJacobians(model, data, q)
        rows = []
        for cm, cd in pairs:
            cm.calc(model, data, cd)
            left = pin.Jlog6(cd.c1Mc2) @ cd.c1Mc2.toActionMatrixInverse()
            rows.append(left @ cm.jacobian(model, data, cd))
        np.testing.assert_allclose(solver.closure_jacobian(q), np.vstack(rows), rtol=0, atol=1e-13)


def test_closure_error_is_log6_of_the_relative_frame_placement(rng):
    solver = ClosedLoopSolver.from_geometry(_geometry(8), STROKES_MM)
    model, data = solver.model, solver.model.createData()
    q = rng.normal(scale=0.2, size=12)
    pin.framesForwardKinematics(model, data, q)
    expected = []
    for a, b in CLOSURE_PAIRS:
        o_a, o_b = data.oMf[model.getFrameId(a)], data.oMf[model.getFrameId(b)]
        expected.append(pin.log6(o_a.actInv(o_b)).vector)
    np.testing.assert_allclose(solver.closure_error(q), np.concatenate(expected), atol=1e-15)


def test_convergence_failure_raises_unless_unchecked(nominal_solver):
    far = [400.0, 400.0, 300.0]
    with pytest.raises(ConvergenceError, match=r"d_mm = \[400\.0, 400\.0, 300\.0\]") as info:
        nominal_solver.solve(far, max_iterations=1)
    assert "1 iterations" in str(info.value) and "residual" in str(info.value)
    sol = nominal_solver.solve(far, check=False, max_iterations=1)
    assert not sol.converged and sol.iterations == 1
    assert sol.residual_mm > nominal_solver.tol_mm


def test_warm_start_reduces_iterations(nominal_solver, rng):
    for d in random_readings(rng, 10):
        previous = nominal_solver.solve(d)
        near = d + rng.uniform(-0.5, 0.5, 3)
        warm = nominal_solver.solve(near, q_init=previous.q)
        cold = nominal_solver.solve(near)
        assert warm.iterations < cold.iterations
        np.testing.assert_allclose(
            warm.platform_position_mm, cold.platform_position_mm, atol=TOL_MM
        )


@pytest.mark.parametrize("seed", [None, 21, 22, 23])
def test_assembles_over_the_whole_stroke_box(seed):
    geometry = _geometry(seed)
    solver = ClosedLoopSolver.from_geometry(geometry, STROKES_MM)
    plane = PlaneModel(geometry.plane_params())
    corners = _grid(2)
    assert len(corners) == 8
    points = np.vstack([corners, _grid(5)])
    expected = plane.forward(points)
    for d, p_ref in zip(points, expected, strict=True):
        sol = solver.solve(d)  # cold start from home: the farthest jumps
        np.testing.assert_allclose(sol.platform_position_mm, p_ref, rtol=0, atol=TOL_MM)


def test_link_lengths_do_not_change_p(rng):
    designs = _perturbed_designs(31)
    longer = [
        replace(ds, link_lengths_mm=ds.link_lengths_mm + rng.uniform(-5.0, 5.0, 2))
        for ds in designs
    ]
    g1, g2 = assemble(designs), assemble(longer)
    assert (
        max(np.abs(a.link1_mm - b.link1_mm).max() for a, b in zip(g1.limbs, g2.limbs, strict=True))
        > 1.0
    )
    s1, s2 = (
        ClosedLoopSolver.from_geometry(g1, STROKES_MM),
        ClosedLoopSolver.from_geometry(g2, STROKES_MM),
    )
    for d in random_readings(rng, 20):
        np.testing.assert_allclose(
            s1.solve(d).platform_position_mm, s2.solve(d).platform_position_mm, atol=TOL_MM
        )


def test_prismatic_direction_matters_only_through_gamma(rng):
    designs = _perturbed_designs(32)
    i = 1
    u1, u2 = designs[i].prismatic_axis, designs[i].revolute_axis
    gamma = np.arccos(u1 @ u2)
    assert gamma > 1e-4
    turned = list(designs)
    turned[i] = replace(designs[i], prismatic_axis=rotate_about(u1, u2, np.radians(150.0)))
    assert np.arccos(turned[i].prismatic_axis @ u2) == pytest.approx(gamma, abs=1e-12)
    tilted = list(designs)  # control: a different γ must move P
    tilted[i] = replace(
        designs[i], prismatic_axis=rotate_about(u1, np.cross(u1, u2) / np.sin(gamma), 0.01)
    )
    solvers = [
        ClosedLoopSolver.from_geometry(assemble(x), STROKES_MM) for x in (designs, turned, tilted)
    ]
    moved = 0.0
    for d in random_readings(rng, 20):
        p0, p_turned, p_tilted = (s.solve(d).platform_position_mm for s in solvers)
        np.testing.assert_allclose(p_turned, p0, rtol=0, atol=TOL_MM)
        moved = max(moved, float(np.abs(p_tilted - p0).max()))
    assert moved > 1e-3


def test_platform_keeps_its_orientation(rng):
    solver = ClosedLoopSolver.from_geometry(_geometry(33), STROKES_MM)
    q = None
    for d in random_readings(rng, 100):
        sol = solver.solve(d, q_init=q)
        q = sol.q
        assert np.linalg.norm(pin.log3(sol.platform_rotation)) <= 1e-12


@pytest.mark.parametrize("seed", [None, 41])
def test_mjcf_route_agrees_with_urdf_route(rng, seed):
    geometry = _geometry(seed)
    urdf = ClosedLoopSolver.from_geometry(geometry, STROKES_MM)
    mjcf = ClosedLoopSolver.from_mjcf(generate_mjcf(geometry, STROKES_MM))
    assert mjcf.motor_joints == urdf.motor_joints
    plane = PlaneModel(geometry.plane_params())
    for d in random_readings(rng, 20):
        a, b = urdf.solve(d), mjcf.solve(d)
        np.testing.assert_allclose(b.platform_position_mm, a.platform_position_mm, atol=TOL_MM)
        np.testing.assert_allclose(b.platform_position_mm, plane.forward(d), atol=TOL_MM)
        np.testing.assert_allclose(b.platform_rotation, np.eye(3), atol=1e-12)


@pytest.mark.parametrize("seed", [None, 51])
def test_yourdfpy_tree_fk_agrees_at_solved_configurations(tmp_path, rng, seed):
    import yourdfpy  # ~1.5 s to load (trimesh, networkx): only in the test that reads with it

    geometry = _geometry(seed)
    paths = write_robot_files(geometry, tmp_path, strokes_mm=STROKES_MM)
    solver = ClosedLoopSolver.from_files(paths["urdf"], paths["yaml"])
    robot = yourdfpy.URDF.load(str(paths["urdf"]), build_scene_graph=True, load_meshes=False)
    model = solver.model
    data = model.createData()
    names = ["platform"] + [f for pair in CLOSURE_PAIRS for f in pair]
    for d in random_readings(rng, 5):
        sol = solver.solve(d)
        robot.update_cfg(
            {
                j: float(sol.q[model.joints[model.getJointId(j)].idx_q])
                for j in robot.actuated_joint_names
            }
        )
        pin.framesForwardKinematics(model, data, sol.q)
        fk = {name: robot.get_transform(name, "base_link") for name in names}
        for name in names:
            np.testing.assert_allclose(
                fk[name], data.oMf[model.getFrameId(name)].homogeneous, rtol=0, atol=1e-12
            )
        for a, b in CLOSURE_PAIRS:  # the loops are closed in yourdfpy's tree FK
            np.testing.assert_allclose(fk[a], fk[b], rtol=0, atol=1e-12)
        np.testing.assert_allclose(
            m_to_mm(fk["platform"][:3, 3]), sol.platform_position_mm, atol=TOL_MM
        )


def test_from_files_and_from_geometry_agree(nominal_solver, rng):
    generated = ClosedLoopSolver.from_geometry(nominal_geometry(), STROKES_MM)
    for d in random_readings(rng, 5):
        np.testing.assert_array_equal(
            generated.solve(d).platform_position_mm, nominal_solver.solve(d).platform_position_mm
        )


def test_bad_inputs_raise_input_error(nominal_solver):
    with pytest.raises(InputError, match="d_mm"):
        nominal_solver.solve([1.0, 2.0])
    with pytest.raises(InputError, match="d_mm"):
        nominal_solver.solve([1.0, np.nan, 2.0])
    with pytest.raises(InputError, match="q"):
        nominal_solver.solve([1.0, 2.0, 3.0], q_init=np.zeros(5))
    with pytest.raises(InputError):
        ClosedLoopSolver.from_geometry(nominal_geometry(), STROKES_MM, tol_mm=0.0)


def test_configuration_places_the_motors(nominal_solver):
    q = nominal_solver.configuration([100.0, 200.0, 300.0])
    model = nominal_solver.model
    for joint, d_m in zip(nominal_solver.motor_joints, (0.1, 0.2, 0.3), strict=True):
        assert q[model.joints[model.getJointId(joint)].idx_q] == pytest.approx(d_m, abs=1e-15)
    assert np.all(q[nominal_solver.passive_q_indices] == 0.0)


def test_reported_residuals_are_those_of_the_returned_configuration(nominal_solver, rng):
    q = None
    for d in random_readings(rng, 20):
        warm = nominal_solver.solve(d, q_init=q)
        cut_short = nominal_solver.solve(d, check=False, max_iterations=1)
        for sol in (warm, cut_short):
            err = nominal_solver.closure_error(sol.q).reshape(-1, 6)
            assert sol.residual_mm == m_to_mm(np.abs(err[:, :3]).max())
            assert sol.residual_rad == np.abs(err[:, 3:]).max()
            assert sol.converged == (
                sol.residual_mm <= nominal_solver.tol_mm
                and sol.residual_rad <= nominal_solver.tol_rad
            )
        q = warm.q


def test_a_nan_jacobian_gives_no_silent_answer(monkeypatch):
    solver = ClosedLoopSolver.from_geometry(nominal_geometry(), STROKES_MM)
    fill = solver._fill_jacobian

    def poisoned():
        fill()
        solver._jac[0, :] = np.nan

    monkeypatch.setattr(solver, "_fill_jacobian", poisoned)
    with pytest.raises(ConvergenceError, match="nan"):
        solver.solve([100.0, 200.0, 150.0])
    sol = solver.solve([100.0, 200.0, 150.0], check=False)
    assert not sol.converged and np.isnan(sol.residual_mm) and sol.iterations == 1


# ------------------------------------------------------------------ along a path
def _circle(n: int, radius_mm: float = 150.0) -> np.ndarray:
    angle = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    centre = np.array(STROKES_MM) / 2
    return centre + np.column_stack(
        [radius_mm * np.cos(angle), radius_mm * np.sin(angle), 50 * np.sin(angle)]
    )


def _counting(solver: ClosedLoopSolver, monkeypatch) -> dict[str, int]:
    """Count the solver's closure evaluations and Jacobians (its Pinocchio work)."""
    calls = {"evaluations": 0, "jacobians": 0}
    evaluate, fill = solver._evaluate, solver._fill_jacobian

    def counted_evaluate(q):
        calls["evaluations"] += 1
        return evaluate(q)

    def counted_fill():
        calls["jacobians"] += 1
        fill()

    monkeypatch.setattr(solver, "_evaluate", counted_evaluate)
    monkeypatch.setattr(solver, "_fill_jacobian", counted_fill)
    return calls


@pytest.mark.parametrize("seed", [None, 5])
def test_a_path_matches_the_plane_model_with_less_work_than_warm_starts(seed, monkeypatch):
    """The predictor-corrector path: every pose within tolerance and on the plane model
    (eq. 3-5) of the same geometry, with under half the Jacobians and fewer closure
    evaluations than per-pose solves warm-started from the previous pose (a 3.1 mm-step
    circle)."""
    geometry = _geometry(seed)
    solver = ClosedLoopSolver.from_geometry(geometry, STROKES_MM)
    path = _circle(300)
    start = solver.solve(path[0]).q
    calls = _counting(solver, monkeypatch)
    result = solver.solve_path(path, q_init=start)
    along_path = dict(calls)
    assert result.converged.all()
    assert np.all(result.residual_mm <= solver.tol_mm)
    assert np.all(result.residual_rad <= solver.tol_rad)
    expected = PlaneModel(geometry.plane_params()).forward(path)
    np.testing.assert_allclose(result.platform_position_mm, expected, rtol=0, atol=TOL_MM)
    eye = np.broadcast_to(np.eye(3), (300, 3, 3))
    np.testing.assert_allclose(result.platform_rotation, eye, rtol=0, atol=1e-12)
    calls.update(evaluations=0, jacobians=0)
    q = start
    for d in path:
        q = solver.solve(d, q_init=q).q
    assert along_path["jacobians"] < 0.5 * calls["jacobians"]
    assert along_path["evaluations"] < calls["evaluations"]
    monkeypatch.undo()
    for k in (0, 150, 299):  # the returned rows are the configurations reported
        err = solver.closure_error(result.q[k]).reshape(-1, 6)
        assert result.residual_mm[k] == m_to_mm(np.abs(err[:, :3]).max())
        np.testing.assert_array_equal(solver.configuration(path[k], result.q[k]), result.q[k])


def test_a_path_from_far_apart_readings_still_converges(nominal_solver, rng):
    """Random readings over the stroke box (jumps of hundreds of mm, where the tangent
    predicts badly): every pose converges onto the plane model."""
    d_all = random_readings(rng, 30)
    result = nominal_solver.solve_path(d_all)
    expected = PlaneModel(nominal_geometry().plane_params()).forward(d_all)
    np.testing.assert_allclose(result.platform_position_mm, expected, rtol=0, atol=TOL_MM)
    assert not result.q.flags.writeable and not result.iterations.flags.writeable


def test_a_path_names_the_pose_that_does_not_converge(nominal_solver):
    path = np.array([[0.0, 0.0, 0.0], [400.0, 400.0, 300.0], [0.0, 0.0, 0.0]])
    with pytest.raises(ConvergenceError, match=r"pose 1: .*d_mm = \[400\.0, 400\.0, 300\.0\]"):
        nominal_solver.solve_path(path, max_iterations=1)
    result = nominal_solver.solve_path(path, check=False, max_iterations=1)
    assert result.converged[0] and not result.converged[1] and len(result.converged) == 3
    with pytest.raises(InputError, match="d_mm"):
        nominal_solver.solve_path([[1.0, 2.0]])
    with pytest.raises(InputError, match="d_mm"):
        nominal_solver.solve_path([[1.0, np.nan, 2.0]])
