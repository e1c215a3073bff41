"""Ball-bar calibration (eq. 15–17) against known simulated machines."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import least_squares

from calibration.ballbar_fits.fit import fit_ballbar, solve_ipopt
from calibration.ballbar_fits.problem import (
    IPOPT_OPTIONS,
    SYMBOLIC_MAX_POSES,
    ballbar_nlp,
    build_ballbar_problem,
)
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import simulate_ballbar
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.plane_to_reduced import reduce_plane
from cpm_model.machines.builtin import (
    BALL_CENTER_MM,
    D0_MM,
    PAPER_BETA_DEG,
    PAPER_DQ_MM,
    default_truth,
)
from tests.helpers import (
    BUILTIN,
    eta_of,
    paper_ballbar_lsq,
    paper_bar_lengths,
    random_plane,
    tilted_truth,
)


def _eta_fit(fit) -> np.ndarray:
    prm = fit.params
    out = [*prm.beta_rad, *prm.dq_mm]
    if fit.fit_length_offset:
        out.append(prm.dl_mm)
    return np.array(out)


def _sigma_eta(fit) -> np.ndarray:
    """Linearised σ of η (γ by the delta method), from the fit's Jacobian."""
    ident = linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names)
    sd = np.array(ident.std)
    g = fit.params.gamma_rad
    sd[[0, 1, 3]] = sd[[0, 1, 3]] / np.sin(g)
    return sd


def test_paper_section5_result_is_recovered():
    """Default truth (the paper's identified machine), the paper's 32-pose campaign."""
    fit = fit_ballbar(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    theta_true = np.radians(np.array(PAPER_BETA_DEG)[[4, 5, 2]])
    err_theta_deg = np.degrees(fit.params.theta_rad - theta_true)
    err_dq_um = (fit.params.dq_mm - np.array(PAPER_DQ_MM)) * 1e3
    assert np.all(np.abs(err_theta_deg) < 0.002), err_theta_deg
    assert np.all(np.abs(err_dq_um) < 5.0), err_dq_um
    assert fit.status == "Solve_Succeeded"
    assert 0.15 < fit.rms_um < 0.45  # uniform ±0.5 µm noise: RMS 0.29 µm


def test_gamma_is_a_zero_gradient_saddle_in_gamma_but_not_in_s():
    """cos γ is even: h(γ) = h(−γ), so ∂h/∂γ = 0 at γ = 0; ∂h/∂(1 − cos γ) is not zero."""
    truth = ReducedParams(np.radians([0.3, -0.2, 0.5]), np.zeros(3), D0_MM)
    meas = simulate_ballbar(truth, noise_um=0.0, machine=BUILTIN)
    eta0 = np.zeros(9)
    for k in (0, 1, 3):
        plus, minus = eta0.copy(), eta0.copy()
        plus[k], minus[k] = 1e-4, -1e-4
        np.testing.assert_array_equal(
            paper_bar_lengths(plus, meas.d_mm), paper_bar_lengths(minus, meas.d_mm)
        )
    problem = build_ballbar_problem(meas.n_poses)
    h, J = problem.jacobian(np.zeros(9), meas.d_mm.T, meas.length_mm, BALL_CENTER_MM, D0_MM)
    grad = np.array(J).T @ np.array(h).ravel()
    assert np.all(np.abs(grad[[0, 1, 3]]) > 1e-3)  # s-gradient at the nominal start


def test_start_at_gamma_zero_does_not_end_at_the_saddle():
    """γ = 0 is a zero-gradient saddle of the cost (cos γ is even): from the nominal start
    γ = 0 the fit must still leave it. True γ = (0.3, −0.2, 0.5)°."""
    truth = ReducedParams(
        np.radians([0.3, -0.2, 0.5]), np.radians([-0.061, 0.133, 0.113]), D0_MM, dq_mm=[1, -1, 1]
    )
    meas = simulate_ballbar(truth, seed=3, machine=BUILTIN)
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)  # x0 = 0: the nominal machine
    sd = _sigma_eta(fit)
    err = _eta_fit(fit) - eta_of(truth)
    assert np.all(np.abs(err) < 3 * sd), err / sd
    assert not np.any(fit.gamma_at_zero)
    assert 0.15 < fit.rms_um < 0.45
    # the saddle itself (γ held at 0) leaves a residual well above the noise
    saddle = least_squares(
        lambda e: paper_bar_lengths(np.r_[0, 0, e[0], 0, e[1:]], meas.d_mm) - meas.length_mm,
        np.zeros(6),
        method="lm",
    )
    assert np.sqrt(np.mean(saddle.fun**2)) * 1e3 > 2 * fit.rms_um


def _scipy_fit(meas, fit_dl=False):
    """scipy least_squares on eq. 16 in the paper's η, from γ = 0.01 rad (off the saddle)."""
    size = 10 if fit_dl else 9
    start = np.zeros(size)
    start[[0, 1, 3]] = 0.01
    eta = paper_ballbar_lsq(meas, start).x.copy()
    eta[[0, 1, 3]] = np.abs(eta[[0, 1, 3]])
    return eta


@pytest.mark.parametrize("seed", range(4))
def test_ipopt_equals_scipy_least_squares(seed):
    rng = np.random.default_rng(100 + seed)
    meas = simulate_ballbar(tilted_truth(rng), seed=seed, machine=BUILTIN)
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    np.testing.assert_allclose(_eta_fit(fit), _scipy_fit(meas), rtol=0, atol=1e-8)


def test_ipopt_equals_scipy_with_length_offset():
    rng = np.random.default_rng(7)
    truth = tilted_truth(rng)
    truth = ReducedParams(truth.gamma_rad, truth.theta_rad, D0_MM, truth.dq_mm, dl_mm=0.05)
    meas = simulate_ballbar(truth, seed=1, machine=BUILTIN)
    fit = fit_ballbar(meas, fit_length_offset=True, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    np.testing.assert_allclose(_eta_fit(fit), _scipy_fit(meas, fit_dl=True), rtol=0, atol=1e-8)


def test_bounded_solution_equals_scipy_bounded_least_squares():
    """Default truth (γ ≈ 0): some 1 − cos γ_i end on the bound; scipy 'trf' with bounds."""
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    fit = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    assert np.any(fit.gamma_at_zero)

    def resid(x):  # x = [s1, s2, θz, s3, θx, θy, δq], γ_i = arccos(1 − s_i)
        g = np.arccos(1.0 - x[[0, 1, 3]])
        eta = np.r_[g[0], g[1], x[2], g[2], x[4], x[5], x[6:9]]
        return paper_bar_lengths(eta, meas.d_mm) - meas.length_mm

    lower = np.r_[0, 0, -np.inf, 0, -np.inf, -np.inf, -np.inf, -np.inf, -np.inf]
    x0 = np.r_[1e-6, 1e-6, 0, 1e-6, 0, 0, 0, 0, 0]
    sol = least_squares(
        resid,
        x0,
        bounds=(lower, np.inf),
        x_scale=np.r_[1e-6, 1e-6, 1e-3, 1e-6, 1e-3, 1e-3, 1, 1, 1],
        method="trf",
        xtol=1e-15,
        ftol=1e-15,
        gtol=1e-15,
    )
    assert 0.5 * np.sum(resid(np.asarray(fit.x)) ** 2) <= sol.cost * (1 + 1e-9)
    np.testing.assert_allclose(fit.x[[2, 4, 5]], sol.x[[2, 4, 5]], rtol=0, atol=1e-8)
    np.testing.assert_allclose(fit.x[6:], sol.x[6:], rtol=0, atol=1e-7)


def test_recovery_over_many_seeds_is_within_the_reported_sigma():
    """γ ~ 0.2–0.5°, δq ~ 1–2 mm: 40 machines × 9 parameters, ±0.5 µm QC10 noise.

    The reported σ uses σ̂² = SSR/(m − p) with m − p = 23, so error/σ is Student-t
    like: E[z²] = 23/21 ≈ 1.10 and P(|z| > 3) ≈ 0.64 % per check, i.e. ~2.3 of the 360
    checks are expected beyond 3σ (more or fewer together, since the nine z of one fit
    are correlated, |ρ| up to 0.96). "All within 3σ" would pass by luck only, so we
    require: fewer than 3 % beyond 3σ, none beyond 5σ (P ≈ 5e-5 per check), and the
    mean z² in [0.7, 1.6] (σ neither too small nor too large; its sampling sd here is
    ≈ 0.15–0.25).
    """
    rng = np.random.default_rng(2024)
    z = []
    for seed in range(40):
        truth = tilted_truth(rng)
        fit = fit_ballbar(
            simulate_ballbar(truth, seed=seed, machine=BUILTIN),
            center_mm=BALL_CENTER_MM,
            d0_mm=D0_MM,
        )
        z.append((_eta_fit(fit) - eta_of(truth)) / _sigma_eta(fit))
    z = np.abs(np.array(z))
    assert np.mean(z > 3) < 0.03 and np.all(z < 5), (np.sum(z > 3), z.max())
    assert 0.7 < np.mean(z**2) < 1.6, np.mean(z**2)


def test_plane_truth_is_recovered_through_the_exact_reduction():
    """A base-frame plane machine: the fit equals reduce_plane(truth, q̄, q̄) (section 4.2)."""
    rng = np.random.default_rng(5)
    plane = random_plane(rng, angle_deg=0.5, n_mm=1.0)
    plane = PlaneParams(plane.normals, np.abs(plane.gamma_rad) + np.radians(0.2), plane.n_mm, D0_MM)
    expected, _ = reduce_plane(plane, BALL_CENTER_MM, BALL_CENTER_MM)
    fit = fit_ballbar(
        simulate_ballbar(plane, noise_um=0.0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    np.testing.assert_allclose(_eta_fit(fit), eta_of(expected), rtol=0, atol=1e-8)
    assert fit.rms_um < 1e-6


def test_length_offset_is_fitted_only_on_request():
    rng = np.random.default_rng(11)
    base = tilted_truth(rng)
    truth = ReducedParams(base.gamma_rad, base.theta_rad, D0_MM, base.dq_mm, dl_mm=0.02)
    meas = simulate_ballbar(truth, seed=2, machine=BUILTIN)
    fixed = fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    fitted = fit_ballbar(meas, fit_length_offset=True, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    assert fixed.params.dl_mm == 0.0 and len(fixed.names) == 9
    assert len(fitted.names) == 10
    sd = linearised_statistics(fitted.jacobian, fitted.residuals_mm, fitted.names).std[9]
    assert abs(fitted.params.dl_mm - 0.02) < 3 * sd
    assert fitted.rms_um < fixed.rms_um


def test_problem_is_built_once_per_shape(monkeypatch):
    """Three datasets of 23 poses and one of 24 (shapes no other test uses): 2 builds."""
    import calibration.ballbar_fits.problem as module

    built = []
    real = module.ca.nlpsol
    monkeypatch.setattr(module.ca, "nlpsol", lambda *a, **k: built.append(a[0]) or real(*a, **k))
    for seed in range(3):
        fit_ballbar(
            simulate_ballbar(default_truth(), n=23, seed=seed, machine=BUILTIN),
            center_mm=BALL_CENTER_MM,
            d0_mm=D0_MM,
        )
    fit_ballbar(
        simulate_ballbar(default_truth(), n=24, seed=0, machine=BUILTIN),
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    assert len(built) == 2
    assert build_ballbar_problem(23) is build_ballbar_problem(23, False)


def test_too_few_poses_is_an_input_error():
    meas = simulate_ballbar(default_truth(), n=9, machine=BUILTIN)
    with pytest.raises(InputError, match="at least 10"):
        fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)


@pytest.mark.parametrize(
    "n, match",
    [
        (None, "sanity bound"),  # the machine's default campaign: the symbolic solver
        (2 * SYMBOLIC_MAX_POSES, "sanity bound|no descent|did not converge"),  # least squares
    ],
)
@pytest.mark.parametrize("factor", [0.5, 2.0])
def test_data_that_do_not_fit_raise_convergence_error(factor, n, match):
    """Lengths scaled by 0.5 or 2 fit no machine near the nominal one: a sanity bound
    (or, past SYMBOLIC_MAX_POSES poses, no descent), on either solver."""
    meas = simulate_ballbar(default_truth(), n=n, seed=0, machine=BUILTIN)
    with pytest.raises(ConvergenceError, match=match):
        fit_ballbar(
            BallbarMeasurements(meas.d_mm, meas.length_mm * factor),
            center_mm=BALL_CENTER_MM,
            d0_mm=D0_MM,
        )


def test_ipopt_failure_raises_convergence_error():
    problem = build_ballbar_problem(32)
    options = {**IPOPT_OPTIONS, "ipopt.max_iter": 2}
    short = dataclasses.replace(
        problem, solver=ca.nlpsol("short", "ipopt", ballbar_nlp(32), options)
    )
    with pytest.raises(ConvergenceError, match="Maximum_Iterations_Exceeded"):
        solve_ipopt(
            short,
            simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
            BALL_CENTER_MM,
            D0_MM,
            np.zeros(9),
        )


@pytest.mark.parametrize(
    ("fit_length_offset", "layout_name", "seed"),
    [(False, "paper", 0), (True, "paper", 3), (False, "scale", 5)],
)
def test_compiled_ipopt_matches_the_virtual_machine_solver(fit_length_offset, layout_name, seed):
    # The compiled cost, gradient and Hessian against IPOPT on ballbar_nlp's SX
    # functions (the earlier solver), on the same simulated campaign and start.
    from calibration.ballbar_fits.problem import compiled_ipopt_solver, pack_parameters
    from cpm_model.kinematics.fit_layout import LAYOUTS

    layout = LAYOUTS[layout_name]
    truth = tilted_truth(np.random.default_rng(seed))
    meas = simulate_ballbar(truth, n=24, seed=seed, machine=BUILTIN)
    problem = build_ballbar_problem(meas.n_poses, fit_length_offset, layout)
    compiled = compiled_ipopt_solver(meas.n_poses, fit_length_offset, layout)
    assert compiled is not None, "no C compiler: the compiled solver is not tested"
    reference = ca.nlpsol("ref", "ipopt", ballbar_nlp(24, fit_length_offset, layout), IPOPT_OPTIONS)
    args = {
        "x0": np.zeros(problem.n_params),
        "p": pack_parameters(meas.d_mm, meas.length_mm, BALL_CENTER_MM, D0_MM),
        "lbx": problem.lbz,
        "ubx": problem.ubz,
    }
    z_ref, z_new = (np.array(s(**args)["x"]).ravel() for s in (reference, compiled))
    assert compiled.stats()["return_status"] == "Solve_Succeeded"
    # Sums in another order round differently, and IPOPT's path may differ by an
    # iteration or two (13 against 11 with δl); the optimum agrees.
    assert abs(compiled.stats()["iter_count"] - reference.stats()["iter_count"]) <= 2
    np.testing.assert_allclose(z_new, z_ref, rtol=0, atol=1e-8)
