"""Campaigns with time and temperature: compensation to 20 °C and the fitted α, against
simulated machines whose scales and bar expand with known α.

Ground truth, written here from the physics and sharing no code with
``calibration.campaigns.thermal``: a scale at T counts pitches of length P₂₀ (1 + α (T − 20)),
so a commanded reading d (counts of pitches at 20 °C) is the true displacement
D = d (1 + α (T − 20)) from the scale's datum; a bar
body at T_b shows the distance L between the balls as L / (1 + α_b (T_b − 20)). The
true lengths come from the paper's equations in numpy (``tests.helpers``) on a truth
with per-axis scale k (rows u_i2ᵀ p = k_i (d_i + d̄0_i) cos γ_i) and uniform ±0.5 µm
noise. Tolerances are 4 σ from that noise and the fit's Jacobian.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.ballbar_fits.lsq import LinearBallbarModel
from calibration.ballbar_fits.thermal_fit import fit_ballbar_alpha, fit_position_alpha
from calibration.campaigns.columns import temperature_findings
from calibration.campaigns.measurements import (
    BallbarMeasurements,
    PositionMeasurements,
    ballbar_csv_text,
    read_ballbar_csv,
    read_position_csv,
    write_ballbar_csv,
    write_position_csv,
)
from calibration.campaigns.simulation import ballbar_pattern, simulate_ballbar
from calibration.campaigns.thermal import TemperatureRamp, compensate_ballbar, compensate_campaign
from calibration.plans.pose_order import repeat_drift
from calibration.reports.thermal_report import compensated_drift, thermal_flags, thermal_section
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.builtin import BALL_CENTER_MM, default_truth
from cpm_model.machines.machine_file import BallbarSpec, ThermalSpec
from tests.helpers import BUILTIN, eta_of, paper_bar_lengths, random_plane

NOISE_UM = 0.5
SIGMA_MM = NOISE_UM / math.sqrt(3.0) * 1e-3  # uniform ±0.5 µm
K_PPM = np.array([30.0, -20.0, 10.0])
ALPHA = np.array([11.5, 10.5, 12.0])  # the truth's scales [ppm/K]
BAR_ALPHA = 11.5
FIT = {"layout": SCALE_LAYOUT, "solver": "gauss-newton"}

THERMAL = ThermalSpec(scale_alpha_ppm_per_K=tuple(ALPHA), source="the simulated truth")
MACHINE = dataclasses.replace(
    BUILTIN,
    thermal=THERMAL,
    ballbar=dataclasses.replace(
        BUILTIN.ballbar, bar_alpha_ppm_per_K=BAR_ALPHA, bar_alpha_source="the simulated bar"
    ),
)


def _truth():
    return dataclasses.replace(default_truth(), scale=1 + K_PPM * 1e-6)


def _campaign(span_K: float, seed: int = 3, n: int = 32, order="random", repeats=0):
    """(raw campaign, the same poses' true lengths and displacements): a pattern in the
    given order, axis temperatures ramping by span_K (a little differently per axis),
    the bar warming by half as much."""
    truth = _truth()
    pattern = ballbar_pattern(
        BUILTIN, BALL_CENTER_MM, n=n, d0_mm=truth.d0_mm, order=order, repeats=repeats, seed=1
    )
    reading = pattern.d_mm  # the commanded readings (counts x pitch at 20 °C) [mm]
    ramp = np.linspace(0.0, 1.0, reading.shape[0])
    temps = 20.5 + span_K * np.column_stack([ramp, ramp**1.2, ramp**0.8])
    bar_temp = 20.3 + 0.5 * span_K * ramp
    pitch = 1.0 + ALPHA * 1e-6 * (temps - 20.0)  # warm pitch / pitch at 20 °C
    D = reading * pitch  # the true displacements from the scales' datum [mm]
    k = truth.scale
    exact = paper_bar_lengths(eta_of(truth), D * k, BALL_CENTER_MM, truth.d0_mm * k)
    rng = np.random.default_rng(seed)
    L = exact + rng.uniform(-NOISE_UM, NOISE_UM, exact.shape) * 1e-3
    raw = BallbarMeasurements(
        d_mm=reading,
        length_mm=L / (1.0 + BAR_ALPHA * 1e-6 * (bar_temp - 20.0)),
        t_s=np.arange(D.shape[0]) * 60.0,
        axis_temp_C=temps,
        bar_temp_C=bar_temp,
    )
    return raw, BallbarMeasurements(d_mm=D, length_mm=L)


def _tolerance_ppm(jacobian, slots) -> np.ndarray:
    """4 σ [ppm] of the scale slots from the instrument noise and the Jacobian."""
    cov = np.linalg.inv(jacobian.T @ jacobian) * SIGMA_MM**2
    return 4.0 * np.sqrt(np.diag(cov)[list(slots)]) * 1e6


def test_a_warm_scale_reads_short_and_compensation_restores_the_displacement():
    raw, at20 = _campaign(span_K=5.0)
    assert np.all(raw.d_mm[1:] < at20.d_mm[1:])  # warmer than 20 °C: fewer pitches
    comp, info = compensate_campaign(raw, MACHINE)
    np.testing.assert_allclose(comp.d_mm, at20.d_mm, rtol=0, atol=1e-10)
    np.testing.assert_allclose(comp.length_mm, at20.length_mm, rtol=0, atol=1e-10)
    assert info.applied and info.notes == ()
    np.testing.assert_array_equal(comp.axis_temp_C, raw.axis_temp_C)


def test_the_compensated_fit_recovers_the_scales_at_20C_and_the_raw_one_does_not():
    raw, _ = _campaign(span_K=5.0)
    comp, _ = compensate_campaign(raw, MACHINE)
    fit = fit_ballbar(comp, BALL_CENTER_MM, _truth().d0_mm, **FIT)
    tol = _tolerance_ppm(fit.jacobian, fit.layout.axis_slots)
    err = (fit.params.scale - 1) * 1e6 - K_PPM
    assert np.all(np.abs(err) < tol), (err, tol)
    raw_fit = fit_ballbar(raw, BALL_CENTER_MM, _truth().d0_mm, **FIT)
    raw_err = (raw_fit.params.scale - 1) * 1e6 - K_PPM
    assert np.max(np.abs(raw_err) / tol) > 2.0  # 5 K of expansion is not noise


def test_alpha_is_recovered_from_a_5K_span_within_4_sigma():
    raw, _ = _campaign(span_K=5.0)
    af = fit_ballbar_alpha(
        raw, BALL_CENTER_MM, _truth().d0_mm, bar_alpha_ppm_per_K=BAR_ALPHA, **FIT
    )
    J = af.jacobian
    cov = np.linalg.inv(J.T @ J) * SIGMA_MM**2
    sd = np.sqrt(np.diag(cov))
    assert np.all(np.abs(af.alpha_ppm_per_K - ALPHA) < 4 * sd[-3:])
    assert np.all(af.identified) and np.all(af.sigma_ppm_per_K < 1.0)
    k_err = (af.fit.params.scale - 1) * 1e6 - K_PPM
    assert np.all(np.abs(k_err) < 4 * sd[list(af.fit.layout.axis_slots)] * 1e6)
    assert np.all(np.abs(af.corr_alpha_k) <= 1.0)


def test_a_0_1K_span_does_not_identify_alpha_and_the_report_flags_it():
    raw, _ = _campaign(span_K=0.1)
    af = fit_ballbar_alpha(
        raw, BALL_CENTER_MM, _truth().d0_mm, bar_alpha_ppm_per_K=BAR_ALPHA, **FIT
    )
    assert not np.any(af.identified)
    assert np.all(af.sigma_ppm_per_K > 5.0)
    _, comp = compensate_campaign(raw, MACHINE)
    flags = thermal_flags(thermal_section(raw, comp, af))
    assert len(flags) == 3 and all("not identified" in f and "0.1 K" in f for f in flags)


def test_alpha_jacobian_matches_finite_differences_of_the_residuals_in_alpha():
    raw, _ = _campaign(span_K=5.0)
    d0 = _truth().d0_mm
    af = fit_ballbar_alpha(raw, BALL_CENTER_MM, d0, bar_alpha_ppm_per_K=BAR_ALPHA, **FIT)
    x, alpha = af.fit.x, af.alpha_ppm_per_K
    model = LinearBallbarModel(x, BALL_CENTER_MM, d0, SCALE_LAYOUT)
    for i in range(3):
        step = np.zeros(3)
        step[i] = 0.01  # ppm/K
        h = [
            model.residuals_mm(m.d_mm, m.length_mm)
            for m in (compensate_ballbar(raw, alpha + s, BAR_ALPHA) for s in (step, -step))
        ]
        fd = (h[0] - h[1]) / 0.02
        np.testing.assert_allclose(af.jacobian[:, -3 + i], fd, rtol=1e-6, atol=1e-12)


def test_a_constant_temperature_cannot_fit_alpha():
    raw, _ = _campaign(span_K=0.0)
    with pytest.raises(InputError, match="does not vary enough"):
        fit_ballbar_alpha(raw, BALL_CENTER_MM, _truth().d0_mm, **FIT)
    flat = dataclasses.replace(raw, axis_temp_C=np.full_like(raw.axis_temp_C, 20.0))
    with pytest.raises(InputError, match="at 20 C throughout"):
        fit_ballbar_alpha(flat, BALL_CENTER_MM, _truth().d0_mm, **FIT)


def test_position_alpha_per_axis_and_common_recovered_within_4_sigma():
    rng = np.random.default_rng(5)
    truth = random_plane(rng)
    n = 60
    D = rng.uniform(0.0, 1.0, (n, 3)) * np.array(BUILTIN.strokes_mm)
    temps = 20.0 + np.linspace(0.0, 6.0, n)
    c, u = np.cos(truth.gamma_rad), truth.normals
    p = np.linalg.solve(u, ((D + truth.d0_mm) * c + truth.n_mm).T).T  # eq. 5 in numpy
    p += rng.normal(0.0, 1e-3, p.shape)  # 1 µm tracker noise
    for alpha, common in ((ALPHA, False), (np.full(3, 11.0), True)):
        reading = D / (1.0 + alpha * 1e-6 * (temps[:, None] - 20.0))
        meas = PositionMeasurements(d_mm=reading, p_mm=p, temp_C=temps)
        af = fit_position_alpha(meas, truth.d0_mm, common=common)
        assert np.all(np.abs(af.alpha_ppm_per_K - alpha) < 4 * af.sigma_ppm_per_K)
        assert np.all(af.identified)


def test_time_and_temperature_columns_round_trip_exactly(tmp_path):
    raw, _ = _campaign(span_K=5.0)
    path = write_ballbar_csv(raw, tmp_path / "bb.csv")
    back = read_ballbar_csv(path, BUILTIN)
    header = path.read_text().splitlines()[0]
    assert header == "d1_mm,d2_mm,d3_mm,length_mm,t_s,temp1_C,temp2_C,temp3_C,bar_temp_C"
    for name in ("d_mm", "length_mm", "t_s", "axis_temp_C", "bar_temp_C"):
        np.testing.assert_array_equal(getattr(back, name), getattr(raw, name))
    assert back.temp_C is None
    one = dataclasses.replace(raw, axis_temp_C=None, temp_C=raw.axis_temp_C[:, 0], t_s=None)
    assert ballbar_csv_text(one).splitlines()[0].endswith("length_mm,temp_C,bar_temp_C")
    pos = PositionMeasurements(d_mm=raw.d_mm, p_mm=raw.d_mm + 1.0, t_s=raw.t_s, temp_C=one.temp_C)
    back = read_position_csv(write_position_csv(pos, tmp_path / "p.csv", frame="base"), BUILTIN)
    np.testing.assert_array_equal(back.temp_C, pos.temp_C)
    np.testing.assert_array_equal(back.t_s, pos.t_s)


def test_columns_by_name_in_any_order(tmp_path):
    path = tmp_path / "bb.csv"
    path.write_text(
        "d1_mm,d2_mm,d3_mm,length_mm,bar_temp_C,t_s,temp_C\n"
        "10,20,30,100,21.5,0,22\n11,21,31,100.1,21.6,5,22.5\n"
    )
    meas = read_ballbar_csv(path, BUILTIN)
    np.testing.assert_array_equal(meas.bar_temp_C, [21.5, 21.6])
    np.testing.assert_array_equal(meas.t_s, [0, 5])
    np.testing.assert_array_equal(meas.temp_C, [22, 22.5])


def test_implausible_temperatures_are_flagged_not_refused():
    raw, _ = _campaign(span_K=5.0)
    hot = raw.axis_temp_C.copy()
    hot[4, 1] = 61.0
    findings = temperature_findings(dataclasses.replace(raw, axis_temp_C=hot))
    assert [(f.key, f.impossible) for f in findings] == [("temp2_C", False)]
    assert "data row 5" in findings[0].message and "61 C" in findings[0].message


def test_without_a_thermal_model_a_campaign_with_temperatures_says_so_in_one_line():
    raw, _ = _campaign(span_K=5.0)
    comp, info = compensate_campaign(raw, BUILTIN)
    assert comp.d_mm is raw.d_mm or np.array_equal(comp.d_mm, raw.d_mm)
    assert not info.applied
    flags = thermal_flags(thermal_section(raw, info))
    assert len(flags) == 2 and "no [thermal] table" in flags[0] and "bar_alpha" in flags[1]


def test_bad_alpha_in_the_machine_file_is_refused():
    with pytest.raises(InputError, match="expected 3 numbers"):
        ThermalSpec(scale_alpha_ppm_per_K=(11.5, 11.5), source="x")
    with pytest.raises(InputError, match=r"\[1\]: 1150 ppm/K is implausible"):
        ThermalSpec(scale_alpha_ppm_per_K=(11.5, 1150.0, 11.5), source="x")
    with pytest.raises(InputError, match="source"):
        ThermalSpec(scale_alpha_ppm_per_K=(11.5, 11.5, 11.5), source="")
    with pytest.raises(InputError, match="both"):
        dataclasses.replace(BUILTIN.ballbar, bar_alpha_ppm_per_K=11.5)
    assert isinstance(MACHINE.ballbar, BallbarSpec)


@pytest.mark.slow
def test_cli_calibrates_a_campaign_with_temperatures_to_20C(tmp_path, capsys):
    """`cpm calibrate ballbar` with the machine's [thermal]: the report's thermal section
    has the spans, the scales at 20 °C are within 4 σ of the truth; --fit-alpha adds α."""
    import json

    from cpm_cli.main import main

    raw, _ = _campaign(span_K=5.0)
    csv = write_ballbar_csv(raw, tmp_path / "bb.csv")
    toml = tmp_path / "machine.toml"
    toml.write_text(MACHINE.to_toml())
    sim = ["simulate", "ballbar", "--machine", str(toml), "--temp-C", "20.5,25.5"]
    assert main([*sim, "--out", str(tmp_path / "sim.csv")]) == 0
    simulated = read_ballbar_csv(tmp_path / "sim.csv", MACHINE)
    assert simulated.temp_C[0] == 20.5 and simulated.temp_C[-1] == 25.5
    assert simulated.bar_temp_C is not None and simulated.t_s[1] == 60.0
    base = ["calibrate", "ballbar", str(csv), "--machine", str(toml), "--widen-range-mm", "3"]
    assert main([*base, "--out", str(tmp_path / "fit.json")]) == 0
    assert main([*base, "--fit-alpha", "--out", str(tmp_path / "fit_alpha.json")]) == 0
    out = capsys.readouterr().out
    assert "thermal: the machine at 20 C" in out and "span 5.00, 5.00, 5.00 K" in out
    fixed = json.loads((tmp_path / "fit.json").read_text())
    section = fixed["report"]["thermal"]
    assert section["compensated"] and section["scale_alpha_ppm_per_K"] == list(ALPHA)
    assert section["temperatures_C"]["axes"]["span"] == pytest.approx([5.0] * 3)
    assert section["temperatures_C"]["bar"]["span"] == pytest.approx(2.5)
    assert section["time_s"]["max"] == 60.0 * (raw.n_poses - 1)
    scale = fixed["report"]["scale"]
    err = np.array(scale["scale_ppm"]) - K_PPM
    assert np.all(np.abs(err) < 4 * np.array(scale["sigma_ppm"]))  # the report's σ
    fitted = json.loads((tmp_path / "fit_alpha.json").read_text())["report"]["thermal"]
    assert fitted["alpha_fit"]["identified"] == [True, True, True]
    got = np.array(fitted["alpha_fit"]["alpha_ppm_per_K"])
    assert np.all(np.abs(got - ALPHA) < 4 * np.array(fitted["alpha_fit"]["sigma_ppm_per_K"]))


def test_repeated_poses_drift_raw_but_not_after_compensation():
    """Reference poses read at the start, middle and end of a 3 K ramp: their raw bar
    lengths drift far above the noise; the compensated fit's residuals do not."""
    raw, _ = _campaign(span_K=3.0, order="balanced", repeats=3)
    sigma_um = NOISE_UM / math.sqrt(3.0)
    assert repeat_drift(raw.d_mm, raw.length_mm, sigma_um).flagged
    comp, _ = compensate_campaign(raw, MACHINE)
    fit = fit_ballbar(comp, BALL_CENTER_MM, _truth().d0_mm, **FIT)
    assert repeat_drift(comp.d_mm, comp.length_mm, sigma_um) is None  # readings differ now
    section, flags = compensated_drift(raw.d_mm, fit.residuals_mm, sigma_um)
    assert section["repeated_readings"] == 3 and not section["flagged"] and flags == []


def test_thermal_keys_round_trip_through_the_machine_file():
    from cpm_model.machines.machine_file import parse_machine

    text = MACHINE.to_toml()
    assert "[thermal]" in text and "bar_alpha_ppm_per_K = 11.5" in text
    back = parse_machine(text, "m.toml")
    assert back == MACHINE and back.thermal == THERMAL
    assert back.fingerprint() == BUILTIN.fingerprint()  # kinematics only
    assert "[thermal]" not in BUILTIN.to_toml() and parse_machine(BUILTIN.to_toml()).thermal is None
    bad = text.replace('source = "the simulated truth"', "")
    with pytest.raises(InputError, match=r"m\.toml: thermal\.source: missing key"):
        parse_machine(bad, "m.toml")


def test_simulated_ramp_reads_the_commanded_counts_of_expanded_displacements():
    """simulate_ballbar with a ramp: the readings are the pattern's, the lengths are the
    paper's equations at the expanded displacements, divided by the bar's expansion."""
    ramp = TemperatureRamp(21.0, 24.0, tuple(ALPHA), BAR_ALPHA, seconds_per_row=30.0)
    truth = _truth()
    meas = simulate_ballbar(truth, BUILTIN, noise_um=0.0, thermal=ramp)
    plain = simulate_ballbar(truth, BUILTIN, noise_um=0.0)
    np.testing.assert_array_equal(meas.d_mm, plain.d_mm)
    temps = np.linspace(21.0, 24.0, meas.n_poses)
    D = meas.d_mm * (1.0 + ALPHA * 1e-6 * (temps[:, None] - 20.0))
    k = truth.scale
    L = paper_bar_lengths(eta_of(truth), D * k, BALL_CENTER_MM, truth.d0_mm * k)
    expected = L / (1.0 + BAR_ALPHA * 1e-6 * (temps - 20.0))
    np.testing.assert_allclose(meas.length_mm, expected, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(meas.temp_C, temps)
    np.testing.assert_array_equal(meas.bar_temp_C, temps)
    assert meas.t_s[-1] == 30.0 * (meas.n_poses - 1) and meas.axis_temp_C is None


def test_spiral_order_confounds_alpha_with_k3_and_the_flag_says_so():
    """A 5 K ramp over the spiral order (time follows the elevation): α3 and k3 correlate
    and σ(k3) with α free is several times the σ that holds α fixed."""
    raw, _ = _campaign(span_K=5.0, order="spiral")
    af = fit_ballbar_alpha(
        raw, BALL_CENTER_MM, _truth().d0_mm, bar_alpha_ppm_per_K=BAR_ALPHA, **FIT
    )
    held = np.sqrt(np.diag(np.linalg.inv(af.fit.jacobian.T @ af.fit.jacobian)))
    free = np.sqrt(np.diag(np.linalg.inv(af.jacobian.T @ af.jacobian)))
    slots = list(af.fit.layout.axis_slots)
    ratio = free[slots] / held[slots]
    assert ratio[2] > 3.0 and abs(af.corr_alpha_k[2]) > 0.9
    _, comp = compensate_campaign(raw, MACHINE)
    section = thermal_section(raw, comp, af)
    sigma_held_ppm = af.sigma_k_ppm / ratio  # the report's σ(k), α held (same residuals)
    flags = thermal_flags(section, sigma_held_ppm)
    assert any("with alpha fitted sigma(k)" in f for f in flags)
