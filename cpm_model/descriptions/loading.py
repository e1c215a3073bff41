"""Loading and validation of closed-loop robot descriptions (URDF + YAML, MJCF).

A closed-loop description is a kinematic tree plus pairs of frames that must
coincide (6D) and the names of the motor joints:

- URDF + loop YAML (Gepetto example-parallel-robots style):
  ``closed_loop: [[A, B], ...]``, ``type: [6d, ...]``, ``name_mot: [...]``;
  the frames are URDF links (usually made by fixed joints).
- MJCF: ``<equality><weld site1= site2=/>`` closures, motors from ``<actuator>``.

Every file goes through an lxml pass first (no DOCTYPE or entity declarations,
no network; a tree with no dangling links; every name the YAML or the welds use
exists) and then through Pinocchio. yourdfpy is not used here: it drops unknown
XML and its validate() misses dangling links. Problems raise
:class:`~cpm_model.core.exceptions.ModelFileError` with one line naming the file, the
key, frame, link or joint, and what was expected. Everything is in Pinocchio
units (metres, radians).
"""

from __future__ import annotations

import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import yaml
from lxml import etree

from cpm_model.core.exceptions import InputError, ModelFileError
from cpm_model.core.guarded_files import MAX_NESTING, check_nesting, read_input_bytes

__all__ = [
    "ClosedLoopModel",
    "load_closed_loop_model",
    "load_mjcf_model",
    "parse_closed_loop_model",
    "validate_robot_files",
]

_URDF_JOINT_TYPES = frozenset(
    {"revolute", "continuous", "prismatic", "fixed", "floating", "planar"}
)
_MOVABLE = frozenset({"revolute", "continuous", "prismatic"})
_CLOSURE_TYPES = frozenset({"6d"})
_PLACEMENT_TOL = 1e-12


@dataclass(frozen=True, eq=False)
class ClosedLoopModel:
    """A Pinocchio tree model with its loop closures (metres, radians).

    model: the Pinocchio tree. closure_pairs: (frame A, frame B) names, in file
    order. constraints: one pin.FrameAnchorConstraintModel per pair (joint
    placements of A and B). motor_joints: actuated joint names. source: where it
    was read from (for messages).
    """

    model: pin.Model
    closure_pairs: tuple[tuple[str, str], ...]
    constraints: tuple
    motor_joints: tuple[str, ...]
    source: str


# ---------------------------------------------------------------- helpers
def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _fail(where: str, what: str) -> ModelFileError:
    return ModelFileError(_one_line(f"{where}: {what}"))


def _read_bytes(path: str | Path, kind: str) -> bytes:
    """The bytes of a regular file (no FIFO, device or link loop; size-capped)."""
    return read_input_bytes(path, f"a {kind} file", error=ModelFileError)


def _yaml_text(data: bytes, where: str) -> str:
    """UTF-8 text of a loop YAML file (a BOM is accepted); binary data is refused."""
    if b"\x00" in data:
        raise _fail(where, "binary data (NUL bytes); expected a loop YAML text file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise _fail(
            where,
            f"line {line}: not UTF-8 text (byte 0x{data[exc.start]:02x}); "
            "expected a loop YAML text file",
        ) from None


def _parse_xml(data: bytes, where: str) -> etree._Element:
    """Parse XML safely; refuse DOCTYPE and entity declarations."""
    parser = etree.XMLParser(
        resolve_entities=False, no_network=True, load_dtd=False, huge_tree=False
    )
    try:
        tree = etree.fromstring(data, parser).getroottree()
    except etree.XMLSyntaxError as exc:
        raise _fail(where, f"not well-formed XML: {exc}") from exc
    info = tree.docinfo
    if info.doctype or info.internalDTD is not None or info.externalDTD is not None:
        raise _fail(where, "DOCTYPE/entity declarations are not allowed; expected plain XML")
    root = tree.getroot()
    if any(True for _ in root.iter(etree.Entity)):
        raise _fail(where, "entity references are not allowed; expected plain XML")
    return root


def _named(el: Any, where: str, what: str) -> str:
    name = el.get("name")
    if not name:
        raise _fail(where, f"a <{what}> element has no name (line {el.sourceline})")
    return name


# ---------------------------------------------------------------- URDF
@dataclass(frozen=True)
class _UrdfInfo:
    links: frozenset[str]
    joints: dict  # name -> type


def _check_urdf_tree(root: Any, where: str) -> _UrdfInfo:
    if root.tag != "robot":
        raise _fail(where, f"root element is <{root.tag}>; expected <robot>")
    links: list[str] = [_named(el, where, "link") for el in root.findall("link")]
    seen: set[str] = set()
    for name in links:
        if name in seen:
            raise _fail(where, f"link '{name}' is defined twice; expected unique link names")
        seen.add(name)
    joints: dict[str, str] = {}
    parent_of: dict[str, str] = {}
    children: dict[str, list[str]] = {name: [] for name in links}
    for el in root.findall("joint"):
        jname = _named(el, where, "joint")
        if jname in joints:
            raise _fail(where, f"joint '{jname}' is defined twice; expected unique joint names")
        kind = el.get("type")
        if kind not in _URDF_JOINT_TYPES:
            raise _fail(
                where,
                f"joint '{jname}' has type {kind!r}; expected one of {sorted(_URDF_JOINT_TYPES)}",
            )
        ends = {}
        for tag in ("parent", "child"):
            sub = el.find(tag)
            link = sub.get("link") if sub is not None else None
            if not link:
                raise _fail(where, f"joint '{jname}' has no <{tag} link=...>")
            if link not in seen:
                raise _fail(
                    where,
                    f"joint '{jname}' {tag} link '{link}' is not defined; "
                    "expected a <link> of this file",
                )
            ends[tag] = link
        child = ends["child"]
        if child in parent_of:
            raise _fail(
                where,
                f"link '{child}' is the child of joints '{parent_of[child]}' "
                f"and '{jname}'; expected a tree",
            )
        parent_of[child] = jname
        children[ends["parent"]].append(child)
        joints[jname] = kind
    if not links:
        raise _fail(where, "no <link> element; expected a robot")
    roots = [name for name in links if name not in parent_of]
    if not roots:
        raise _fail(where, "the joints form a cycle; expected a tree (loops go in the YAML)")

    def subtree(name: str) -> set[str]:
        out, stack = set(), [name]
        while stack:
            cur = stack.pop()
            if cur in out:
                continue
            out.add(cur)
            stack.extend(children[cur])
        return out

    trees = {name: subtree(name) for name in roots}
    root_link = max(roots, key=lambda name: (len(trees[name]), -roots.index(name)))
    reached = trees[root_link]
    for name in links:
        if name not in reached:
            raise _fail(
                where,
                f"link '{name}' is dangling (no joint connects it to root link "
                f"'{root_link}'); expected every link in one tree",
            )
    return _UrdfInfo(links=frozenset(links), joints=joints)


def _as_list(value: object, key: str, where: str) -> list[Any]:
    if not isinstance(value, list):
        raise _fail(where, f"key '{key}' is {type(value).__name__}; expected a list")
    return value


def _check_loop_yaml(
    text: str, where: str, urdf: _UrdfInfo, urdf_where: str
) -> tuple[tuple[tuple[str, str], ...], tuple[str, ...]]:
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        problem = getattr(exc, "problem", None) or exc
        raise _fail(where, f"not valid YAML{at}: {problem}") from exc
    except RecursionError:
        raise _fail(where, f"nested too deeply (more than {MAX_NESTING} levels)") from None
    try:
        check_nesting(doc, where)
    except InputError as exc:
        raise ModelFileError(str(exc)) from None
    if not isinstance(doc, dict):
        raise _fail(
            where,
            f"top level is {type(doc).__name__}; expected a mapping with keys "
            "closed_loop, type, name_mot",
        )
    for key in ("closed_loop", "type", "name_mot"):
        if key not in doc:
            raise _fail(where, f"missing key '{key}'; expected closed_loop, type and name_mot")
    loops = _as_list(doc["closed_loop"], "closed_loop", where)
    types = _as_list(doc["type"], "type", where)
    motors = _as_list(doc["name_mot"], "name_mot", where)
    if not loops:
        raise _fail(where, "closed_loop is empty; expected at least one [A, B] frame pair")
    if len(types) != len(loops):
        raise _fail(
            where,
            f"type has {len(types)} entries for {len(loops)} closed_loop pairs; "
            "expected one per pair",
        )
    pairs = []
    for k, pair in enumerate(loops):
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(x, str) for x in pair)
        ):
            raise _fail(where, f"closed_loop[{k}] is {pair!r}; expected [frame_A, frame_B]")
        for j, frame in enumerate(pair):
            if frame not in urdf.links:
                raise _fail(
                    where,
                    f"closed_loop[{k}][{j}]: frame '{frame}' is not a link of "
                    f"{urdf_where}; expected a closure frame link",
                )
        if pair[0] == pair[1]:
            raise _fail(where, f"closed_loop[{k}]: both frames are '{pair[0]}'; expected two")
        pairs.append((pair[0], pair[1]))
    for k, kind in enumerate(types):
        if str(kind).lower() not in _CLOSURE_TYPES:
            raise _fail(
                where,
                f"type[{k}] is {kind!r}; expected 6d (3d point closures let the platform rotate)",
            )
    if not motors:
        raise _fail(where, "name_mot is empty; expected the motor joint names")
    for k, joint in enumerate(motors):
        if not isinstance(joint, str) or joint not in urdf.joints:
            raise _fail(
                where,
                f"name_mot[{k}]: motor joint {joint!r} is not a joint of "
                f"{urdf_where}; expected one of its movable joints",
            )
        if urdf.joints[joint] not in _MOVABLE:
            raise _fail(
                where,
                f"name_mot[{k}]: joint '{joint}' is {urdf.joints[joint]}; "
                "expected a prismatic or revolute joint",
            )
    if len(set(motors)) != len(motors):
        raise _fail(where, "name_mot lists a joint twice; expected distinct motor joints")
    return tuple(pairs), tuple(motors)


def _frame_constraint(
    model: pin.Model, frame_a: str, frame_b: str, where: str
) -> pin.FrameAnchorConstraintModel:
    for name in (frame_a, frame_b):
        if not model.existFrame(name):
            raise _fail(where, f"frame '{name}' is missing from the Pinocchio model")
    fa = model.frames[model.getFrameId(frame_a)]
    fb = model.frames[model.getFrameId(frame_b)]
    if fa.parentJoint == fb.parentJoint:
        raise _fail(
            where,
            f"closure frames '{frame_a}' and '{frame_b}' are on the same rigid "
            "body; expected frames of two different chains",
        )
    return pin.FrameAnchorConstraintModel(
        model, fa.parentJoint, fa.placement, fb.parentJoint, fb.placement
    )


def parse_closed_loop_model(
    urdf_text: str | bytes,
    yaml_text: str | bytes,
    urdf_name: str = "<urdf string>",
    yaml_name: str = "<yaml string>",
) -> ClosedLoopModel:
    """Validate and load a URDF/YAML pair given as text (names only for messages)."""
    data = urdf_text.encode("utf-8") if isinstance(urdf_text, str) else bytes(urdf_text)
    info = _check_urdf_tree(_parse_xml(data, urdf_name), urdf_name)
    if isinstance(yaml_text, bytes):
        yaml_text = _yaml_text(yaml_text, yaml_name)
    pairs, motors = _check_loop_yaml(yaml_text, yaml_name, info, urdf_name)
    try:
        model = pin.buildModelFromXML(data.decode("utf-8"))
    except Exception as exc:  # Boost.Python raises RuntimeError/ValueError
        raise _fail(urdf_name, f"Pinocchio cannot load it: {exc}") from exc
    for joint in motors:
        if not model.existJointName(joint):
            raise _fail(urdf_name, f"motor joint '{joint}' is missing from the Pinocchio model")
    constraints = tuple(_frame_constraint(model, a, b, urdf_name) for a, b in pairs)
    return ClosedLoopModel(
        model=model,
        closure_pairs=pairs,
        constraints=constraints,
        motor_joints=motors,
        source=f"{urdf_name} + {yaml_name}",
    )


def load_closed_loop_model(urdf_path: str | Path, yaml_path: str | Path) -> ClosedLoopModel:
    """Validate and load a URDF file and its loop YAML file."""
    urdf = _read_bytes(urdf_path, "URDF")
    text = _yaml_text(_read_bytes(yaml_path, "YAML"), str(yaml_path))
    return parse_closed_loop_model(urdf, text, str(urdf_path), str(yaml_path))


def validate_robot_files(urdf_path: str | Path, yaml_path: str | Path) -> None:
    """Raise ModelFileError (one line) if the URDF/YAML pair cannot be used."""
    load_closed_loop_model(urdf_path, yaml_path)


# ---------------------------------------------------------------- MJCF
def _check_mjcf(root: Any, where: str) -> tuple[tuple[tuple[str, str], ...], tuple[str, ...]]:
    if root.tag != "mujoco":
        raise _fail(where, f"root element is <{root.tag}>; expected <mujoco>")
    world = root.find("worldbody")
    if world is None or len(world.findall("body")) != 1:
        raise _fail(where, "expected <worldbody> with exactly one root <body>")
    sites = {el.get("name") for el in world.iter("site") if el.get("name")}
    joints = {el.get("name"): el.get("type", "hinge") for el in world.iter("joint")}
    pairs = []
    equality = root.find("equality")
    for el in equality if equality is not None else ():
        if not isinstance(el.tag, str):
            continue
        if el.tag != "weld":
            raise _fail(
                where,
                f"<equality><{el.tag}> (line {el.sourceline}) is not supported; "
                "expected 6D <weld site1= site2=/> closures",
            )
        pair = (el.get("site1"), el.get("site2"))
        for key, name in zip(("site1", "site2"), pair, strict=True):
            if not name:
                raise _fail(
                    where, f"<weld> (line {el.sourceline}) has no {key}; expected site-based welds"
                )
            if name not in sites:
                raise _fail(where, f"<weld> {key} '{name}' is not a <site> of the model")
        pairs.append(pair)
    if not pairs:
        raise _fail(where, "no <equality><weld/> closure; expected at least one")
    motors = []
    actuator = root.find("actuator")
    for el in actuator if actuator is not None else ():
        if not isinstance(el.tag, str):
            continue
        joint = el.get("joint")
        if joint not in joints:
            raise _fail(
                where, f"<actuator><{el.tag}> joint {joint!r} is not a <joint> of the model"
            )
        if joints[joint] not in ("slide", "hinge"):
            raise _fail(
                where, f"actuated joint '{joint}' has type {joints[joint]}; expected slide or hinge"
            )
        motors.append(joint)
    if not motors:
        raise _fail(where, "no <actuator> with a joint; expected the motor joints")
    return tuple(pairs), tuple(motors)


def _same_placement(a: pin.SE3, b: pin.SE3) -> bool:
    return bool(np.allclose(a.homogeneous, b.homogeneous, rtol=0.0, atol=_PLACEMENT_TOL))


def _match_constraints(
    model: pin.Model, constraints: list[Any], pairs: Sequence[tuple[str, str]], where: str
) -> tuple[Any, ...]:
    """Order Pinocchio's weld constraints as the file's pairs, checking each matches."""
    ordered = []
    for site1, site2 in pairs:
        f1 = model.frames[model.getFrameId(site1)]
        f2 = model.frames[model.getFrameId(site2)]
        for cm in constraints:
            if (
                cm.joint1_id == f1.parentJoint
                and cm.joint2_id == f2.parentJoint
                and _same_placement(cm.joint1_placement, f1.placement)
                and _same_placement(cm.joint2_placement, f2.placement)
            ):
                ordered.append(cm)
                break
        else:
            raise _fail(
                where,
                f"Pinocchio's constraints do not contain the weld "
                f"{site1} ≡ {site2}; expected one frame-anchor constraint per weld",
            )
    return tuple(ordered)


def load_mjcf_model(path_or_text: str | Path) -> ClosedLoopModel:
    """Validate and load an MJCF (a path, or the XML text itself) with Pinocchio's
    native parser and constraint reading (buildModelAndConstraintsFromMJCF)."""
    is_text = isinstance(path_or_text, str) and path_or_text.lstrip().startswith("<")
    where = "<mjcf string>" if is_text else str(path_or_text)
    if is_text and isinstance(path_or_text, str):
        data = path_or_text.encode("utf-8")
    else:
        data = _read_bytes(path_or_text, "MJCF")
    pairs, motors = _check_mjcf(_parse_xml(data, where), where)
    try:
        if is_text:  # Pinocchio's MJCF parser reads files only
            with tempfile.TemporaryDirectory(prefix="cpm_mjcf_") as tmp:
                path = Path(tmp, "model.mjcf.xml")
                path.write_bytes(data)
                model, points, frames = pin.buildModelAndConstraintsFromMJCF(str(path))
        else:
            model, points, frames = pin.buildModelAndConstraintsFromMJCF(str(path_or_text))
    except Exception as exc:  # Boost.Python raises RuntimeError/ValueError
        raise _fail(where, f"Pinocchio cannot load it: {exc}") from exc
    if len(points) or len(frames) != len(pairs):
        raise _fail(
            where,
            f"Pinocchio read {len(frames)} weld and {len(points)} point "
            f"constraints; expected {len(pairs)} welds",
        )
    for joint in motors:
        if not model.existJointName(joint):
            raise _fail(where, f"motor joint '{joint}' is missing from the Pinocchio model")
    return ClosedLoopModel(
        model=model,
        closure_pairs=pairs,
        constraints=_match_constraints(model, list(frames), pairs, where),
        motor_joints=motors,
        source=where,
    )
