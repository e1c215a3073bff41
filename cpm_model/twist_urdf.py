"""Robot descriptions of a twisted 3-PRRR (tree URDF, MJCF) and its compliant tree.

`generate_twist_urdf` / `generate_twist_mjcf` start from today's generator
(`cpm_model.urdf_gen`) and replace the axes of the joints limb{i}_M and limb{i}_B
by the twisted axes of `TwistGeometry.joint_axes`; everything else (names,
origins, limits, closure frames, loop YAML) is unchanged, and zero twist returns
today's text exactly.

`generate_compliant_urdf` adds, after every revolute joint J = limb{i}_{A,M,B},
two small rotational DOF at the same point (bending of the bearing):

    J (axis a) ─ child_bend0 ─ J_bend1 (axis b1) ─ child_bend1 ─ J_bend2 (axis b2) ─ child

b1 is the outgoing link direction (A→M, M→B, B→P) made perpendicular to a, and
b2 = a × b1, so (a, b1, b2) is right-handed and orthonormal at home. The bending
axes are fixed in the link after the bearing. With isotropic bending stiffness
the elastic energy ½ k (θ1² + θ2²) does not depend on the choice of b1 in the
plane perpendicular to a (to second order).
"""

from __future__ import annotations

import re

import numpy as np

from .errors import InputError
from .machine import STROKES_MM
from .twist_geometry import TwistGeometry
from .urdf_gen import PASSIVE_JOINTS, format_vector, generate_mjcf, generate_urdf

__all__ = [
    "BENDING_JOINTS",
    "bending_axes",
    "generate_compliant_urdf",
    "generate_twist_mjcf",
    "generate_twist_urdf",
]

BENDING_JOINTS = tuple(f"{name}_bend{k}" for name in PASSIVE_JOINTS for k in (1, 2))
"""The eighteen bending DOF of the compliant tree, two per revolute joint."""


def _check(tg) -> TwistGeometry:
    if not isinstance(tg, TwistGeometry):
        raise InputError(f"expected a TwistGeometry, got {type(tg).__name__}")
    return tg


def _replace_once(pattern: str, repl, text: str, what: str) -> str:
    out, count = re.subn(pattern, repl, text, count=1, flags=re.DOTALL)
    if count != 1:
        raise InputError(f"twist: cannot find {what} in the generated description")
    return out


def _twist_axes(tg: TwistGeometry, text: str, axis_pattern, what: str) -> str:
    """`text` with the axis of each joint limb{i}_M and limb{i}_B set to its twisted axis.

    `axis_pattern(joint)`: a regex whose groups 1 and 2 enclose that joint's axis value.
    """
    for i in range(3):
        _, m_axis, b_axis = tg.joint_axes(i)
        for joint, axis in ((f"limb{i + 1}_M", m_axis), (f"limb{i + 1}_B", b_axis)):
            repl = rf"\g<1>{format_vector(axis)}\g<2>"
            text = _replace_once(axis_pattern(joint), repl, text, f"{what} {joint}")
    return text


def generate_twist_urdf(tg: TwistGeometry, strokes_mm=STROKES_MM, name: str = "cpm") -> str:
    """Tree URDF (metres) of the twisted chain; the loop YAML is today's
    (`generate_loop_yaml(tg.geometry)`)."""
    tg = _check(tg)
    text = generate_urdf(tg.geometry, strokes_mm, name=name)
    if tg.is_zero:
        return text
    return _twist_axes(
        tg,
        text,
        lambda joint: (
            rf'(<joint name="{joint}" type="revolute">(?:(?!</joint>).)*?<axis xyz=")[^"]*(")'
        ),
        "joint",
    )


def generate_twist_mjcf(tg: TwistGeometry, strokes_mm=STROKES_MM, name: str = "cpm") -> str:
    """MJCF of the twisted chain (today's MJCF with the M and B hinge axes tilted)."""
    tg = _check(tg)
    text = generate_mjcf(tg.geometry, strokes_mm, name=name)
    if tg.is_zero:
        return text
    return _twist_axes(
        tg, text, lambda joint: rf'(<joint name="{joint}" type="hinge" axis=")[^"]*(")', "hinge"
    )


def bending_axes(tg: TwistGeometry) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{revolute joint: (b1, b2)} unit bending axes, base frame at home."""
    tg = _check(tg)
    out = {}
    for i, limb in enumerate(tg.geometry.limbs):
        outgoing = (limb.link1_mm, limb.link2_mm, -np.asarray(limb.attach_mm))
        for j, axis, link in zip("AMB", tg.joint_axes(i), outgoing, strict=True):
            w = np.asarray(link, dtype=float) - float(np.dot(link, axis)) * axis
            if np.linalg.norm(w) < 1e-9:  # link along the axis: any perpendicular
                w = np.cross(axis, np.eye(3)[int(np.argmin(np.abs(axis)))])
            b1 = w / np.linalg.norm(w)
            out[f"limb{i + 1}_{j}"] = (b1, np.cross(axis, b1))
    return out


def _bend_block(joint: str, child: str, axes) -> str:
    link = (
        '  <link name="{0}">\n    <inertial>\n      <origin xyz="0 0 0" rpy="0 0 0"/>\n'
        '      <mass value="0.01"/>\n      <inertia ixx="1e-06" ixy="0" ixz="0" '
        'iyy="1e-06" iyz="0" izz="1e-06"/>\n    </inertial>\n  </link>\n'
    )
    out = [link.format(f"{child}_bend0"), link.format(f"{child}_bend1")]
    ends = ((f"{child}_bend0", f"{child}_bend1"), (f"{child}_bend1", child))
    for k, ((parent, kid), axis) in enumerate(zip(ends, axes, strict=True), start=1):
        out.append(
            f'  <joint name="{joint}_bend{k}" type="revolute">\n'
            f'    <parent link="{parent}"/>\n    <child link="{kid}"/>\n'
            f'    <origin xyz="0 0 0" rpy="0 0 0"/>\n    <axis xyz="{format_vector(axis)}"/>\n'
            f'    <limit lower="-0.1" upper="0.1" effort="1000.0" velocity="1.0"/>\n'
            "  </joint>\n"
        )
    return "".join(out)


def generate_compliant_urdf(tg: TwistGeometry, strokes_mm=STROKES_MM, name: str = "cpm") -> str:
    """Tree URDF of the twisted chain with two bending DOF after every revolute
    joint (module docstring); for `UrdfChain` (a tree, no loop YAML needed)."""
    tg = _check(tg)
    text = generate_twist_urdf(tg, strokes_mm, name=name)
    axes = bending_axes(tg)
    for i in (1, 2, 3):
        for j, joint in enumerate(f"limb{i}_{x}" for x in "AMB"):
            child = f"limb{i}_link{j + 1}"
            pattern = (
                rf'(<joint name="{joint}" type="revolute">\s*<parent link="[^"]*"/>\s*'
                rf'<child link="){child}("/>(?:(?!</joint>).)*?</joint>\n)'
            )
            repl = rf"\g<1>{child}_bend0\g<2>" + _bend_block(joint, child, axes[joint]).replace(
                "\\", "\\\\"
            )
            text = _replace_once(pattern, repl, text, f"joint {joint}")
    return text
