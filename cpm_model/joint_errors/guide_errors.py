"""Guide errors of the prismatic joints, as functions of the reading, through the closed chain.

A guide that is not straight moves its carriage off the ideal line as the reading
d_i changes: laterally (perpendicular to the prismatic axis u_i1) and angularly
(pitch and yaw, rotations about two axes perpendicular to u_i1). Per limb i the four
carriage errors, in the prismatic joint's home basis (`cpm_model.kinematics.joint_frames`:
b_x, b_y ⟂ u_i1), are

    g_i = [δ_x, δ_y [mm], ε_x, ε_y [rad]]   (`CARRIAGE_COMPONENTS`)

a translation along b_x, b_y and a rotation about b_x, b_y through the slider point
S_i. A carriage error moves everything after the carriage rigidly, so it is the
placement error of the limb's first revolute joint A (`error_model` group
``placement``: rotation about A's home point, then a translation, base frame) with
rotation ε = ε_x b_x + ε_y b_y and translation δ + ε × (A_i − S_i) (first order).
`GuideResponse` propagates it through the compliant closed chain
(`error_compliance.CompliantErrorChain`, bearings and links as declared, guides
rigid): the first-order platform displacement δP(d) = G(d) g(d) + G_sf(d) g(d_sf),
the second term the misfit at the stress-free readings d_sf that the welds absorb.

Straightness (`GuideStraightness`) is the bow of the error budget: a lateral offset
e_i(d) = 4 A_i u (1 − u), u = d_i / Δd_i, along a unit direction n_i ⟂ u_i1, and the
carriage follows the rail's slope, a rotation e_i′(d) (u_i1 × n_i) with
e_i′ = 4 A_i (1 − 2u) / Δd_i. The lateral part is a motion the three revolute joints
(parallel to u_i1) provide and does not reach P; the slope acts through its arm from
the carriage to P and binds through the closed chain.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import frozen_rows, frozen_vector, read_only
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.joint_errors.model import ErrorModel, parse_error_model
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.kinematics.joint_frames import joint_frames
from cpm_model.machines.stiffness import ChainStiffness

__all__ = [
    "CARRIAGE_COMPONENTS",
    "GuideResponse",
    "GuideStraightness",
    "carriage_placement_map",
    "guide_error_model",
    "next_axis_directions",
]

CARRIAGE_COMPONENTS = ("lateral_bx_mm", "lateral_by_mm", "rotation_bx_rad", "rotation_by_rad")
"""The four carriage errors of a limb, in its prismatic joint's home basis (b_x, b_y)."""

_MODEL_TEXT = 'name = "guide carriages"\n[[errors]]\njoints = "limb*_A"\nparams = ["placement"]\n'
_PLACEMENT = ("rot_x", "rot_y", "rot_z", "pos_x", "pos_y", "pos_z")


def guide_error_model() -> ErrorModel:
    """The error model that carries the carriage errors: placement of limb1_A … limb3_A
    (18 parameters, limb order, rot_x, rot_y, rot_z [rad], pos_x, pos_y, pos_z [mm])."""
    return parse_error_model(_MODEL_TEXT, "guide carriages")


def carriage_placement_map(geometry: FullGeometry) -> np.ndarray:
    """[18 x 12] matrix M: placement errors of `guide_error_model` = M g, g the twelve
    carriage errors (limb order, `CARRIAGE_COMPONENTS` each), first order."""
    frames = joint_frames(geometry)
    out = np.zeros((18, 12))
    for i in range(3):
        prismatic, first = frames[f"limb{i + 1}_P"], frames[f"limb{i + 1}_A"]
        arm = first.point_mm - prismatic.point_mm  # A − S [mm]
        block = np.zeros((6, 4))
        for k, b in enumerate((prismatic.b_x, prismatic.b_y)):
            block[3:, k] = b  # lateral translation
            block[:3, 2 + k] = b  # rotation about b through S: about A, plus b × (A − S)
            block[3:, 2 + k] = np.cross(b, arm)
        out[6 * i : 6 * i + 6, 4 * i : 4 * i + 4] = block
    return out


def next_axis_directions(geometry: FullGeometry) -> np.ndarray:
    """[3 x 3] bow directions n_i of the error budget: guide i bows along base axis
    i + 1 (X → Y, Y → Z, Z → X), made perpendicular to u_i1 and unit."""
    out = []
    for i, limb in enumerate(geometry.limbs):
        u = np.asarray(limb.prismatic_axis, dtype=float)
        n = np.eye(3)[(i + 1) % 3]
        n = n - (n @ u) * u
        out.append(n / np.linalg.norm(n))
    return np.array(out)


@dataclass(frozen=True)
class GuideStraightness:
    """A parabolic bow of every guide over its stroke (module docstring).

    sag_um [3]: A_i, the bow's sag at mid-stroke (sign included) [µm]; strokes_mm [3]:
    Δd_i (from the machine's `MachineSpec`) [mm]; directions [3 x 3]: unit n_i ⟂ u_i1,
    base frame (e.g. `next_axis_directions`).
    """

    sag_um: np.ndarray
    strokes_mm: np.ndarray
    directions: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "sag_um", frozen_vector(self.sag_um, 3, "sag_um"))
        strokes = frozen_vector(self.strokes_mm, 3, "strokes_mm")
        if np.any(strokes <= 0):
            raise InputError(f"strokes_mm: expected 3 strokes > 0 mm, got {strokes.tolist()}")
        object.__setattr__(self, "strokes_mm", strokes)
        n = np.asarray(frozen_rows(self.directions, "directions"), dtype=float)
        if n.shape != (3, 3) or not np.allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-9):
            raise InputError(f"directions: expected 3 unit vectors, got {n.tolist()}")
        object.__setattr__(self, "directions", read_only(n))

    def bow_mm(self, d_mm: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """(lateral offset e_i [mm], slope e_i′ [rad]) [n x 3] at readings d_mm [n x 3]."""
        d = np.atleast_2d(np.asarray(d_mm, dtype=float))
        u = d / self.strokes_mm
        sag_mm = self.sag_um * 1e-3
        return 4.0 * sag_mm * u * (1.0 - u), 4.0 * sag_mm * (1.0 - 2.0 * u) / self.strokes_mm

    def carriage_errors(self, geometry: FullGeometry, d_mm: ArrayLike) -> np.ndarray:
        """[n x 12] carriage errors g (limb order, `CARRIAGE_COMPONENTS`) at d_mm [n x 3]:
        translation e_i n_i and rotation e_i′ (u_i1 × n_i) in the b_x, b_y basis."""
        frames = joint_frames(geometry)
        offset, slope = self.bow_mm(d_mm)
        out = np.zeros((offset.shape[0], 12))
        for i in range(3):
            f = frames[f"limb{i + 1}_P"]
            n = self.directions[i]
            if abs(n @ f.axis) > 1e-9:
                raise InputError(
                    f"directions[{i}]: expected a direction ⟂ the axis of limb {i + 1}"
                )
            w = np.cross(f.axis, n)
            basis = np.array([f.b_x, f.b_y])
            out[:, 4 * i : 4 * i + 2] = offset[:, [i]] * (basis @ n)
            out[:, 4 * i + 2 : 4 * i + 4] = slope[:, [i]] * (basis @ w)
        return out


class GuideResponse:
    """First-order platform response to carriage errors through the compliant chain.

    geometry: the machine's chain geometry; stiffness: bearings (and links) of the
    chain (guides are imposed, not compliant: declared guide stiffness is ignored).
    """

    def __init__(self, geometry: FullGeometry, stiffness: ChainStiffness) -> None:
        if not isinstance(stiffness, ChainStiffness):
            raise InputError(
                f"stiffness: expected a ChainStiffness, got {type(stiffness).__name__}"
            )
        rigid_guides = stiffness.with_values(guide_Nm_per_rad=None, actuator_N_per_um=None)
        self.geometry = geometry
        self.chain = ErrorChain(geometry, guide_error_model())
        self.compliant = CompliantErrorChain(self.chain, rigid_guides)
        self.placement_map = read_only(carriage_placement_map(geometry))

    def matrices(
        self, d_mm: ArrayLike, stress_free_mm: ArrayLike | None = None
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per row of d_mm [n x 3]: (G [3 x 12], G_sf [3 x 12]) [mm per mm or rad] with
        δP(d) = G g(d) + G_sf g(d_sf) (base frame; stress-free readings default to the
        stiffness's)."""
        pairs = self.compliant.split_responses(d_mm, stress_free_mm)
        return [
            (at_d.position_mm @ self.placement_map, at_sf.position_mm @ self.placement_map)
            for at_d, at_sf in pairs
        ]

    def displacement_mm(
        self,
        straightness: GuideStraightness,
        d_mm: ArrayLike,
        stress_free_mm: ArrayLike | None = None,
    ) -> np.ndarray:
        """[n x 3] first-order platform displacement [mm] (base frame) of the bow at the
        readings d_mm [n x 3]."""
        d = np.atleast_2d(np.asarray(d_mm, dtype=float))
        sf = self.compliant.stiffness.stress_free_mm if stress_free_mm is None else stress_free_mm
        d_sf = np.asarray(frozen_vector(sf, 3, "stress_free_mm"))
        g = straightness.carriage_errors(self.geometry, d)
        g_sf = straightness.carriage_errors(self.geometry, d_sf)[0]
        mats = self.matrices(d, d_sf)
        return np.array([a @ gk + b @ g_sf for (a, b), gk in zip(mats, g, strict=True)])
