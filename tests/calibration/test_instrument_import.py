"""`cpm campaign import`: instrument exports with declared columns, units and number format.

Ground truth: points and lengths drawn here, written into exports the way the layouts
are described in `calibration.campaigns.instrument_import` (header row Name,X,Y,Z,Time; the
European variant with ';' and decimal commas; a title block; inches; deviations in
µm from a nominal length), and read back to the drawn values within the rounding of
the written digits. Then the import feeds `cpm campaign merge`, and a bad-export
corpus is refused one line at a time with nothing written.
"""

from __future__ import annotations

import numpy as np
import pytest

from calibration.campaigns.instrument_import import ImportSpec, import_export, parse_columns
from cpm_cli.main import main
from cpm_model.core.exceptions import InputError
from tests.refusals import one_error_line


def _points(rng, n: int = 12) -> np.ndarray:
    return rng.uniform(-2000.0, 2000.0, (n, 3))  # a tracker's frame, mm


def _clock(seconds: float) -> str:
    h, rest = divmod(seconds, 3600.0)
    m, s = divmod(rest, 60.0)
    return f"{int(h):02d}:{int(m):02d}:{s:06.3f}"


def _tracker_export(points_mm, unit_mm=1.0, eu=False, title=()) -> tuple[str, np.ndarray]:
    """The tracker-points layout: header Name,X,Y,Z,Time, one point a row."""
    sep = ";" if eu else ","
    times = 36000.0 + 7.25 * np.arange(len(points_mm))
    rows = [*title, sep.join(["Name", "X", "Y", "Z", "Time"])]
    for k, (p, t) in enumerate(zip(points_mm / unit_mm, times, strict=True), start=1):
        cells = [f"{v:.9f}" for v in p]
        if eu:
            cells = [c.replace(".", ",") for c in cells]
        rows.append(sep.join([f"P{k:03d}", *cells, _clock(t).replace(".", "," if eu else ".")]))
    return "\r\n".join(rows) + "\r\n", times - times[0]


def _read_points(path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows = [r for r in path.read_text().splitlines() if not r.startswith("#")]
    assert rows[0] == "pose_index,x_mm,y_mm,z_mm,t_s"
    data = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    return data[:, 0], data[:, 1:4], data[:, 4]


@pytest.mark.parametrize(
    ("eu", "units", "unit_mm", "extra"),
    [
        (False, "mm", 1.0, []),
        (True, "mm", 1.0, []),
        (False, "inch", 25.4, ["--units", "inch"]),
    ],
)
def test_tracker_points_layout(tmp_path, capsys, rng, eu, units, unit_mm, extra):
    points = _points(rng)
    text, times = _tracker_export(points, unit_mm, eu)
    export = tmp_path / "tracker.csv"
    export.write_bytes(text.encode())
    layout = "tracker-points-eu" if eu else "tracker-points"
    out = tmp_path / "points.csv"
    assert (
        main(["campaign", "import", str(export), "--layout", layout, "--out", str(out), *extra])
        == 0
    )
    assert f"units {units}" in capsys.readouterr().out
    pose, got, t_s = _read_points(out)
    np.testing.assert_array_equal(pose, np.arange(1, len(points) + 1))
    np.testing.assert_allclose(got, points, rtol=0, atol=unit_mm * 5e-10 + 1e-12)
    np.testing.assert_allclose(t_s, times, rtol=0, atol=5e-4)  # 3 decimals written


def test_columns_by_number_after_a_title_block(tmp_path, rng):
    points = _points(rng, 5)
    text, _ = _tracker_export(points, title=("Job: cell 4", "Units: mm", ""))
    export = tmp_path / "t.csv"
    export.write_text(text)
    spec = ImportSpec(columns=parse_columns("name=1,x=2,y=3,z=4"), header_lines=4)
    table = import_export(export, spec)
    assert table.kind == "points" and table.t_s is None
    np.testing.assert_allclose(table.values_mm, points, rtol=0, atol=1e-9)


def test_ballbar_deviations_in_um_feed_the_merge(tmp_path, capsys):
    """Readings exported as deviations [µm] from the nominal bar, merged with a log."""
    from tests.calibration.test_campaign_merge import SETTLE_UM, _campaign, _log_text

    _, reached, lengths = _campaign()
    nominal = 150.0
    dev_um = (lengths - nominal) * 1e3
    rows = ["Pose,Length"] + [f"{k},{v:.6f}" for k, v in enumerate(dev_um, start=1)]
    export = tmp_path / "bar.csv"
    export.write_text("\n".join(rows) + "\n")
    readings = tmp_path / "readings.csv"
    argv = ["campaign", "import", export, "--layout", "ballbar-readings", "--units", "um"]
    argv += ["--nominal-mm", nominal, "--out", readings]
    assert main([str(a) for a in argv]) == 0
    (tmp_path / "log.csv").write_text(_log_text(reached))
    out = tmp_path / "meas.csv"
    argv = ["campaign", "merge", "--joints", tmp_path / "log.csv", "--readings", readings]
    argv += ["--out", out, "--settle-um", SETTLE_UM]
    assert main([str(a) for a in argv]) == 0, capsys.readouterr().err
    rows = out.read_text().splitlines()
    got = np.array([float(r.split(",")[3]) for r in rows[1:]])
    np.testing.assert_allclose(got, lengths, rtol=0, atol=5e-10)  # 1e-6 um written


GOOD = "Name,X,Y,Z,Time\nP001,1.5,2.5,3.5,10:00:00\nP002,4.5,5.5,6.5,10:00:05\n"

# (export text, extra options, fragments of the one-line message)
BAD_EXPORTS = [
    ("", [], ["0 lines", "header lines"]),
    ("Name,X,Y,Z,Time\n", [], ["no data rows"]),
    ("Name;X;Y;Z;Time\nP001;1;2;3;10:00:00\n", [], ["line 1", "no column 'Name'", "';'"]),
    ("Nom,X,Y,Z,Time\nP001,1,2,3,10:00:00\n", [], ["line 1", "no column 'Name'"]),
    (GOOD.replace("2.5", "abc"), [], ["line 2", "column y", "'abc' is not a number"]),
    (GOOD.replace("6.5,10:00:05", "6.5"), [], ["line 3", "4 cells", "at least 5"]),
    (GOOD.replace("P002", "P001"), [], ["line 3", "pose 1 appears twice", "line 2"]),
    (GOOD.replace("P002", "Origin"), [], ["line 3", "column name", "'Origin'", "P001"]),
    (GOOD.replace("10:00:05", "noon"), [], ["line 3", "column time", "not a time"]),
    (GOOD.replace("1.5", "nan"), [], ["line 2", "column x", "'nan' is not a number"]),
    (GOOD.replace("1.5", "1,5"), ["--delimiter", ";"], ["line 1", "no column 'Name'"]),
    (
        "Name;X;Y;Z;Time\nP001;1,5;2;3;10:00:00\n",
        ["--delimiter", ";"],
        ["line 2", "column x", "'1,5'", "--decimal-comma"],
    ),
    (GOOD, ["--decimal-comma"], ["delimiter", "decimal commas", "--delimiter"]),
    (GOOD, ["--units", "ft"], ["units", "'ft'", "um, mm, inch"]),
]


@pytest.mark.parametrize(("text", "extra", "fragments"), BAD_EXPORTS)
def test_bad_exports_are_refused_with_one_line(tmp_path, capsys, text, extra, fragments):
    export = tmp_path / "export.csv"
    export.write_text(text)
    out = tmp_path / "points.csv"
    argv = ["campaign", "import", str(export), "--layout", "tracker-points", "--out", str(out)]
    assert main([*argv, *extra]) == 2
    one_error_line(capsys, *fragments)
    assert not out.exists()
    assert export.read_text() == text


@pytest.mark.parametrize(
    ("argv", "fragments"),
    [
        (["--columns", "length"], ["FIELD=COLUMN"]),
        (["--columns", "x=1,y=2"], ["either length", "x, y and z"]),
        (["--columns", "pose=1,size=2"], ["unknown field 'size'"]),
        (["--columns", "length=2", "--layout", "ballbar-readings"], ["one of --layout"]),
        ([], ["one of --layout"]),
        (["--layout", "renishaw"], ["layout", "'renishaw'", "tracker-points"]),
        (["--columns", "pose=1,length=Len", "--header-lines", "0"], ["names need a header"]),
    ],
)
def test_bad_mappings_are_refused(tmp_path, capsys, argv, fragments):
    export = tmp_path / "e.csv"
    export.write_text("Pose,Len\n1,150.0\n")
    out = tmp_path / "r.csv"
    assert main(["campaign", "import", str(export), "--out", str(out), *argv]) == 2
    one_error_line(capsys, *fragments)
    assert not out.exists()


def test_pose_column_must_be_whole(tmp_path):
    export = tmp_path / "e.csv"
    export.write_text("Pose,Len\n1.5,150.0\n")
    spec = ImportSpec(columns={"pose": "Pose", "length": "Len"})
    with pytest.raises(InputError, match=r"e\.csv: line 2: column pose: 1\.5, expected a whole"):
        import_export(export, spec)
