"""The bar's calibration: first-order propagation against refits (Monte Carlo, finite
differences) and the analytic δl case.

Convention: a bar δ longer than its certificate value reads δ short of the centre
distance, so the simulated readings are the true distances minus δ.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from calibration.ballbar_fits.bar_length import bar_length_propagation, bar_length_section
from calibration.ballbar_fits.batch import fit_ballbar_batch
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_lengths_mm, ballbar_pattern
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.builtin import default_truth
from tests.helpers import BUILTIN

_PIVOT = BUILTIN.ballbar.pivot_mm
_LENGTHS = BUILTIN.ballbar.lengths_mm
_SLOTS = list(SCALE_LAYOUT.axis_slots)


def _campaign(seed: int = 0):
    truth = default_truth()
    d = ballbar_pattern(BUILTIN, d0_mm=truth.d0_mm).d_mm
    exact = ballbar_lengths_mm(truth, d, _PIVOT)
    noise = np.random.default_rng(seed).uniform(-0.5, 0.5, exact.size) * 1e-3
    return truth, d, exact + noise


def _fit(d, lengths, d0, offset=False):
    meas = BallbarMeasurements(d, lengths)
    return fit_ballbar(meas, _PIVOT, d0, layout=SCALE_LAYOUT, fit_length_offset=offset)


def test_shift_of_a_longer_bar_matches_the_refit():
    truth, d, lengths = _campaign()
    fit = _fit(d, lengths, truth.d0_mm)
    section = bar_length_section(bar_length_propagation(fit, _LENGTHS), _SLOTS)
    predicted = np.array(section["shift_per_um_longer"]["common"]["scale_ppm"])
    refit = _fit(d, lengths - 1e-3, truth.d0_mm)  # every length 1 µm longer
    measured = -(refit.x[_SLOTS] - fit.x[_SLOTS]) * 1e6
    assert predicted == pytest.approx(measured, rel=1e-3, abs=1e-3)
    # one length: its own sensitivity
    short = np.isclose(fit.measurements.length_mm, _LENGTHS[0], atol=5.0)
    refit = _fit(d, lengths - 1e-3 * short, truth.d0_mm)
    first = np.array(section["shift_per_um_longer"][f"{_LENGTHS[0]:g}_mm"]["scale_ppm"])
    assert first == pytest.approx(-(refit.x[_SLOTS] - fit.x[_SLOTS]) * 1e6, rel=1e-3, abs=1e-3)


def test_sigma_bar_against_a_monte_carlo_over_the_bar_lengths():
    """400 campaigns, each length off by its own N(0, U²): the refits' spread of every
    parameter within 10 % of sigma_bar (the sample std of 400 is within ±3.5 % (1 SE))."""
    truth, d, lengths = _campaign()
    u_um = 1.0
    fit = _fit(d, lengths, truth.d0_mm)
    prop = bar_length_propagation(fit, _LENGTHS, u_um)
    group = np.argmin(np.abs(lengths[:, None] - np.array(_LENGTHS)[None, :]), axis=1)
    rng = np.random.default_rng(5)
    delta = rng.normal(0.0, u_um * 1e-3, (400, len(_LENGTHS)))
    runs = fit_ballbar_batch(d, lengths - delta[:, group], _PIVOT, truth.d0_mm, layout=SCALE_LAYOUT)
    assert runs.converged.all()
    spread = np.asarray(runs.x).std(axis=0, ddof=1)
    assert spread == pytest.approx(prop.sigma_bar, rel=0.10)
    combined = np.sqrt(prop.sigma_fit**2 + prop.sigma_bar**2)
    assert np.allclose(prop.sigma_combined, combined)


def test_with_dl_fitted_only_the_length_difference_matters():
    """δl absorbs a common error exactly; independent errors of the two lengths then act
    as a scale (ΔL₁ − ΔL₂) / (L₂ − L₁) on every axis: σ_bar(k) = √2 U / (L₂ − L₁)."""
    truth, d, lengths = _campaign()
    fit = _fit(d, lengths, truth.d0_mm, offset=True)
    prop = bar_length_propagation(fit, _LENGTHS, 1.0)
    assert np.abs(prop.common[_SLOTS]).max() < 1e-9
    analytic = math.sqrt(2.0) * 1e-3 / (max(_LENGTHS) - min(_LENGTHS))
    assert prop.sigma_bar[_SLOTS] == pytest.approx(np.full(3, analytic), rel=2e-3)
    # σ(k) with δl predicted from the fit without it = the σ of the fit with δl, once
    # both use one residual σ (SSR / (m − p) of each fit)
    plain_fit = _fit(d, lengths, truth.d0_mm)
    plain = bar_length_propagation(plain_fit, _LENGTHS)
    assert np.all(plain.sigma_with_dl[_SLOTS] > plain.sigma_without_dl[_SLOTS])
    m = d.shape[0]
    ssr_dl, ssr = np.sum(fit.residuals_mm**2), np.sum(plain_fit.residuals_mm**2)
    scale = math.sqrt((ssr_dl / (m - 10)) / (ssr / (m - 9)))
    assert plain.sigma_with_dl[_SLOTS] * scale == pytest.approx(prop.sigma_fit[_SLOTS], rel=0.02)
    assert prop.sigma_without_dl[_SLOTS] / scale == pytest.approx(plain.sigma_fit[_SLOTS], rel=0.02)


def test_cli_bar_uncertainty(tmp_path, capsys):
    import json

    from cpm_cli.main import main

    meas = tmp_path / "meas.csv"
    assert main(["simulate", "ballbar", "--out", str(meas)]) == 0
    fit = tmp_path / "fit.json"
    argv = ["calibrate", "ballbar", str(meas), "--bar-uncertainty-um", "0.5", "--out", str(fit)]
    assert main(argv) == 0
    assert "bar uncertainty 0.5 um" in capsys.readouterr().out
    bar = json.loads(fit.read_text())["report"]["bar_length"]
    sigma = np.array(bar["sigma_combined"]["scale_ppm"])
    parts = np.hypot(bar["sigma_fit"]["scale_ppm"], bar["sigma_bar"]["scale_ppm"])
    assert np.allclose(sigma, parts)
    assert main([*argv[:-2], "--bar-uncertainty-um", "-1", "--out", str(tmp_path / "x.json")]) == 2
    assert "--bar-uncertainty-um" in capsys.readouterr().err
