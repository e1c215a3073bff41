"""Large ball-bar campaigns: the vectorised residuals and Jacobian against the
symbolic (CasADi SX) problem, the Gauss–Newton fit against IPOPT on the default
campaign, recovery of known machines from large simulated campaigns, and no
per-pose symbolic work for large campaigns."""

from __future__ import annotations

import numpy as np
import pytest

import calibration.ballbar_fits.problem as ballbar_problem
from calibration.ballbar_fits.fit import GAUSS_NEWTON_STATUS, fit_ballbar
from calibration.ballbar_fits.lsq import LinearBallbarModel, solve_lsq
from calibration.ballbar_fits.problem import SYMBOLIC_MAX_POSES, build_ballbar_problem
from calibration.campaigns.fast_checks import duplicate_rows, tall_svd
from calibration.campaigns.measurements import _parse_rows, ballbar_csv_text
from calibration.campaigns.simulation import simulate_ballbar
from calibration.reports.fit_report import ballbar_report
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from tests.helpers import BUILTIN

CENTRE, D0 = np.array(BALL_CENTER_MM), np.array(D0_MM)
THETA_SLOTS, DQ_SLOTS = [2, 4, 5], [6, 7, 8]
TILTED = ReducedParams(
    np.radians([0.3, 0.2, 0.5]), np.radians([-0.061, 0.133, 0.113]), D0_MM, dq_mm=[0.5, -0.4, 1.0]
)


@pytest.mark.parametrize("with_dl", [False, True])
def test_vectorised_residuals_and_jacobian_equal_the_symbolic_problem(with_dl):
    meas = simulate_ballbar(TILTED, seed=1, machine=BUILTIN)
    problem = build_ballbar_problem(meas.n_poses, with_dl)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = rng.normal(0.0, 1.0, problem.n_params) * problem.scale
        x[[0, 1, 3]] = np.abs(x[[0, 1, 3]])
        h_sx, j_sx = problem.jacobian(x, meas.d_mm.T, meas.length_mm, CENTRE, D0)
        model = LinearBallbarModel(x, CENTRE, D0)
        h, J = model.residuals_jacobian(meas.d_mm, meas.length_mm)
        np.testing.assert_allclose(h, np.array(h_sx).ravel(), rtol=0, atol=1e-11)
        np.testing.assert_allclose(J, np.array(j_sx), rtol=1e-10, atol=1e-10)
        np.testing.assert_array_equal(model.residuals_mm(meas.d_mm, meas.length_mm), h)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("with_dl", [False, True])
def test_gauss_newton_ends_where_ipopt_ends_on_the_default_campaign(seed, with_dl):
    meas = simulate_ballbar(
        default_truth(), seed=seed, machine=BUILTIN
    )  # the default 32-pose campaign
    ipopt = fit_ballbar(
        meas, fit_length_offset=with_dl, solver="ipopt", center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    gn = fit_ballbar(
        meas,
        fit_length_offset=with_dl,
        solver="gauss-newton",
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    assert ipopt.solver == "ipopt" and gn.solver == "gauss-newton"
    assert gn.status == GAUSS_NEWTON_STATUS
    dtheta_deg = np.degrees(np.abs(gn.x[THETA_SLOTS] - ipopt.x[THETA_SLOTS]))
    assert dtheta_deg.max() < 1e-6
    assert np.abs(gn.x[DQ_SLOTS] - ipopt.x[DQ_SLOTS]).max() < 1e-6
    gamma = np.degrees(np.abs(gn.params.gamma_rad - ipopt.params.gamma_rad))
    assert gamma.max() < 1e-4
    np.testing.assert_array_equal(gn.gamma_at_zero, ipopt.gamma_at_zero)
    assert abs(gn.rms_um - ipopt.rms_um) < 1e-9


def test_the_default_campaign_still_goes_through_ipopt():
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    assert fit.solver == "ipopt" and fit.status == "Solve_Succeeded"
    assert ballbar_report(fit, accuracy_um=0.5)["solver"]["name"] == "ipopt"


@pytest.mark.parametrize("with_dl", [False, True])
def test_a_large_noise_free_campaign_recovers_the_true_machine(with_dl):
    n = 20 * SYMBOLIC_MAX_POSES
    meas = simulate_ballbar(TILTED, n=n, noise_um=0.0, seed=5, machine=BUILTIN)
    fit = fit_ballbar(
        meas, fit_length_offset=with_dl, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )  # auto: Gauss–Newton
    assert fit.solver == "gauss-newton" and fit.n_poses == n
    truth = FIT_LAYOUT.from_params(TILTED, with_dl)
    assert np.degrees(np.abs(fit.x[THETA_SLOTS] - truth[THETA_SLOTS])).max() < 1e-9
    assert np.abs(fit.x[DQ_SLOTS] - truth[DQ_SLOTS]).max() < 1e-8
    np.testing.assert_allclose(fit.params.gamma_rad, TILTED.gamma_rad, rtol=1e-6)
    assert fit.rms_um < 1e-6
    report = ballbar_report(fit, accuracy_um=0.5)
    assert report["solver"]["name"] == "gauss-newton"
    assert not any(flag.startswith("solver:") for flag in report["flags"])


def test_a_large_noisy_campaign_is_within_its_linearised_uncertainty():
    meas = simulate_ballbar(TILTED, n=50_000, noise_um=0.5, seed=7, machine=BUILTIN)
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    sigma = linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names).std
    truth = FIT_LAYOUT.from_params(TILTED, False)
    assert np.all(np.abs(fit.x - truth) < 5.0 * sigma)
    assert abs(fit.rms_um - 0.5 / np.sqrt(3.0)) < 0.01  # uniform ±0.5 µm: σ = 0.289 µm


def test_a_large_campaign_builds_no_per_pose_symbolic_expression():
    before = ballbar_problem._sx_functions.cache_info().currsize
    ipopt_before = ballbar_problem._ipopt_solver.cache_info().currsize
    n = 200_000
    meas = simulate_ballbar(default_truth(), n=n, seed=2, machine=BUILTIN)
    problem = build_ballbar_problem(n)
    h, J = problem.jacobian(np.zeros(9), meas.d_mm.T, meas.length_mm, CENTRE, D0)
    assert np.array(J).shape == (n, 9) and np.array(h).shape == (n, 1)
    model = LinearBallbarModel(np.zeros(9), CENTRE, D0)
    ref_h, ref_j = model.residuals_jacobian(meas.d_mm, meas.length_mm)
    np.testing.assert_array_equal(np.array(J), ref_j)
    fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    assert ballbar_problem._sx_functions.cache_info().currsize == before
    assert ballbar_problem._ipopt_solver.cache_info().currsize == ipopt_before


def test_solve_lsq_without_bounds_may_take_negative_s():
    meas = simulate_ballbar(
        default_truth(), seed=0, machine=BUILTIN
    )  # default truth: γ1 = 0, so s1 < 0 fits the noise better
    free = solve_lsq(meas.d_mm, meas.length_mm, CENTRE, D0, np.zeros(9), bounded=False)
    bounded = solve_lsq(meas.d_mm, meas.length_mm, CENTRE, D0, np.zeros(9))
    assert free.residuals_mm @ free.residuals_mm <= bounded.residuals_mm @ bounded.residuals_mm
    assert np.all(bounded.x[[0, 1, 3]] >= 0.0) and not free.active.any()


def test_an_unknown_solver_is_refused():
    with pytest.raises(InputError, match="solver: expected one of auto, ipopt, gauss-newton"):
        fit_ballbar(
            simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
            solver="newton",
            center_mm=BALL_CENTER_MM,
            d0_mm=D0_MM,
        )


def test_the_plain_csv_fast_path_equals_the_checking_loop(monkeypatch, tmp_path):
    meas = simulate_ballbar(TILTED, n=300, seed=4, machine=BUILTIN)
    text = ballbar_csv_text(meas)
    header = ("d1_mm", "d2_mm", "d3_mm", "length_mm")
    fast, fast_lines = _parse_rows(tmp_path / "bb.csv", text, header)
    import calibration.campaigns.measurements as measurements

    monkeypatch.setattr(measurements, "_plain_rows", lambda lines, n: None)
    slow, slow_lines = _parse_rows(tmp_path / "bb.csv", text, header)
    assert fast_lines is None and slow_lines == list(range(2, 302))
    assert fast.view(np.int64).tolist() == slow.view(np.int64).tolist()
    np.testing.assert_array_equal(fast[:, :3], meas.d_mm)
    np.testing.assert_array_equal(fast[:, 3], meas.length_mm)
    monkeypatch.undo()
    spaced = text.replace(",", ", ", 5) + "\n\n"  # not plain: the checking loop reads it
    np.testing.assert_array_equal(_parse_rows(tmp_path / "bb.csv", spaced, header)[0], slow)
    overflow = text.replace(repr(float(meas.length_mm[3])), "1e999", 1)
    with pytest.raises(InputError, match="line 5: column length_mm: '1e999', expected a finite"):
        _parse_rows(tmp_path / "bb.csv", overflow, header)


def _duplicate_rows_by_unique(rows):
    """The reference: numpy.unique over rows, first repeat in file order."""
    _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    for j, k in enumerate(np.asarray(inverse).reshape(-1)):
        if first[k] != j:
            return len(first), (int(first[k]) + 1, j + 1)
    return len(first), None


def test_duplicate_rows_agrees_with_numpy_unique():
    rng = np.random.default_rng(0)
    for _ in range(500):
        n, k = int(rng.integers(1, 40)), int(rng.integers(1, 5))
        rows = rng.integers(0, 3, (n, k)).astype(float) * 0.5
        assert duplicate_rows(rows) == _duplicate_rows_by_unique(rows), rows
    rows = rng.uniform(0, 300, (100_000, 3))
    assert duplicate_rows(rows) == (100_000, None)
    rows[77_000] = rows[12]
    rows[99_999] = rows[5]
    assert duplicate_rows(rows) == (99_998, (13, 77_001))


def test_tall_svd_equals_the_plain_svd():
    rng = np.random.default_rng(1)
    for shape in ((10_000, 9), (20, 9), (9, 9)):
        a = rng.normal(size=shape) * np.logspace(0, 6, shape[1])
        _, s, vt = tall_svd(a)
        _, s_ref, vt_ref = np.linalg.svd(a, full_matrices=False)
        np.testing.assert_allclose(s, s_ref, rtol=1e-12)
        np.testing.assert_allclose(np.abs(vt @ vt_ref.T), np.eye(shape[1]), atol=1e-8)
