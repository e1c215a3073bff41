"""Full-position calibration (eq. 10–13) against known plane machines."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.campaigns.measurements import PositionMeasurements
from calibration.campaigns.simulation import simulate_position
from calibration.position_fits.fit import fit_position, limb_closed_form, limb_least_squares
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import PlaneParams
from cpm_model.machines.builtin import D0_MM, STROKES_MM, default_truth
from tests.helpers import BUILTIN, random_plane, random_readings


def _exact(truth: PlaneParams, d_mm) -> PositionMeasurements:
    """Points of the plane model solved directly from eq. 5 (numpy, no cpm model code)."""
    rhs = (d_mm + truth.d0_mm) * np.cos(truth.gamma_rad) + truth.n_mm
    return PositionMeasurements(d_mm, np.linalg.solve(truth.normals, rhs.T).T)


def _assert_plane_equal(fit, truth: PlaneParams, atol: float) -> None:
    np.testing.assert_allclose(fit.params.normals, truth.normals, rtol=0, atol=atol)
    np.testing.assert_allclose(fit.params.gamma_rad, np.abs(truth.gamma_rad), rtol=0, atol=atol)
    np.testing.assert_allclose(fit.params.n_mm, truth.n_mm, rtol=0, atol=atol)


@pytest.mark.parametrize("seed", range(10))
def test_exact_data_give_the_plane_parameters(seed):
    rng = np.random.default_rng(seed)
    truth = random_plane(rng, angle_deg=0.5, n_mm=2.0)
    fit = fit_position(_exact(truth, random_readings(rng, 30)), d0_mm=D0_MM)
    assert fit.method == "least-squares"
    _assert_plane_equal(fit, truth, 1e-9)
    assert fit.max_abs_um < 1e-6


@pytest.mark.parametrize("seed", range(10))
def test_four_point_closed_form_equals_least_squares_on_exact_data(seed):
    rng = np.random.default_rng(50 + seed)
    truth = random_plane(rng, angle_deg=1.0, n_mm=2.0)
    meas = _exact(truth, random_readings(rng, 4))
    closed = fit_position(meas, d0_mm=D0_MM)
    assert closed.method == "closed-form"
    _assert_plane_equal(closed, truth, 1e-9)
    for i in range(3):
        u_c, c_c, n_c = limb_closed_form(meas.p_mm, meas.d_mm[:, i], D0_MM[i], i)
        u_l, c_l, n_l = limb_least_squares(meas.p_mm, meas.d_mm[:, i], D0_MM[i], i)
        np.testing.assert_allclose(u_c, u_l, atol=1e-12)
        assert abs(c_c - c_l) < 1e-12 and abs(n_c - n_l) < 1e-9


def test_closed_form_handles_u_z_zero_where_the_papers_divisor_fails():
    """u12 = [1, 0, 0], u22 in the XY plane: eq. 12's division by u_i2,z is by 0."""
    normals = np.array([[1.0, 0.0, 0.0], [-np.sin(0.002), np.cos(0.002), 0.0], [0.0, 0.0, 1.0]])
    truth = PlaneParams(normals, np.radians([0.3, 0.2, 0.1]), [0.5, -0.3, 0.2], D0_MM)
    rng = np.random.default_rng(1)
    fit = fit_position(_exact(truth, random_readings(rng, 4)), d0_mm=D0_MM)
    _assert_plane_equal(fit, truth, 1e-9)


def test_closed_form_matches_the_papers_eq13_for_the_z_limb():
    """For the Z limb u_z ≈ 1, so eq. 13 as printed (÷ u_i2,z) is well posed: compare."""
    rng = np.random.default_rng(3)
    truth = random_plane(rng, angle_deg=1.0)
    meas = _exact(truth, random_readings(rng, 4))
    p, d = meas.p_mm, meas.d_mm[:, 2]
    dp = p[3] - p[:3]
    A = np.column_stack([dp[:, 0], dp[:, 1], -(d[3] - d[:3])])
    ux_uz, uy_uz, c_uz = np.linalg.solve(A, -dp[:, 2])
    u_paper = np.array([ux_uz, uy_uz, 1.0]) / np.linalg.norm([ux_uz, uy_uz, 1.0])
    u, c, _ = limb_closed_form(p, d, D0_MM[2], 2)
    np.testing.assert_allclose(u, u_paper, atol=1e-12)
    assert abs(c - c_uz / np.linalg.norm([ux_uz, uy_uz, 1.0])) < 1e-12


def test_noisy_recovery_is_within_the_reported_sigma():
    """Perturbed normals (±1°), |γ| 0.5–1°, 10 µm Gaussian tracker noise, 200 poses.

    12 parameters × 15 machines; error/σ is Student-t with 588 dof (≈ normal), so
    ~0.5 of 180 checks are expected beyond 3σ: we require at most 2 (tilts of u, s and
    n, the fit variables, compared in the fit's own tangent coordinates), none beyond
    4.5σ, and the mean z² in [0.6, 1.5].
    """
    rng = np.random.default_rng(77)
    z = []
    for seed in range(15):
        base = random_plane(rng, angle_deg=1.0, n_mm=2.0)
        gamma = np.radians(rng.uniform(0.5, 1.0, 3)) * rng.choice([-1, 1], 3)
        truth = PlaneParams(base.normals, gamma, base.n_mm, D0_MM)
        fit = fit_position(
            simulate_position(truth, n=200, noise_um=10.0, seed=seed, machine=BUILTIN), d0_mm=D0_MM
        )
        resid = fit.plane_residuals_mm.T.reshape(-1)
        sd = linearised_statistics(fit.jacobian, resid, fit.names).std
        for i in range(3):
            t = fit.tangents[i]
            du = truth.normals[i] - fit.params.normals[i]
            s_true = 1.0 - np.cos(truth.gamma_rad[i])
            err = [
                t[0] @ du,
                t[1] @ du,
                s_true - fit.x[4 * i + 2],
                truth.n_mm[i] - fit.x[4 * i + 3],
            ]
            z += list(np.array(err) / sd[4 * i : 4 * i + 4])
    z = np.abs(np.array(z))
    assert np.sum(z > 3) <= 2 and np.all(z < 4.5), (np.sum(z > 3), z.max())
    assert 0.6 < np.mean(z**2) < 1.5, np.mean(z**2)


def test_noise_making_cos_gamma_above_one_is_flagged_and_refitted():
    """γ = 0 exactly: noise gives c > 1 in about half the limbs; γ = 0 is returned."""
    truth = PlaneParams(np.eye(3), np.zeros(3), [0.1, 0.2, 0.3], D0_MM)
    seen = 0
    for seed in range(6):
        fit = fit_position(
            simulate_position(truth, n=60, noise_um=5.0, seed=seed, machine=BUILTIN), d0_mm=D0_MM
        )
        for limb, gamma in zip(fit.limbs, fit.params.gamma_rad, strict=True):
            if limb.gamma_at_zero:
                seen += 1
                assert limb.cos_gamma > 1.0 and gamma == 0.0
            assert np.isclose(np.linalg.norm(limb.u), 1.0)
        assert fit.rms_um < 5.0 * np.sqrt(3) * 1.5
    assert 3 <= seen <= 15


def test_coplanar_poses_name_the_limb_and_the_condition_number():
    rng = np.random.default_rng(4)
    truth = random_plane(rng)
    d = random_readings(rng, 20)
    d[:, 2] = 150.0  # every point on one Z plane
    with pytest.raises(InputError, match=r"limb 1 \(X\).*condition number"):
        fit_position(_exact(truth, d), d0_mm=D0_MM)


def test_repeated_poses_are_degenerate():
    rng = np.random.default_rng(5)
    truth = random_plane(rng)
    d = np.repeat(random_readings(rng, 3), 4, axis=0)
    with pytest.raises(InputError, match=r"limb 1 \(X\): degenerate.*condition number"):
        fit_position(_exact(truth, d), d0_mm=D0_MM)


def test_noisy_coplanar_poses_are_degenerate_too():
    rng = np.random.default_rng(6)
    truth = random_plane(rng)
    d = random_readings(rng, 30)
    d[:, 0] = 200.0
    meas = _exact(truth, d)
    noisy = PositionMeasurements(d, meas.p_mm + rng.normal(0, 0.01, meas.p_mm.shape))
    with pytest.raises(InputError, match="condition number"):
        fit_position(noisy, d0_mm=D0_MM)


def test_fewer_than_four_poses():
    rng = np.random.default_rng(7)
    meas = _exact(random_plane(rng), random_readings(rng, 3))
    with pytest.raises(InputError, match=r"limb 1 \(X\): 3 poses.*at least 4.*condition number"):
        fit_position(meas, d0_mm=D0_MM)


def test_closed_form_rejects_other_pose_counts():
    rng = np.random.default_rng(8)
    meas = _exact(random_plane(rng), random_readings(rng, 5))
    with pytest.raises(InputError, match="exactly 4 poses"):
        fit_position(meas, method="closed-form", d0_mm=D0_MM)


def test_fit_frame_and_readings_stay_in_the_stroke_box():
    meas = simulate_position(default_truth(), n=100, noise_um=0.0, seed=1, machine=BUILTIN)
    assert np.all(meas.d_mm >= 0) and np.all(meas.d_mm <= np.array(STROKES_MM))
