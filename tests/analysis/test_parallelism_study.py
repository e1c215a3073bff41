"""Pieces of the parallelism (twist and tilt) study: patterns, the observability
projection against a constructed ground truth, the rigid sweep against Pinocchio."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.error_studies.parallelism_fit import twist_truth
from analysis.error_studies.parallelism_study import (
    DEFAULT_MODEL_PATH,
    _Rigid,
    bar_jacobian_mm,
    observability,
    pattern_vector,
    workspace_grid_mm,
)
from calibration.campaigns.simulation import ballbar_pattern
from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.model import load_error_model
from cpm_model.kinematics.eta_slots import GAMMA_SLOTS
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.machine_file import example_machine_path, load_machine
from cpm_model.machines.stiffness import ChainStiffness
from tests.helpers import BUILTIN, eta_of, paper_bar_lengths

LONG = load_machine(example_machine_path("long_strokes"))


@pytest.fixture(scope="module")
def model():
    return load_error_model(DEFAULT_MODEL_PATH)


def test_study_model_file(model):
    assert model.axis_reference == "previous"
    assert {p.joint[-1] for p in model.parameters} == {"M", "B"}
    assert sorted({p.name for p in model.parameters}) == ["tilt", "twist"]
    e = pattern_vector(model, "twist", 2e-4)
    assert np.count_nonzero(e) == 6 and set(e[e != 0]) == {2e-4}
    with pytest.raises(InputError, match="no offset_x"):
        pattern_vector(model, "offset_x", 1.0)


def test_observability_of_a_constructed_jacobian(rng):
    """Columns = (part inside the fit's range) + (orthogonal part with known singular
    values): the projection returns exactly the orthogonal part's singular values, and
    the worst bar residual is the largest |row sum| of that part over sign patterns."""
    n, m, scale = 32, 4, 1e-3
    j_fit = rng.normal(size=(n, 9))
    q, _ = np.linalg.qr(np.hstack([j_fit, rng.normal(size=(n, m))]))
    outside = (
        q[:, 9 : 9 + m] @ np.diag([4.0, 3.0, 2.0, 1.0]) @ np.linalg.qr(rng.normal(size=(m, m)))[0]
    )
    j_par = j_fit @ rng.normal(size=(9, m)) + outside
    out = observability(j_fit, j_par, scale, noise_um=2.5)
    np.testing.assert_allclose(out["singular_values_after_fit_um"], [4e0, 3e0, 2e0, 1e0], rtol=1e-9)
    assert out["observable_combinations"] == 2  # 4 and 3 µm above 2.5 µm
    signs = np.array([[1 if (v >> b) & 1 else -1 for b in range(m)] for v in range(2**m)])
    worst = np.abs(outside @ (signs.T * scale)).max() * 1e3
    assert out["bar_residual_after_fit_max_um"] == pytest.approx(worst, rel=1e-9)
    inside = observability(j_fit, j_fit[:, :m], scale, noise_um=0.5)
    assert max(inside["singular_values_after_fit_um"]) < 1e-9


def test_fit_jacobian_has_regular_axis_columns_at_zero_gamma():
    """The fit's s columns do not vanish at γ ≈ 0 (the γ columns of β′ do) and match
    finite differences of the bar lengths of the fit's own model."""
    from cpm_model.kinematics.reduced_model import ReducedModel
    from cpm_model.machines.builtin import BALL_CENTER_MM

    d = ballbar_pattern(BUILTIN).d_mm[:6]
    truth = default_truth()
    jac = bar_jacobian_mm(d, truth, BALL_CENTER_MM)
    assert np.linalg.norm(jac[:, GAMMA_SLOTS], axis=0).min() > 10.0
    x = FIT_LAYOUT.from_params(truth, fit_length_offset=False)
    h = 1e-7  # forward differences: s_i = 1 − cos γ_i ≥ 0 is at its bound here

    def lengths(x_mm):
        return ReducedModel(FIT_LAYOUT.to_params(x_mm, truth.d0_mm)).bar_length(d, BALL_CENTER_MM)

    for col in range(9):
        step = np.zeros(9)
        step[col] = h
        fd = (lengths(x + step) - lengths(x)) / h
        np.testing.assert_allclose(jac[:, col], fd, rtol=1e-4, atol=1e-4)


def test_rigid_sweep_zero_and_pinocchio(model):
    geometry = BUILTIN.geometry()
    grid = workspace_grid_mm(2, 2, BUILTIN.strokes_mm)
    rigid = _Rigid(geometry, model, grid, BUILTIN.strokes_mm)
    res, agree = rigid.sweep_point(np.zeros(len(model)), 1)
    assert res.max() < 1e-10 and agree < 1e-10
    res, agree = rigid.sweep_point(pattern_vector(model, "twist", np.radians(0.01)), 1)
    assert res[0] < 1e-10 < res.max()  # stress-free at home, binds elsewhere
    assert agree < 1e-9 * res.max() + 1e-12


@pytest.mark.parametrize("machine", [BUILTIN, LONG], ids=["builtin", "long_strokes"])
def test_twist_truth_is_the_papers_truth_on_the_machine(machine, model):
    """The studies' truth: a full chain with the machine's links whose error-free bar
    lengths are eq. 15 (numpy reference) with the paper's β′, δq, the machine's d̄0 and
    pivot, over the machine's ball-bar pattern."""
    truth = twist_truth(machine)
    d = ballbar_pattern(machine).d_mm
    lengths = truth.bar_lengths_mm(d, model, np.zeros(len(model)), ChainStiffness(5e4, "u"))
    ref = paper_bar_lengths(eta_of(default_truth()), d, machine.ballbar.pivot_mm, machine.d0_mm)
    assert np.abs(lengths - ref).max() < 1e-9
    for limb, spec in zip(truth.geometry.limbs, machine.limbs, strict=True):
        got = [np.linalg.norm(limb.link1_mm), np.linalg.norm(limb.link2_mm)]
        np.testing.assert_allclose(got, spec.link_lengths_mm, rtol=1e-12)


def test_study_needs_a_machine():
    from analysis.error_studies.parallelism_study import run_parallelism_study

    with pytest.raises(InputError, match="MachineSpec"):
        run_parallelism_study("long_strokes.toml", quick=True)
