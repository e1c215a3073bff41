"""URDF / YAML / MJCF generation: checked-in files, exact numbers, tree FK at home.

Ground truth: the geometry's own vectors (home points A_i, M_i, B_i, P), yourdfpy's
independent tree FK, and Pinocchio's MJCF parser.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import yaml
from lxml import etree

from cpm_model.core.exceptions import InputError
from cpm_model.core.units import mm_to_m
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.descriptions.generation import (
    MOTOR_JOINTS,
    generate_loop_yaml,
    generate_mjcf,
    generate_urdf,
    write_robot_files,
)
from cpm_model.descriptions.loading import parse_closed_loop_model
from cpm_model.kinematics.geometry import assemble, perturb_design
from cpm_model.machines.builtin import STROKES_MM, default_designs, nominal_geometry
from tests.helpers import BUILTIN

REPO = Path(__file__).resolve().parents[2]
URDF_DIR = REPO / "urdf"


def _perturbed(seed: int):
    rng = np.random.default_rng(seed)
    return assemble([perturb_design(d, rng) for d in default_designs()])


def _home_points_m(geometry):
    """Expected home frames from the geometry: name → position [m] (base frame)."""
    out = {}
    limbs = geometry.limbs
    for i, limb in enumerate(limbs, start=1):
        s = limb.slider_mm(0.0)
        a = s + limb.carriage_mm
        m = a + limb.link1_mm
        b = m + limb.link2_mm
        out.update({f"limb{i}_slider": s, f"limb{i}_link1": a, f"limb{i}_link2": m})
        out[f"limb{i}_link3"] = b
    out["platform"] = geometry.home_platform_mm
    for k in (2, 3):
        out[f"closedloop{k}_A"] = out[f"limb{k}_link3"]
        out[f"closedloop{k}_B"] = geometry.home_platform_mm + limbs[k - 1].attach_mm
    return {name: mm_to_m(p) for name, p in out.items()}


@pytest.mark.parametrize(
    ("fname", "make"),
    [
        ("cpm.urdf", lambda g: generate_urdf(g, name="cpm-prototype", machine=BUILTIN)),
        ("cpm.yaml", lambda g: generate_loop_yaml(g)),
        ("cpm.mjcf.xml", lambda g: generate_mjcf(g, name="cpm-prototype", machine=BUILTIN)),
    ],
)
def test_checked_in_files_equal_generator_output(fname, make):
    text = (URDF_DIR / fname).read_text(encoding="utf-8")
    assert text == make(BUILTIN.geometry()), (
        f"urdf/{fname} is stale: run `cpm urdf --out urdf --force`"
    )


def test_generation_is_deterministic_and_has_no_negative_zero():
    g = _perturbed(3)
    for make in (generate_urdf, generate_mjcf):
        text = make(g, STROKES_MM)
        assert text == make(_perturbed(3), STROKES_MM)
        assert "-0 " not in text and '-0"' not in text and "-0.0 " not in text


def test_urdf_numbers_are_the_geometry_exactly():
    g = _perturbed(5)
    root = etree.fromstring(generate_urdf(g, STROKES_MM).encode())
    joints = {j.get("name"): j for j in root.findall("joint")}

    def vec(el, attr):
        return np.array([float(x) for x in el.get(attr).split()])

    for i, limb in enumerate(g.limbs, start=1):
        p = joints[f"limb{i}_P"]
        assert p.get("type") == "prismatic"
        slider0 = limb.rail_point_mm + (limb.d0_mm + limb.d0_error_mm) * limb.prismatic_axis
        np.testing.assert_array_equal(vec(p.find("origin"), "xyz"), mm_to_m(slider0))
        np.testing.assert_array_equal(vec(p.find("axis"), "xyz"), limb.prismatic_axis)
        assert float(p.find("limit").get("lower")) == 0.0
        assert float(p.find("limit").get("upper")) == mm_to_m(STROKES_MM[i - 1])
        for name, vector in (("A", limb.carriage_mm), ("M", limb.link1_mm), ("B", limb.link2_mm)):
            j = joints[f"limb{i}_{name}"]
            assert j.get("type") == "revolute"
            np.testing.assert_array_equal(vec(j.find("origin"), "xyz"), mm_to_m(vector))
            np.testing.assert_array_equal(vec(j.find("axis"), "xyz"), limb.revolute_axis)
    for j in root.findall("joint"):
        assert j.find("origin").get("rpy") == "0 0 0"
    for link in root.findall("link"):
        if link.get("name").startswith("closedloop"):  # frames only
            assert link.find("inertial") is None
        else:
            assert float(link.find("inertial/mass").get("value")) > 0


@pytest.mark.parametrize("seed", [None, 13])
def test_loop_yaml_names_the_motors_and_frames_that_pinocchio_closes(seed):
    g = nominal_geometry() if seed is None else _perturbed(seed)
    urdf, loop_yaml = generate_urdf(g, STROKES_MM), generate_loop_yaml(g)
    doc = yaml.safe_load(loop_yaml)
    root = etree.fromstring(urdf.encode())
    prismatic = [j.get("name") for j in root.findall("joint") if j.get("type") == "prismatic"]
    assert sorted(doc["name_mot"]) == sorted(prismatic) and len(prismatic) == 3
    pairs = doc["closed_loop"]
    assert doc["type"] == ["6d"] * len(pairs)  # 3D closures would leave the platform free
    solver = ClosedLoopSolver(parse_closed_loop_model(urdf, loop_yaml))
    model = solver.model
    assert all(model.existFrame(name) for pair in pairs for name in pair)
    assert 6 * len(pairs) >= model.nq - len(prismatic)  # enough equations for the passive joints
    data = model.createData()

    def gaps(q):
        pin.framesForwardKinematics(model, data, q)
        out = []
        for a, b in pairs:
            rel = data.oMf[model.getFrameId(a)].actInv(data.oMf[model.getFrameId(b)])
            out.append((np.abs(rel.translation).max(), np.abs(rel.rotation - np.eye(3)).max()))
        return np.array(out)

    rng = np.random.default_rng(0)
    assert np.all(gaps(rng.uniform(-0.2, 0.2, model.nq)).max(axis=1) > 1e-4)  # a real loop
    for d in rng.uniform(0.0, 1.0, (10, 3)) * np.array(STROKES_MM):
        closed = gaps(solver.solve(d).q)
        assert closed[:, 0].max() < 1e-12 and closed[:, 1].max() < 1e-12  # m, rad


@pytest.mark.parametrize("seed", [None, 11])
def test_yourdfpy_tree_fk_at_home_matches_the_geometry(tmp_path, seed):
    import yourdfpy  # ~1.5 s to load (trimesh, networkx): only in the test that reads with it

    g = nominal_geometry() if seed is None else _perturbed(seed)
    path = write_robot_files(g, tmp_path, strokes_mm=STROKES_MM)["urdf"]
    robot = yourdfpy.URDF.load(str(path), build_scene_graph=True, load_meshes=False)
    assert robot.validate()
    robot.update_cfg(np.zeros(len(robot.actuated_joint_names)))
    for name, p_m in _home_points_m(g).items():
        t = robot.get_transform(name, "base_link")
        np.testing.assert_allclose(t[:3, 3], p_m, rtol=0, atol=1e-15, err_msg=name)
        np.testing.assert_allclose(t[:3, :3], np.eye(3), rtol=0, atol=1e-15, err_msg=name)


@pytest.mark.parametrize("seed", [None, 12])
def test_pinocchio_loads_urdf_and_mjcf_with_the_same_home_frames(tmp_path, seed):
    g = nominal_geometry() if seed is None else _perturbed(seed)
    paths = write_robot_files(g, tmp_path, strokes_mm=STROKES_MM)
    urdf_model = pin.buildModelFromUrdf(str(paths["urdf"]))
    mjcf_model, points, welds = pin.buildModelAndConstraintsFromMJCF(str(paths["mjcf"]))
    assert len(points) == 0 and len(welds) == 2
    expected = _home_points_m(g)
    for model in (urdf_model, mjcf_model):
        assert model.nq == 12 and model.nv == 12
        data = model.createData()
        pin.framesForwardKinematics(model, data, pin.neutral(model))
        for name, p_m in expected.items():
            placement = data.oMf[model.getFrameId(name)]
            np.testing.assert_allclose(placement.translation, p_m, atol=1e-15, err_msg=name)
            np.testing.assert_allclose(placement.rotation, np.eye(3), atol=1e-15)
        for i, joint in enumerate(MOTOR_JOINTS):
            k = model.joints[model.getJointId(joint)].idx_q
            assert model.lowerPositionLimit[k] == 0.0
            assert model.upperPositionLimit[k] == pytest.approx(mm_to_m(STROKES_MM[i]))


def test_write_robot_files_is_atomic_and_returns_paths(tmp_path):
    g = nominal_geometry()
    out = tmp_path / "new" / "dir"
    paths = write_robot_files(g, out, stem="robot", strokes_mm=STROKES_MM)
    assert {k: p.name for k, p in paths.items()} == {
        "urdf": "robot.urdf",
        "yaml": "robot.yaml",
        "mjcf": "robot.mjcf.xml",
    }
    assert paths["urdf"].read_text() == generate_urdf(g, STROKES_MM, name="robot")
    assert paths["mjcf"].read_text() == generate_mjcf(g, STROKES_MM, name="robot")
    with pytest.raises(InputError, match="--force"):
        write_robot_files(_perturbed(1), out, stem="robot", strokes_mm=STROKES_MM)
    assert paths["urdf"].read_text() == generate_urdf(g, STROKES_MM, name="robot")
    write_robot_files(_perturbed(1), out, stem="robot", strokes_mm=STROKES_MM, force=True)
    assert paths["urdf"].read_text() == generate_urdf(_perturbed(1), STROKES_MM, name="robot")
    assert sorted(p.name for p in out.iterdir()) == ["robot.mjcf.xml", "robot.urdf", "robot.yaml"]


@pytest.mark.parametrize(
    ("call", "needle"),
    [
        (lambda: generate_urdf("not a geometry", STROKES_MM), "geometry"),
        (lambda: generate_urdf(nominal_geometry()), "strokes_mm"),
        (lambda: generate_urdf(nominal_geometry(), strokes_mm=(400, 400)), "strokes_mm"),
        (lambda: generate_mjcf(nominal_geometry(), strokes_mm=(400, -1, 300)), "strokes_mm"),
        (lambda: generate_urdf(nominal_geometry(), STROKES_MM, name='x" evil="1'), "name"),
    ],
)
def test_bad_inputs_raise_input_error(call, needle):
    with pytest.raises(InputError, match=needle):
        call()


def test_cli_writes_the_nominal_files(tmp_path, capsys):
    from cpm_cli.main import main

    assert main(["urdf", "--out", str(tmp_path)]) == 0
    for fname in ("cpm.urdf", "cpm.yaml", "cpm.mjcf.xml"):
        assert (tmp_path / fname).read_text() == (URDF_DIR / fname).read_text()
    assert main(["urdf", "--out", str(tmp_path)]) == 2
    assert "--force" in capsys.readouterr().err
