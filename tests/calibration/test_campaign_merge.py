"""`cpm campaign merge`: the controller's joint log and the instrument's readings.

Ground truth: a simulated campaign from a known truth machine. The joints the
controller reached differ from the commanded ones by a few µm (known); the log
samples each pose through a decaying oscillation (the settling transient) with
uniform encoder noise, and moves between poses with index 0. The merge must give the
reached joints to within the settle tolerance plus the noise, and the readings
exactly. Then a bad-input corpus: each malformed log or readings file is refused with
one line naming the file, the line and the pose, and nothing is written.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.campaigns.measurements import read_ballbar_csv
from calibration.campaigns.simulation import simulate_ballbar
from cpm_cli.main import main
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.machine_file import load_example_machine
from tests.helpers import BUILTIN, random_reduced
from tests.refusals import one_error_line

NOISE_UM = 0.1
SETTLE_UM = 1.0
OVERSHOOT_UM = 20.0


def _campaign(seed: int = 3):
    """(commanded d [n x 3], reached d [n x 3], readings [n]) of a known truth."""
    rng = np.random.default_rng(seed)
    truth = random_reduced(rng, angle_deg=0.05, dq_mm=0.2)
    commanded = simulate_ballbar(truth, BUILTIN, noise_um=0.0, seed=seed).d_mm
    offset_um = rng.uniform(3.0, 5.0, commanded.shape) * rng.choice([-1, 1], commanded.shape)
    reached = np.clip(commanded + offset_um * 1e-3, 0.0, np.array(BUILTIN.strokes_mm))
    lengths = ReducedModel(truth).bar_length(reached, BUILTIN.ballbar.pivot_mm)
    return commanded, reached, lengths


def _log_text(reached, seed: int = 4, settle_samples: int = 60, record: str | None = None):
    """A sampler's log: moves (index 0), then per pose a decaying transient plus noise."""
    rng = np.random.default_rng(seed)
    rows, t, previous = [], 0.0, reached[0] + 1.0
    for k, d in enumerate(reached, start=1):
        for s in np.linspace(0.0, 1.0, 20, endpoint=False):  # the move, index 0
            rows.append((t, 0, *(previous + s * (d - previous))))
            t += 0.001
        for j in range(settle_samples):
            wobble = OVERSHOOT_UM * np.exp(-j / 8.0) * np.cos(0.9 * j + np.arange(3))
            noise = rng.uniform(-NOISE_UM, NOISE_UM, 3)
            rows.append((t, k, *(d + (wobble + noise) * 1e-3)))
            t += 0.001
        previous = d
    lines = [] if record is None else [record]
    lines.append("t_s,pose_index,j0_mm,j1_mm,j2_mm")
    lines += [f"{r[0]:.6f},{float(r[1]):.6f},{r[2]:.9f},{r[3]:.9f},{r[4]:.9f}" for r in rows]
    return "\n".join(lines) + "\n"


def _readings_text(lengths) -> str:
    rows = ["# readings of the ball bar", "pose_index,length_mm"]
    rows += [f"{k},{float(v)!r}" for k, v in enumerate(lengths, start=1)]
    return "\n".join(rows) + "\n"


@pytest.fixture(scope="module")
def campaign():
    return _campaign()


def _merge(tmp_path, log: str, readings: str, *extra):
    (tmp_path / "log.csv").write_text(log)
    (tmp_path / "readings.csv").write_text(readings)
    out = tmp_path / "meas.csv"
    argv = ["campaign", "merge", "--joints", tmp_path / "log.csv", "--readings"]
    argv += [tmp_path / "readings.csv", "--out", out, "--settle-um", SETTLE_UM, *extra]
    return main([str(a) for a in argv]), out


def test_merge_gives_the_reached_joints_and_the_exact_readings(tmp_path, capsys, campaign):
    commanded, reached, lengths = campaign
    code, out = _merge(tmp_path, _log_text(reached), _readings_text(lengths))
    assert code == 0, capsys.readouterr().err
    assert f"{len(lengths)} poses" in capsys.readouterr().out
    meas = read_ballbar_csv(out, BUILTIN)
    np.testing.assert_array_equal(meas.length_mm, lengths)
    error_um = np.abs(meas.d_mm - reached) * 1e3
    # the settled samples lie within SETTLE_UM of each other and NOISE_UM of the truth
    assert error_um.max() <= SETTLE_UM + NOISE_UM
    assert error_um.max() < 0.5  # measured 0.04 um (31 settled samples a pose, seed 4)
    assert (np.abs(commanded - reached) * 1e3).min() >= 3.0 - 1e-6  # not the commands


def test_a_log_of_another_machine_is_refused(tmp_path, capsys, campaign):
    _, reached, lengths = campaign
    other = load_example_machine("long_strokes")
    record = "# machine: " + json.dumps(other.record())
    code, out = _merge(tmp_path, _log_text(reached, record=record), _readings_text(lengths))
    assert code == 2
    one_error_line(capsys, "log.csv: line 1", "recorded for machine")
    assert not out.exists()


def _lines(text: str) -> list[str]:
    return text.splitlines()


def _joined(lines: list[str]) -> str:
    return "\n".join(lines) + "\n"


def _replace_row(text: str, line: int, **cells) -> str:
    rows = _lines(text)
    header = rows[0].split(",")
    values = rows[line - 1].split(",")
    for key, value in cells.items():
        values[header.index(key)] = value
    rows[line - 1] = ",".join(values)
    return _joined(rows)


def _pose_lines(log: str, k: int) -> list[int]:
    return [n for n, row in enumerate(_lines(log)[1:], start=2) if float(row.split(",")[1]) == k]


def _log_cases(log: str) -> list[tuple[str, str, list[str]]]:
    """(name, log text, fragments) of malformed logs made from the good `log`."""
    rows = _lines(log)
    p3 = _pose_lines(log, 3)
    p5 = _pose_lines(log, 5)
    swapped = rows[:]  # pose 3's last sample moved after pose 5: pose 3 in two runs
    moved = swapped.pop(p3[-1] - 1)
    swapped.insert(p5[-1] - 1, moved)
    for n in range(2, len(swapped) + 1):  # keep the times increasing
        cells = swapped[n - 1].split(",")
        cells[0] = f"{(n - 2) * 0.001:.6f}"
        swapped[n - 1] = ",".join(cells)
    short = [r for n, r in enumerate(rows, start=1) if n not in p5[:-3]]  # 3 samples left
    return [
        ("empty", "", ["line 1: empty file", "t_s,pose_index"]),
        ("header", _joined(["t,pose,j0,j1,j2", *rows[1:]]), ["line 1: header", "expected t_s"]),
        ("ragged", _joined([*rows[:9], rows[9] + ",1", *rows[10:]]), ["line 10: 6 values"]),
        ("text", _replace_row(log, 12, j1_mm="abc"), ["line 12", "column j1_mm", "'abc'"]),
        ("nan", _replace_row(log, 7, j2_mm="nan"), ["line 7", "column j2_mm", "finite"]),
        ("time", _replace_row(log, 30, t_s="0.0"), ["line 30", "not after", "increasing"]),
        ("fraction", _replace_row(log, 40, pose_index="2.5"), ["line 40", "whole number"]),
        ("negative", _replace_row(log, 41, pose_index="-1"), ["line 41", "whole number >= 0"]),
        ("twice", _joined(swapped), ["pose 3 logged twice", f"lines {p3[0]}-"]),
        ("unsettled", _joined(short), ["pose 5 unsettled", "um", "--settle-um"]),
        (
            "no_pose",
            _joined([rows[0], "0.0,0,1,1,1", "0.1,0,1,1,1"]),
            ["no pose logged"],
        ),
        (
            "stroke",
            _joined(
                [rows[0]]
                + [
                    ",".join([c if i != 2 else "-1.5" for i, c in enumerate(r.split(","))])
                    if n in p5
                    else r
                    for n, r in enumerate(rows[1:], start=2)
                ]
            ),
            [f"lines {p5[0]}-{p5[-1]}", "pose 5", "d1 = -1.500 mm is outside the stroke"],
        ),
    ]


def _readings_cases(lengths) -> list[tuple[str, str, list[str]]]:
    good = _readings_text(lengths)
    rows = _lines(good)
    dup = rows[:5] + [rows[4]] + rows[5:]
    return [
        ("dup", _joined(dup), ["readings.csv: line 6", "pose 3 read twice", "line 5"]),
        ("zero", _joined([*rows[:2], "0,150.0", *rows[2:]]), ["line 3", "whole number >= 1"]),
        ("extra", _joined([*rows, "99,150.0"]), ["pose 99 is missing from the log"]),
        ("missing", _joined(rows[:-1]), [f"pose {len(lengths)}", "has no reading"]),
        ("header", _joined([rows[0], "pose,length", *rows[2:]]), ["line 2: header"]),
    ]


def _range_case(lengths) -> tuple[str, str, list[str]]:
    rows = _lines(_readings_text(lengths))
    rows[5] = f"4,{float(lengths[3]) + 1.5!r}"
    return ("range", _joined(rows), ["line 6", "pose 4", "instrument's range"])


def test_bad_logs_are_refused_with_one_line(tmp_path, capsys, campaign):
    _, reached, lengths = campaign
    log = _log_text(reached[:8], settle_samples=40)
    readings = _readings_text(lengths[:8])
    cases = _log_cases(log)
    assert len(cases) >= 12
    _assert_logs_refused(tmp_path, capsys, cases, readings)


def _assert_refused(tmp_path, capsys, cases, bad_file: str, merge) -> None:
    """Each (name, text, message fragments) is refused by ``merge(folder, text)``: exit 2,
    one line naming ``bad_file`` with the fragments, no output written."""
    for name, text, fragments in cases:
        folder = tmp_path / name
        folder.mkdir()
        code, out = merge(folder, text)
        assert code == 2, name
        one_error_line(capsys, bad_file, *fragments)
        assert not out.exists(), name


def _assert_logs_refused(tmp_path, capsys, cases, readings) -> None:
    """Each (name, log text, message fragments) is refused with one line naming log.csv."""
    _assert_refused(
        tmp_path, capsys, cases, "log.csv", lambda folder, log: _merge(folder, log, readings)
    )


def test_bad_readings_are_refused_with_one_line(tmp_path, capsys, campaign):
    _, reached, lengths = campaign
    log = _log_text(reached[:8], settle_samples=40)
    cases = [*_readings_cases(lengths[:8]), _range_case(lengths[:8])]
    _assert_refused(
        tmp_path, capsys, cases, "readings.csv", lambda folder, text: _merge(folder, log, text)
    )


def _with_settled(log: str, moving: int) -> str:
    """`log` with the settled column: 0 on index-0 rows and on the first `moving`
    samples of each pose (the transient), 1 on the rest."""
    rows = _lines(log)
    out, previous, run = [rows[0] + ",settled"], None, 0
    for row in rows[1:]:
        k = int(float(row.split(",")[1]))
        run = run + 1 if k == previous else 0
        previous = k
        out.append(f"{row},{int(k != 0 and run >= moving)}")
    return _joined(out)


def test_the_settled_column_keeps_only_samples_in_position(tmp_path, capsys, campaign):
    """With the settled flag, the transient samples are dropped even where the spread
    test alone would keep them (a settle tolerance wider than the transient)."""
    _, reached, lengths = campaign
    log = _log_text(reached[:8], seed=5, settle_samples=60)
    code, out = _merge(tmp_path, _with_settled(log, 45), _readings_text(lengths[:8]), "--force")
    assert code == 0, capsys.readouterr().err
    assert "settled samples a pose 15-15" in capsys.readouterr().out
    meas = read_ballbar_csv(out, BUILTIN)
    # the last 15 samples decayed to 20 um * exp(-45/8) = 0.07 um: within noise of the truth
    assert np.abs(meas.d_mm - reached[:8]).max() * 1e3 < NOISE_UM + 0.1
    (tmp_path / "wide").mkdir()
    code, out = _merge(tmp_path / "wide", log, _readings_text(lengths[:8]), "--settle-um", "100")
    assert code == 0  # without the flag a 100 um tolerance keeps the whole transient
    assert np.abs(read_ballbar_csv(out, BUILTIN).d_mm - reached[:8]).max() * 1e3 > 0.3


def test_bad_settled_columns_are_refused_with_one_line(tmp_path, capsys, campaign):
    _, reached, lengths = campaign
    log = _with_settled(_log_text(reached[:8], settle_samples=40), 10)
    readings = _readings_text(lengths[:8])
    p4 = _pose_lines(log, 4)
    never = _lines(log)
    for n in p4[-8:]:  # pose 4 in position on fewer samples than --min-samples 5 needs
        never[n - 1] = never[n - 1][: -len("1")] + "0"
    cases = [
        ("flag", _replace_row(log, 30, settled="2"), ["line 30", "column settled", "0 (moving)"]),
        ("never", _joined(never), ["pose 4 unsettled", "not flagged settled"]),
        (
            "header",
            _joined(["t_s,pose_index,j0_mm,j1_mm,j2_mm,inpos", *_lines(log)[1:]]),
            ["line 1: header", "[,settled]"],
        ),
    ]
    _assert_logs_refused(tmp_path, capsys, cases, readings)
