"""Measurement files: ball-bar and position campaigns as CSV.

Ball-bar CSV, header ``d1_mm,d2_mm,d3_mm,length_mm``: one row a pose, the three
actuator readings d_i (measured from d̄0_i, eq. 1) and the measured bar length.
Position CSV, header ``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm``: the readings and the
measured platform point in the base frame (the frame the fit takes as its base).

Optional time and temperature columns may follow the required ones, by name
(``t_s``, ``temp_C`` or ``temp1_C,temp2_C,temp3_C``, and ``bar_temp_C`` for the ball
bar; :mod:`calibration.campaigns.columns`); the measurement objects carry them as
arrays, None when absent, and the writers write them back.

Comment lines starting with ``#`` before the header (the writers' ``# frame: …``) are
skipped. A campaign made on a machine other than the embedded default starts with one
comment line recording it, ``# machine: {"name": "...", "fingerprint": "..."}``
(`MachineSpec.record`), before any other line; files of the default machine have no
such line, exactly as before. Reading takes the machine the campaign is for (the
embedded default when None): a recorded machine must match it, and every reading
must lie in its strokes.

Reading validates everything before any computation and raises one-line
:class:`~cpm_model.core.exceptions.InputError` messages naming the file, the line and what
was expected. Writing is atomic and refuses to overwrite without ``force``.
"""

from __future__ import annotations

import csv
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.columns import (
    AXIS_TEMP_COLUMNS,
    BALLBAR_OPTIONAL_COLUMNS,
    POSITION_OPTIONAL_COLUMNS,
    checked_temperatures,
    checked_times,
    column_values,
    optional_columns,
)
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import (
    MAX_INPUT_BYTES,
    atomic_write_text,
    read_input_text,
    shorten,
)
from cpm_model.core.validation import check_fields, frozen_rows, read_only

if TYPE_CHECKING:
    from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "BALLBAR_HEADER",
    "BallbarMeasurements",
    "MACHINE_PREFIX",
    "MAX_LENGTH_MM",
    "MIN_LENGTH_MM",
    "POSITION_HEADER",
    "PositionMeasurements",
    "ballbar_csv_text",
    "finite_cell",
    "read_ballbar_csv",
    "read_position_csv",
    "write_ballbar_csv",
    "write_position_csv",
]

BALLBAR_HEADER = ("d1_mm", "d2_mm", "d3_mm", "length_mm")
"""Columns of a ball-bar measurement file, in order."""

POSITION_HEADER = ("d1_mm", "d2_mm", "d3_mm", "x_mm", "y_mm", "z_mm")
"""Columns of a position measurement file, in order."""

MIN_LENGTH_MM = 10.0
"""Shortest plausible ball-bar length [mm]; shorter values look like metres."""

MAX_LENGTH_MM = 10000.0
"""Longest plausible ball-bar length [mm]; longer values look like micrometres."""

MACHINE_PREFIX = "# machine: "
"""Start of the optional first line recording the campaign's machine (a JSON object)."""


_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
"""A decimal number as the writer prints it (no '_', no hex, ASCII digits only)."""

_NON_FINITE = re.compile(r"[+-]?(?:nan|inf|infinity)", re.IGNORECASE)

_PLAIN_BLOCK = 1 << 16
"""Rows converted at a time by the plain-file fast path of ``_parse_rows``."""


@dataclass(frozen=True)
class BallbarMeasurements:
    """A ball-bar campaign (eq. 15).

    d_mm: [n x 3] actuator readings d_i [mm] (from d̄0_i, eq. 1).
    length_mm: [n] measured bar lengths l_j [mm].
    t_s: [n] time since the start [s], non-decreasing; temp_C: [n] one machine
    temperature [°C]; axis_temp_C: [n x 3] the temperature of each axis's scale [°C];
    bar_temp_C: [n] the bar's temperature [°C]. Each None when the campaign has none
    (:mod:`calibration.campaigns.columns`).
    """

    d_mm: np.ndarray
    length_mm: np.ndarray
    t_s: np.ndarray | None = None
    temp_C: np.ndarray | None = None
    axis_temp_C: np.ndarray | None = None
    bar_temp_C: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_fields(self, d_mm=frozen_rows, length_mm=self._lengths)
        _check_conditions(self)
        n = self.d_mm.shape[0]
        object.__setattr__(
            self, "bar_temp_C", checked_temperatures(self.bar_temp_C, "bar_temp_C", n)
        )

    def _lengths(self, value: ArrayLike, name: str) -> np.ndarray:
        length = read_only(np.asarray(value, dtype=float).reshape(-1))
        if length.shape != (self.d_mm.shape[0],):
            raise InputError(f"{name}: expected {self.d_mm.shape[0]} lengths, got {length.size}")
        if not np.all(np.isfinite(length)) or np.any(length <= 0):
            raise InputError(f"{name}: expected finite positive lengths")
        return length

    @property
    def n_poses(self) -> int:
        """Number of poses n."""
        return int(self.d_mm.shape[0])


@dataclass(frozen=True)
class PositionMeasurements:
    """A full-position campaign (eq. 8), e.g. from a laser tracker.

    d_mm: [n x 3] actuator readings d_i [mm] (from d̄0_i, eq. 1).
    p_mm: [n x 3] measured platform points in the base frame [mm].
    t_s, temp_C, axis_temp_C: as `BallbarMeasurements` (None when absent).
    """

    d_mm: np.ndarray
    p_mm: np.ndarray
    t_s: np.ndarray | None = None
    temp_C: np.ndarray | None = None
    axis_temp_C: np.ndarray | None = None

    def __post_init__(self) -> None:
        check_fields(self, d_mm=frozen_rows, p_mm=frozen_rows)
        if self.p_mm.shape != self.d_mm.shape:
            raise InputError(
                f"p_mm: expected shape {self.d_mm.shape} like d_mm, got {self.p_mm.shape}"
            )
        _check_conditions(self)

    @property
    def n_poses(self) -> int:
        """Number of poses n."""
        return int(self.d_mm.shape[0])


def _check_conditions(meas: BallbarMeasurements | PositionMeasurements) -> None:
    """Check and freeze t_s, temp_C and axis_temp_C of a measurement object."""
    n = meas.d_mm.shape[0]
    object.__setattr__(meas, "t_s", checked_times(meas.t_s, "t_s", n))
    object.__setattr__(meas, "temp_C", checked_temperatures(meas.temp_C, "temp_C", n))
    axis = checked_temperatures(meas.axis_temp_C, "axis_temp_C", n, width=3)
    object.__setattr__(meas, "axis_temp_C", axis)
    if meas.temp_C is not None and axis is not None:
        raise InputError("temp_C, axis_temp_C: expected one machine temperature or one per axis")


# --------------------------------------------------------------------------- reading


def _read_text(path: Path) -> str:
    return read_input_text(path, "a UTF-8 CSV text file")


def _check_delimiter(path: Path, lineno: int, line: str) -> None:
    for char, name in ((";", "semicolons"), ("\t", "tabs")):
        if char in line:
            raise InputError(
                f"{path}: line {lineno}: values separated by {name}; "
                "expected commas (save the file as comma-separated CSV)"
            )


def _cell(text: str) -> str:
    return text.strip().strip('"').strip()


def _csv_cells(path: Path, first_line: int, lines: list[str]) -> list[tuple[int, list[str]]]:
    """Rows of `lines` split by the csv module, each with its line number."""
    reader = csv.reader(lines)
    out = []
    limit = csv.field_size_limit(MAX_INPUT_BYTES)  # a cell may be as long as the file
    try:
        for cells in reader:
            out.append((first_line - 1 + reader.line_num, cells))
    except csv.Error as exc:
        raise InputError(f"{path}: line {first_line - 1 + reader.line_num}: {exc}") from None
    finally:
        csv.field_size_limit(limit)
    return out


def _check_header(path: Path, line: str, expected: tuple[str, ...], at: int = 1) -> None:
    _check_delimiter(path, at, line)
    rows = _csv_cells(path, at, [line])
    cells = [_cell(c) for c in (rows[0][1] if rows and rows[0][1] else [""])]
    if tuple(cells) == expected:
        return
    want = ",".join(expected)
    other = POSITION_HEADER if expected == BALLBAR_HEADER else BALLBAR_HEADER
    if tuple(cells) == other:
        kind = "position" if other == POSITION_HEADER else "ball-bar"
        raise InputError(f"{path}: line {at}: this is a {kind} file; expected the header {want}")
    try:
        float(cells[0])
    except ValueError:
        pass
    else:
        raise InputError(f"{path}: line {at}: no header row; expected the header {want}")
    if len(cells) != len(expected):
        raise InputError(
            f"{path}: line {at}: header has {len(cells)} columns {shorten(cells)}; "
            f"expected {len(expected)} columns {want}"
        )
    wrong = [
        f"column {k + 1} {shorten(repr(c))} should be {e!r}"
        for k, (c, e) in enumerate(zip(cells, expected, strict=True))
        if c != e
    ]
    raise InputError(f"{path}: line {at}: bad header ({'; '.join(wrong)}); expected columns {want}")


def finite_cell(source: object, lineno: int, column: str, text: str, value: float) -> float:
    """``value``, the number read from the CSV cell ``text``, if it is finite.

    Raises:
        InputError: one line naming the file, line and column, when ``value`` is NaN or
            infinite (a cell spelled nan/inf, or one the caller could not read).
    """
    if not math.isfinite(value):
        raise InputError(
            f"{source}: line {lineno}: column {column}: {shorten(repr(text))}, "
            "expected a finite number"
        )
    return value


def _parse_rows(
    path: Path, text: str, header: tuple[str, ...]
) -> tuple[np.ndarray, list[int] | None]:
    """The data rows [n x columns] and the line number of each (blank lines skipped);
    None for the line numbers of a plain file (``_row_lines`` gives them on demand)."""
    lines = text.splitlines()
    skip = _comment_lines(lines)
    lines = lines[skip:]
    if not lines or all(not ln.strip() for ln in lines):
        raise InputError(
            f"{path}: line {skip + 1}: empty file; expected the header {','.join(header)}"
        )
    _check_header(path, lines[0], header, skip + 1)
    plain = _plain_rows(lines, len(header))
    if plain is not None:
        return plain, None
    rows, row_lines = [], []
    for lineno, cells in _csv_cells(path, skip + 2, lines[1:]):
        if len(cells) <= 1 and not "".join(cells).strip():
            continue
        _check_delimiter(path, lineno, lines[lineno - 1 - skip])
        if len(cells) != len(header):
            raise InputError(
                f"{path}: line {lineno}: {len(cells)} values, expected {len(header)} "
                f"({','.join(header)})"
            )
        row = []
        for name, cell in zip(header, cells, strict=True):
            text_value = _cell(cell)
            if _NON_FINITE.fullmatch(text_value):
                value = math.nan
            elif _NUMBER.fullmatch(text_value):
                value = float(text_value)
            else:
                shown = shorten(repr(text_value))
                raise InputError(f"{path}: line {lineno}: column {name}: {shown} is not a number")
            row.append(finite_cell(path, lineno, name, text_value, value))
        rows.append(row)
        row_lines.append(lineno)
    if not rows:
        raise InputError(
            f"{path}: line {skip + 2}: no data rows after the header; expected one row a pose"
        )
    return np.array(rows, dtype=float), row_lines


def _plain_rows(lines: list[str], n_columns: int) -> np.ndarray | None:
    """The data of a file whose rows are all plain "number,number,…" (as the writer
    prints them; blank lines allowed), converted by float() like ``_parse_rows`` but
    in blocks; None as soon as a row is anything else (the checking loop then
    reports it)."""
    number = _NUMBER.pattern
    row = re.compile(f"{number}(?:,{number}){{{n_columns - 1}}}")
    blocks = []
    for k in range(1, len(lines), _PLAIN_BLOCK):
        block = lines[k : k + _PLAIN_BLOCK]
        if not all(map(row.fullmatch, block)):
            block = [ln for ln in block if ln.strip()]
            if not all(map(row.fullmatch, block)):
                return None
        if block:
            cells = ",".join(block).split(",")
            blocks.append(np.fromiter(map(float, cells), dtype=float, count=len(cells)))
    if not blocks:
        return None
    data = np.concatenate(blocks).reshape(-1, n_columns)
    return data if np.all(np.isfinite(data)) else None


def _comment_lines(lines: list[str]) -> int:
    """How many lines before the header are comments (``#`` first, e.g. ``# frame: base``)."""
    count = 0
    while count < len(lines) and lines[count].lstrip().startswith("#"):
        count += 1
    return count


def _row_lines(text: str) -> list[int]:
    """Physical line numbers of the data rows (leading comments, header, blank lines skipped)."""
    lines = text.splitlines()
    first = _comment_lines(lines) + 1
    return [k for k, ln in enumerate(lines, start=1) if k > first and ln.strip()]


_RECORD = re.compile(r"\s*#\s*machine\s*:", re.IGNORECASE)


def _check_machine_record(path: Path, text: str, machine: MachineSpec) -> None:
    """InputError unless every machine record among the comment lines before the header
    (any number of them, anywhere among those lines) is `machine`'s; two records that
    differ are refused as conflicting."""
    lines = text.splitlines()
    records = []
    for lineno, line in enumerate(lines[: _comment_lines(lines)], start=1):
        match = _RECORD.match(line)
        if match is None:
            continue
        body = line[match.end() :].strip()
        try:
            record = json.loads(body)
        except (json.JSONDecodeError, RecursionError) as exc:
            reason = f" ({exc.msg})" if isinstance(exc, json.JSONDecodeError) else ""
            raise InputError(
                f"{path}: line {lineno}: machine record is not valid JSON{reason}; expected "
                f'{MACHINE_PREFIX}{{"name": ..., "fingerprint": ...}}'
            ) from None
        records.append((lineno, record))
    for later, b in records[1:]:
        first, a = records[0]
        if a != b:
            raise InputError(
                f"{path}: line {later}: machine record {shorten(b)} conflicts with the "
                f"record on line {first} {shorten(a)}; expected one machine per campaign"
            )
    for lineno, record in records[:1]:
        machine.check_record(record, f"{path}: line {lineno}")


def _machine(machine: object) -> MachineSpec:
    from cpm_model.machines.machine_file import MachineSpec

    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    return machine


def _check_strokes(
    path: str | Path, d_mm: np.ndarray, lines: list[int], machine: MachineSpec
) -> None:
    bad = machine.outside_strokes(d_mm)
    if bad.any():
        j, i = np.argwhere(bad)[0]
        raise InputError(
            f"{path}: line {lines[j]}: column d{i + 1}_mm = {d_mm[j, i]:.6g} mm is outside the "
            f"stroke [0, {machine.strokes_mm[i]:g}] mm"
        )


def _columns(
    path: Path, text: str, required: tuple[str, ...], allowed: tuple[str, ...]
) -> tuple[str, ...]:
    """The header's columns: `required` plus the optional ones named after them
    (:func:`calibration.campaigns.columns.optional_columns`); just `required` when the
    header's first columns are something else (``_check_header`` then says what)."""
    lines = text.splitlines()
    skip = _comment_lines(lines)
    if skip >= len(lines) or ";" in lines[skip] or "\t" in lines[skip]:
        return required
    rows = _csv_cells(path, skip + 1, [lines[skip]])
    cells = [_cell(c) for c in (rows[0][1] if rows else [])]
    if len(cells) <= len(required) or tuple(cells[: len(required)]) != required:
        known = all(c in allowed for c in cells[len(required) :])
        return required + tuple(cells[len(required) :]) if known else required
    return required + optional_columns(path, cells, required, allowed, skip + 1)


def _read_campaign(
    path: str | Path,
    machine: MachineSpec | None,
    header: tuple[str, ...],
    allowed: tuple[str, ...] = (),
) -> tuple[Path, MachineSpec, str, np.ndarray, list[int] | None, tuple[str, ...]]:
    """(path, machine, text, data [n x columns], row line numbers or None, columns) of a
    campaign CSV: read, parsed, and its machine record checked against `machine`."""
    path = Path(path)
    machine = _machine(machine)
    text = _read_text(path)
    columns = _columns(path, text, header, allowed)
    data, lines = _parse_rows(path, text, columns)
    _check_machine_record(path, text, machine)
    return path, machine, text, data, lines, columns


def _conditions(
    path: str | Path,
    text: str,
    data: np.ndarray,
    lines: list[int] | None,
    columns: tuple[str, ...],
    required: tuple[str, ...],
) -> dict[str, np.ndarray]:
    """The optional columns' measurement fields, checked with the file's line numbers."""
    cache: list[list[int]] = []

    def line_numbers() -> list[int]:
        if not cache:
            cache.append(lines if lines is not None else _row_lines(text))
        return cache[0]

    extra = columns[len(required) :]
    return column_values(path, extra, data[:, len(required) :], line_numbers)


def read_ballbar_csv(path: str | Path, machine: MachineSpec | None) -> BallbarMeasurements:
    """Read and validate a ball-bar measurement CSV (header ``d1_mm,d2_mm,d3_mm,length_mm``,
    then any optional columns of ``BALLBAR_OPTIONAL_COLUMNS``) of `machine` (a
    `MachineSpec`)."""
    path, machine, text, data, row_lines, columns = _read_campaign(
        path, machine, BALLBAR_HEADER, BALLBAR_OPTIONAL_COLUMNS
    )
    conditions = _conditions(path, text, data, row_lines, columns, BALLBAR_HEADER)
    length = data[:, 3]
    suspect = np.flatnonzero((length < MIN_LENGTH_MM) | (length > MAX_LENGTH_MM))
    bad_reading = bool(machine.outside_strokes(data[:, :3]).any())
    lines = row_lines if row_lines is not None else []
    if not lines and (suspect.size or bad_reading):
        lines = _row_lines(text)
    for j in suspect[:1]:
        value = length[j]
        if value <= 0:
            raise InputError(
                f"{path}: line {lines[j]}: column length_mm = {value:.6g}, "
                "expected a positive length in mm"
            )
        if value < MIN_LENGTH_MM:
            raise InputError(
                f"{path}: line {lines[j]}: column length_mm = {value:.6g} looks like metres; "
                f"expected millimetres (>= {MIN_LENGTH_MM:g} mm)"
            )
        if value > MAX_LENGTH_MM:
            raise InputError(
                f"{path}: line {lines[j]}: column length_mm = {value:.6g} looks like "
                f"micrometres; expected millimetres (<= {MAX_LENGTH_MM:g} mm)"
            )
    _check_strokes(path, data[:, :3], lines, machine)
    return BallbarMeasurements(d_mm=data[:, :3], length_mm=length, **conditions)


def read_position_csv(path: str | Path, machine: MachineSpec | None) -> PositionMeasurements:
    """Read and validate a position measurement CSV (header ``d1_mm,...,x_mm,y_mm,z_mm``,
    then any optional columns of ``POSITION_OPTIONAL_COLUMNS``) of `machine` (a
    `MachineSpec`)."""
    path, machine, text, data, lines, columns = _read_campaign(
        path, machine, POSITION_HEADER, POSITION_OPTIONAL_COLUMNS
    )
    if lines is None:
        lines = _row_lines(text)
    conditions = _conditions(path, text, data, lines, columns, POSITION_HEADER)
    _check_strokes(path, data[:, :3], lines, machine)
    d, p = data[:, :3], data[:, 3:6]
    span_d, span_p = float(np.ptp(d, axis=0).max()), float(np.ptp(p, axis=0).max())
    if len(d) > 1 and span_d > 10.0 and span_p < 1e-2 * span_d:
        raise InputError(
            f"{path}: line {lines[0]}: columns x_mm,y_mm,z_mm span {span_p:.3g} while the "
            f"readings span {span_d:.3g} mm: positions look like metres; expected millimetres"
        )
    if len(d) > 1 and span_d > 10.0 and span_p > 100.0 * span_d:
        raise InputError(
            f"{path}: line {lines[0]}: columns x_mm,y_mm,z_mm span {span_p:.3g} while the "
            f"readings span {span_d:.3g} mm: positions look like micrometres; expected "
            "millimetres"
        )
    return PositionMeasurements(d_mm=d, p_mm=p, **conditions)


# --------------------------------------------------------------------------- writing


def _csv_text(header: tuple[str, ...], data: np.ndarray, machine: MachineSpec | None = None) -> str:
    from cpm_model.machines.machine_file import machine_record

    record = machine_record(machine)
    rows = [] if record is None else [MACHINE_PREFIX + json.dumps(record, sort_keys=True)]
    rows.append(",".join(header))
    rows += [",".join(repr(float(v)) for v in row) for row in data]
    return "\n".join(rows) + "\n"


def _optional_data(
    meas: BallbarMeasurements | PositionMeasurements, allowed: tuple[str, ...]
) -> tuple[tuple[str, ...], list[np.ndarray]]:
    """The optional columns `meas` carries, in the writer's order, and their values."""
    names, values = [], []
    for name in allowed:
        if name in AXIS_TEMP_COLUMNS:
            axis = meas.axis_temp_C
            if axis is not None:
                names.append(name)
                values.append(axis[:, AXIS_TEMP_COLUMNS.index(name)])
        elif getattr(meas, name) is not None:
            names.append(name)
            values.append(getattr(meas, name))
    return tuple(names), values


def ballbar_csv_text(meas: BallbarMeasurements, machine: MachineSpec | None = None) -> str:
    """The CSV text of a ball-bar campaign (exact float round trip; its optional columns
    when present), with the record line of `machine` unless it is None or the embedded
    default."""
    names, values = _optional_data(meas, BALLBAR_OPTIONAL_COLUMNS)
    data = np.column_stack([meas.d_mm, meas.length_mm, *values])
    return _csv_text(BALLBAR_HEADER + names, data, machine)


def write_ballbar_csv(
    meas: BallbarMeasurements,
    path: str | Path,
    force: bool = False,
    machine: MachineSpec | None = None,
) -> Path:
    """Write a ball-bar campaign atomically (exact float round trip); refuses to overwrite.
    machine: recorded as in `ballbar_csv_text`."""
    return atomic_write_text(path, ballbar_csv_text(meas, machine), force=force)


def write_position_csv(
    meas: PositionMeasurements,
    path: str | Path,
    force: bool = False,
    frame: str | None = None,
    machine: MachineSpec | None = None,
) -> Path:
    """Write a position campaign atomically (exact float round trip); refuses to overwrite.

    frame: the frame of x_mm, y_mm, z_mm (e.g. "base" or "reduced"), written as a comment
    line ``# frame: …`` (the readers skip comment lines before the header); machine:
    recorded as in `ballbar_csv_text` (its record stays the first line).
    """
    names, values = _optional_data(meas, POSITION_OPTIONAL_COLUMNS)
    data = np.column_stack([meas.d_mm, meas.p_mm, *values])
    text = _csv_text(POSITION_HEADER + names, data, machine)
    if frame is not None:
        first, _, rest = text.partition("\n")
        line = f"# frame: {frame} (x_mm,y_mm,z_mm)\n"
        text = f"{first}\n{line}{rest}" if first.startswith(MACHINE_PREFIX) else line + text
    return atomic_write_text(path, text, force=force)
