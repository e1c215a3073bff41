"""The command line of a real campaign: set-up, the bar's range, the error budget, the
centring of a circular test and the frames of the outputs.

Ground truths: the paper's equations written out with numpy (tests.helpers), the
first-order centring term −e·u of a pivot offset e, and the linearised σ of a fit.
"""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from calibration.campaigns.measurements import read_ballbar_csv, read_position_csv
from calibration.reports.fit_report import format_summary
from cpm_cli.main import main
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from cpm_model.machines.param_files import save_params
from tests.helpers import BUILTIN, eta_of, paper_bar_lengths, paper_normals

RANGE_MM = 1.0  # the default bar's range about each nominal length
NOMINAL_MM = np.array([100.0, 150.0])


def _paper_forward_mm(params: ReducedParams, d_mm) -> np.ndarray:
    """p(d) of the reduced model from the paper's equations (numpy, no library code)."""
    eta = eta_of(params)
    normals = paper_normals(eta[4], eta[5], eta[2])
    rhs = (np.atleast_2d(d_mm) + np.asarray(params.d0_mm)) * np.cos(eta[[0, 1, 3]])
    return np.linalg.solve(normals, rhs.T).T


def _deviation_mm(length_mm) -> np.ndarray:
    length = np.asarray(length_mm)
    nearest = NOMINAL_MM[np.argmin(np.abs(length[:, None] - NOMINAL_MM[None, :]), axis=1)]
    return length - nearest


def _error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


# --------------------------------------------------------------------------- simulate
def test_default_campaign_locates_the_pivot_and_stays_in_range(tmp_path, capsys):
    out = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--out", str(out)]) == 0
    assert "--pivot setup" in capsys.readouterr().out
    meas = read_ballbar_csv(out, machine=BUILTIN)
    assert np.max(np.abs(_deviation_mm(meas.length_mm))) < RANGE_MM
    # the ball sits where the true machine is when the nominal controller is at q̄
    truth = default_truth()
    pivot = _paper_forward_mm(truth, np.array(BALL_CENTER_MM) - np.array(D0_MM))[0]
    expected = paper_bar_lengths(
        np.r_[eta_of(truth)[:6], 0.0, 0.0, 0.0], meas.d_mm, center_mm=pivot
    )
    assert np.max(np.abs(meas.length_mm - expected)) <= 0.5e-3 + 1e-9  # ±0.5 µm noise


def test_centring_error_moves_the_located_ball(tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main(["simulate", "ballbar", "--noise-um", "0", "--out", str(a)]) == 0
    argv = ["simulate", "ballbar", "--noise-um", "0", "--centring-error-um=-20,0,0"]
    assert main([*argv, "--out", str(b)]) == 0
    ma, mb = read_ballbar_csv(a, machine=BUILTIN), read_ballbar_csv(b, machine=BUILTIN)
    truth = default_truth()
    pivot = _paper_forward_mm(truth, np.array(BALL_CENTER_MM) - np.array(D0_MM))[0]
    p = _paper_forward_mm(truth, ma.d_mm)
    moved = np.linalg.norm(p - (pivot + [-0.020, 0.0, 0.0]), axis=1)
    np.testing.assert_allclose(mb.length_mm, moved, atol=1e-9)
    assert not np.allclose(ma.length_mm, mb.length_mm, atol=1e-3)


def test_paper_pivot_is_refused_by_the_range_unless_widened(tmp_path, capsys):
    out = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--pivot", "paper", "--out", str(out)]) == 2
    line = _error_line(capsys)
    assert "row 3" in line and "range" in line and "21 of 32" in line
    assert not out.exists()
    argv = ["simulate", "ballbar", "--pivot", "paper", "--widen-range-mm", "2"]
    assert main([*argv, "--out", str(out)]) == 0
    meas = read_ballbar_csv(out, machine=BUILTIN)
    assert np.sum(np.abs(_deviation_mm(meas.length_mm)) > RANGE_MM) == 21


def test_budget_file_round_trip_and_budget_campaign(tmp_path, capsys):
    budget = tmp_path / "budget.toml"
    assert main(["simulate", "budget", "--out", str(budget)]) == 0
    text = budget.read_text()
    assert "backlash_um = [2.0, 2.0, 2.0]" in text and "noise_um = 0.5" in text
    out = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--error-budget", str(budget), "--out", str(out)]) == 0
    assert "error budget" in capsys.readouterr().out
    assert (
        np.max(np.abs(_deviation_mm(read_ballbar_csv(out, machine=BUILTIN).length_mm))) < RANGE_MM
    )
    argv = ["simulate", "ballbar", "--error-budget", str(budget), "--noise-um", "1"]
    assert main([*argv, "--out", str(tmp_path / "n.csv")]) == 2
    assert "noise" in _error_line(capsys)


# --------------------------------------------------------------------------- calibrate
def test_out_of_range_row_refused_with_its_number_and_accepted_when_widened(tmp_path, capsys):
    good = tmp_path / "m.csv"
    assert main(["simulate", "ballbar", "--out", str(good)]) == 0
    rows = good.read_text().splitlines()
    cells = rows[5].split(",")  # data row 5
    cells[3] = repr(float(cells[3]) + 1.5)
    rows[5] = ",".join(cells)
    bad = tmp_path / "bad.csv"
    bad.write_text("\n".join(rows) + "\n")
    fit = tmp_path / "fit.json"
    capsys.readouterr()
    assert main(["calibrate", "ballbar", str(bad), "--out", str(fit)]) == 2
    line = _error_line(capsys)
    assert str(bad) in line and "row 5" in line and "range" in line
    assert not fit.exists()
    argv = ["calibrate", "ballbar", str(bad), "--out", str(fit), "--widen-range-mm", "1"]
    assert main(argv) == 0
    assert fit.exists()


@pytest.fixture(scope="module")
def zero_budget_fit(tmp_path_factory):
    """A campaign of a machine with clear γ (no bound active) calibrated with a zero budget."""
    work = tmp_path_factory.mktemp("budget")
    truth = ReducedParams.from_beta(np.radians([0.3, 0.4, 0.113, 0.5, -0.061, 0.133]), D0_MM)
    save_params(truth, work / "truth.json")
    (work / "zero.toml").write_text("noise_um = 0.5\n")
    meas, fit = work / "m.csv", work / "fit.json"
    assert (
        main(["simulate", "ballbar", "--truth", str(work / "truth.json"), "--out", str(meas)]) == 0
    )
    argv = ["calibrate", "ballbar", str(meas), "--out", str(fit), "--monte-carlo", "400"]
    assert main([*argv, "--error-budget", str(work / "zero.toml"), "--seed", "2"]) == 0
    return json.loads(fit.read_text())["report"]


def test_error_budget_monte_carlo_reports_every_parameter(zero_budget_fit, capsys):
    section = zero_budget_fit["error_budget_monte_carlo"]
    names = zero_budget_fit["fit_variables"]["names"]
    listed = [row["parameter"] for row in section["parameters"]]
    # one row a fitted parameter; θ and δq by the fit's names (the per-axis parameters
    # are named by the Monte Carlo's own parameterisation)
    assert len(listed) == len(names)
    theta_dq = ("theta", "dq")
    assert [n for n in listed if n.startswith(theta_dq)] == [
        n for n in names if n.startswith(theta_dq)
    ]
    for row in section["parameters"]:
        for key in ("bias", "std", "rms_error", "sigma_instrument", "sigma_residual", "unit"):
            assert key in row
        assert row["rms_error"] == pytest.approx(
            np.sqrt(row["bias"] ** 2 + row["std"] ** 2 * 399 / 400), rel=1e-9
        )
    assert section["n_runs"] == 400 and section["n_failed"] == 0
    assert section["circle_after_max_abs_radial_error_um_mean"] > 0.0
    mc = zero_budget_fit["monte_carlo"]
    assert len(mc["bias_bounded"]) == len(mc["rms_error_bounded"]) == len(names)


def test_zero_budget_equals_the_instrument_only_figures(zero_budget_fit):
    section = zero_budget_fit["error_budget_monte_carlo"]
    rows = section["parameters"]
    std = np.array([r["std"] for r in rows])
    bias = np.array([r["bias"] for r in rows])
    sigma_instrument = np.array([r["sigma_instrument"] for r in rows])
    # the spread of 400 refits equals the linearised instrument-only σ (±0.5 µm uniform,
    # σ = 0.5/√3 µm) within the Monte Carlo tolerance (std error of a std ~ 1/√800 = 3.5 %)
    np.testing.assert_allclose(std / sigma_instrument, 1.0, atol=0.15)
    assert np.all(np.abs(bias) < 4.0 * std / np.sqrt(400) + 0.05 * sigma_instrument)
    # instrument-only σ = the fit's linearised σ rescaled from its residual to 0.5/√3 µm
    fv = zero_budget_fit["fit_variables"]
    ratio = (0.5 / np.sqrt(3.0)) / zero_budget_fit["residuals"]["sigma_um"]
    factors = {"theta": np.degrees(1.0), "dq": 1e3}  # θ, δq: the same in every layout
    by_name = {row["parameter"]: row for row in rows}
    checked = 0
    for name, sd in zip(fv["names"], fv["sigma"], strict=True):
        factor = next((f for prefix, f in factors.items() if name.startswith(prefix)), None)
        if factor is not None:
            assert by_name[name]["sigma_instrument"] == pytest.approx(sd * ratio * factor, rel=0.05)
            checked += 1
    assert checked == 6


def test_pure_noise_intervals_cover_95_percent_within_binomial_limits(zero_budget_fit):
    coverage = zero_budget_fit["uncertainty"]["coverage_95"]
    n = coverage["n_runs"]
    assert n == 400
    # instrument noise only: each parameter's coverage is a binomial fraction of n
    # campaigns about 0.95; 3.5 sd: about 1 false alarm in 2000 per parameter
    tolerance = 3.5 * math.sqrt(0.95 * 0.05 / n)
    for row in coverage["parameters"]:
        assert abs(row["coverage"] - 0.95) <= tolerance, row
    rows = zero_budget_fit["uncertainty"]["parameters"]
    assert {row["unit"] for row in rows} == {"ppm", "deg", "um"}
    assert all(f"U95_{row['unit']}" in row for row in rows)
    text = format_summary(zero_budget_fit)
    assert "uncertainty budget" in text and "coverage of the 95 % intervals over 400" in text


# --------------------------------------------------------------------------- circle test
def _nominal_file(tmp_path):
    nominal = ReducedParams.from_beta(np.zeros(6), D0_MM)
    return str(save_params(nominal, tmp_path / "nominal.json"))


def _trace(folder):
    with (folder / "trace.csv").open() as fh:
        comment = fh.readline()
        rows = list(csv.DictReader(fh))
    return comment, rows


@pytest.mark.parametrize("truth_kind", ["nominal", "paper"])
def test_pivot_offset_contribution_is_the_first_order_value(tmp_path, capsys, truth_kind):
    truth = _nominal_file(tmp_path)
    if truth_kind == "paper":
        truth = str(save_params(default_truth(), tmp_path / "truth.json"))
    e_um = np.array([30.0, -40.0, 0.0])
    centred, placed = tmp_path / "c", tmp_path / "p"
    base = ["circle-test", "--truth", truth, "--points", "72"]
    assert main([*base, "--out", str(centred)]) == 0
    assert main([*base, "--pivot-offset-um", "30,-40,0", "--out", str(placed)]) == 0
    assert "centring: pivot offset (30.0, -40.0) um" in capsys.readouterr().out
    _, rows_c = _trace(centred)
    comment, rows_p = _trace(placed)
    assert comment.startswith("# frame: base")
    phi = np.radians([float(r["angle_deg"]) for r in rows_p])
    change = np.array([float(p["radial_error_um"]) - float(c["radial_error_um"])
                       for p, c in zip(rows_p, rows_c, strict=True)])  # fmt: skip
    first_order = -(e_um[0] * np.cos(phi) + e_um[1] * np.sin(phi))
    # second order |e|²/(2R) = 0.008 µm; the path's tilt and ellipse ~ 1e-3 of |e|
    np.testing.assert_allclose(change, first_order, atol=0.1)
    metrics = json.loads((placed / "metrics.json").read_text())
    centring = metrics["centring"]
    assert centring["centring_contribution_max_abs_um"] == pytest.approx(50.0, abs=0.1)
    assert centring["centring_contribution_ptp_um"] == pytest.approx(100.0, abs=0.2)
    np.testing.assert_allclose(centring["in_plane_offset_um"], e_um[:2], atol=1e-6)
    centred_metrics = json.loads((centred / "metrics.json").read_text())
    iso_centred = np.array(centred_metrics["centring"]["iso_centre_pivot_offset_um"])
    # ISO 230-4's least-squares centre sees e through the path's affine distortion A:
    # |e| ‖A − I‖ ≈ 50 µm x 2e-3 (θz = 0.113°) = 0.1 µm for the paper's truth, 0 nominal
    np.testing.assert_allclose(
        np.array(centring["iso_centre_pivot_offset_um"]) - iso_centred, e_um[:2], atol=0.15
    )
    assert centring["max_abs_radial_error_centred_um"] == pytest.approx(
        centred_metrics["max_abs_radial_error_um"], abs=1e-9
    )
    assert metrics["frames"]["commanded"] == "base"


def test_pivot_fixed_needs_its_position(tmp_path, capsys):
    argv = ["circle-test", "--truth", _nominal_file(tmp_path), "--pivot", "fixed"]
    assert main([*argv, "--out", str(tmp_path / "c")]) == 2
    assert "--pivot-at-mm" in _error_line(capsys)
    at = ["--pivot-at-mm", "430.01,430,-530", "--points", "72", "--out", str(tmp_path / "c")]
    assert main([*argv, *at]) == 0
    centring = json.loads((tmp_path / "c" / "metrics.json").read_text())["centring"]
    np.testing.assert_allclose(centring["in_plane_offset_um"], [10.0, 0.0], atol=1e-6)


@pytest.mark.parametrize(
    ("pivot", "fragment"),
    [(["--pivot", "fixed"], "--pivot-at-mm X,Y,Z"), (["--pivot-at-mm", "1,2,3"], "fixed only")],
)
def test_reproduce_refuses_a_pivot_position_it_misses_or_would_ignore(
    tmp_path, capsys, pivot, fragment
):
    out = tmp_path / "r"
    assert main(["reproduce", *pivot, "--out", str(out)]) == 2
    assert fragment in _error_line(capsys)
    assert not out.exists()


# --------------------------------------------------------------------------- frames
def test_fk_and_ik_print_the_frame_of_the_parameter_file(tmp_path, capsys):
    reduced = save_params(default_truth(), tmp_path / "r.json")
    normals = np.eye(3)
    plane = save_params(PlaneParams(normals, np.zeros(3), np.zeros(3), D0_MM), tmp_path / "p.json")
    for path, frame in ((reduced, "reduced"), (plane, "base")):
        assert main(["fk", "--params", str(path), "100", "150", "200"]) == 0
        fk = json.loads(capsys.readouterr().out)
        assert fk["frame"] == frame
        assert main(["ik", "--params", str(path), *map(repr, fk["p_mm"])]) == 0
        ik = json.loads(capsys.readouterr().out)
        assert ik["frame"] == frame
        np.testing.assert_allclose(ik["d_mm"], [100.0, 150.0, 200.0], atol=1e-9)
    expected = _paper_forward_mm(default_truth(), [100.0, 150.0, 200.0])[0]
    assert main(["fk", "--params", str(reduced), "100", "150", "200"]) == 0
    np.testing.assert_allclose(json.loads(capsys.readouterr().out)["p_mm"], expected, atol=1e-9)


def test_position_csv_names_its_frame_and_reads_back_with_or_without_it(tmp_path):
    out = tmp_path / "p.csv"
    assert main(["simulate", "position", "--n", "8", "--noise-um", "0", "--out", str(out)]) == 0
    text = out.read_text()
    assert text.startswith("# frame: reduced")  # the default truth is a reduced file
    new = read_position_csv(out, machine=BUILTIN)
    old = tmp_path / "old.csv"
    old.write_text(text.split("\n", 1)[1])  # the same file without the comment
    back = read_position_csv(old, machine=BUILTIN)
    np.testing.assert_array_equal(new.p_mm, back.p_mm)
    np.testing.assert_allclose(new.p_mm, _paper_forward_mm(default_truth(), new.d_mm), atol=1e-9)
