"""The home frame of every joint of a 3-PRRR (base frame, millimetres): its point, its
axis a and two unit vectors b_x, b_y = a × b_x across it, in which per-joint error models
(`cpm_model.joint_errors.model`) and the joints' stiffness state their angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.kinematics.geometry import FullGeometry

__all__ = ["JointFrame", "axis_angles", "joint_frames"]


def _unit(v: ArrayLike) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _perp(v: ArrayLike, axis: ArrayLike) -> np.ndarray:
    axis = np.asarray(axis, dtype=float)
    return np.asarray(v, dtype=float) - float(np.dot(v, axis)) * axis


@dataclass(frozen=True)
class JointFrame:
    """A joint at home, base frame: point on the axis [mm], axis a, b_x, b_y = a × b_x."""

    name: str
    kind: str
    point_mm: np.ndarray
    axis: np.ndarray
    b_x: np.ndarray
    b_y: np.ndarray


def _prismatic_bx(axis: np.ndarray) -> np.ndarray:
    k = int(np.argmin(np.abs(axis)))
    return _unit(np.cross(np.eye(3)[k], axis))


def joint_frames(geometry: FullGeometry) -> dict[str, JointFrame]:
    """The home frame of every joint of `JOINT_NAMES` (`cpm_model.joint_errors.model`)."""
    frames = {}
    platform = geometry.home_platform_mm
    for i, limb in enumerate(geometry.limbs, start=1):
        slider = limb.slider_mm(0.0)
        a_point = slider + limb.carriage_mm
        m_point = a_point + limb.link1_mm
        b_point = m_point + limb.link2_mm
        u1, u2 = limb.prismatic_axis, limb.revolute_axis
        bx = _prismatic_bx(u1)
        frames[f"limb{i}_P"] = JointFrame(
            f"limb{i}_P", "prismatic", slider, u1, bx, np.cross(u1, bx)
        )
        for name, point, link in (
            ("A", a_point, limb.link1_mm),
            ("M", m_point, limb.link1_mm),
            ("B", b_point, limb.link2_mm),
        ):
            bx = _unit(_perp(link, u2))
            frames[f"limb{i}_{name}"] = JointFrame(
                f"limb{i}_{name}", "revolute", point, u2, bx, np.cross(u2, bx)
            )
    for k in (2, 3):
        frames[f"closedloop{k}"] = JointFrame(
            f"closedloop{k}", "weld", platform, np.eye(3)[2], np.eye(3)[0], np.eye(3)[1]
        )
    return frames


def axis_angles(frame: JointFrame, axis: ArrayLike) -> tuple[float, float]:
    """The two axis-error angles [rad] that turn `frame`'s home axis into the unit
    `axis` (base frame): (twist about b_x, then tilt about b_y), as `ErrorChain`
    applies them (``twist``/``tilt`` of a revolute joint, ``dir_x``/``dir_y`` of a
    prismatic one); exact, for |angles| < 90°."""
    t = _unit(axis)
    return float(-np.arcsin(t @ frame.b_y)), float(np.arctan2(t @ frame.b_x, t @ frame.axis))
