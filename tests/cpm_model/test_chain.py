"""UrdfChain against Pinocchio (ground truth) and finite differences."""

from __future__ import annotations

import importlib.metadata
import math
import sys
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest
from lxml import etree

from cpm_model.core.exceptions import InputError, ModelFileError
from cpm_model.descriptions.urdf_chain import UrdfChain

_ROBOTS_SUBDIR = Path("cmeel.prefix", "share", "example-robot-data", "robots")


def _robots_dir() -> Path:
    candidates = []
    try:
        dist = importlib.metadata.distribution("example-robot-data")
        candidates.append(Path(str(dist.locate_file(""))) / _ROBOTS_SUBDIR)
    except importlib.metadata.PackageNotFoundError:
        pass
    candidates += [Path(p) / _ROBOTS_SUBDIR for p in sys.path if p]
    for path in candidates:
        if path.is_dir():
            return path
    pytest.fail("example-robot-data robots directory not found")


# (URDF path relative to the robots dir, strip <mimic> elements)
ROBOTS = {
    "ur5": ("ur_description/urdf/ur5_robot.urdf", False),
    "panda": ("panda_description/urdf/panda.urdf", True),  # prismatic fingers, one mimic
    "solo12": ("solo_description/robots/solo12.urdf", False),  # tree: four legs
    "kinova": ("kinova_description/robots/kinova.urdf", False),  # continuous joints
}


def _joint(name: str, kind: str, parent: str, child: str, xyz: str, rpy: str, axis: str) -> str:
    """One URDF <joint> element; a revolute or prismatic joint gets limits of +-2 or +-0.5."""
    lines = [
        f'  <joint name="{name}" type="{kind}">',
        f'    <parent link="{parent}"/><child link="{child}"/>',
        f'    <origin xyz="{xyz}" rpy="{rpy}"/>',
    ]
    if axis:
        lines.append(f'    <axis xyz="{axis}"/>')
    limit = {"prismatic": 0.5, "revolute": 2}.get(kind)
    if limit is not None:
        lines.append(f'    <limit lower="{-limit}" upper="{limit}" effort="1" velocity="1"/>')
    return "\n".join([*lines, "  </joint>"])


# A tree with every joint type the chain reads, at general origins and axes:
# (name, type, parent, child, origin xyz, origin rpy, axis).
_HANDWRITTEN_JOINTS = [
    ("j_slide", "prismatic", "base", "slider", "0.1 -0.2 0.3", "0.3 -0.7 1.1", "0.1 0.99 0.05"),
    ("j_side", "fixed", "base", "side", "-0.4 0.05 0.2", "1.2 0.4 -2.0", ""),
    ("j_arm", "revolute", "slider", "arm", "0.0 0.25 -0.1", "-0.5 0.2 0.9", "0.3 -0.4 0.866"),
    ("j_tip", "fixed", "arm", "tip", "0.5 0.1 0.02", "2.5 -1.3 0.4", ""),
    (
        "j_wheel",
        "continuous",
        "side",
        "wheel",
        "0.0 0.0 0.1",
        f"0.0 {math.pi / 2!r} 0.0",
        "-0.2 0.7 0.3",
    ),
]
HANDWRITTEN = "\n".join(
    [
        '<?xml version="1.0"?>',
        '<robot name="test">',
        '  <link name="base"/><link name="slider"/><link name="arm"/><link name="tip"/>',
        '  <link name="side"/><link name="wheel"/>',
        *(_joint(*joint) for joint in _HANDWRITTEN_JOINTS),
        "</robot>",
        "",
    ]
)


def _load(xml: str) -> tuple[UrdfChain, pin.Model]:
    return UrdfChain.from_string(xml, source="test"), pin.buildModelFromXML(xml)


def _robot_xml(name: str) -> str:
    rel, strip_mimic = ROBOTS[name]
    path = _robots_dir() / rel
    if not strip_mimic:
        return path.read_text()
    tree = etree.parse(str(path))
    for el in tree.getroot().iter("mimic"):
        el.getparent().remove(el)
    return etree.tostring(tree, encoding="unicode")


def _random_configs(chain: UrdfChain, model: pin.Model, seed: int, count: int) -> np.ndarray:
    """Uniform samples within Pinocchio's limits, ±π where unlimited (continuous joints)."""
    lower, upper = np.full(chain.nq, -math.pi), np.full(chain.nq, math.pi)
    for i, name in enumerate(chain.joint_names):
        jid = model.getJointId(name)
        if model.nqs[jid] == 1:
            lower[i] = model.lowerPositionLimit[model.idx_qs[jid]]
            upper[i] = model.upperPositionLimit[model.idx_qs[jid]]
    return np.random.default_rng(seed).uniform(lower, upper, size=(count, chain.nq))


def _compare_with_pinocchio(chain: UrdfChain, model: pin.Model, seed: int) -> tuple[float, float]:
    data = model.createData()
    cols = list(chain.pinocchio_order(model))
    max_t = max_j = 0.0
    for q in _random_configs(chain, model, seed, count=5):
        q_pin = chain.pinocchio_q(q, model)
        pin.framesForwardKinematics(model, data, q_pin)
        for link in chain.link_names:
            assert model.existFrame(link, pin.FrameType.BODY), link
            fid = model.getFrameId(link, pin.FrameType.BODY)
            expected = data.oMf[fid].homogeneous
            max_t = max(max_t, np.abs(chain.placement(q, link) - expected).max())
            p = np.asarray(chain.position_fun(link)(q)).ravel()
            max_t = max(max_t, np.abs(p - expected[:3, 3]).max())
            jac = pin.computeFrameJacobian(model, data, q_pin, fid, pin.LOCAL_WORLD_ALIGNED)
            max_j = max(max_j, np.abs(chain.jacobian(q, link) - jac[:, cols]).max())
    return max_t, max_j


def _vee(w: np.ndarray) -> np.ndarray:
    return 0.5 * np.array([w[2, 1] - w[1, 2], w[0, 2] - w[2, 0], w[1, 0] - w[0, 1]])


def _check_finite_differences(chain: UrdfChain, q: np.ndarray, link: str) -> None:
    """Jacobian vs central differences of position_fun (linear) and of R (angular)."""
    h = 1e-6
    jac = chain.jacobian(q, link)
    pos = chain.position_fun(link)
    rot = chain.placement(q, link)[:3, :3]
    for i in range(chain.nq):
        dq = np.zeros(chain.nq)
        dq[i] = h
        dp = (np.asarray(pos(q + dq)) - np.asarray(pos(q - dq))).ravel() / (2 * h)
        np.testing.assert_allclose(jac[:3, i], dp, rtol=0, atol=1e-7)
        d_rot = (chain.placement(q + dq, link) - chain.placement(q - dq, link))[:3, :3] / (2 * h)
        np.testing.assert_allclose(jac[3:, i], _vee(d_rot @ rot.T), rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_matches_pinocchio_on_example_robots(name: str) -> None:
    xml = _robot_xml(name)
    chain, model = _load(xml)
    assert model.nv == chain.nq == len(chain.joint_names)
    assert sorted(chain.joint_names) == sorted(model.names[1:])
    max_t, max_j = _compare_with_pinocchio(chain, model, seed=sum(map(ord, name)))
    assert max_t < 1e-12, max_t
    assert max_j < 1e-10, max_j


@pytest.mark.parametrize("name", sorted(ROBOTS))
def test_jacobian_matches_finite_differences_on_example_robots(name: str) -> None:
    chain, model = _load(_robot_xml(name))
    (q,) = _random_configs(chain, model, seed=11, count=1)
    for link in chain.link_names[-3:]:
        _check_finite_differences(chain, q, link)


def test_handwritten_unaligned_axes_and_fixed_rpy() -> None:
    chain, model = _load(HANDWRITTEN)
    assert chain.root_link == "base"
    assert chain.joint_names == ("j_slide", "j_arm", "j_wheel")  # depth-first, document order
    assert chain.link_names == ("base", "slider", "arm", "tip", "side", "wheel")
    assert chain.nq == 3
    max_t, max_j = _compare_with_pinocchio(chain, model, seed=3)
    assert max_t < 1e-12, max_t
    assert max_j < 1e-10, max_j
    for q in _random_configs(chain, model, seed=5, count=3):
        for link in ("tip", "wheel", "slider"):
            _check_finite_differences(chain, q, link)


def test_prismatic_column_is_the_normalised_axis_in_root_axes() -> None:
    chain = UrdfChain.from_string(HANDWRITTEN)
    q = np.array([0.2, -0.4, 1.0])
    axis = np.array([0.1, 0.99, 0.05]) / np.linalg.norm([0.1, 0.99, 0.05])
    joint_rot = chain.placement(q, "slider")[:3, :3]  # prismatic motion does not rotate
    for link in ("slider", "arm", "tip"):
        jac = chain.jacobian(q, link)
        np.testing.assert_allclose(jac[:3, 0], joint_rot @ axis, rtol=0, atol=1e-14)
        np.testing.assert_allclose(jac[3:, 0], 0.0, rtol=0, atol=1e-14)
    np.testing.assert_allclose(chain.jacobian(q, "wheel")[:, :2], 0.0, rtol=0, atol=1e-14)


def test_symbolic_and_numeric_inputs_agree() -> None:
    chain = UrdfChain.from_string(HANDWRITTEN)
    q = np.array([0.1, 0.7, -2.0])
    expected = chain.placement(q, "tip")
    for kind in (ca.SX, ca.MX):
        sym = kind.sym("q", chain.nq)
        expr = chain.placement_expr(sym, "tip")
        assert isinstance(expr, kind) and expr.shape == (4, 4)
        value = ca.Function("f", [sym], [expr])(q).full()
        np.testing.assert_allclose(value, expected, rtol=0, atol=1e-14)
    for numeric in (q, list(q), q.reshape(-1, 1), ca.DM(q)):
        out = chain.placement_expr(numeric, "tip")
        assert isinstance(out, np.ndarray)
        np.testing.assert_allclose(out, expected, rtol=0, atol=0)
    fun = chain.placement_fun("tip", name="tip_pose")
    assert fun.name() == "tip_pose" and fun.size_out(0) == (4, 4)
    np.testing.assert_allclose(fun(q).full(), expected, rtol=0, atol=1e-14)
    np.testing.assert_allclose(chain.position(q, "tip"), expected[:3, 3], rtol=0, atol=0)
    assert chain.jacobian_fun("tip").size_out(0) == (6, 3)
    np.testing.assert_allclose(chain.placement(q, "base"), np.eye(4), rtol=0, atol=0)


def test_bad_queries_raise_input_error() -> None:
    chain = UrdfChain.from_string(HANDWRITTEN)
    with pytest.raises(InputError, match="no link 'nope'"):
        chain.placement(np.zeros(3), "nope")
    with pytest.raises(InputError, match="shape"):
        chain.placement(np.zeros(4), "tip")
    with pytest.raises(InputError, match="shape"):
        chain.placement_expr(ca.SX.sym("q", 2), "tip")
    with pytest.raises(InputError, match="non-finite"):
        chain.placement([0.0, math.nan, 0.0], "tip")


def test_mimic_joint_is_refused() -> None:
    path = _robots_dir() / ROBOTS["panda"][0]
    with pytest.raises(ModelFileError, match="panda_finger_joint2.*mimic"):
        UrdfChain.from_file(path)


def _two_links(joint: str) -> str:
    return f'<robot name="r"><link name="a"/><link name="b"/>{joint}</robot>'


@pytest.mark.parametrize(
    ("xml", "pattern"),
    [
        (
            _two_links(
                '<joint name="jf" type="floating"><parent link="a"/><child link="b"/></joint>'
            ),
            "joint 'jf' has type 'floating'",
        ),
        (
            _two_links(
                '<joint name="jp" type="planar"><parent link="a"/><child link="b"/></joint>'
            ),
            "joint 'jp' has type 'planar'",
        ),
        (_two_links(""), "exactly one root link.*'a', 'b'"),
        (
            _two_links(
                '<joint name="jx" type="revolute"><parent link="ghost"/><child link="b"/></joint>'
            ),
            "joint 'jx': parent link 'ghost' does not exist",
        ),
        (
            _two_links(
                '<joint name="jz" type="prismatic"><parent link="a"/><child link="b"/>'
                '<axis xyz="0 0 0"/></joint>'
            ),
            "joint 'jz' has a zero <axis>",
        ),
        (
            _two_links(
                '<joint name="jo" type="revolute"><parent link="a"/><child link="b"/>'
                '<origin xyz="0 1"/></joint>'
            ),
            "joint 'jo'.*xyz=\"0 1\".*three finite numbers",
        ),
        (
            '<!DOCTYPE r [<!ENTITY x "y">]><robot name="&x;"><link name="a"/></robot>',
            "DOCTYPE declares entities",
        ),
        ("<robot><link name='a'></robot>", "not well-formed XML"),
        ("<sdf/>", "<sdf>, expected <robot>"),
    ],
)
def test_bad_files_raise_model_file_error(xml: str, pattern: str) -> None:
    with pytest.raises(ModelFileError, match=pattern) as info:
        UrdfChain.from_string(xml, source="bad.urdf")
    assert str(info.value).startswith("bad.urdf: ")
    assert "\n" not in str(info.value)


def test_missing_file_raises_model_file_error(tmp_path: Path) -> None:
    with pytest.raises(ModelFileError, match="absent.urdf: file not found"):
        UrdfChain.from_file(tmp_path / "absent.urdf")


def test_from_file_equals_from_string() -> None:
    path = _robots_dir() / ROBOTS["ur5"][0]
    a = UrdfChain.from_file(path)
    b = UrdfChain.from_string(path.read_text(), source=str(path))
    assert a == b and a.source == str(path)


@pytest.fixture(scope="module")
def checked_in_cpm():
    """(UrdfChain, pin.Model) of the checked-in CPM tree URDF, loaded once for the module."""
    return _load((Path(__file__).resolve().parents[2] / "urdf" / "cpm.urdf").read_text())


@pytest.mark.parametrize("seed", range(3))
def test_cpm_urdf_matches_pinocchio(checked_in_cpm, seed):
    """The checked-in CPM tree URDF (and a perturbed one): every link, 1e-12."""
    from cpm_model.descriptions.generation import generate_urdf
    from cpm_model.kinematics.geometry import assemble, perturb_design
    from cpm_model.machines.builtin import STROKES_MM, default_designs

    rng = np.random.default_rng(seed)
    perturbed = generate_urdf(
        assemble([perturb_design(d, rng) for d in default_designs()]), STROKES_MM
    )
    for chain, model in (checked_in_cpm, _load(perturbed)):
        assert chain.nq == 12
        max_t, max_j = _compare_with_pinocchio(chain, model, seed)
        assert max_t <= 1e-12 and max_j <= 1e-12
