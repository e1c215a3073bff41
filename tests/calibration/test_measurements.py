"""Measurement CSV files: exact round trips and one-line errors naming file and line."""

from __future__ import annotations

from functools import partial

import numpy as np
import pytest

from calibration.campaigns.measurements import (
    BallbarMeasurements,
    PositionMeasurements,
    read_ballbar_csv,
    read_position_csv,
    write_ballbar_csv,
    write_position_csv,
)
from cpm_model.core.exceptions import InputError
from tests.helpers import BUILTIN
from tests.refusals import file_refusal

GOOD_BALLBAR = "d1_mm,d2_mm,d3_mm,length_mm\n205,203.2,250,100.0005\n100,150,200,149.9997\n"
GOOD_POSITION = "d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm\n10,20,30,235,246.8,-650\n"


def test_ballbar_round_trip_is_exact(tmp_path, rng):
    d = rng.uniform(0, 1, (32, 3)) * [400, 400, 300]
    meas = BallbarMeasurements(d, rng.uniform(99, 151, 32))
    path = write_ballbar_csv(meas, tmp_path / "m.csv")
    back = read_ballbar_csv(path, machine=BUILTIN)
    np.testing.assert_array_equal(back.d_mm, meas.d_mm)
    np.testing.assert_array_equal(back.length_mm, meas.length_mm)
    assert path.read_text().splitlines()[0] == "d1_mm,d2_mm,d3_mm,length_mm"


def test_position_round_trip_is_exact(tmp_path, rng):
    d = rng.uniform(0, 1, (10, 3)) * [400, 400, 300]
    meas = PositionMeasurements(d, d + [225.0, 226.8, -680.0] + rng.normal(0, 0.01, (10, 3)))
    back = read_position_csv(write_position_csv(meas, tmp_path / "p.csv"), machine=BUILTIN)
    np.testing.assert_array_equal(back.d_mm, meas.d_mm)
    np.testing.assert_array_equal(back.p_mm, meas.p_mm)
    assert (tmp_path / "p.csv").read_text().startswith("d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm\n")


def test_writing_refuses_to_overwrite_without_force(tmp_path):
    meas = BallbarMeasurements([[1.0, 2.0, 3.0]], [100.0])
    path = tmp_path / "m.csv"
    path.write_text("keep me")
    with pytest.raises(InputError, match="exists; pass --force"):
        write_ballbar_csv(meas, path)
    assert path.read_text() == "keep me"
    write_ballbar_csv(meas, path, force=True)
    assert read_ballbar_csv(path, machine=BUILTIN).n_poses == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.csv"]  # no temporary left


def test_bom_crlf_spaces_and_blank_lines_are_accepted(tmp_path):
    path = tmp_path / "m.csv"
    text = GOOD_BALLBAR.replace(",", " , ").replace("\n", "\r\n") + "\r\n\r\n"
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    meas = read_ballbar_csv(path, machine=BUILTIN)
    np.testing.assert_array_equal(meas.length_mm, [100.0005, 149.9997])


BALLBAR_CASES = [
    ("", "line 1: empty file"),
    ("d1_mm,d2_mm,d3_mm,length_mm\n", "line 2: no data rows"),
    ("d1,d2,d3,length\n1,2,3,100\n", "expected columns d1_mm,d2_mm,d3_mm,length_mm"),
    ("d1_mm,d2_mm,d3_mm,lenght_mm\n1,2,3,100\n", "column 4 'lenght_mm' should be 'length_mm'"),
    ("d1_mm,d2_mm,d3_mm\n1,2,3\n", "header has 3 columns"),
    ("1,2,3,100\n", "line 1: no header row"),
    ("d1_mm;d2_mm;d3_mm;length_mm\n1;2;3;100\n", "line 1: values separated by semicolons"),
    ("d1_mm\td2_mm\td3_mm\tlength_mm\n1\t2\t3\t100\n", "line 1: values separated by tabs"),
    (GOOD_BALLBAR + "1,2,3\n", "line 4: 3 values, expected 4"),
    (GOOD_BALLBAR + "1,2,3,100,5\n", "line 4: 5 values, expected 4"),
    (GOOD_BALLBAR + "1,abc,3,100\n", "line 4: column d2_mm: 'abc' is not a number"),
    (GOOD_BALLBAR + "1,2,3,nan\n", "line 4: column length_mm: 'nan', expected a finite number"),
    (GOOD_BALLBAR + "1,2,inf,100\n", "line 4: column d3_mm: 'inf', expected a finite number"),
    (GOOD_BALLBAR + "1,2,3,-100\n", "line 4: column length_mm = -100, expected a positive"),
    (GOOD_BALLBAR + "1,2,3,0\n", "line 4: column length_mm = 0, expected a positive"),
    (GOOD_BALLBAR + "1,2,3,0.15\n", "line 4: column length_mm = 0.15 looks like metres"),
    (GOOD_BALLBAR + "1,2,312.5,100\n", "line 4: column d3_mm = 312.5 mm is outside the stroke"),
    (GOOD_BALLBAR + "-0.5,2,3,100\n", "line 4: column d1_mm = -0.5 mm is outside the stroke"),
    (GOOD_POSITION, "this is a position file"),
]


def test_readings_on_the_stroke_limits_are_accepted(tmp_path):
    path = tmp_path / "m.csv"
    path.write_text("d1_mm,d2_mm,d3_mm,length_mm\n0,400,300.0000001,100\n")
    assert read_ballbar_csv(path, machine=BUILTIN).n_poses == 1


def test_binary_garbage_missing_file_and_directory(tmp_path):
    garbage = tmp_path / "g.csv"
    garbage.write_bytes(bytes(range(256)) * 4)
    with pytest.raises(InputError, match=r"g\.csv: line 1: binary data"):
        read_ballbar_csv(garbage, machine=BUILTIN)
    latin = tmp_path / "l.csv"
    latin.write_bytes(b"d1_mm,d2_mm,d3_mm,length_mm\n1,2,3,100\xb5\n")
    with pytest.raises(InputError, match=r"l\.csv: line 2: not UTF-8 text"):
        read_ballbar_csv(latin, machine=BUILTIN)
    with pytest.raises(InputError, match=r"nope\.csv: file not found"):
        read_ballbar_csv(tmp_path / "nope.csv", machine=BUILTIN)
    with pytest.raises(InputError, match="is a directory"):
        read_position_csv(tmp_path, machine=BUILTIN)


POSITION_CASES = [
    ("d1_mm,d2_mm,d3_mm,x_mm,y_mm\n1,2,3,4,5\n", "expected 6 columns"),
    ("d1_mm,d2_mm,d3_mm,x_mm,y_mm,zz_mm\n1,2,3,4,5,6\n", "column 6 'zz_mm' should be 'z_mm'"),
    (GOOD_POSITION + "1,2,3,4,5\n", "line 3: 5 values, expected 6"),
    (GOOD_POSITION + "1,2,3,4,5,x\n", "line 3: column z_mm: 'x' is not a number"),
    (GOOD_BALLBAR, "this is a ball-bar file"),
    (
        "d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm\n10,20,30,0.235,0.2468,-0.65\n"
        "300,350,250,0.525,0.5768,-0.43\n",
        "positions look like metres",
    ),
]


@pytest.mark.parametrize(
    "read, content, fragment",
    [(partial(read_ballbar_csv, machine=BUILTIN), *case) for case in BALLBAR_CASES]
    + [(partial(read_position_csv, machine=BUILTIN), *case) for case in POSITION_CASES],
)
def test_bad_file_is_one_line_naming_file_and_line(tmp_path, read, content, fragment):
    path = tmp_path / "bad.csv"
    msg = file_refusal(read, path, content)
    assert "\n" not in msg and msg.startswith(str(path)) and fragment in msg, msg


def test_dataclasses_validate_their_shapes():
    with pytest.raises(InputError, match="d_mm"):
        BallbarMeasurements(np.zeros((3, 2)), np.ones(3) * 100)
    with pytest.raises(InputError, match="length_mm"):
        BallbarMeasurements(np.zeros((3, 3)), np.ones(2) * 100)
    with pytest.raises(InputError, match="p_mm"):
        PositionMeasurements(np.zeros((3, 3)), np.zeros((2, 3)))
    meas = BallbarMeasurements(np.zeros((2, 3)), [100.0, 120.0])
    with pytest.raises(ValueError):
        meas.d_mm[0, 0] = 1.0  # read-only
