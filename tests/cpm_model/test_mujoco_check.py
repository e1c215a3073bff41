"""MuJoCo as an independent consumer of the generated MJCF.

Ground truth: the plane model of each machine (exact for these chains), MuJoCo's
own inertia of the geoms (inertiafromgeom) and body masses, yourdfpy's reading of
the URDF, Pinocchio's closed-loop solve (elbow hinge angles over the stroke box).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from matplotlib.image import imread

from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.descriptions.generation import (
    ACTUATOR_ACCELERATION_M_S2,
    MOTOR_JOINTS,
    elbow_ranges_rad,
    generate_mjcf,
    generate_urdf,
)
from cpm_model.machines.machine_file import default_machine, example_machine_path, load_machine
from cpm_model.machines.shapes import machine_shapes
from cpm_model.verification.mujoco_check import (
    command_readings,
    compile_mjcf,
    hold_readings,
    hold_summary,
    stroke_box_readings,
)

REPO = Path(__file__).resolve().parents[2]
MACHINES = example_machine_path("long_strokes").parent  # the example machines cpm ships
HELD = ("default", "long_strokes", "flipped_elbow")


def _spec(name):
    return default_machine() if name == "default" else load_machine(MACHINES / f"{name}.toml")


def _mjcf(spec) -> str:
    return generate_mjcf(spec.geometry(), machine=spec)


def _body_inertia(model, body: int) -> pin.Inertia:
    """MuJoCo's inertia of a body about its frame origin (body frame)."""
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.body_iquat[body])
    rot = rot.reshape(3, 3)
    about_com = rot @ np.diag(model.body_inertia[body]) @ rot.T
    return pin.Inertia(model.body_mass[body], model.body_ipos[body].copy(), about_com)


def _geom_frame(model, geom: int) -> np.ndarray:
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[geom])
    out = np.eye(4)
    out[:3, :3] = rot.reshape(3, 3)
    out[:3, 3] = model.geom_pos[geom]
    return out


@pytest.mark.parametrize("name", HELD)
def test_mjcf_loads_without_warnings_with_stroke_limits(name):
    spec = _spec(name)
    model = compile_mjcf(_mjcf(spec))
    assert (model.nq, model.nv, model.nu, model.neq) == (12, 12, 3, 2)
    assert all(t == mujoco.mjtEq.mjEQ_WELD for t in model.eq_type)
    for i, joint in enumerate(MOTOR_JOINTS):
        j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        stroke_m = spec.strokes_mm[i] / 1000.0
        np.testing.assert_allclose(model.jnt_range[j], [0.0, stroke_m], rtol=1e-15)
        np.testing.assert_allclose(model.actuator_ctrlrange[i], [0.0, stroke_m], rtol=1e-15)
        assert model.actuator_trnid[i, 0] == j
    assert model.opt.gravity[2] < 0  # MuJoCo's default gravity is kept in the file


@pytest.mark.parametrize("name", HELD)
def test_held_readings_without_gravity_equal_the_plane_model(name):
    spec = _spec(name)
    results = hold_readings(spec)
    print(hold_summary(spec, results))
    np.testing.assert_array_equal([r.d_mm for r in results], stroke_box_readings(spec))
    for r in results:
        expected = spec.platform_mm(r.d_mm)  # the machine's own plane-model solve
        assert np.linalg.norm(r.platform_mm - expected) * 1000.0 < 1.0, r
        assert r.error_um < 1.0 and r.slide_error_um < 1.0 and r.weld_residual_um < 1.0


def test_gravity_sag_of_the_default_machine_is_below_50_um():
    spec = default_machine()
    results = hold_readings(spec, gravity=True)
    print(hold_summary(spec, results))
    for r in results:
        assert r.sag_um < 50.0 and r.error_um < 50.0 and r.weld_residual_um < 50.0, r
    # gravity acted: the Z servo (vertical slide) droops under the weight
    assert max(r.slide_error_um for r in results) > 1.0


def test_an_unstable_servo_is_reported_not_settled():
    spec = default_machine()
    text = re.sub(r'kp="[^"]*"', 'kp="1e9"', _mjcf(spec))
    with pytest.raises(ConvergenceError, match="not settled"):
        hold_readings(spec, readings_mm=[[0.0, 0.0, 300.0]], mjcf_text=text, max_hold_s=0.2)


def test_readings_outside_the_stroke_box_are_refused():
    with pytest.raises(InputError, match="stroke box"):
        hold_readings(default_machine(), readings_mm=[[0.0, 0.0, 301.0]])


def test_mujoco_refusal_is_an_input_error():
    with pytest.raises(InputError, match="MuJoCo cannot load"):
        compile_mjcf(_mjcf(default_machine()).replace('joint="limb3_P"/>', 'joint="ghost"/>'))


@pytest.mark.parametrize("name", ["default", "unequal_links"])
def test_inertials_equal_mujoco_inertia_of_the_geoms(name):
    """MuJoCo's inertia from the geoms (solid cylinders) equals the file's inertial
    plus the inertia of the tube bores (none for the solid links of unequal_links)."""
    spec = _spec(name)
    text = _mjcf(spec)
    explicit = compile_mjcf(text)
    geom_text = re.sub(r"\n *<inertial [^>]*/>", "", text).replace(
        'inertiafromgeom="false"', 'inertiafromgeom="true"'
    )
    from_geoms = compile_mjcf(geom_text)
    density = spec.material.density_kg_m3
    bores: dict[str, pin.Inertia] = {}
    for shape in machine_shapes(spec.geometry(), spec.strokes_mm, spec.sections):
        if shape.bore_radius_m > 0:
            r, length = shape.bore_radius_m, shape.size_m[1]
            core = pin.Inertia.FromCylinder(density * np.pi * r**2 * length, r, length)
            placed = pin.SE3(shape.rotation, shape.center_m).act(core)
            bores[shape.body] = bores.get(shape.body, pin.Inertia.Zero()) + placed
    assert (len(bores) > 0) == (name == "default")
    for body in range(1, explicit.nbody):
        body_name = mujoco.mj_id2name(explicit, mujoco.mjtObj.mjOBJ_BODY, body)
        ours = _body_inertia(explicit, body) + bores.get(body_name, pin.Inertia.Zero())
        theirs = _body_inertia(from_geoms, body)
        assert ours.mass > 0.1, body_name
        np.testing.assert_allclose(ours.mass, theirs.mass, rtol=1e-9, err_msg=body_name)
        np.testing.assert_allclose(ours.matrix(), theirs.matrix(), rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("name", HELD)
def test_urdf_inertials_and_visuals_match_the_mjcf(tmp_path, name):
    import yourdfpy  # ~1.5 s to load (trimesh, networkx): only in the test that reads with it

    spec = _spec(name)
    path = tmp_path / "robot.urdf"
    path.write_text(generate_urdf(spec.geometry(), machine=spec))
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=False, load_meshes=False)
    model = compile_mjcf(_mjcf(spec))
    visuals = 0
    for link in robot.robot.links:
        if link.name.startswith("closedloop"):
            assert link.inertial is None and not link.visuals
            continue
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, link.name)
        ref = _body_inertia(model, body)
        inertial = link.inertial
        assert inertial.mass == pytest.approx(ref.mass, rel=1e-12)
        np.testing.assert_allclose(inertial.origin[:3, 3], ref.lever, atol=1e-15)
        np.testing.assert_allclose(inertial.inertia, ref.inertia, rtol=1e-9, atol=1e-15)
        for visual in link.visuals:
            visuals += 1
            geom = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, visual.name)
            assert model.geom_bodyid[geom] == body
            np.testing.assert_allclose(visual.origin, _geom_frame(model, geom), atol=1e-12)
            size = model.geom_size[geom]
            g = visual.geometry
            if g.box is not None:
                np.testing.assert_allclose(g.box.size, 2.0 * size, rtol=1e-15)
            elif g.cylinder is not None:
                assert (g.cylinder.radius, g.cylinder.length) == pytest.approx(
                    (size[0], 2.0 * size[1]), rel=1e-15
                )
            else:
                assert g.sphere.radius == pytest.approx(size[0], rel=1e-15)
    assert visuals == model.ngeom


def test_a_description_without_a_machine_has_no_pivot_and_the_assumed_sections():
    spec = default_machine()
    g = spec.geometry()
    bare, full = generate_urdf(g, spec.strokes_mm), generate_urdf(g, machine=spec)
    assert "ballbar_pivot" in full and "ballbar_pivot" not in bare
    # the built-in machine's sections and material are the assumed ones: same inertias
    masses = [re.findall(r'<mass value="([^"]+)"', text) for text in (bare, full)]
    assert masses[0][1:] == masses[1][1:] and len(masses[0]) > 10  # [0]: the base with the pivot


@pytest.mark.slow
def test_offscreen_render_gives_a_picture_or_names_the_missing_opengl(tmp_path):
    """In a fresh process with MUJOCO_GL=egl: a non-black PNG where EGL exists,
    else the one-line InputError that says what to set."""
    script = (
        "import sys\n"
        "from cpm_model.core.exceptions import InputError\n"
        "from cpm_model.machines.machine_file import default_machine\n"
        "from cpm_model.verification.mujoco_check import render_png\n"
        "try:\n"
        f"    render_png(default_machine(), [0.0, 400.0, 300.0], {str(tmp_path / 'm.png')!r},"
        " width=320, height=240)\n"
        "except InputError as exc:\n"
        "    print(exc)\n"
        "    sys.exit(2)\n"
    )
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO)}
    run = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120
    )
    if run.returncode == 2:
        assert "MUJOCO_GL" in run.stdout and "\n" not in run.stdout.strip()
        return
    assert run.returncode == 0, run.stderr
    image = imread(tmp_path / "m.png")
    assert image.shape[:2] == (240, 320)
    assert (image[..., :3].max(axis=-1) > 0.2).mean() > 0.01  # the machine is lit and visible


# ---------------------------------------------------------------- commanding the MJCF
STEP_TOL_UM = 1.0
"""A step, gravity off, once settled: no load on the servos (no droop), so what is
left is the welds' steady violation (< 1 µm, as for `hold_readings`)."""
STROKE_END_TOL_MM = 1e-6  # settled slides at a stroke end: the servo target is the end


def _far_corner(spec) -> np.ndarray:
    return np.array(spec.strokes_mm)


def _without_limits(text: str) -> str:
    """The MJCF as generated before force limits, elbow ranges, stiff limits and kv 2e4."""
    text = re.sub(r' forcerange="[^"]*"', "", text)
    text = re.sub(r'kv="[^"]*"', 'kv="4000.0"', text)
    text = re.sub(r' solreflimit="[^"]*"', "", text)
    free = f'{-np.pi!r} {np.pi!r}"'
    return re.sub(r'(limb\d_M" type="hinge" axis="[^"]*" range=")[^"]*"', rf"\g<1>{free}", text)


@pytest.mark.parametrize("name", HELD)
def test_a_step_to_the_far_corner_ends_on_the_plane_model_inside_the_strokes(name):
    spec = _spec(name)
    d = _far_corner(spec)
    run = command_readings(_mjcf(spec), d, ramp_s=0.0)
    error_um = np.linalg.norm(run.platform_mm - spec.platform_mm(d)) * 1000.0
    assert error_um < STEP_TOL_UM, run
    assert np.all(run.slides_mm >= -STROKE_END_TOL_MM), run
    assert np.all(run.slides_mm <= d + STROKE_END_TOL_MM), run
    assert run.elbow_clearance_deg > 0.0  # no elbow reached its limit on the way
    assert run.peak_force == pytest.approx(run.force_limit, rel=1e-12)  # the step saturated


def test_steps_to_every_corner_and_the_centre_settle_on_the_plane_model():
    """Mid-stroke targets have no stroke end to stop an overshoot: the saturated servo
    must brake by itself (with kv = 4e3 N s/m the step to the centre oscillated)."""
    spec = default_machine()
    text = _mjcf(spec)
    lower, upper = spec.stroke_box_mm()
    for d in stroke_box_readings(spec)[1:]:  # [0] is home
        run = command_readings(text, d, ramp_s=0.0)
        assert np.linalg.norm(run.platform_mm - spec.platform_mm(d)) * 1000.0 < STEP_TOL_UM
        np.testing.assert_allclose(run.slides_mm, d, rtol=0, atol=STROKE_END_TOL_MM)
        assert run.elbow_clearance_deg > 0.0 and run.settled_s < 1.5, run


def test_without_the_limits_the_step_jams_in_the_other_elbow_mode():
    """The check above can fail: the unlimited servos flip an elbow and end mm off."""
    spec = default_machine()
    d = _far_corner(spec)
    run = command_readings(_without_limits(_mjcf(spec)), d, ramp_s=0.0)
    assert np.linalg.norm(run.platform_mm - spec.platform_mm(d)) > 1.0  # mm
    assert np.max(run.slides_mm - d) > 1.0  # a slide held past its stroke end [mm]


def test_force_limit_is_the_moving_mass_at_the_design_acceleration_plus_g():
    spec = default_machine()
    model = compile_mjcf(_mjcf(spec))
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "base_link")
    moving_kg = float(model.body_mass.sum() - model.body_mass[base])  # world has 0
    limit_n = moving_kg * (ACTUATOR_ACCELERATION_M_S2 + 9.81)
    for i in range(3):
        np.testing.assert_allclose(model.actuator_forcerange[i], [-limit_n, limit_n], rtol=1e-12)
        assert model.actuator_forcelimited[i]
    # the limit carries the weight of the whole moving machine with margin
    assert limit_n > 2.0 * moving_kg * 9.81


@pytest.mark.parametrize("name", HELD)
def test_elbow_ranges_contain_the_box_and_exclude_the_other_elbow_mode(name):
    """Pinocchio's closed-loop solve over the stroke box puts each elbow hinge inside its
    range; the range ends keep the bend strictly between stretched and folded on the
    home side, so the mirror assembly (bend -psi) is outside."""
    spec = _spec(name)
    geometry = spec.geometry()
    ranges = elbow_ranges_rad(geometry, spec.strokes_mm)
    solver = ClosedLoopSolver.from_geometry(geometry, spec.strokes_mm)
    model = solver.model
    idx = [model.joints[model.getJointId(f"limb{i}_M")].idx_q for i in (1, 2, 3)]
    lower, upper = spec.stroke_box_mm()
    grid = np.stack(
        np.meshgrid(*[np.linspace(lo, hi, 4) for lo, hi in zip(lower, upper, strict=True)])
    )
    q = None
    for d in grid.reshape(3, -1).T:
        q = solver.solve(d, q_init=q).q
        assert np.all(q[idx] > ranges[:, 0]) and np.all(q[idx] < ranges[:, 1]), (d, q[idx])
    for limb, (lo, hi) in zip(geometry.limbs, ranges, strict=True):
        u = limb.revolute_axis
        e1, e2 = (v - (v @ u) * u for v in (limb.link1_mm, limb.link2_mm))
        psi0 = np.arctan2(np.cross(e1, e2) @ u, e1 @ e2)  # signed home bend
        for end in (psi0 + lo, psi0 + hi):
            assert np.sign(end) == np.sign(psi0) and 0.0 < abs(end) < np.pi
        assert not lo < -2.0 * psi0 < hi  # the mirror pose at home
