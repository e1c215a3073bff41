"""A measurement campaign as a controller program: G-code that visits the planned poses.

`campaign_program` turns the poses of a plan (`cpm plan` POSES.csv, read by
`read_poses`: readings d_mm and their nominal points) into a LinuxCNC (rs274ngc)
program. The program commands the controller's world coordinates: w = d + d̄0 for a
controller with the nominal kinematics (eq. 1, base frame), or w = forward(d) of the
calibrated model the controller runs (a parameter file: base frame for a plane set,
reduced frame for a reduced one), so that the controller's inverse kinematics brings
the actuators to the planned readings d.

At each pose k (1-based, the row order of the plan; a reference pose repeated in the
plan is visited, and indexed, each time):

1. ``G1`` to the approach point a_k = w_k − approach_mm · u (u the unit approach
   direction in the world frame), then ``G1`` to w_k: the last move always runs
   along +u, so backlash is taken up the same way at every pose;
2. ``G4 P<SETTLE_S>`` (the interpreter ends a move about one servo period before the
   joints' last step: measured in headless LinuxCNC 2.9, a pose's first sample lagged
   by up to 0.475 µm without it), then ``M68 E0 Q<k>``: ``motion.analog-out-00`` = k (an
   immediate analog output; a HAL sampler of that pin aligns the log on the pose), then
   ``G4 P<dwell_s>`` to settle and be sampled;
3. ``M68 E0 Q0``: 0 means "between poses" while the machine moves on.

The program starts with ``G21 G90 G94 G17 G40 G49 G80`` (mm, absolute, feed per minute)
and ``G61`` (exact path: no blending at the corners), ends with ``M2``, and every move is
``G1`` at ``feed_mm_min``. Coordinates are written with 7 decimals (≤ 5e-8 mm rounding).

Strokes: every commanded point (each pose and each approach point) is mapped through
the model's inverse and must lie in the machine's strokes (`MachineSpec.outside_strokes`);
the first one that does not is refused with its pose named. The models are affine in
d (nominal, plane, reduced), so a straight world move between two points inside the
stroke box stays inside it (the box is convex): checking the points checks the moves.
The first move starts from wherever the machine stands (inside its strokes after homing).
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from calibration.campaigns.measurements import PositionMeasurements, read_position_csv
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import shorten
from cpm_model.core.validation import bounded_float, check_fields, frozen_rows, read_only
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.machine_file import MachineSpec

if TYPE_CHECKING:
    from cpm_model.kinematics.plane_model import PlaneModel
    from cpm_model.kinematics.reduced_model import ReducedModel

__all__ = [
    "CampaignProgram",
    "INDEX_PIN",
    "NOMINAL_MATCH_MM",
    "ProgramSpec",
    "SETTLE_S",
    "approach_direction",
    "campaign_program",
    "read_poses",
    "source_label",
]

INDEX_PIN = "motion.analog-out-00"
"""The HAL pin ``M68 E0 Q<k>`` sets to the pose index k (0 between poses)."""

SETTLE_S = 0.05
"""Wait after each move before the pose index is set [s] (module docstring, step 2)."""

NOMINAL_MATCH_MM = 1e-3
"""Largest |x,y,z − (d + d̄0)| [mm] of a plan row: the plan was made for this machine's d̄0."""

_AXES = {"x": 0, "y": 1, "z": 2}
_DIRECTION = re.compile(r"\s*([+-]?)\s*([xyz])\s*", re.IGNORECASE)
_DECIMALS = 7
_UNSAFE = re.compile(r"[^A-Za-z0-9 ._,+=@%:/\[\]-]")


@dataclass(frozen=True)
class ProgramSpec:
    """How the program visits each pose.

    dwell_s: settling dwell at each pose [s] (``G4 P``), > 0. approach_mm: length of the
    final approach move [mm], >= 0 (0: straight to the pose). approach_dir: unit
    direction u of the final move, controller world frame. feed_mm_min: feed of every
    move [mm/min], > 0.
    """

    dwell_s: float
    approach_mm: float
    approach_dir: np.ndarray
    feed_mm_min: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "dwell_s", bounded_float(self.dwell_s, "dwell_s", 0.0, True))
        object.__setattr__(self, "approach_mm", bounded_float(self.approach_mm, "approach_mm", 0.0))
        object.__setattr__(
            self, "feed_mm_min", bounded_float(self.feed_mm_min, "feed_mm_min", 0.0, True)
        )
        u = np.asarray(self.approach_dir, dtype=float).reshape(-1)
        norm = float(np.linalg.norm(u)) if u.shape == (3,) else math.nan
        if not (math.isfinite(norm) and abs(norm - 1.0) < 1e-9):
            raise InputError(f"approach_dir: expected a unit 3-vector, got {shorten(u.tolist())}")
        object.__setattr__(self, "approach_dir", read_only(u.copy()))


@dataclass(frozen=True)
class CampaignProgram:
    """A generated campaign program.

    text: the G-code. world_mm: [n x 3] commanded pose points, approach_points_mm:
    [n x 3] the approach points, both in the controller world frame `frame` ("base" or
    "reduced") [mm]. kinematics: "nominal" or "plane"/"reduced" (a parameter file).
    """

    text: str
    world_mm: np.ndarray
    approach_points_mm: np.ndarray
    frame: str
    kinematics: str

    def __post_init__(self) -> None:
        check_fields(self, world_mm=frozen_rows, approach_points_mm=frozen_rows)

    @property
    def n_poses(self) -> int:
        """Number of poses visited."""
        return int(self.world_mm.shape[0])


def approach_direction(text: str) -> np.ndarray:
    """The unit approach direction of `text`: an axis ``x``, ``+y``, ``-z`` or three
    comma-separated components ``0,0,-1`` (normalised), controller world frame."""
    if not isinstance(text, str):
        raise InputError(f"approach direction: expected text like -z, got {shorten(text)}")
    match = _DIRECTION.fullmatch(text)
    if match:
        u = np.zeros(3)
        u[_AXES[match.group(2).lower()]] = -1.0 if match.group(1) == "-" else 1.0
        return u
    try:
        u = np.array([float(v) for v in text.split(",")])
    except ValueError:
        u = np.array([])
    norm = float(np.linalg.norm(u)) if u.shape == (3,) and np.all(np.isfinite(u)) else 0.0
    if norm < 1e-9:
        raise InputError(
            f"approach direction: {shorten(repr(text))}; expected an axis (x, +y, -z) or a "
            "non-zero vector UX,UY,UZ"
        )
    return u / norm


def read_poses(path: str | Path, machine: MachineSpec) -> PositionMeasurements:
    """The poses of a plan CSV (`calibration.plans.planning.plan_csv_text`: header
    ``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm``, x, y, z the nominal base-frame points) for
    `machine`: every reading in its strokes, and every point d + d̄0 within
    `NOMINAL_MATCH_MM` (a plan made for another d̄0 is refused, pose named)."""
    poses = read_position_csv(path, machine)
    gap = np.abs(poses.p_mm - (poses.d_mm + np.array(machine.d0_mm))).max(axis=1)
    bad = np.flatnonzero(gap > NOMINAL_MATCH_MM)
    if bad.size:
        k = int(bad[0])
        raise InputError(
            f"{path}: pose {k + 1}: x_mm,y_mm,z_mm differ from d + d0 of machine "
            f"{machine.name!r} by {gap[k]:.6g} mm; expected the plan of this machine "
            "(`cpm plan ... --machine FILE`)"
        )
    return poses


def _model(
    params: PlaneParams | ReducedParams | None, machine: MachineSpec
) -> tuple[NominalModel | ReducedModel | PlaneModel, str, str]:
    """(model, frame, kinematics name) of the controller's kinematics."""
    if params is None:
        return NominalModel(machine.nominal_params()), "base", "nominal"
    fam = family_of(params)
    return fam.model(params), fam.frame, fam.name


def _number(value: float) -> str:
    text = f"{value:.{_DECIMALS}f}"
    return "0.0000000" if float(text) == 0.0 else text


def _move(point: Iterable[float], feed: float | None = None, note: str = "") -> str:
    words = " ".join(f"{axis}{_number(v)}" for axis, v in zip("XYZ", point, strict=True))
    feed_word = "" if feed is None else f" F{feed:.6g}"
    return f"G1 {words}{feed_word}" + (f" ({note})" if note else "")


def _comment(text: str) -> str:
    """An rs274ngc comment: parentheses cannot nest, so none are left inside."""
    return "(" + re.sub(r"[()\n\r]", "_", text) + ")"


def _check_point(
    model: NominalModel | ReducedModel | PlaneModel,
    point: np.ndarray,
    machine: MachineSpec,
    where: str,
    what: str,
    frame: str,
) -> None:
    reached = model.inverse(point)
    violation = machine.stroke_violation(reached)
    if violation is not None:
        coords = ", ".join(f"{v:.4f}" for v in point)
        raise InputError(
            f"{where}: {what} ({coords}) mm, {frame} frame, is out of reach: {violation[2]}; "
            "expected "
            "every commanded point inside the strokes (shorten --approach-mm or change "
            "--approach-dir)"
        )


def campaign_program(
    poses: PositionMeasurements,
    machine: MachineSpec,
    spec: ProgramSpec,
    params: ReducedParams | PlaneParams | None = None,
    source: str = "poses",
    params_source: str | None = None,
) -> CampaignProgram:
    """The LinuxCNC program that visits `poses` (their readings d_mm, in order).

    machine: the machine (strokes, d̄0 of the nominal kinematics, record). params: the
    calibrated set the controller runs (None: nominal kinematics, base frame). source,
    params_source: file names quoted in the program's comments and in errors. Raises
    InputError naming the pose whose point or approach point leaves the strokes.
    """
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    if not isinstance(poses, PositionMeasurements):
        raise InputError(f"poses: expected PositionMeasurements, got {type(poses).__name__}")
    if not isinstance(spec, ProgramSpec):
        raise InputError(f"spec: expected a ProgramSpec, got {type(spec).__name__}")
    model, frame, kinematics = _model(params, machine)
    d = poses.d_mm
    world = np.atleast_2d(model.forward(d))
    approach = world - spec.approach_mm * spec.approach_dir
    for k in range(d.shape[0]):
        where = f"{source}: pose {k + 1}"
        violation = machine.stroke_violation(d[k])
        if violation is not None:
            raise InputError(f"{where}: {violation[2]}; expected readings inside the strokes")
        _check_point(model, world[k], machine, where, "the pose", frame)
        _check_point(model, approach[k], machine, where, "its approach point", frame)
    text = _program_text(
        world, approach, d, spec, machine, frame, kinematics, source, params_source
    )
    return CampaignProgram(
        text=text, world_mm=world, approach_points_mm=approach, frame=frame, kinematics=kinematics
    )


def source_label(text: object) -> str:
    """A file or machine name made safe for a program comment: characters other than
    letters, digits, space and ``._,+=@%:/[]-`` become ``_``; at most 120 characters."""
    label = _UNSAFE.sub("_", str(text))
    return label if len(label) <= 120 else label[:117] + "..."


def _program_text(
    world: np.ndarray,
    approach: np.ndarray,
    d: np.ndarray,
    spec: ProgramSpec,
    machine: MachineSpec,
    frame: str,
    kinematics: str,
    source: str,
    params_source: str | None,
) -> str:
    if kinematics == "nominal":
        what = "nominal kinematics p = d + d0"
    else:
        named = "parameters given in code" if params_source is None else Path(params_source).name
        what = f"calibrated {kinematics} kinematics of {source_label(named)}"
    u = ", ".join(f"{v:.6g}" for v in spec.approach_dir)
    record = machine.record()
    lines = [
        _comment(f"cpm campaign program: {d.shape[0]} poses of {source_label(Path(source).name)}"),
        _comment(f"machine {source_label(record['name'])}, fingerprint {record['fingerprint']}"),
        _comment(f"world frame: {frame}; {what}"),
        _comment(
            f"each pose: G1 to the approach point {spec.approach_mm:.6g} mm before it, G1 along "
            f"u = [{u}], M68 E0 Q<pose> sets {INDEX_PIN}, G4 dwell {spec.dwell_s:.6g} s, Q0"
        ),
        "G21 G90 G94 G17 G40 G49 G80",
        "G61",
        "M68 E0 Q0",
    ]
    for k in range(d.shape[0]):
        reading = ", ".join(f"{v:.6f}" for v in d[k])
        lines.append(_comment(f"pose {k + 1}: d = {reading} mm"))
        if spec.approach_mm > 0.0:
            lines.append(_move(approach[k], spec.feed_mm_min, "approach"))
            lines.append(_move(world[k]))
        else:
            lines.append(_move(world[k], spec.feed_mm_min))
        lines += [f"G4 P{SETTLE_S:g}", f"M68 E0 Q{k + 1}", f"G4 P{spec.dwell_s:.6g}", "M68 E0 Q0"]
    lines.append("M2")
    return "\n".join(lines) + "\n"
