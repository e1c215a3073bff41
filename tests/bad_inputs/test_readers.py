"""Every reader goes through the guarded input layer (`cpm_model.core.guarded_files`).

The library source holds no file read outside the layer; every CLI option that
names an input file refuses a FIFO, /dev/zero, a directory, a latin-1 byte and
deep nesting with exit 2 and one line, without blocking; the error-model,
``[stiffness]`` and error-budget files refuse wrong types and implausible
magnitudes with the file and the key named.
"""

from __future__ import annotations

import functools
import json
import os
import re
import shutil
import tempfile
import time
import tracemalloc
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cpm_model.core.guarded_files as files
from analysis.accuracy.error_budget import read_error_budget
from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.model import load_error_model
from cpm_model.machines.machine_file import example_machine_path
from cpm_model.machines.stiffness import load_stiffness

from .test_cli_corpus import BB, CIRCLE, CODEGEN, CORPUS, FK, POS, SIM, _fill, assert_bad
from .test_file_safety import no_hang  # noqa: F401  (fixture)

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ("cpm_model", "calibration", "analysis", "cpm_cli")
LAYER = ROOT / "cpm_model" / "core" / "guarded_files.py"

# a file opened or read by anything but the layer: open(), Path.open/read_text/read_bytes,
# io/codecs/os.fdopen, numpy/pandas loaders, json/tomllib/yaml/pickle.load of a handle
_READ = re.compile(
    r"(?<![\w.])open\(|\bio\.open\(|\bcodecs\.open\(|(?<!\bos)\.open\(|\.read_text\(|"
    r"\.read_bytes\(|\bnp\.(loadtxt|genfromtxt|load|fromfile)\(|\bpd\.read_\w+\(|"
    r"\b(json|tomllib|tomli|yaml|pickle)\.load\(|\byaml\.(safe_)?load_all\("
)
_READ_HINTS = ("open(", "read_text(", "read_bytes(", "np.", "pd.read_", ".load(", "load_all(")
"""A line _READ matches contains one of these (the regex only runs on those lines)."""


def test_no_library_module_reads_a_file_outside_the_input_layer():
    found = []
    for package in LIBRARY:
        for path in sorted((ROOT / package).rglob("*.py")):
            if path == LAYER:
                continue
            for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                if not any(hint in line for hint in _READ_HINTS):
                    continue
                code = line.split("#", 1)[0]
                if _READ.search(code):
                    found.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()}")
    assert not found, "reads outside cpm_model.core.guarded_files:\n" + "\n".join(found)


def test_the_reader_pattern_catches_the_usual_spellings():
    for code in (
        "open(p)",
        "with open(p, 'rb') as f:",
        "Path(p).read_text(encoding='utf-8')",
        "p.read_bytes()",
        "path.open()",
        "np.loadtxt(p)",
        "json.load(fh)",
        "tomllib.load(fh)",
    ):
        assert _READ.search(code), code
    for code in ("os.open(os.devnull, os.O_WRONLY)", "read_input_text(p)", "json.loads(t)"):
        assert not _READ.search(code), code
    # one spelling of each alternative of the pattern: its match holds a hint, so the
    # lines without a hint that the scan skips cannot match
    for code in (
        "open(p)",
        "io.open(p)",
        "codecs.open(p)",
        "path.open()",
        "p.read_text()",
        "p.read_bytes()",
        "np.genfromtxt(p)",
        "np.fromfile(p)",
        "pd.read_csv(p)",
        "pickle.load(fh)",
        "yaml.safe_load_all(fh)",
    ):
        match = _READ.search(code)
        assert match and any(hint in match.group(0) for hint in _READ_HINTS), code


# ------------------------------------------------------------ special files, every option
ERRORS = ["errors", "study", "--errors", "{in}", "--out", "{out}/study"]
TWIST = ["twist-study", "--errors", "{in}", "--quick", "--out", "{out}/twist"]
BUDGET = ["simulate", "ballbar", "--error-budget", "{in}", "--out", "{out}/bb.csv"]
BB_BUDGET = [
    "calibrate",
    "ballbar",
    str(CORPUS / "bb_good.csv"),
    "--monte-carlo",
    "3",
    "--error-budget",
    "{in}",
    "--out",
    "{out}/fit.json",
]
MACHINE = ["simulate", "ballbar", "--machine", "{in}", "--out", "{out}/bb.csv"]
MACHINE_CHECK = ["machine", "check", "--json", "{in}"]

# (label, argv, format of the file: toml, json or csv)
READERS = [
    ("errors-study--errors", ERRORS, "toml"),
    ("twist-study--errors", TWIST, "toml"),
    ("simulate--error-budget", BUDGET, "toml"),
    ("calibrate--error-budget", BB_BUDGET, "toml"),
    ("simulate--machine", MACHINE, "toml"),
    ("machine-check", MACHINE_CHECK, "toml"),
    ("fk--params", FK, "json"),
    ("codegen--params", CODEGEN, "json"),
    (
        "export--params",
        ["export", "--params", "{in}", "--format", "urdf", "--out", "{out}/r.urdf"],
        "json",
    ),
    ("circle-test--truth", CIRCLE, "json"),
    ("plan--truth", ["plan", "ballbar", "--truth", "{in}", "--out", "{out}/plan.csv"], "json"),
    ("simulate--truth", SIM, "json"),
    ("calibrate-ballbar-csv", BB, "csv"),
    ("calibrate-position-csv", POS, "csv"),
]

_DEEP = {"toml": "a = " + "[" * 100 + "]" * 100 + "\n", "json": "[" * 100 + "]" * 100}
_VERY_DEEP = {"toml": "a = " + "[" * 100_000, "json": "[" * 100_000}


def _special(kind: str, fmt: str, tmp_path: Path) -> tuple[str, str]:
    """(path, fragment of the message) of one special input."""
    if kind == "fifo":
        path = tmp_path / f"fifo.{fmt}"
        os.mkfifo(path)
        return str(path), "FIFO"
    if kind == "dev-zero":
        return "/dev/zero", "character device"
    if kind == "directory":
        path = tmp_path / f"folder.{fmt}"
        path.mkdir()
        return str(path), "is a directory"
    if kind == "latin-1":
        path = tmp_path / f"latin1.{fmt}"
        path.write_bytes(b'name = "\xb5m"\n' if fmt == "toml" else b"\xb5\n")
        return str(path), "not UTF-8 text (byte 0xb5)"
    path = tmp_path / f"{kind}.{fmt}"
    path.write_text((_DEEP if kind == "deep" else _VERY_DEEP)[fmt])
    return str(path), "nested too deeply"


KINDS = ["fifo", "dev-zero", "directory", "latin-1", "deep", "very-deep"]
CASES = [
    (label, argv, fmt, kind)
    for label, argv, fmt in READERS
    for kind in KINDS
    if fmt != "csv" or "deep" not in kind  # nesting: TOML and JSON only
]


@pytest.mark.usefixtures("no_hang")
@pytest.mark.parametrize("label, argv, fmt, kind", CASES, ids=[f"{c[0]}-{c[3]}" for c in CASES])
def test_every_reader_option_refuses_special_files_in_a_few_seconds(
    tmp_path, capsys, label, argv, fmt, kind
):
    path, fragment = _special(kind, fmt, tmp_path)
    start = time.perf_counter()
    assert_bad(_fill(argv, path, tmp_path), capsys, tmp_path, [path, fragment])
    assert time.perf_counter() - start < 8.0


# ------------------------------------------------------------ bounded message shortening
def test_shortening_a_200_MB_header_copies_only_its_head():
    cells = ["x" * 200_000_000, "d2_mm"]
    tracemalloc.start()
    try:
        short = files.shorten(cells)
        text = files.shorten(cells[0])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 1_000_000, peak  # bytes: the 200 MB cell is never copied
    assert len(short) <= 80 and short.startswith("['xxx") and short.endswith("(2 items)")
    assert len(text) <= 80 and text.endswith("... (200000000 characters)")


def test_a_csv_with_a_2_MB_header_line_is_one_short_line(tmp_path, capsys):
    """2 MB: 16 times the csv module's default cell limit (128 KiB), which the reader
    lifts; the message must stay short however long the cell (20 MB took ~0.8 s)."""
    meas = tmp_path / "bb.csv"
    meas.write_text("d1_mm," + "x" * 2_000_000 + ",d3\n1,2,3\n")
    argv = ["calibrate", "ballbar", str(meas), "--out", str(tmp_path / "fit.json")]
    line = assert_bad(argv, capsys, tmp_path, [str(meas), "line 1", "header has 3 columns"])
    assert len(line) < 300 + len(str(meas))


# ------------------------------------------------------------ wrong types and magnitudes
# (corpus file, reader, key named, what the message says)
CONTENT_CASES = [
    ("errors_not_tables.toml", load_error_model, "errors[0]", "expected a table"),
    (
        "errors_bearing_string.toml",
        load_stiffness,
        "bearing_Nm_per_rad",
        "number in N·m/rad, got a string '5e4'",
    ),
    (
        "errors_bearing_bool.toml",
        load_stiffness,
        "bearing_Nm_per_rad",
        "number in N·m/rad, got a boolean true",
    ),
    ("errors_bearing_huge.toml", load_stiffness, "bearing_Nm_per_rad", "< 1e+10 N·m/rad"),
    ("errors_poisson_string.toml", load_stiffness, "links.poisson", "number, got a string 'abc'"),
    ("errors_poisson_list.toml", load_stiffness, "links.poisson", "number, got an array [0.3]"),
    (
        "errors_wall_string.toml",
        load_stiffness,
        "links.wall_mm",
        "number in mm, got a string 'thin'",
    ),
    (
        "errors_material_list.toml",
        load_stiffness,
        "links.material",
        "a string, got an array ['steel']",
    ),
    ("errors_nested.toml", load_stiffness, "nested too deeply", "32 levels"),
    (
        "budget_backlash_bools.toml",
        read_error_budget,
        "backlash_um[0]",
        "number in um, got a boolean true",
    ),
    ("budget_noise_huge.toml", read_error_budget, "noise_um", "expected a number <= 10000 um, got"),
    (
        "budget_string_number.toml",
        read_error_budget,
        "thermal_delta_K",
        "number in K, got a string '0.5'",
    ),
    ("budget_nested.toml", read_error_budget, "nested too deeply", "32 levels"),
]


@pytest.mark.parametrize("name, read, key, what", CONTENT_CASES, ids=[c[0] for c in CONTENT_CASES])
def test_wrong_types_and_magnitudes_name_the_file_and_the_key(tmp_path, name, read, key, what):
    path = tmp_path / name
    shutil.copyfile(CORPUS / name, path)
    with pytest.raises(InputError) as info:
        read(path)
    message = str(info.value)
    assert "\n" not in message and message.startswith(f"{path}: "), message
    assert key in message and what in message, message


@pytest.mark.parametrize(
    "name, argv",
    [
        ("errors_poisson_list.toml", ERRORS),
        ("errors_not_tables.toml", ERRORS),
        ("budget_backlash_bools.toml", BUDGET),
    ],
)
def test_wrong_types_through_the_cli_exit_2_with_one_line(tmp_path, capsys, name, argv):
    path = tmp_path / name
    shutil.copyfile(CORPUS / name, path)
    assert_bad(_fill(argv, path, tmp_path), capsys, tmp_path, [str(path)])


def test_the_largest_accepted_stiffness_and_budget_values_are_read(tmp_path):
    """The caps are inclusive-exclusive as stated: just below them the files are read."""
    model = tmp_path / "m.toml"
    model.write_text((CORPUS / "errors_bearing_huge.toml").read_text().replace("1e300", "9.99e9"))
    assert load_stiffness(model).bearing_Nm_per_rad == 9.99e9
    budget = tmp_path / "b.toml"
    budget.write_text("noise_um = 10000.0\nbacklash_um = [10000, 0, 0]\n")
    got = read_error_budget(budget)
    assert got.noise_um == 1.0e4 and got.backlash_um.tolist() == [1.0e4, 0.0, 0.0]


# ------------------------------------------------------------ the campaign's machine record
def _record(path) -> str:
    from cpm_model.machines.machine_file import load_machine

    return "# machine: " + json.dumps(load_machine(path).record())


OTHER = example_machine_path("flipped_elbow")


def _campaign(tmp_path, name: str, comments: list[str]) -> Path:
    path = tmp_path / name
    body = (CORPUS / name).read_text()
    path.write_text("".join(c + "\n" for c in comments) + body)
    return path


@pytest.mark.parametrize("name", ["bb_good.csv", "pos_good.csv"])
@pytest.mark.parametrize("above", [0, 1, 5])
def test_a_foreign_machine_record_is_found_below_any_number_of_comments(tmp_path, name, above):
    from calibration.campaigns.measurements import read_ballbar_csv, read_position_csv
    from cpm_model.machines.machine_file import default_machine

    read = read_ballbar_csv if name.startswith("bb") else read_position_csv
    comments = [f"# note {k}: set up by hand" for k in range(above)] + [_record(OTHER)]
    path = _campaign(tmp_path, name, [*comments, "# frame: base"])
    with pytest.raises(InputError) as info:
        read(path, default_machine())
    message = str(info.value)
    assert message.startswith(f"{path}: line {above + 1}: machine: recorded for machine")
    assert "flipped-elbow-cpm" in message and "--machine" in message


def test_conflicting_machine_records_are_refused(tmp_path, capsys):
    from calibration.campaigns.measurements import read_ballbar_csv
    from cpm_model.machines.machine_file import default_machine

    own = "# machine: " + json.dumps(default_machine().record())
    path = _campaign(tmp_path, "bb_good.csv", [own, "# checked twice", _record(OTHER)])
    with pytest.raises(InputError, match=r"line 3: machine record .* conflicts with the record"):
        read_ballbar_csv(path, machine=default_machine())
    argv = ["calibrate", "ballbar", str(path), "--out", str(tmp_path / "fit.json")]
    assert_bad(argv, capsys, tmp_path, [str(path), "line 3", "conflicts", "line 1"])
    same = _campaign(tmp_path, "bb_good.csv", ["# a", own, "# b", own])
    assert (
        read_ballbar_csv(same, machine=default_machine()).n_poses
        == read_ballbar_csv(CORPUS / "bb_good.csv", machine=default_machine()).n_poses
    )


# ------------------------------------------------------------ random values for every key
_VALUE = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.lists(st.one_of(st.booleans(), st.floats(-1e6, 1e6), st.text(max_size=3)), max_size=4),
    st.dictionaries(st.text(max_size=8), st.floats(-10, 10), max_size=2),
)
_GOOD_STIFFNESS = {
    "bearing_Nm_per_rad": 5.0e4,
    "bearing_source": "assumed",
    "stress_free_mm": [0.0, 0.0, 0.0],
    "bearing_factors": {"limb*_A": 2.0},
    "links": {
        "material": "steel",
        "shape": "rectangular",
        "width_mm": 40.0,
        "depth_mm": 30.0,
        "wall_mm": 2.0,
    },
    "guides": {"actuator_N_per_um": 200.0, "guide_Nm_per_rad": 1e5, "source": "catalogue"},
}
_PLACES = [(None, k) for k in _GOOD_STIFFNESS] + [
    (table, k) for table in ("links", "guides") for k in _GOOD_STIFFNESS[table]
]
_PLACES += [("links", k) for k in ("E_GPa", "poisson", "material_source", "diameter_mm")]
_PLACES += [("links", "from_machine")]


@functools.cache
def _stiffness_machine():
    """The built-in machine and its geometry, built once (both frozen: no example can
    change them) rather than in each of the 150 examples."""
    from cpm_model.machines.machine_file import default_machine

    machine = default_machine()
    return machine, machine.geometry()


@settings(max_examples=150, deadline=None)
@given(changes=st.lists(st.tuples(st.sampled_from(_PLACES), _VALUE), min_size=1, max_size=3))
def test_random_stiffness_values_give_a_stiffness_or_one_line_naming_the_file(changes):
    """Any value at any key: a valid ChainStiffness whose joint matrices are finite, or
    an InputError of one line naming the file; never another exception or a warning."""
    from cpm_model.machines.stiffness import parse_stiffness

    table = json.loads(json.dumps(_GOOD_STIFFNESS))
    for (inner, key), value in changes:
        target = table if inner is None else table.get(inner)
        if isinstance(target, dict):  # (a sub-table replaced earlier takes no keys)
            target[key] = value
    machine, geometry = _stiffness_machine()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        try:
            stiffness = parse_stiffness(table, "s.toml", machine)
        except InputError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("s.toml: [stiffness]"), exc
            return
        k = stiffness.joint_matrices(geometry)
    assert np.all(np.isfinite(k)) and np.all(np.linalg.eigvalsh(k) > 0)


_BUDGET_KEYS = [
    "backlash_um",
    "periodic_amplitude_um",
    "periodic_pitch_mm",
    "straightness_um",
    "thermal_ppm_per_K",
    "thermal_delta_K",
    "noise_um",
    "approach",
]
_TOML_VALUE = st.sampled_from(
    ["1", "0", "-1", "1e300", "true", '"abc"', "[1, 2, 3]", "[true, true, true]", "[0, 0, 0]"]
    + ["[1e400, 0, 0]", "{a = 1}", "[[1]]", '"direct"', "inf", "nan", "[nan, 0, 0]", "[1, 2]"]
    + ["[10000.5, 0, 0]", "10000.0", "2e4", "[-0.0, 5, 1e-300]"]
)


@settings(max_examples=100, deadline=None)
@given(items=st.dictionaries(st.sampled_from(_BUDGET_KEYS), _TOML_VALUE, min_size=1, max_size=4))
def test_random_budget_files_give_a_budget_or_one_line_naming_the_file(items):
    text = "".join(f"{k} = {v}\n" for k, v in items.items())
    with tempfile.TemporaryDirectory(prefix="cpm_budget_") as tmp:
        path = Path(tmp) / "b.toml"
        path.write_text(text)
        try:
            budget = read_error_budget(path)
        except InputError as exc:
            assert "\n" not in str(exc) and str(exc).startswith(f"{path}: "), exc
            return
    for key, value in budget.to_dict().items():
        if key != "approach" and value is not None:  # noise_um None: the machine's
            assert np.all(np.isfinite(value)), (key, value)


def test_the_nesting_check_visits_shared_nodes_once_per_depth():
    """9 references to the level below, 31 levels (a YAML alias bomb): 9^31 paths, checked
    in well under a second; one level more is refused."""
    node: list = [1.0] * 9
    for _ in range(files.MAX_NESTING - 1):
        node = [node] * 9
    start = time.perf_counter()
    files.check_nesting(node, "bomb.yaml")
    assert time.perf_counter() - start < 1.0
    with pytest.raises(InputError, match=r"^bomb.yaml: nested too deeply \(more than 32"):
        files.check_nesting([node], "bomb.yaml")


def test_machine_check_json_refuses_huge_values_and_prints_only_finite_numbers(tmp_path, capsys):
    from cpm_cli.main import main

    huge = tmp_path / "huge.toml"
    shutil.copyfile(CORPUS / "machine_huge_stroke.toml", huge)
    assert_bad(["machine", "check", "--json", str(huge)], capsys, tmp_path, [str(huge), "1e+120"])
    big = tmp_path / "big.toml"  # the largest strokes accepted: the chain cannot reach them
    text = (CORPUS / "machine_huge_stroke.toml").read_text()
    big.write_text(text.replace("[1e120, 400.0, 300.0]", "[99999.0, 99999.0, 99999.0]"))
    assert main(["machine", "check", "--json", str(big)]) == 2  # a machine that cannot work

    def refuse(name):
        raise AssertionError(f"non-finite {name} in the JSON output")

    captured = capsys.readouterr()
    assert "cannot assemble" in captured.err and len(captured.err.splitlines()) == 1
    record = json.loads(captured.out, parse_constant=refuse)
    assert record["strokes_mm"] == [99999.0] * 3 and record["assembles"] is False


_TOML_PIECES = st.sampled_from(
    [
        "name = ",
        "errors",
        "[[errors]]\n",
        "[stiffness]\n",
        "[stiffness.links]\n",
        "joints = ",
        "params = ",
    ]
    + ['"limb*_[MB]"', '["axis"]', '"x"', "1", "1e300", "true", "[", "]", "{", "}", ",", "\n", "="]
    + [
        "strokes_mm = ",
        "[[limb]]\n",
        "[ballbar]\n",
        "poses = ",
        "bearing_Nm_per_rad = ",
        '"\\u00b5"',
    ]
)


@settings(max_examples=150, deadline=None)
@given(pieces=st.lists(_TOML_PIECES, max_size=30))
def test_random_toml_documents_give_a_model_or_one_line(pieces):
    """Random TOML-ish text into the error-model, stiffness and machine parsers: a result
    or one InputError line naming the source, never another exception."""
    from cpm_model.joint_errors.model import parse_error_model
    from cpm_model.machines.machine_file import parse_machine
    from cpm_model.machines.stiffness import parse_stiffness

    text = "".join(pieces)
    for parse in (
        lambda t: parse_error_model(t, "e.toml"),
        lambda t: parse_machine(t, "e.toml"),
        lambda t: parse_stiffness(files.parse_toml(t, "e.toml").get("stiffness", {}), "e.toml"),
    ):
        try:
            parse(text)
        except InputError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("e.toml: "), exc
