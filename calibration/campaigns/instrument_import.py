"""Instrument exports read with a declared column mapping, units and number format.

An export is a text table: ``header_lines`` lines before the data (a title block and/or a
header row; column names are looked up in the last of them), one row a point, cells
separated by ``delimiter``, numbers with a decimal point or, with ``decimal_comma``,
a decimal comma (``150,0012``; the delimiter is then typically ``;``). `ImportSpec`
declares which column holds which field, by 1-based position (``3``) or header name
(``Length``, matched without case):

- ball-bar readings: ``length`` (and optionally ``pose``): written as a readings file
  ``pose_index,length_mm`` (`calibration.campaigns.log_merge`);
- points: ``x``, ``y``, ``z`` (optionally ``name``, ``pose``, ``time``): written as
  ``pose_index,x_mm,y_mm,z_mm[,t_s]``, coordinates in the instrument's own frame.

Lengths and coordinates are converted from ``units`` (``um``, ``mm``, ``inch`` = 25.4 mm)
to mm; ``nominal_mm`` is added to lengths when the instrument exports deviations from a
nominal bar length. The pose index is the ``pose`` column, else the number that ends the
point ``name`` (``P007`` → 7), else the row order (1, 2, ...); each pose once. ``time``
is seconds, ``[hh:]mm:ss[.s]`` or an ISO date-time; written as t_s, seconds since the
first row.

Named layouts (`LAYOUTS`) are starting points, not vendor formats: ``tracker-points``
is the common shape of a laser tracker's point export (a header row ``Name,X,Y,Z,Time``,
one measured point a row, coordinates in mm; column names and order vary with the
software: check the export and override with ``--columns``), ``tracker-points-eu`` the
same with ``;`` and decimal commas; ``ballbar-readings`` a static ball-bar readings table
with a header row ``Pose,Length`` in mm. Every refusal is one line naming the file, the
line and the column.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from calibration.campaigns.log_merge import readings_csv_text
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import read_input_text, shorten
from cpm_model.core.validation import finite_float, integer

__all__ = [
    "FIELDS",
    "ImportSpec",
    "ImportedTable",
    "LAYOUTS",
    "UNITS_MM",
    "import_export",
    "imported_csv_text",
    "layout_spec",
    "parse_columns",
]

UNITS_MM = {"um": 1e-3, "mm": 1.0, "inch": 25.4}
"""Millimetres per unit of the units an export may be in."""

FIELDS = ("length", "name", "pose", "time", "x", "y", "z")
"""Fields a column mapping may name."""

_NUMBER = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_CLOCK = re.compile(r"(?:([0-9]+):)?([0-9]+):([0-9]+(?:[.,][0-9]+)?)")
_TRAILING = re.compile(r"([0-9]+)\s*$")


@dataclass(frozen=True)
class ImportSpec:
    """How to read an export.

    columns: {field: 1-based column number (int) or header name (str)}, fields from
    `FIELDS`; either ``length`` or all of ``x``, ``y``, ``z``. units: key of `UNITS_MM`.
    decimal_comma: numbers written ``1,5``. delimiter: one character. header_lines: lines
    before the data (names looked up in the last). nominal_mm: added to lengths [mm].
    """

    columns: dict
    units: str = "mm"
    decimal_comma: bool = False
    delimiter: str = ","
    header_lines: int = 1
    nominal_mm: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.columns, dict) or not self.columns:
            raise InputError("columns: expected a mapping FIELD=COLUMN, e.g. length=3")
        for key, value in self.columns.items():
            if key not in FIELDS:
                raise InputError(f"columns: unknown field {key!r}; expected one of {FIELDS}")
            ok = (isinstance(value, int) and value >= 1) or (isinstance(value, str) and value)
            if not ok:
                raise InputError(f"columns: {key}: expected a column number >= 1 or a name")
        points = {"x", "y", "z"} <= set(self.columns)
        if ("length" in self.columns) == points:
            raise InputError(
                "columns: expected either length (ball-bar readings) or x, y and z (points)"
            )
        if self.units not in UNITS_MM:
            raise InputError(f"units: {self.units!r}; expected one of {', '.join(UNITS_MM)}")
        if not isinstance(self.delimiter, str) or len(self.delimiter) != 1:
            raise InputError(f"delimiter: expected one character, got {shorten(self.delimiter)}")
        if self.decimal_comma and self.delimiter == ",":
            raise InputError(
                "delimiter: ',' cannot separate cells that use decimal commas; pass "
                "--delimiter ';' (or tab)"
            )
        object.__setattr__(self, "header_lines", integer(self.header_lines, "header_lines", 0))
        object.__setattr__(self, "nominal_mm", finite_float(self.nominal_mm, "nominal_mm"))
        names = [v for v in self.columns.values() if isinstance(v, str)]
        if names and self.header_lines == 0:
            raise InputError("columns: names need a header line; pass --header-lines >= 1")

    @property
    def kind(self) -> str:
        """The kind of export: "readings" (a length column) or "points" (x, y, z)."""
        return "readings" if "length" in self.columns else "points"


LAYOUTS = {
    "tracker-points": ImportSpec(
        columns={"name": "Name", "x": "X", "y": "Y", "z": "Z", "time": "Time"}
    ),
    "tracker-points-eu": ImportSpec(
        columns={"name": "Name", "x": "X", "y": "Y", "z": "Z", "time": "Time"},
        decimal_comma=True,
        delimiter=";",
    ),
    "ballbar-readings": ImportSpec(columns={"pose": "Pose", "length": "Length"}),
}
"""Named layouts (generic, see the module docstring); options given with one override it."""


@dataclass(frozen=True)
class ImportedTable:
    """An imported export: kind ("readings" or "points"), pose_index [n] (>= 1),
    values_mm [n] lengths or [n x 3] points (instrument frame) [mm], t_s [n] seconds
    since the first row or None, source the file."""

    kind: str
    pose_index: np.ndarray
    values_mm: np.ndarray
    t_s: np.ndarray | None
    source: str


def parse_columns(text: str) -> dict:
    """``"pose=1,length=Value"`` → {"pose": 1, "length": "Value"} (numbers are 1-based
    column positions, anything else a header name)."""
    out: dict = {}
    for part in str(text).split(","):
        key, sep, value = (s.strip() for s in part.partition("="))
        if not sep or not key or not value:
            raise InputError(
                f"columns: {shorten(repr(part))}; expected FIELD=COLUMN pairs separated by "
                "commas, e.g. pose=1,length=3 or x=X,y=Y,z=Z"
            )
        if key.lower() in out:
            raise InputError(f"columns: field {key!r} given twice")
        out[key.lower()] = int(value) if value.isdigit() else value
    return out


def layout_spec(name: str, **overrides: Any) -> ImportSpec:
    """The spec of layout `name` with the given fields replaced (None values ignored)."""
    if name not in LAYOUTS:
        raise InputError(f"layout: {name!r}; expected one of {', '.join(LAYOUTS)}")
    return replace(LAYOUTS[name], **{k: v for k, v in overrides.items() if v is not None})


def _resolve(spec: ImportSpec, header: list[str] | None, source: str, line: int) -> dict:
    positions = {}
    names = None if header is None else [h.strip().strip('"').lower() for h in header]
    for key, value in spec.columns.items():
        if isinstance(value, int):
            positions[key] = value - 1
            continue
        # ImportSpec refuses column names without a header line
        assert header is not None and names is not None
        if value.lower() not in names:
            seen = header[0] if len(header) == 1 else ""
            other = next((c for c in (";", "\t", ",") if c in seen and c != spec.delimiter), None)
            hint = (
                "" if other is None else f" (cells look separated by {other!r}: pass --delimiter)"
            )
            raise InputError(
                f"{source}: line {line}: no column {value!r} for {key} in the header "
                f"(columns: {shorten(', '.join(h.strip() for h in header))}); expected the "
                f"names of --columns or of the layout{hint}"
            )
        positions[key] = names.index(value.lower())
    return positions


def _number(cell: str, where: str, spec: ImportSpec) -> float:
    text = cell.strip().strip('"').strip()
    if spec.decimal_comma:
        text = text.replace(",", ".")
    if _NUMBER.fullmatch(text):
        value = float(text)
        if math.isfinite(value):
            return value
    hint = ""
    if not spec.decimal_comma and re.fullmatch(r"[+-]?[0-9]+,[0-9]+", text):
        hint = " (decimal comma? pass --decimal-comma)"
    raise InputError(f"{where}: {shorten(repr(cell.strip()))} is not a number{hint}")


def _seconds(cell: str, where: str) -> float:
    text = cell.strip().strip('"').strip()
    if _NUMBER.fullmatch(text):
        return float(text)
    clock = _CLOCK.fullmatch(text)
    if clock:
        hours, minutes, seconds = clock.groups()
        return int(hours or 0) * 3600 + int(minutes) * 60 + float(seconds.replace(",", "."))
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        raise InputError(
            f"{where}: {shorten(repr(text))} is not a time; expected seconds, hh:mm:ss or an "
            "ISO date-time"
        ) from None


def import_export(path: str | Path, spec: ImportSpec) -> ImportedTable:
    """Read the export at `path` as `spec` declares (see the module docstring)."""
    if not isinstance(spec, ImportSpec):
        raise InputError(f"spec: expected an ImportSpec, got {type(spec).__name__}")
    source = str(path)
    lines = read_input_text(path, "a UTF-8 text export").splitlines()
    if len(lines) < spec.header_lines:
        raise InputError(
            f"{source}: {len(lines)} lines, expected {spec.header_lines} header lines and data"
        )
    header = None
    if spec.header_lines:
        last = lines[spec.header_lines - 1]
        header = last.split() if spec.delimiter == " " else last.split(spec.delimiter)
    positions = _resolve(spec, header, source, spec.header_lines)
    unit = UNITS_MM[spec.units]
    poses: list[int] = []
    values: list[Any] = []
    times: list[float] = []
    first_line: dict[int, int] = {}
    for lineno in range(spec.header_lines + 1, len(lines) + 1):
        text = lines[lineno - 1]
        if not text.strip():
            continue
        cells = text.split() if spec.delimiter == " " else text.split(spec.delimiter)
        need = max(positions.values()) + 1
        if len(cells) < need:
            raise InputError(
                f"{source}: line {lineno}: {len(cells)} cells, expected at least {need} "
                f"(delimiter {spec.delimiter!r})"
            )

        def cell(key: str, cells: list[str] = cells, lineno: int = lineno) -> tuple[str, str]:
            return cells[positions[key]], f"{source}: line {lineno}: column {key}"

        if spec.kind == "readings":
            values.append(_number(*cell("length"), spec) * unit + spec.nominal_mm)
        else:
            values.append([_number(*cell(axis), spec) * unit for axis in "xyz"])
        if "time" in positions:
            times.append(_seconds(*cell("time")))
        if "pose" in positions:
            raw, where = cell("pose")
            pose = _number(raw, where, replace(spec, decimal_comma=False))
            if pose != int(pose) or pose < 1:
                raise InputError(f"{where}: {pose:g}, expected a whole number >= 1")
            pose = int(pose)
        elif "name" in positions:
            raw, where = cell("name")
            match = _TRAILING.search(raw.strip().strip('"'))
            if match is None or int(match.group(1)) < 1:
                raise InputError(
                    f"{where}: point name {shorten(repr(raw.strip()))} ends in no pose number "
                    ">= 1; expected names like P001 (or map a pose column)"
                )
            pose = int(match.group(1))
        else:
            pose = len(values)
        if pose in first_line:
            raise InputError(
                f"{source}: line {lineno}: pose {pose} appears twice (first on line "
                f"{first_line[pose]}); expected one row a pose"
            )
        first_line[pose] = lineno
        poses.append(pose)
    if not values:
        raise InputError(f"{source}: no data rows after line {spec.header_lines}")
    t_s = None if not times else np.array(times) - times[0]
    return ImportedTable(
        kind=spec.kind,
        pose_index=np.array(poses),
        values_mm=np.array(values, dtype=float),
        t_s=t_s,
        source=source,
    )


def imported_csv_text(table: ImportedTable) -> str:
    """The cpm file of an import: a readings file (``pose_index,length_mm``) or a points
    file (``pose_index,x_mm,y_mm,z_mm[,t_s]``, instrument frame), exact float round trip."""
    if table.kind == "readings":
        return readings_csv_text(table.pose_index, table.values_mm, table.source)
    name = re.sub(r"[\x00-\x1f\x7f]", "_", Path(table.source).name)
    header = "pose_index,x_mm,y_mm,z_mm" + ("" if table.t_s is None else ",t_s")
    rows = [f"# imported from {name} (x_mm,y_mm,z_mm: instrument frame)", header]
    for j, k in enumerate(table.pose_index):
        cells = [str(int(k)), *(repr(float(v)) for v in table.values_mm[j])]
        if table.t_s is not None:
            cells.append(repr(float(table.t_s[j])))
        rows.append(",".join(cells))
    return "\n".join(rows) + "\n"
