"""Work-size caps, messages that name the culprit, and the plausibility limits.

Caps: every work-size option refuses a value above its limit with one line
naming the option and the limit. Messages: option names instead of internal
names, echoed values shortened, impossible magnitudes refused before any
computation (no numpy warning). Plausibility: parameter files, readings and
fit results a real machine cannot have are refused (file and key named) unless
--allow-implausible; implausible ones are warned about on stderr and flagged in
the report. The unit errors are made from a simulated campaign by the known
factor (inches, metres, swapped columns) and must be recognised as such.
"""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import cpm_cli.values as values
import cpm_model.machines.plausibility as plaus
from calibration.campaigns.instrument_setup import setup_truth
from cpm_cli.errors import MAX_GRID
from cpm_cli.main import main
from cpm_model.machines.builtin import BALL_CENTER_MM, STROKES_MM, default_truth

from .test_cli_corpus import CORPUS, assert_bad


# ------------------------------------------------------------ caps
def _cap_cases():
    big = "1000000000"
    return [
        (["plan", "ballbar", "--candidates", big], ["--candidates", "at most 100000"]),
        (["plan", "ballbar", "--starts", big], ["--starts", f"at most {values.MAX_STARTS}"]),
        (["plan", "ballbar", "--n", big], ["--n", f"at most {values.MAX_PLAN_POSES}"]),
        (
            ["plan", "ballbar", "--compare-monte-carlo", big],
            ["--compare-monte-carlo", f"at most {values.MAX_COMPARE_RUNS}"],
        ),
        (
            ["plan", "ballbar", "--candidates", "100000", "--radii", "100,150,200,250,300"]
            + ["--hemisphere", "full"],
            ["--candidates", f"at most {values.MAX_CANDIDATE_POSES}"],
        ),
        (["simulate", "ballbar", "--n", big], ["--n", f"at most {values.MAX_POSES}"]),
        (["simulate", "position", "--n", big], ["--n", f"at most {values.MAX_POSES}"]),
        (
            ["calibrate", "ballbar", "{bb}", "--monte-carlo", big],
            ["--monte-carlo", f"at most {values.MAX_MONTE_CARLO_RUNS}"],
        ),
        (["verify", "--samples", big], ["--samples", f"at most {values.MAX_SAMPLES}"]),
        (
            ["reproduce", "--verify-samples", big],
            ["--verify-samples", f"at most {values.MAX_SAMPLES}"],
        ),
        (["circle-test", "--truth", "{params}", "--points", big], ["--points", "at most"]),
        (
            ["errors", "study", "--errors", "all", "--grid", "1000"],
            ["--grid", f"at most {MAX_GRID}"],
        ),
        (["simulate", "ballbar", "--noise-um", "1e12"], ["--noise-um", "at most 10000 µm"]),
        (["plan", "ballbar", "--noise-um", "1e12"], ["--noise-um", "at most 10000 µm"]),
        (["simulate", "ballbar", "--n", "1"], ["--n: 1 poses for 2 bar lengths"]),
        (
            ["simulate", "ballbar", "--radii", ",".join(str(100 + k) for k in range(65))],
            ["--radii", f"at most {values.MAX_BAR_LENGTHS} radii", "'65 radii'"],
        ),
    ]


def _fill(argv, w: Path) -> list[str]:
    shutil.copyfile(CORPUS / "bb_good.csv", w / "bb.csv")
    shutil.copyfile(CORPUS / "params_good.json", w / "p.json")
    out = [
        a.replace("{bb}", str(w / "bb.csv")).replace("{params}", str(w / "p.json")) for a in argv
    ]
    suffix = ".csv" if argv[0] in ("plan", "simulate") else ".json"
    if argv[0] in ("verify",):
        return out
    if argv[0] in ("reproduce", "circle-test", "errors"):
        return [*out, "--out", str(w / "o")]
    return [*out, "--out", str(w / f"o{suffix}")]


@pytest.mark.parametrize("argv, fragments", _cap_cases(), ids=lambda v: " ".join(v[:3]))
def test_every_work_size_option_is_capped(tmp_path, capsys, argv, fragments):
    assert_bad(_fill(argv, tmp_path), capsys, tmp_path, fragments)


def test_monte_carlo_is_refused_on_more_than_100_poses_before_fitting(tmp_path, capsys):
    big = tmp_path / "big.csv"
    n = values.MAX_MONTE_CARLO_POSES + 1
    assert main(["simulate", "ballbar", "--n", str(n), "--out", str(big)]) == 0
    capsys.readouterr()
    argv = ["calibrate", "ballbar", str(big), "--monte-carlo", "10", "--out", str(tmp_path / "f")]
    assert_bad(argv, capsys, tmp_path, ["--monte-carlo", f"at most {n - 1} poses", f"has {n}"])


def _machine_with(w: Path, old: str, new: str) -> Path:
    """The built-in machine file (a corpus copy) with one line changed."""
    text = (
        (CORPUS / "machine_poses_fraction.toml").read_text().replace("poses = 32.5", "poses = 32")
    )
    assert old in text
    path = w / "m.toml"
    path.write_text(text.replace(old, new, 1))
    return path


_SIM = ["simulate", "ballbar"]
_MACHINE_CAPS = {
    "poses-2e6": (
        "poses = 32",
        "poses = 2000000",
        _SIM,
        ["ballbar.poses", "expected an integer <= 1000000, got 2000000"],
    ),
    "poses-1e29": ("poses = 32", "poses = 1e29", _SIM, ["ballbar.poses", "integer"]),
    "poses-below-lengths": (
        "poses = 32",
        "poses = 1",
        _SIM,
        ["ballbar.poses", "at least one pose per bar length (2), got 1"],
    ),
    "plan-poses": (
        "poses = 32",
        "poses = 20000",
        ["plan", "ballbar"],
        ["ballbar.poses", "at most 10000 (give --n)"],
    ),
    "1e4-lengths": (  # 156 times the cap (1e5 took ~0.6 s of TOML parsing, the same check)
        "lengths_mm = [100.0, 150.0]",
        "lengths_mm = [" + ", ".join(f"{100 + k}.0" for k in range(10_000)) + "]",
        _SIM,
        ["ballbar.lengths_mm", "expected 1 to 64 bar lengths > 0 mm, got 10000"],
    ),
    "accuracy": (
        "accuracy_um = 0.5",
        "accuracy_um = 1e5",
        _SIM,
        ["ballbar.accuracy_um", "expected a number <= 10000 um"],
    ),
    "density": (
        "density_kg_m3 = 2700.0",
        "density_kg_m3 = 1e308",
        ["urdf"],
        ["material.density_kg_m3", "expected a number < 100000 kg/m^3, got 1e+308"],
    ),
}


@pytest.mark.parametrize(
    "old, new, argv, fragments", _MACHINE_CAPS.values(), ids=list(_MACHINE_CAPS)
)
def test_machine_file_values_cannot_bypass_the_caps(tmp_path, capsys, old, new, argv, fragments):
    machine = _machine_with(tmp_path, old, new)
    out = ["--out", str(tmp_path / ("o" if argv[0] == "urdf" else "o.csv"))]
    line = assert_bad([*argv, "--machine", str(machine), *out], capsys, tmp_path, fragments)
    assert line.startswith(f"cpm: error: {machine}: ") and len(line) < 300 + len(str(machine))


# ------------------------------------------------------------ messages
@pytest.mark.parametrize(
    "extra, fragments",
    [
        (["--length-scale-mm", "0"], ["--length-scale-mm", "> 0 mm"]),
        (["--n", "5"], ["--n:", "5 poses for 9 parameters"]),
        (["--n", "9"], ["--n:", "at least 10"]),
        (["--margin-mm=-1"], ["--margin-mm"]),
    ],
)
def test_plan_messages_name_the_option(tmp_path, capsys, extra, fragments):
    argv = ["plan", "ballbar", *extra, "--out", str(tmp_path / "p.csv")]
    line = assert_bad(argv, capsys, tmp_path, fragments)
    assert "length_scale_mm" not in line and "candidates_per_sphere" not in line


def test_a_huge_center_value_is_echoed_shortened(tmp_path, capsys):
    center = "1," * 60_000 + "1"
    argv = ["simulate", "ballbar", f"--center={center}", "--out", str(tmp_path / "o.csv")]
    line = assert_bad(argv, capsys, tmp_path, ["--center", "characters)"])
    assert len(line) < 300


def test_an_impossible_truth_names_file_and_key_with_no_numpy_warning(tmp_path, capsys):
    truth = tmp_path / "dq.json"
    shutil.copyfile(CORPUS / "params_dq_huge.json", truth)
    argv = ["simulate", "ballbar", "--truth", str(truth), "--out", str(tmp_path / "o.csv")]
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy RuntimeWarning would fail the run
        assert_bad(argv, capsys, tmp_path, [str(truth), "key 'dq_mm[0]'", "1e+308 mm"])


# ------------------------------------------------------------ plausibility of parameter files
IMPOSSIBLE_FILES = [
    ("params_gamma_89.json", "gamma_deg[1]"),
    ("params_theta_44.json", "theta_deg[1]"),
    ("params_d0_huge.json", "d0_mm[0]"),
    ("params_dq_huge.json", "dq_mm[0]"),
    ("params_plane_parallel.json", "limbs[*].u"),
    ("params_plane_swapped.json", "limbs[0].u"),
]

COMMANDS = {
    "fk": ["fk", "--params", "{p}", "10", "20", "30"],
    "ik": ["ik", "--params", "{p}", "430", "430", "-530"],
    "codegen": ["codegen", "--params", "{p}", "--out", "{w}/c"],
    "simulate": ["simulate", "ballbar", "--truth", "{p}", "--out", "{w}/o.csv"],
    "circle-test": ["circle-test", "--truth", "{p}", "--out", "{w}/d"],
    "circle-controller": ["circle-test", "--truth", "{good}", "--controller", "{p}"]
    + ["--out", "{w}/d"],
    "export": ["export", "--params", "{p}", "--format", "mjcf", "--out", "{w}/r.xml"],
    "campaign-program": ["campaign", "program", "--poses", "{w}/poses.csv", "--params", "{p}"]
    + ["--out", "{w}/c.ngc"],
}


def _argv(template, w: Path, params: Path) -> list[str]:
    shutil.copyfile(CORPUS / "params_good.json", w / "good.json")
    return [a.format(p=params, w=w, good=w / "good.json") for a in template]


@pytest.mark.parametrize("command", sorted(COMMANDS))
@pytest.mark.parametrize("name, key", IMPOSSIBLE_FILES, ids=[f[0] for f in IMPOSSIBLE_FILES])
def test_impossible_parameters_are_refused_everywhere(tmp_path, capsys, command, name, key):
    params = tmp_path / name
    shutil.copyfile(CORPUS / name, params)
    argv = _argv(COMMANDS[command], tmp_path, params)
    line = assert_bad(argv, capsys, tmp_path, [str(params)])
    if not (command == "simulate" and name.startswith("params_plane")):  # needs a reduced truth
        assert f"key '{key}'" in line and "--allow-implausible" in line, line


def test_implausible_parameters_are_warned_about_on_stderr(tmp_path, capsys):
    params = tmp_path / "g.json"
    shutil.copyfile(CORPUS / "params_gamma_2_5.json", params)
    code = main(["fk", "--params", str(params), "10", "20", "30"])
    captured = capsys.readouterr()
    assert code == 0
    assert json.loads(captured.out)["p_mm"]  # the result is still given
    assert captured.err.startswith(f"cpm: warning: {params}: key 'gamma_deg[1]': 2.5 deg")


def test_the_override_turns_a_refusal_into_a_warning_and_a_report_flag(tmp_path, capsys):
    params = tmp_path / "t.json"
    shutil.copyfile(CORPUS / "params_theta_44.json", params)
    out = tmp_path / "d"
    argv = ["circle-test", "--truth", str(params), "--out", str(out), "--allow-implausible"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert f"cpm: warning: {params}: key 'theta_deg[1]': 44.9 deg" in err
    flags = json.loads((out / "metrics.json").read_text())["flags"]
    assert any("theta_deg[1]" in f and "impossible" in f for f in flags), flags


@pytest.mark.parametrize(
    "readings, fragment, code",
    [
        (["1e308", "0", "0"], "D1: 1e+308 mm", 2),
        (["500", "0", "0"], "cpm: warning: D1: 500 mm, outside the stroke [0, 400] mm", 0),
        (["0", "0", "-40"], "cpm: warning: D3: -40 mm, outside the stroke [0, 300] mm", 0),
    ],
)
def test_fk_readings_far_outside_the_strokes(tmp_path, capsys, readings, fragment, code):
    shutil.copyfile(CORPUS / "params_good.json", tmp_path / "p.json")
    got = main(["fk", "--params", str(tmp_path / "p.json"), *readings])
    captured = capsys.readouterr()
    assert got == code and fragment in captured.err, captured.err
    assert len(captured.err.strip().splitlines()) == 1


def test_readings_within_the_strokes_are_not_flagged():
    assert plaus.readings_findings([0.0, 400.0, 300.0], strokes_mm=STROKES_MM) == []
    assert (
        plaus.readings_findings([-39.0, 439.0, 329.0], strokes_mm=STROKES_MM) == []
    )  # within the 10 % margin


def test_the_normals_limit_is_the_angle_limit():
    """Two unit rows at 90° − α have σ_min = √(1 − sin α): just inside the 10° limit is
    not "nearly parallel", just outside is."""
    for alpha_deg, parallel in ((9.9, False), (10.1, True)):
        # limb 2's axis tilted towards X by 90° - alpha from X: alpha from being parallel
        a = math.radians(90.0 - alpha_deg)
        normals = np.array([[1.0, 0.0, 0.0], [math.cos(a), math.sin(a), 0.0], [0.0, 0.0, 1.0]])
        sigma = np.linalg.svd(normals, compute_uv=False)[-1]
        assert sigma == pytest.approx(math.sqrt(1 - math.sin(math.radians(alpha_deg))))
        found = [f.key for f in plaus._normal_findings(normals)]
        assert ("limbs[*].u" in found) == parallel, found


# ------------------------------------------------------------ fit results: units, columns, pivot
@pytest.fixture(scope="module")
def position_campaign(tmp_path_factory):
    w = tmp_path_factory.mktemp("pos")
    assert main(["simulate", "position", "--n", "50", "--out", str(w / "pos.csv")]) == 0
    rows = [r for r in csv.reader((w / "pos.csv").open()) if r and not r[0].startswith("#")]
    return rows[0], [[float(x) for x in r] for r in rows[1:]]


def _write(path: Path, header, rows) -> Path:
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(repr, r)) + "\n" for r in rows))
    return path


@pytest.mark.parametrize(
    "convert, fragment",
    [
        (lambda r: r[:3] + [v / 25.4 for v in r[3:]], "(x_mm, y_mm, z_mm) look like inches"),
        (lambda r: [v / 25.4 for v in r[:3]] + r[3:], "(d1_mm, d2_mm, d3_mm) look like inches"),
        (lambda r: [v / 1000 for v in r[:3]] + r[3:], "(d1_mm, d2_mm, d3_mm) look like metres"),
        (lambda r: r[:3] + [r[4], r[3], r[5]], "limb 1's axis is along Y, expected X"),
    ],
    ids=["positions-inches", "readings-inches", "readings-metres", "x-y-swapped"],
)  # fmt: skip
def test_position_campaigns_in_wrong_units_are_refused(
    tmp_path, capsys, position_campaign, convert, fragment
):
    header, rows = position_campaign
    meas = _write(tmp_path / "bad.csv", header, [convert(r) for r in rows])
    argv = ["calibrate", "position", str(meas), "--out", str(tmp_path / "fit.json")]
    assert_bad(argv, capsys, tmp_path, [str(meas), fragment, "--allow-implausible"])


def test_a_position_campaign_with_z_negated_is_refused_as_a_reversed_axis(
    tmp_path, capsys, position_campaign
):
    """z negated: the fit gives limb 3 the normal (0, 0, -1), +d3 moving the platform down."""
    header, rows = position_campaign
    meas = _write(tmp_path / "neg.csv", header, [r[:5] + [-r[5]] for r in rows])
    out = tmp_path / "fit.json"
    argv = ["calibrate", "position", str(meas), "--out", str(out)]
    fragments = [str(meas), "key 'limbs[2].u'", "points against its actuator", "--allow-impl"]
    assert_bad(argv, capsys, tmp_path, fragments)
    assert main([*argv, "--allow-implausible"]) == 0
    assert "limbs[2].u" in capsys.readouterr().err
    assert json.loads(out.read_text())["limbs"][2]["u"][2] == pytest.approx(-1.0, abs=1e-4)


@pytest.mark.parametrize(
    "argv",
    [
        ["fk", "--params", "{in}", "10", "20", "30"],
        ["ik", "--params", "{in}", "300", "300", "-500"],
        ["codegen", "--params", "{in}", "--out", "{out}/c"],
        ["codegen", "--target", "linuxcnc", "--params", "{in}", "--out", "{out}/k"],
    ],
    ids=["fk", "ik", "codegen-c", "codegen-linuxcnc"],
)
def test_a_parameter_file_with_a_reversed_axis_is_refused(tmp_path, capsys, argv):
    params = tmp_path / "rev.json"
    shutil.copyfile(CORPUS / "params_plane_reversed_z.json", params)
    filled = [a.replace("{in}", str(params)).replace("{out}", str(tmp_path)) for a in argv]
    assert_bad(filled, capsys, tmp_path, [str(params), "limbs[2].u", "points against"])
    assert main([*filled, "--allow-implausible"]) == 0
    assert "limbs[2].u" in capsys.readouterr().err


def test_reversal_is_measured_against_the_actuator_direction():
    """u_i2 · u_i1 < 0 is refused, whatever u_i1 is; 80 deg away but on its side is not a
    reversal (it is the angle check's)."""
    tilted = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    axes = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])
    keys = [f.key for f in plaus._normal_findings(tilted, axes) if "against" in f.message]
    assert keys == ["limbs[2].u"]
    assert not [f for f in plaus._normal_findings(tilted) if "against" in f.message]


def test_a_position_campaign_in_mm_passes(tmp_path, capsys, position_campaign):
    header, rows = position_campaign
    meas = _write(tmp_path / "ok.csv", header, rows)
    assert main(["calibrate", "position", str(meas), "--out", str(tmp_path / "fit.json")]) == 0
    assert "cpm: warning" not in capsys.readouterr().err


@pytest.fixture(scope="module")
def ballbar_campaign(tmp_path_factory):
    w = tmp_path_factory.mktemp("bb")
    assert main(["simulate", "ballbar", "--out", str(w / "bb.csv")]) == 0
    return w / "bb.csv"


def test_a_ball_bar_centre_far_from_the_pivot_is_refused(tmp_path, capsys, ballbar_campaign):
    argv = ["calibrate", "ballbar", str(ballbar_campaign), "--center=0,0,0"]
    argv += ["--out", str(tmp_path / "fit.json")]
    assert_bad(argv, capsys, tmp_path, ["--center:", "fitted pivot is", "not the pivot"])


def test_a_ball_bar_centre_20_mm_off_is_flagged(tmp_path, capsys, ballbar_campaign):
    """The simulated pivot is where the nominal controller puts 430,430,-530 (the set-up
    procedure): a --center 20 mm lower gives a fitted |δq| ≈ 20 mm, above the 10 mm flag."""
    fit = tmp_path / "fit.json"
    argv = ["calibrate", "ballbar", str(ballbar_campaign), "--center=430,430,-550"]
    code = main([*argv, "--out", str(fit)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    located = setup_truth(
        default_truth(), controller=None, center_mm=BALL_CENTER_MM
    ).dq_mm  # the simulated ball relative to q̄
    expected = float(np.linalg.norm(located + np.array([0.0, 0.0, 20.0])))
    assert f"cpm: warning: --center: the fitted pivot is {expected:.2f} mm" in captured.err
    report = json.loads(fit.read_text())["report"]
    assert any(f.startswith("--center: the fitted pivot") for f in report["flags"])
    assert np.linalg.norm(json.loads(fit.read_text())["dq_mm"]) == pytest.approx(expected, abs=0.01)


def test_implausible_truth_shows_in_the_calibration_report(tmp_path, capsys):
    truth = tmp_path / "t.json"
    shutil.copyfile(CORPUS / "params_gamma_2_5.json", truth)
    meas = tmp_path / "bb.csv"
    assert main(["simulate", "ballbar", "--truth", str(truth), "--out", str(meas)]) == 0
    assert "gamma_deg[1]" in capsys.readouterr().err  # warned when simulating
    fit = tmp_path / "fit.json"
    assert main(["calibrate", "ballbar", str(meas), "--out", str(fit)]) == 0
    err = capsys.readouterr().err
    # γ2 = 2.5° shows as γ2 or, with the reading-scale model, as k2 = cos 2.5° (-952 ppm)
    assert re.search(rf"cpm: warning: {re.escape(str(meas))}: key '(gamma_deg|scale)\[1\]'", err)
    flags = json.loads(fit.read_text())["report"]["flags"]
    assert any(("gamma_deg[1]" in f or "scale[1]" in f) and "implausible" in f for f in flags)


def test_the_scale_limits_are_the_angle_limits():
    """A reading scale k acts as cos γ: k = cos 9.9° is only implausible, cos 10.1°
    impossible; k = cos 0.9° passes."""
    found = {
        a: plaus._scale_findings([1.0, math.cos(math.radians(a)), 1.0]) for a in (0.9, 9.9, 10.1)
    }
    assert found[0.9] == []
    assert [(f.key, f.impossible) for f in found[9.9]] == [("scale[1]", False)]
    assert [(f.key, f.impossible) for f in found[10.1]] == [("scale[1]", True)]


def test_the_grid_of_a_compliance_study_is_capped_before_any_work(tmp_path, capsys):
    """A [stiffness] table makes each grid pose a compliant equilibrium (~0.13 s each):
    its --grid cap is MAX_COMPLIANCE_GRID, refused with the file named before any work."""
    from cpm_cli.errors import MAX_COMPLIANCE_GRID
    from cpm_model.joint_errors.model import example_error_model_path

    model = tmp_path / "m.toml"
    shutil.copyfile(example_error_model_path("parallelism_compliant"), model)
    argv = ["errors", "study", "--errors", str(model), "--out", str(tmp_path / "o")]
    grid = str(MAX_COMPLIANCE_GRID + 1)
    assert_bad(
        [*argv, "--grid", grid],
        capsys,
        tmp_path,
        ["--grid", f"{grid} readings per axis", str(model), f"at most {MAX_COMPLIANCE_GRID}"],
    )


def test_monte_carlo_runs_times_poses_are_capped_before_fitting(tmp_path, capsys):
    """The Monte Carlo's work is runs × poses: beyond MAX_MONTE_CARLO_POSE_RUNS it is
    refused with the option, the file and the largest run count for this campaign."""
    bb = tmp_path / "bb.csv"
    shutil.copyfile(CORPUS / "bb_good.csv", bb)
    poses = sum(1 for line in bb.read_text().splitlines() if line[:1].isdigit())
    runs = values.MAX_MONTE_CARLO_POSE_RUNS // poses
    argv = ["calibrate", "ballbar", str(bb), "--out", str(tmp_path / "fit.json")]
    assert_bad(
        [*argv, "--monte-carlo", str(runs + 1)],
        capsys,
        tmp_path,
        ["--monte-carlo", str(bb), f"{poses} poses", f"at most {runs} runs on this campaign"],
    )
