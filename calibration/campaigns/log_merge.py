"""A ball-bar campaign merged from the controller's joint log and the instrument's readings.

The joint log (LOG.csv) is what a sampler of the controller wrote while the campaign
program (`calibration.campaigns.program`) ran: leading comment lines (``#``; a machine
record ``# machine: {"name": ..., "fingerprint": ...}`` among them as in cpm's campaign
files, required to match the machine when present), then the header and one row a sample::

    t_s,pose_index,j0_mm,j1_mm,j2_mm[,settled]

t_s: time [s], strictly increasing. pose_index: the value of ``motion.analog-out-00``
(the program's ``M68 E0 Q<k>``): k >= 1 at pose k, 0 between poses; a whole number
(``3.000000`` as a sampler prints it is 3). j0_mm, j1_mm, j2_mm: the joint positions
LinuxCNC reached (``joint.N.pos-fb``), the actuator readings d_1, d_2, d_3 [mm].
settled (optional): 1 where the controller reported the machine in position
(``motion.in-position``), else 0; the log `analysis.deployment.linuxcnc_log` configures writes it.

The readings (READINGS.csv): comment lines, then the header ``pose_index,length_mm`` and
one row a pose: the instrument's bar length [mm] at pose k
(`calibration.campaigns.instrument_import`
writes it from an instrument export).

Merging, per pose k: the samples of k form one run of consecutive rows (k in two runs is
refused: a pose logged twice). Its settled samples are the longest tail of the run
whose spread (max − min of each joint) is at most ``settle_um`` (and, with a settled
column, whose samples are all flagged settled); at least
``min_samples`` of them are required (else the pose is unsettled). The reached
joints are their mean. Every logged pose needs exactly one reading and every reading a
logged pose; a reading must lie in the instrument's range (`BallbarInstrument`) and the
reached joints in the strokes. Each refusal is one line naming the file, the line(s)
and the pose. The result is a ball-bar campaign in pose order
(`calibration.campaigns.measurements.write_ballbar_csv`).
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.instrument_setup import BallbarInstrument
from calibration.campaigns.measurements import BallbarMeasurements, finite_cell
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import read_input_text, shorten
from cpm_model.core.validation import bounded_float, check_fields, frozen_rows, integer, read_only
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "JointLog",
    "LOG_HEADER",
    "LOG_SETTLED",
    "MergedCampaign",
    "PoseReadings",
    "READINGS_HEADER",
    "SettleSpec",
    "merge_campaign",
    "read_joint_log",
    "read_pose_readings",
    "readings_csv_text",
    "settled_joints",
]

LOG_HEADER = ("t_s", "pose_index", "j0_mm", "j1_mm", "j2_mm")
"""Columns of a joint log, in order."""

LOG_SETTLED = "settled"
"""The optional last column of a joint log: 1 in position, 0 not (a whole number)."""

READINGS_HEADER = ("pose_index", "length_mm")
"""Columns of a readings file, in order."""

_INDEX_TOL = 1e-6
_INTEGER_FIELDS = ("pose_index", "lines", "samples")
_RECORD = re.compile(r"\s*#\s*machine\s*:", re.IGNORECASE)
_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")


def _frozen(value: ArrayLike, key: str) -> np.ndarray:
    """A read-only 1-D copy: integers for pose indices, line numbers and counts,
    booleans for the settled flags."""
    dtype = int if key in _INTEGER_FIELDS else bool if key == "settled" else float
    arr = np.array(value, dtype=dtype).reshape(-1)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class SettleSpec:
    """When a pose counts as settled.

    settle_um: largest spread (max − min, each joint) of the settled samples [µm], > 0.
    min_samples: fewest settled samples a pose needs, >= 1.
    """

    settle_um: float
    min_samples: int

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "settle_um", bounded_float(self.settle_um, "settle_um", 0.0, strict=True)
        )
        object.__setattr__(self, "min_samples", integer(self.min_samples, "min_samples"))


@dataclass(frozen=True)
class JointLog:
    """A joint log: t_s [n] [s], pose_index [n] (0 between poses), joints_mm [n x 3]
    reached readings d_i [mm], lines [n] the file line of each sample, source the file;
    settled [n] booleans (in position) when the log has the settled column, else None."""

    t_s: np.ndarray
    pose_index: np.ndarray
    joints_mm: np.ndarray
    lines: np.ndarray
    source: str
    settled: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_fields(self, joints_mm=frozen_rows)
        for key in ("t_s", "pose_index", "lines", "settled"):
            if getattr(self, key) is None:
                continue
            value = _frozen(getattr(self, key), key)
            if value.shape != (self.joints_mm.shape[0],):
                raise InputError(f"{key}: expected {self.joints_mm.shape[0]} values")
            object.__setattr__(self, key, value)


@dataclass(frozen=True)
class PoseReadings:
    """Instrument readings: pose_index [n] (>= 1, distinct), length_mm [n] bar lengths
    [mm], lines [n] the file line of each, source the file."""

    pose_index: np.ndarray
    length_mm: np.ndarray
    lines: np.ndarray
    source: str

    def __post_init__(self) -> None:
        for key in ("pose_index", "length_mm", "lines"):
            object.__setattr__(self, key, _frozen(getattr(self, key), key))


@dataclass(frozen=True)
class MergedCampaign:
    """The merge: measurements (reached joints and readings, pose order), pose_index [n],
    samples [n] settled samples averaged per pose, spread_um [n] their largest spread [µm]."""

    measurements: BallbarMeasurements
    pose_index: np.ndarray
    samples: np.ndarray
    spread_um: np.ndarray

    @property
    def n_poses(self) -> int:
        """Number of merged poses."""
        return self.measurements.n_poses


# --------------------------------------------------------------------------- reading


def _check_records(path: str, lines: list[str], n_comments: int, machine: MachineSpec) -> None:
    for lineno, line in enumerate(lines[:n_comments], start=1):
        match = _RECORD.match(line)
        if match is None:
            continue
        try:
            record = json.loads(line[match.end() :].strip())
        except (json.JSONDecodeError, RecursionError):
            raise InputError(
                f'{path}: line {lineno}: machine record is not valid JSON; expected {{"name": '
                '..., "fingerprint": ...}'
            ) from None
        machine.check_record(record, f"{path}: line {lineno}")


def _read_table(
    path: str | Path,
    header: tuple[str, ...],
    machine: MachineSpec,
    optional: tuple[str, ...] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """(data [n x columns], line numbers [n]) of a comma-separated table with `header`
    (or `header` + `optional`) after leading ``#`` comment lines (machine records
    checked); blank lines skipped."""
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    source = str(path)
    lines = read_input_text(path, "a UTF-8 CSV text file").splitlines()
    skip = 0
    while skip < len(lines) and lines[skip].lstrip().startswith("#"):
        skip += 1
    want = ",".join(header)
    if skip == len(lines):
        raise InputError(f"{source}: line {skip + 1}: empty file; expected the header {want}")
    got = tuple(c.strip() for c in lines[skip].split(","))
    if optional and got == (*header, *optional):
        header = got
        want = ",".join(header)
    elif got != header:
        extra = "".join(f"[,{name}]" for name in optional)
        raise InputError(
            f"{source}: line {skip + 1}: header {shorten(lines[skip])!r}; expected {want}{extra}"
        )
    _check_records(source, lines, skip, machine)
    rows, numbers = [], []
    for lineno in range(skip + 2, len(lines) + 1):
        text = lines[lineno - 1]
        if not text.strip():
            continue
        cells = [c.strip() for c in text.split(",")]
        if len(cells) != len(header):
            raise InputError(
                f"{source}: line {lineno}: {len(cells)} values, expected {len(header)} ({want})"
            )
        row = []
        for name, cell in zip(header, cells, strict=True):
            value = float(cell) if _NUMBER.fullmatch(cell) else math.nan
            row.append(finite_cell(source, lineno, name, cell, value))
        rows.append(row)
        numbers.append(lineno)
    if not rows:
        raise InputError(f"{source}: line {skip + 2}: no data rows after the header")
    return np.array(rows), np.array(numbers)


def _indices(source: str, values: np.ndarray, lines: np.ndarray, low: int) -> np.ndarray:
    whole = np.round(values)
    bad = np.flatnonzero((np.abs(values - whole) > _INDEX_TOL) | (whole < low))
    if bad.size:
        j = int(bad[0])
        raise InputError(
            f"{source}: line {lines[j]}: column pose_index = {values[j]:.6g}, expected a whole "
            f"number >= {low}"
        )
    return whole.astype(int)


def read_joint_log(path: str | Path, machine: MachineSpec) -> JointLog:
    """Read and validate a joint log (layout in the module docstring) of `machine`."""
    data, lines = _read_table(path, LOG_HEADER, machine, optional=(LOG_SETTLED,))
    source = str(path)
    step = np.diff(data[:, 0])
    back = np.flatnonzero(step <= 0.0)
    if back.size:
        j = int(back[0]) + 1
        raise InputError(
            f"{source}: line {lines[j]}: t_s = {data[j, 0]:.6g} s is not after the previous "
            f"sample's {data[j - 1, 0]:.6g} s; expected increasing times"
        )
    index = _indices(source, data[:, 1], lines, 0)
    settled = None
    if data.shape[1] > len(LOG_HEADER):
        flag = data[:, len(LOG_HEADER)]
        bad = np.flatnonzero((flag != 0.0) & (flag != 1.0))
        if bad.size:
            j = int(bad[0])
            raise InputError(
                f"{source}: line {lines[j]}: column {LOG_SETTLED} = {flag[j]:.6g}, expected "
                "0 (moving) or 1 (in position)"
            )
        settled = flag == 1.0
    return JointLog(
        t_s=data[:, 0],
        pose_index=index,
        joints_mm=data[:, 2:5],
        lines=lines,
        source=source,
        settled=settled,
    )


def read_pose_readings(path: str | Path, machine: MachineSpec) -> PoseReadings:
    """Read and validate a readings file (``pose_index,length_mm``) of `machine`: whole
    pose indices >= 1, each once, and every length in the instrument's range."""
    data, lines = _read_table(path, READINGS_HEADER, machine)
    source = str(path)
    index = _indices(source, data[:, 0], lines, 1)
    first: dict[int, int] = {}
    for k, line in zip(index, lines, strict=True):
        if int(k) in first:
            raise InputError(
                f"{source}: line {line}: pose {k} read twice (first on line {first[int(k)]}); "
                "expected one reading a pose"
            )
        first[int(k)] = int(line)
    length = data[:, 1]
    instrument = BallbarInstrument.of(machine)
    bad = np.flatnonzero(instrument.out_of_range(length))
    if bad.size:
        j = int(bad[0])
        nominal = float(instrument.nominal_for(length[j : j + 1])[0])
        raise InputError(
            f"{source}: line {lines[j]}: pose {index[j]}: length_mm = {length[j]:.6g} is "
            f"{length[j] - nominal:+.6g} mm from the nominal length {nominal:g} mm; expected a "
            f"reading within the instrument's range ±{instrument.range_mm:g} mm"
        )
    return PoseReadings(pose_index=index, length_mm=length, lines=lines, source=source)


# --------------------------------------------------------------------------- merging


def _tail_start(joints: np.ndarray, tol_mm: float, settled: np.ndarray | None) -> int:
    """First row of the longest tail of `joints` [m x 3] whose spread is <= tol_mm and,
    with `settled` [m], whose rows are all settled (m: none qualifies)."""
    low = np.minimum.accumulate(joints[::-1], axis=0)[::-1]
    high = np.maximum.accumulate(joints[::-1], axis=0)[::-1]
    ok = np.flatnonzero(np.max(high - low, axis=1) <= tol_mm)
    start = int(ok[0])  # the last row alone always qualifies
    if settled is not None:
        moving = np.flatnonzero(~settled)
        if moving.size:
            start = max(start, int(moving[-1]) + 1)
    return start


def settled_joints(log: JointLog, settle: SettleSpec) -> dict[int, tuple]:
    """{pose k: (reached joints [3] mm, settled samples, spread µm, first line, last line)}
    of every pose in `log`; InputError for a pose logged in two runs or unsettled."""
    index = log.pose_index
    edges = np.flatnonzero(np.diff(index)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [index.size]])
    out: dict[int, tuple] = {}
    tol_mm = settle.settle_um * 1e-3
    for a, b in zip(starts, ends, strict=True):
        k = int(index[a])
        if k == 0:
            continue
        first, last = int(log.lines[a]), int(log.lines[b - 1])
        if k in out:
            raise InputError(
                f"{log.source}: lines {out[k][3]}-{out[k][4]} and {first}-{last}: pose {k} "
                "logged twice; expected each pose once (the program gives every visit its "
                "own index)"
            )
        joints = log.joints_mm[a:b]
        flags = None if log.settled is None else log.settled[a:b]
        start = _tail_start(joints, tol_mm, flags)
        count = joints.shape[0] - start
        if count < settle.min_samples:
            n_last = min(settle.min_samples, joints.shape[0])
            tail = joints[-settle.min_samples :]
            spread = float(np.max(np.ptp(tail, axis=0))) * 1e3
            moving = 0 if flags is None else int(np.count_nonzero(~flags[-n_last:]))
            flagged = f", {moving} of them not flagged {LOG_SETTLED}" if moving else ""
            raise InputError(
                f"{log.source}: lines {first}-{last}: pose {k} unsettled: its last "
                f"{n_last} samples spread {spread:.3g} um{flagged}, "
                f"expected at most --settle-um {settle.settle_um:g} um over at least "
                f"{settle.min_samples} settled samples (a longer dwell settles it)"
            )
        tail = joints[start:]
        spread = float(np.max(np.ptp(tail, axis=0))) * 1e3
        out[k] = (tail.mean(axis=0), count, spread, first, last)
    if not out:
        raise InputError(
            f"{log.source}: no pose logged (pose_index is 0 everywhere); expected the "
            "index the campaign program sets at each pose"
        )
    return out


def merge_campaign(
    log: JointLog, readings: PoseReadings, machine: MachineSpec, settle: SettleSpec
) -> MergedCampaign:
    """The ball-bar campaign of `log` (reached joints) and `readings`, in pose order."""
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    reached = settled_joints(log, settle)
    by_pose = {int(k): j for j, k in enumerate(readings.pose_index)}
    for k, line in zip(readings.pose_index, readings.lines, strict=True):
        if int(k) not in reached:
            raise InputError(
                f"{readings.source}: line {line}: pose {k} is missing from the log "
                f"{log.source} (logged poses: {_ranges(sorted(reached))})"
            )
    poses = sorted(reached)
    for k in poses:
        if k not in by_pose:
            _, _, _, first, last = reached[k]
            raise InputError(
                f"{readings.source}: pose {k} (logged on lines {first}-{last} of {log.source}) "
                "has no reading; expected one reading for every logged pose"
            )
        d, _, _, first, last = reached[k]
        violation = machine.stroke_violation(d)
        if violation is not None:
            raise InputError(
                f"{log.source}: lines {first}-{last}: pose {k}: reached {violation[2]}"
            )
    d_mm = np.array([reached[k][0] for k in poses])
    length = np.array([readings.length_mm[by_pose[k]] for k in poses])
    return MergedCampaign(
        measurements=BallbarMeasurements(d_mm=d_mm, length_mm=length),
        pose_index=_frozen(poses, "pose_index"),
        samples=_frozen([reached[k][1] for k in poses], "samples"),
        spread_um=read_only(np.array([reached[k][2] for k in poses])),
    )


def _ranges(values: list[int]) -> str:
    """[1, 2, 3, 7] as "1-3, 7"."""
    parts, start = [], None
    for j, v in enumerate(values):
        if start is None:
            start = v
        if j + 1 == len(values) or values[j + 1] != v + 1:
            parts.append(f"{start}" if start == v else f"{start}-{v}")
            start = None
    return shorten(", ".join(parts))


def readings_csv_text(
    pose_index: ArrayLike, length_mm: ArrayLike, source: str | None = None
) -> str:
    """A readings file (``pose_index,length_mm``, exact float round trip), with a first
    comment line naming `source` when given."""
    index = np.asarray(pose_index).reshape(-1)
    length = np.asarray(length_mm, dtype=float).reshape(-1)
    if index.shape != length.shape:
        raise InputError(f"expected as many lengths as pose indices, got {length.size}")
    name = None if source is None else re.sub(r"[\x00-\x1f\x7f]", "_", Path(source).name)
    rows = [] if name is None else [f"# imported from {name}"]
    rows.append(",".join(READINGS_HEADER))
    rows += [f"{int(k)},{float(v)!r}" for k, v in zip(index, length, strict=True)]
    return "\n".join(rows) + "\n"
