"""Bias and RMS error of the two ball-bar models by Monte Carlo, and the CLI's --model.

Ground truth: the known simulated machine (the paper's identified result, γ1 = 0, so
the paper model's bound 1 − cos γ1 ≥ 0 is active in about half the campaigns).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.ballbar_fits.batch import monte_carlo_batch
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.simulation import simulate_ballbar
from calibration.reports.fit_report import ballbar_report, format_summary
from calibration.uncertainty.montecarlo import monte_carlo_ballbar
from cpm_cli.main import main
from cpm_model.kinematics.eta_slots import DQ_SLOTS
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, SCALE_LAYOUT
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from cpm_model.machines.param_files import load_params, params_to_dict
from tests.helpers import BUILTIN

N_RUNS = 600


def _dq_bias(layout):
    """(bias [3], standard error [3]) of δq about the truth [mm]."""
    mc = monte_carlo_batch(default_truth(), n_runs=N_RUNS, seed=1, layout=layout, machine=BUILTIN)
    assert np.all(mc.fits.converged)
    err = np.asarray(mc.fits.x)[:, list(DQ_SLOTS)] - mc.x_true[list(DQ_SLOTS)]
    return err.mean(axis=0), err.std(axis=0, ddof=1) / np.sqrt(N_RUNS)


def test_scale_model_is_unbiased_where_the_bounded_model_is_not():
    bias_scale, se_scale = _dq_bias(SCALE_LAYOUT)
    bias_paper, se_paper = _dq_bias(FIT_LAYOUT)
    assert np.all(np.abs(bias_scale) < 4.0 * se_scale), (bias_scale, se_scale)
    assert np.abs(bias_paper[0]) > 5.0 * se_paper[0], (bias_paper, se_paper)


def test_monte_carlo_report_gives_bias_and_rms_error_of_both_estimators():
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        layout=SCALE_LAYOUT,
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    mc = monte_carlo_ballbar(fit, 60, seed=0)
    report = ballbar_report(fit, mc, accuracy_um=0.5)
    section = report["monte_carlo"]
    assert section["estimator_of_the_fit"] == "free"
    for key in ("bias_free", "bias_bounded", "rms_error_free", "rms_error_bounded"):
        assert len(section[key]) == len(fit.names)
    # RMS error ≥ |bias| and ≥ the spread (up to the N − 1 / N factor)
    spread = np.asarray(section["std_free"]) * np.sqrt((mc.n_runs - 1) / mc.n_runs)
    assert np.all(np.asarray(section["rms_error_free"]) >= np.abs(section["bias_free"]))
    assert np.all(np.asarray(section["rms_error_free"]) >= spread * (1 - 1e-12))
    # the scale model's report carries no flags of the paper's bound
    assert not any("1 - cos gamma >= 0" in flag for flag in report["flags"])
    text = format_summary(report, params_to_dict(fit.params))
    assert "bias free" in text and "rms error free" in text and "k - 1 [ppm]" in text


@pytest.mark.parametrize("model", ["scale", "paper"])
def test_cli_model_option(tmp_path, capsys, model):
    meas, out = tmp_path / "m.csv", tmp_path / "fit.json"
    assert main(["simulate", "ballbar", "--out", str(meas)]) == 0
    args = ["calibrate", "ballbar", str(meas), "--out", str(out)]
    assert main(args if model == "scale" else [*args, "--model", "paper"]) == 0
    text = capsys.readouterr().out
    obj = json.loads(out.read_text())
    assert obj["report"]["model"] == model and len(obj["scale"]) == 3
    params = load_params(out, machine=BUILTIN)
    if model == "scale":
        assert params.gamma_rad.tolist() == [0.0, 0.0, 0.0]
        assert obj["report"]["bounds_active"] == []
        np.testing.assert_allclose(params.scale, obj["report"]["scale"]["k"], rtol=0, atol=0)
    else:
        assert params.scale.tolist() == [1.0, 1.0, 1.0]
        active = obj["report"]["gamma_at_zero"]
        assert len(obj["report"]["bounds_active"]) == sum(active)
        assert ("bound active" in text) == any(active)


def test_export_writes_a_fitted_scale_in_the_transmission(tmp_path, capsys):
    """The default (scale-model) calibration exports; the URDF's transmissions hold
    the fitted k (joint = actuator / reduction) and its chain, solved at the slider
    travel k d, puts the platform where `cpm fk` does."""
    from lxml import etree

    from cpm_model.descriptions.closed_loop import ClosedLoopSolver

    meas, fit = tmp_path / "m.csv", tmp_path / "fit.json"
    assert main(["simulate", "ballbar", "--out", str(meas)]) == 0
    assert main(["calibrate", "ballbar", str(meas), "--out", str(fit)]) == 0
    capsys.readouterr()
    k = np.array(json.loads(fit.read_text())["scale"])
    assert np.all(k != 1.0)
    urdf = tmp_path / "fit.urdf"
    assert main(["export", "--params", str(fit), "--format", "urdf", "--out", str(urdf)]) == 0
    capsys.readouterr()
    root = etree.parse(str(urdf)).getroot()
    reductions = [
        float(t.findtext("actuator/mechanicalReduction")) for t in root.iter("transmission")
    ]
    np.testing.assert_allclose(1.0 / np.array(reductions), k, rtol=1e-15)
    solver = ClosedLoopSolver.from_files(urdf, urdf.with_suffix(".yaml"))
    d = np.array([300.0, 100.0, 250.0])
    assert main(["fk", "--params", str(fit), *(str(v) for v in d)]) == 0
    expected = np.array(json.loads(capsys.readouterr().out)["p_mm"])
    got = solver.solve(k * d).platform_position_mm
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
