"""Covariance, correlation and observability indices against hand computations."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.statistics.identifiability import linearised_statistics, observability_indices


def test_indices_of_known_singular_values():
    sv = np.array([4.0, 2.0, 1.0])
    obs = observability_indices(sv, n_rows=16)
    assert obs["O1_borm_menq"] == pytest.approx((4 * 2 * 1) ** (1 / 3) / 4)
    assert obs["O2_driels_pathre"] == pytest.approx(1 / 4)
    assert obs["O3_nahvi_hollerbach"] == pytest.approx(1.0)
    assert obs["O4_noise_amplification"] == pytest.approx(1 / 4)
    assert obs["O5_sun_hollerbach"] == pytest.approx(1 / (1 / 4 + 1 / 2 + 1))


def test_linear_least_squares_statistics(rng):
    """cov = σ² (JᵀJ)⁻¹ with σ² = SSR/(m − p), whatever the column units."""
    J = rng.normal(size=(40, 4)) * [1e3, 1.0, 1e-3, 10.0]
    r = rng.normal(size=40) * 0.01
    ident = linearised_statistics(J, r, ("a", "b", "c", "d"))
    sigma2 = r @ r / 36
    cov = sigma2 * np.linalg.inv(J.T @ J)
    np.testing.assert_allclose(ident.covariance, cov, rtol=1e-9)
    np.testing.assert_allclose(ident.std, np.sqrt(np.diag(cov)), rtol=1e-9)
    sd = np.sqrt(np.diag(cov))
    np.testing.assert_allclose(ident.correlation, cov / np.outer(sd, sd), rtol=1e-9, atol=1e-12)
    Js = J / np.linalg.norm(J, axis=0)
    np.testing.assert_allclose(ident.singular_values, np.linalg.svd(Js, compute_uv=False))
    assert ident.condition_number == pytest.approx(np.linalg.cond(Js))
    assert ident.sigma_residual == pytest.approx(np.sqrt(sigma2))


def test_correlated_pairs_and_rank_deficiency(rng):
    a = rng.normal(size=30)
    J = np.column_stack([a, a + 1e-3 * rng.normal(size=30), rng.normal(size=30)])
    ident = linearised_statistics(J, rng.normal(size=30), ("x", "y", "z"))
    pairs = ident.correlated_pairs()
    assert pairs and pairs[0][:2] == ("x", "y") and abs(pairs[0][2]) > 0.95
    J[:, 1] = 2 * J[:, 0]
    ident = linearised_statistics(J, rng.normal(size=30), ("x", "y", "z"))
    assert ident.condition_number == np.inf
    assert np.isinf(ident.std[0]) and np.isinf(ident.std[1]) and np.isfinite(ident.std[2])


def test_without_redundancy_sigma_is_unknown():
    ident = linearised_statistics(np.eye(3) * [1.0, 2.0, 4.0], np.zeros(3), ("a", "b", "c"))
    assert np.isnan(ident.sigma_residual) and np.all(np.isnan(ident.std))
    np.testing.assert_allclose(ident.singular_values, [1.0, 1.0, 1.0])
    np.testing.assert_allclose(ident.correlation, np.eye(3))


def test_schur_combinations_invert_the_extra_block_of_the_covariance():
    """[(JᵀJ)⁻¹]_ee = S⁻¹ (block inverse): V diag(1/λ) Vᵀ equals that block."""
    from calibration.statistics.identifiability import schur_combinations

    rng = np.random.default_rng(4)
    jx, je = rng.normal(size=(40, 6)), rng.normal(size=(40, 3))
    lam, vec = schur_combinations(jx, je)
    j = np.hstack([jx, je])
    block = np.linalg.inv(j.T @ j)[6:, 6:]
    np.testing.assert_allclose(vec @ np.diag(1.0 / lam) @ vec.T, block, rtol=1e-9)
    assert np.all(np.diff(lam) <= 0)
    np.testing.assert_allclose(vec.T @ vec, np.eye(3), atol=1e-12)
    assert np.all(vec[np.argmax(np.abs(vec), axis=0), range(3)] > 0)
