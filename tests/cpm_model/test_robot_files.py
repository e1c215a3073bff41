"""Loading and validation of URDF/YAML pairs and MJCF files."""

from __future__ import annotations

from pathlib import Path

import pinocchio as pin
import pytest
from lxml import etree

from cpm_model.core.exceptions import ModelFileError
from cpm_model.descriptions.generation import generate_loop_yaml, generate_mjcf, generate_urdf
from cpm_model.descriptions.loading import (
    ClosedLoopModel,
    load_closed_loop_model,
    load_mjcf_model,
    parse_closed_loop_model,
    validate_robot_files,
)
from cpm_model.machines.builtin import STROKES_MM, nominal_geometry

REPO = Path(__file__).resolve().parents[2]
GOOD_YAML = generate_loop_yaml(nominal_geometry())
GOOD_URDF = generate_urdf(nominal_geometry(), STROKES_MM)
GOOD_MJCF = generate_mjcf(nominal_geometry(), STROKES_MM)


def _write(tmp_path: Path, urdf: str = GOOD_URDF, loop: str = GOOD_YAML):
    u, y = tmp_path / "robot.urdf", tmp_path / "robot.yaml"
    u.write_text(urdf)
    y.write_text(loop)
    return u, y


def _edit_urdf(edit) -> str:
    root = etree.fromstring(GOOD_URDF.encode())
    edit(root)
    return etree.tostring(root, encoding="unicode")


def _drop(root, tag: str, name: str) -> None:
    el = root.find(f"{tag}[@name='{name}']")
    root.remove(el)


def test_checked_in_pair_loads():
    loop = load_closed_loop_model(REPO / "urdf" / "cpm.urdf", REPO / "urdf" / "cpm.yaml")
    assert isinstance(loop, ClosedLoopModel)
    assert loop.closure_pairs == (
        ("closedloop2_A", "closedloop2_B"),
        ("closedloop3_A", "closedloop3_B"),
    )
    assert loop.motor_joints == ("limb1_P", "limb2_P", "limb3_P")
    assert len(loop.constraints) == 2
    assert all(isinstance(c, pin.FrameAnchorConstraintModel) for c in loop.constraints)
    assert loop.model.nq == 12
    assert validate_robot_files(REPO / "urdf" / "cpm.urdf", REPO / "urdf" / "cpm.yaml") is None


def test_constraints_anchor_the_named_frames():
    loop = parse_closed_loop_model(GOOD_URDF, GOOD_YAML)
    model = loop.model
    for (a, b), cm in zip(loop.closure_pairs, loop.constraints, strict=True):
        fa, fb = model.frames[model.getFrameId(a)], model.frames[model.getFrameId(b)]
        assert (cm.joint1_id, cm.joint2_id) == (fa.parentJoint, fb.parentJoint)
        assert cm.joint1_placement.isApprox(fa.placement, 1e-15)
        assert cm.joint2_placement.isApprox(fb.placement, 1e-15)


def _yaml_edit(old: str, new: str, needles: list[str]) -> tuple:
    """A case: the good URDF, the good YAML with `old` replaced by `new`."""
    return GOOD_URDF, GOOD_YAML.replace(old, new), needles


def _urdf_edit(old: str, new: str, needles: list[str], count: int = -1) -> tuple:
    """A case: the good URDF with `old` replaced by `new` (the first `count`), the good YAML."""
    return GOOD_URDF.replace(old, new, count), GOOD_YAML, needles


URDF_CASES = {
    "missing closure frame": (
        _edit_urdf(
            lambda r: (_drop(r, "link", "closedloop2_B"), _drop(r, "joint", "closedloop2_B_fixed"))
        ),
        GOOD_YAML,
        ["robot.yaml", "closedloop2_B", "closed_loop[0][1]"],
    ),
    "closure frame typo in yaml": _yaml_edit(
        "closedloop3_A", "closedloop3_X", ["robot.yaml", "closedloop3_X"]
    ),
    "3d closure": _yaml_edit(
        "type: [6d, 6d]", "type: [6d, 3d]", ["robot.yaml", "type[1]", "3d", "6d"]
    ),
    "dangling link": _urdf_edit(
        "</robot>",
        '  <link name="orphan_link"/>\n</robot>',
        ["robot.urdf", "orphan_link", "dangling"],
    ),
    "unknown motor": _yaml_edit("limb3_P]", "limb9_P]", ["robot.yaml", "name_mot[2]", "limb9_P"]),
    "fixed joint as motor": _yaml_edit(
        "limb3_P]", "platform_fixed]", ["robot.yaml", "platform_fixed", "fixed"]
    ),
    "entity declaration": (
        GOOD_URDF.replace(
            '<?xml version="1.0"?>',
            '<?xml version="1.0"?>\n<!DOCTYPE robot [<!ENTITY big "0.1">]>',
        ).replace('<mass value="', '<mass value="&big;" old="', 1),
        GOOD_YAML,
        ["robot.urdf", "DOCTYPE"],
    ),
    "yaml not a mapping": (
        GOOD_URDF,
        "- closedloop2_A\n- closedloop2_B\n",
        ["robot.yaml", "mapping"],
    ),
    "yaml missing key": (
        GOOD_URDF,
        "\n".join(line for line in GOOD_YAML.splitlines() if not line.startswith("name_mot")),
        ["robot.yaml", "name_mot"],
    ),
    "yaml syntax": (GOOD_URDF, "closed_loop: [[a, b]\ntype: [6d]\n", ["robot.yaml", "YAML"]),
    "yaml pair shape": _yaml_edit(
        "[closedloop2_A, closedloop2_B]", "[closedloop2_A]", ["robot.yaml", "closed_loop[0]"]
    ),
    "yaml type count": _yaml_edit("type: [6d, 6d]", "type: [6d]", ["robot.yaml", "type"]),
    "unknown joint parent": _urdf_edit(
        '<parent link="limb2_link1"/>',
        '<parent link="nowhere"/>',
        ["robot.urdf", "limb2_M", "nowhere"],
    ),
    "link with two parents": _urdf_edit(
        '<child link="closedloop3_B"/>',
        '<child link="closedloop2_B"/>',
        ["robot.urdf", "closedloop2_B", "tree"],
    ),
    "not xml": ("<robot name='x'><link name='a'></robot>", GOOD_YAML, ["robot.urdf", "XML"]),
    "wrong root": ('<?xml version="1.0"?><mujoco model="x"/>', GOOD_YAML, ["robot.urdf", "robot"]),
    "bad joint type": _urdf_edit(
        'type="revolute"', 'type="hinge"', ["robot.urdf", "limb1_A", "hinge"], count=1
    ),
}


@pytest.mark.parametrize("case", sorted(URDF_CASES))
def test_urdf_yaml_validation_errors_name_the_problem(tmp_path, case):
    urdf, loop, needles = URDF_CASES[case]
    u, y = _write(tmp_path, urdf, loop)
    with pytest.raises(ModelFileError) as info:
        validate_robot_files(u, y)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, f"{case}: {needle!r} not in {message!r}"


def test_missing_files_raise_model_file_error(tmp_path):
    u, y = _write(tmp_path)
    with pytest.raises(ModelFileError, match="nope.urdf"):
        load_closed_loop_model(tmp_path / "nope.urdf", y)
    with pytest.raises(ModelFileError, match="nope.yaml"):
        load_closed_loop_model(u, tmp_path / "nope.yaml")


def test_yaml_type_is_case_insensitive():
    loop = parse_closed_loop_model(GOOD_URDF, GOOD_YAML.replace("[6d, 6d]", "[6D, 6d]"))
    assert len(loop.constraints) == 2


def test_mjcf_path_and_text_load_the_same_constraints(tmp_path):
    path = tmp_path / "cpm.mjcf.xml"
    path.write_text(GOOD_MJCF)
    from_path, from_text = load_mjcf_model(path), load_mjcf_model(GOOD_MJCF)
    for loop in (from_path, from_text):
        assert loop.closure_pairs == (
            ("closedloop2_A", "closedloop2_B"),
            ("closedloop3_A", "closedloop3_B"),
        )
        assert loop.motor_joints == ("limb1_P", "limb2_P", "limb3_P")
        assert len(loop.constraints) == 2
    urdf = parse_closed_loop_model(GOOD_URDF, GOOD_YAML)
    for a, b in zip(from_path.constraints, urdf.constraints, strict=True):
        assert (a.joint1_id, a.joint2_id) == (b.joint1_id, b.joint2_id)
        assert a.joint1_placement.isApprox(b.joint1_placement, 1e-15)
        assert a.joint2_placement.isApprox(b.joint2_placement, 1e-15)


MJCF_CASES = {
    # Pinocchio 4.1 silently accepts a weld to an unknown site; the lxml pass must not.
    "unknown site": (GOOD_MJCF.replace('site2="closedloop2_B"', 'site2="ghost"'), ["ghost"]),
    "connect closure": (
        GOOD_MJCF.replace('<weld name="closure3"', '<connect name="closure3"'),
        ["connect", "weld"],
    ),
    "body weld": (
        GOOD_MJCF.replace(
            'site1="closedloop3_A" site2="closedloop3_B"', 'body1="limb3_link3" body2="platform"'
        ),
        ["site1"],
    ),
    "no actuator": (GOOD_MJCF.split("  <actuator>")[0] + "</mujoco>\n", ["actuator"]),
    "unknown actuated joint": (
        GOOD_MJCF.replace('joint="limb3_P"/>', 'joint="ghost_P"/>'),
        ["ghost_P"],
    ),
    "doctype": (
        GOOD_MJCF.replace("<mujoco", '<!DOCTYPE mujoco [<!ENTITY e "1">]>\n<mujoco', 1),
        ["DOCTYPE"],
    ),
    "no welds": (
        GOOD_MJCF.split("  <equality>")[0] + GOOD_MJCF.split("</equality>\n")[1],
        ["weld"],
    ),
}


@pytest.mark.parametrize("case", sorted(MJCF_CASES))
def test_mjcf_validation_errors_name_the_problem(tmp_path, case):
    text, needles = MJCF_CASES[case]
    path = tmp_path / "bad.mjcf.xml"
    path.write_text(text)
    with pytest.raises(ModelFileError) as info:
        load_mjcf_model(path)
    message = str(info.value)
    assert "\n" not in message and "bad.mjcf.xml" in message
    for needle in needles:
        assert needle in message, f"{case}: {needle!r} not in {message!r}"
