"""The bad-input corpus through the `cpm` CLI.

Every case: the exit code, one line on stderr that names the file (when there is
one) and the problem, nothing on stdout, and nothing written: the folder the
command runs in is byte-for-byte what it was before.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from cpm_cli.main import main

CORPUS = Path(__file__).with_name("corpus")

BB = ["calibrate", "ballbar", "{in}", "--out", "{out}/fit.json"]
POS = ["calibrate", "position", "{in}", "--out", "{out}/fit.json"]
FK = ["fk", "--params", "{in}", "10", "20", "30"]
SIM = ["simulate", "ballbar", "--truth", "{in}", "--out", "{out}/bb.csv"]
CODEGEN = ["codegen", "--params", "{in}", "--out", "{out}/c"]
CIRCLE = ["circle-test", "--truth", "{in}", "--out", "{out}/circle"]

# (corpus file, command, fragments the one-line message must contain)
FILE_CASES = [
    # ball-bar CSV: structure
    ("empty.csv", BB, ["line 1: empty file", "d1_mm,d2_mm,d3_mm,length_mm"]),
    ("bb_header_only.csv", BB, ["no data rows after the header"]),
    ("bb_blank_after_header.csv", BB, ["no data rows after the header"]),
    ("bb_bad_column_name.csv", BB, ["line 1", "'length' should be 'length_mm'"]),
    ("bb_three_columns.csv", BB, ["line 1", "header has 3 columns", "expected 4"]),
    ("bb_no_header.csv", BB, ["line 1: no header row"]),
    ("bb_ragged_row.csv", BB, ["line 3: 3 values, expected 4"]),
    ("bb_trailing_comma.csv", BB, ["line 2: 5 values, expected 4"]),
    ("bb_decimal_comma.csv", BB, ["line 2: 5 values, expected 4"]),
    ("bb_non_numeric.csv", BB, ["line 3", "column d3_mm", "'abc' is not a number"]),
    ("bb_quoted_text.csv", BB, ["line 2", "column d1_mm", "'ten' is not a number"]),
    ("bb_underscore_number.csv", BB, ["line 2", "'1_0' is not a number"]),
    ("bb_nan.csv", BB, ["line 2", "column length_mm", "'nan'", "finite"]),
    ("bb_inf.csv", BB, ["line 2", "column d2_mm", "'-inf'", "finite"]),
    ("bb_semicolon.csv", BB, ["line 1", "semicolons", "expected commas"]),
    ("bb_tab.csv", BB, ["line 1", "tabs", "expected commas"]),
    ("garbage.bin", BB, ["line 1", "not UTF-8 text"]),
    ("bb_nul_bytes.csv", BB, ["binary data (NUL bytes)"]),
    ("bb_latin1.csv", BB, ["line 2", "not UTF-8 text (byte 0xb5)"]),
    ("pos_good.csv", BB, ["line 1", "this is a position file"]),
    # ball-bar CSV: values
    ("bb_metres.csv", BB, ["line 2", "column length_mm", "looks like metres"]),
    ("bb_micrometres.csv", BB, ["line 2", "looks like micrometres"]),
    ("bb_negative_length.csv", BB, ["line 3", "-120", "expected a positive length"]),
    ("bb_zero_length.csv", BB, ["line 2", "expected a positive length"]),
    ("bb_out_of_stroke.csv", BB, ["line 3", "d1_mm = 410.5", "outside the stroke [0, 400]"]),
    ("bb_negative_reading.csv", BB, ["line 3", "d3_mm = -5", "outside the stroke [0, 300]"]),
    # ball-bar CSV: the optional time and temperature columns
    ("bb_time_backwards.csv", BB, ["line 7", "column t_s", "200 s is before", "240 s"]),
    ("bb_temp_below_absolute_zero.csv", BB, ["line 5", "column temp_C", "below absolute zero"]),
    ("bb_temp_axes_incomplete.csv", BB, ["line 1", "temp1_C,temp2_C,temp3_C", "missing temp3_C"]),
    ("bb_temp_and_axes.csv", BB, ["line 1", "both temp_C and temp1_C"]),
    ("bb_unknown_column.csv", BB, ["line 1", "column 5 'temp_F'", "t_s,temp_C"]),
    ("bb_temp_twice.csv", BB, ["line 1", "column 6 'temp_C' appears twice"]),
    ("pos_bar_temp.csv", POS, ["line 1", "column 7 'bar_temp_C'", "t_s,temp_C,temp1_C"]),
    ("bb_good.csv", [*BB, "--fit-alpha"], ["fitting alpha needs temperature columns"]),
    # ball-bar CSV: identifiability
    ("bb_too_few_rows.csv", BB, ["6 poses for 9 unknowns", "more poses than unknowns"]),
    ("bb_duplicated_poses.csv", BB, ["only 2 distinct poses", "rows 1 and 2 are the same"]),
    ("bb_constant_d3.csv", BB, ["rank 5 of 9", "gamma3, theta_x, theta_y, dq_z cannot be"]),
    # position CSV
    ("pos_header_only.csv", POS, ["no data rows"]),
    ("pos_ragged_row.csv", POS, ["line 3: 5 values, expected 6"]),
    ("pos_too_few_rows.csv", POS, ["3 poses", "at least 4"]),
    ("pos_duplicated_poses.csv", POS, ["only 2 distinct poses"]),
    ("pos_collinear.csv", POS, ["limb 1 (X)", "needs 3", "u1, gamma1 and n1"]),
    ("pos_coplanar.csv", POS, ["limb 1 (X)", "rank 2, needs 3", "cannot be identified"]),
    ("pos_metres.csv", POS, ["x_mm,y_mm,z_mm", "look like metres"]),
    ("pos_out_of_stroke.csv", POS, ["line 3", "d2_mm = 450", "outside the stroke"]),
    ("bb_good.csv", POS, ["line 1", "this is a ball-bar file"]),
    # parameter JSON, through the commands that read one
    ("params_missing_key.json", FK, ["theta_deg: missing key (expected 3 numbers in deg)"]),
    ("params_wrong_type.json", FK, ["theta_deg[1]: expected a number in deg", "'0.1'"]),
    ("params_bool.json", FK, ["gamma_deg[2]: expected a number in deg, got a boolean true"]),
    ("params_short_list.json", FK, ["d0_mm: expected 3 numbers in mm, got 2"]),
    ("params_unknown_model.json", FK, ['model: expected "reduced" or "plane"', "'serial'"]),
    ("params_no_model.json", FK, ["model: missing key"]),
    ("params_nan.json", SIM, ["non-finite number NaN"]),
    ("params_overflow.json", SIM, ["dl_mm: expected a finite number"]),
    ("params_unknown_key.json", CODEGEN, ["gama_deg: unknown key (expected one of"]),
    ("params_duplicate_key.json", CODEGEN, ["key 'gamma_deg' appears twice"]),
    ("params_out_of_range.json", CIRCLE, ["theta_deg[1]: expected a number < 45 deg, got 50"]),
    ("params_syntax.json", CIRCLE, ["line 3", "not valid JSON"]),
    ("params_not_object.json", FK, ["expected a JSON object, got an array"]),
    ("params_report_not_object.json", FK, ["report: expected an object"]),
    ("params_plane_two_limbs.json", FK, ["limbs: expected a list of 3 limb objects, got 2"]),
    ("params_plane_not_unit.json", FK, ["limbs[1].u", "unit vector"]),
    ("params_plane_missing_n.json", FK, ["limbs[0].n_mm: missing key (expected a number in mm)"]),
    ("params_nul_bytes.json", FK, ["line 1", "binary data (NUL bytes)"]),
    ("garbage.bin", FK, ["not UTF-8 text"]),
    ("bb_good.csv", FK, ["line 1", "not valid JSON"]),
]


def _snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()} | {
        str(p.relative_to(root)) + "/": b"" for p in root.rglob("*") if p.is_dir()
    }


def run_cli(argv: list[str], capsys) -> tuple[int, str]:
    """(exit code, the single stderr line); stdout must be empty."""
    code = main(argv)
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "", captured.out
    assert len(lines) == 1, captured.err
    assert lines[0].startswith("cpm: "), lines[0]
    return code, lines[0]


def assert_bad(argv, capsys, tmp_path: Path, fragments, code: int = 2) -> str:
    """Run argv in tmp_path; exit `code`, one line with every fragment, nothing written."""
    before = _snapshot(tmp_path)
    got, line = run_cli(argv, capsys)
    assert got == code, line
    for fragment in fragments:
        assert fragment in line, line
    assert "Traceback" not in line
    assert _snapshot(tmp_path) == before
    return line


def _fill(argv, infile, tmp_path):
    return [a.replace("{in}", str(infile)).replace("{out}", str(tmp_path)) for a in argv]


@pytest.mark.parametrize(
    "name, argv, fragments",
    FILE_CASES,
    ids=[f"{c[0]}-{c[1][0]}-{c[1][1]}" for c in FILE_CASES],
)
def test_bad_file_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, name, argv, fragments):
    infile = tmp_path / name
    shutil.copyfile(CORPUS / name, infile)
    line = assert_bad(_fill(argv, infile, tmp_path), capsys, tmp_path, fragments)
    assert str(infile) in line  # the file is named


def test_corpus_has_at_least_40_bad_inputs():
    bad = {p.name for p in CORPUS.iterdir()} - {
        "bb_good.csv",
        "pos_good.csv",
        "params_good.json",
        "robot_good.urdf",
        "loop_good.yaml",
    }
    assert len(bad) >= 40
    used = {name for name, _, _ in FILE_CASES}
    assert used <= {p.name for p in CORPUS.iterdir()}


@pytest.mark.parametrize(
    "argv",
    [BB, POS, FK, CODEGEN],
    ids=["calibrate-ballbar", "calibrate-position", "fk", "codegen"],
)
def test_missing_file_and_directory(tmp_path, capsys, argv):
    missing = tmp_path / "nope.csv"
    assert_bad(_fill(argv, missing, tmp_path), capsys, tmp_path, [str(missing), "not found"])
    folder = tmp_path / "folder"
    folder.mkdir()
    assert_bad(_fill(argv, folder, tmp_path), capsys, tmp_path, [str(folder), "is a directory"])


def test_deeply_nested_json_is_refused(tmp_path, capsys):
    path = tmp_path / "deep.json"
    path.write_text("[" * 100_000)
    assert_bad(_fill(FK, path, tmp_path), capsys, tmp_path, [str(path), "nested too deeply"])


def test_integer_too_long_for_python_is_refused(tmp_path, capsys):
    path = tmp_path / "long.json"
    path.write_text('{"model": "reduced", "gamma_deg": [0, 0, 1' + "0" * 5000 + "]}")
    assert_bad(_fill(FK, path, tmp_path), capsys, tmp_path, [str(path), "JSON number"])


def test_bom_is_accepted(tmp_path, capsys):
    bom = tmp_path / "bom.csv"
    bom.write_bytes(b"\xef\xbb\xbf" + (CORPUS / "pos_good.csv").read_bytes())
    assert main(["calibrate", "position", str(bom), "--out", str(tmp_path / "fit.json")]) == 0
    assert (tmp_path / "fit.json").is_file()
    params = tmp_path / "p.json"
    params.write_bytes(b"\xef\xbb\xbf" + (CORPUS / "params_good.json").read_bytes())
    capsys.readouterr()
    assert main(["fk", "--params", str(params), "1", "2", "3"]) == 0


def test_drawing_a_machine_at_a_reading_where_its_chain_cannot_close_is_bad_input(tmp_path, capsys):
    """machine_corner_unreachable.toml: limb 3's links 310 + 310 mm are 641.988 mm short of
    joining A and B at the corner (400, 400, 300) (|A->B| from the file's geometry): exit 2
    with the file and --reading named, not a solver failure (exit 3)."""
    machine = tmp_path / "m.toml"
    shutil.copyfile(CORPUS / "machine_corner_unreachable.toml", machine)
    argv = ["machine", "draw", str(machine), "--reading", "400,400,300", "--out"]
    line = assert_bad([*argv, str(tmp_path / "m.png")], capsys, tmp_path, [str(machine)])
    for fragment in ("--reading", "cannot close", "limb 3", "310 + 310 mm", "620 mm"):
        assert fragment in line, line
    assert main([*argv[:3], "--reading", "0,0,300", "--out", str(tmp_path / "ok.png")]) == 0


_BUDGET_AND_MODEL_CASES = [
    (
        "budget_backlash_10mm.toml",
        ["simulate", "ballbar", "--error-budget", "{in}", "--out", "{out}/sim.csv"],
        ["the simulated campaign leaves the bar's range", "row 1", "±1 mm"],
    ),
    (
        "budget_noise_10mm.toml",
        ["calibrate", "ballbar", "{bb}", "--monte-carlo", "3", "--error-budget", "{in}"]
        + ["--out", "{out}/fit.json"],
        ["budget Monte Carlo run 1", "R = 150 mm XY circle", "outside the stroke"],
    ),
    (
        "errors_stress_free_outside.toml",
        ["errors", "study", "--errors", "{in}", "--grid", "2", "--out", "{out}/e"],
        ["[stiffness] stress_free_mm", "[90000.0, 0.0, 0.0]", "inside the stroke box"],
    ),
]


@pytest.mark.parametrize(
    "name, argv, fragments", _BUDGET_AND_MODEL_CASES, ids=[c[0] for c in _BUDGET_AND_MODEL_CASES]
)
def test_budget_and_error_model_values_that_fail_later_name_the_file(
    tmp_path, capsys, name, argv, fragments
):
    """Values accepted by the reader that make the simulated campaign, the budget Monte
    Carlo or the compliance study fail: the message names the file, not a bare "row 1"
    or another command's options."""
    path = tmp_path / name
    shutil.copyfile(CORPUS / name, path)
    shutil.copyfile(CORPUS / "bb_good.csv", tmp_path / "bb.csv")
    filled = [a.replace("{in}", str(path)).replace("{out}", str(tmp_path)) for a in argv]
    filled = [a.replace("{bb}", str(tmp_path / "bb.csv")) for a in filled]
    line = assert_bad(filled, capsys, tmp_path, [f"cpm: error: {path}: ", *fragments])
    assert "--radius" not in line


def test_stress_free_readings_outside_the_strokes_name_the_option(tmp_path, capsys):
    model = tmp_path / "m.toml"
    shutil.copyfile(CORPUS / "errors_stress_free_outside.toml", model)
    model.write_text(model.read_text().replace("[90000.0, 0.0, 0.0]", "[0.0, 0.0, 0.0]"))
    argv = ["errors", "study", "--errors", str(model), "--stress-free-mm", "5000,0,0"]
    argv += ["--grid", "2", "--out", str(tmp_path / "e")]
    assert_bad(argv, capsys, tmp_path, ["cpm: error: --stress-free-mm: ", "[5000.0, 0.0, 0.0]"])
