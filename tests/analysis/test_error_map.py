"""Workspace error maps and the propagated position accuracy of a calibration.

The covariance propagation is checked against the empirical spread of the
position error at held-out poses over many simulated calibrations, in two ways:
(1) parameter sets drawn from the covariance itself (cheap and exact in law), and
(2) genuine ball-bar identifications of the paper's 32-pose campaign with 0.5 µm
noise, fitted here by a small Gauss–Newton loop (the calibration package is
written in parallel and not used), against Σ = σ² (JᵀJ)⁻¹ of that campaign.
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.accuracy.workspace_map import (
    commanded_grid_mm,
    position_error_map,
    save_map_slices_png,
    stroke_grid,
)
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import (
    BALL_CENTER_MM,
    D0_MM,
    STROKES_MM,
    default_truth,
    nominal_params,
)
from tests.helpers import (
    eta_jacobian_fun,
    eta_position_sigma_mm,
    paper_bar_lengths,
    random_plane,
    random_readings,
)

NOMINAL = NominalModel(nominal_params())
TRUTH_PARAMS = ReducedParams(
    gamma_rad=np.radians([0.3, -0.2, 0.5]),
    theta_rad=np.radians([0.05, -0.03, 0.1]),
    d0_mm=D0_MM,
    dq_mm=(0.02, -0.01, 0.5),
)


def _reduced_from_eta(eta) -> ReducedModel:
    return ReducedModel(
        ReducedParams.from_beta(eta[:6], d0_mm=D0_MM, dq_mm=eta[6:9], dl_mm=float(eta[9]))
    )


def _rotation(axis, angle_rad) -> np.ndarray:
    k = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle_rad) * kx + (1 - np.cos(angle_rad)) * kx @ kx


def test_grid_shapes_and_commanded_points():
    axes = stroke_grid(50.0, strokes_mm=STROKES_MM)
    assert [len(a) for a in axes] == [9, 9, 7]
    assert [len(a) for a in stroke_grid(30.0, strokes_mm=STROKES_MM)] == [15, 15, 11]
    wmap = position_error_map(
        ReducedModel(default_truth()), NOMINAL, spacing_mm=50.0, strokes_mm=STROKES_MM, d0_mm=D0_MM
    )
    assert wmap.value_um.shape == (9, 9, 7)
    assert wmap.p_cmd_mm.shape == (9, 9, 7, 3)
    np.testing.assert_allclose(wmap.p_cmd_mm[0, 0, 0], D0_MM)
    np.testing.assert_allclose(wmap.p_cmd_mm[-1, -1, -1], np.add(D0_MM, STROKES_MM))
    np.testing.assert_allclose(wmap.p_cmd_mm[2, 3, 4], np.add(D0_MM, [100.0, 150.0, 200.0]))
    with pytest.raises(InputError, match="spacing"):
        stroke_grid(0.0, strokes_mm=STROKES_MM)
    with pytest.raises(InputError, match="align"):
        position_error_map(NOMINAL, NOMINAL, align="best", strokes_mm=STROKES_MM, d0_mm=D0_MM)


def test_before_map_is_the_affine_error_and_after_is_zero():
    truth = ReducedModel(default_truth())
    wmap = position_error_map(truth, NOMINAL, spacing_mm=50.0, strokes_mm=STROKES_MM, d0_mm=D0_MM)
    # p_act = N⁻¹ diag(cos γ) p for the nominal controller (n = 0), N from section 4.2
    g1, g2, g3 = default_truth().gamma_rad
    tx, ty, tz = default_truth().theta_rad
    normals = np.array(
        [
            [1.0, 0.0, 0.0],
            [-np.sin(tz), np.cos(tz), 0.0],
            [np.cos(tx) * np.sin(ty), -np.sin(tx), np.cos(tx) * np.cos(ty)],
        ]
    )
    a_mat = np.linalg.solve(normals, np.diag(np.cos([g1, g2, g3])))
    p = wmap.p_cmd_mm
    expected = np.linalg.norm(p @ (a_mat - np.eye(3)).T, axis=-1) * 1000.0
    np.testing.assert_allclose(wmap.value_um, expected, rtol=1e-9)
    after = position_error_map(truth, truth, spacing_mm=50.0, strokes_mm=STROKES_MM, d0_mm=D0_MM)
    assert after.max_um < 1e-6


def test_alignment_removes_a_rigid_frame_change(rng):
    ctrl = random_plane(rng)
    q, t = _rotation([0.3, -1.0, 0.5], np.radians(0.2)), np.array([0.4, -0.3, 1.1])
    # the same planes seen in a frame p' = Q p + t: u'_i = Q u_i, n'_i = n_i + u'_i · t
    normals = ctrl.normals @ q.T
    truth = PlaneParams(
        normals=normals, gamma_rad=ctrl.gamma_rad, n_mm=ctrl.n_mm + normals @ t, d0_mm=D0_MM
    )
    args = (PlaneModel(truth), PlaneModel(ctrl))
    raw = position_error_map(*args, spacing_mm=100.0, strokes_mm=STROKES_MM, d0_mm=D0_MM)
    p = raw.p_cmd_mm
    expected = np.linalg.norm(p @ (q - np.eye(3)).T + t, axis=-1) * 1000.0
    np.testing.assert_allclose(raw.value_um, expected, rtol=1e-8)
    centre = np.add(D0_MM, np.array(STROKES_MM) / 2)
    centred = position_error_map(
        *args, spacing_mm=100.0, align="centre", strokes_mm=STROKES_MM, d0_mm=D0_MM
    )
    expected = np.linalg.norm((p - centre) @ (q - np.eye(3)).T, axis=-1) * 1000.0
    np.testing.assert_allclose(centred.value_um, expected, rtol=1e-7, atol=1e-6)
    assert (
        position_error_map(
            *args, spacing_mm=100.0, align="rigid", strokes_mm=STROKES_MM, d0_mm=D0_MM
        ).max_um
        < 1e-6
    )


def test_jacobian_matches_finite_differences(rng):
    eta = ReducedModel(TRUTH_PARAMS).eta
    d = random_readings(rng, 5)
    jac_fun = eta_jacobian_fun(D0_MM)
    for dk in d:
        jac = np.array(jac_fun(eta, dk))
        fd = np.zeros((3, 10))
        for j in range(10):
            h = 1e-5  # rad or mm: truncation ~ h^2 |p'''|, rounding ~ 1e-16 |p| / h
            step = np.zeros(10)
            step[j] = h
            fd[:, j] = (
                _reduced_from_eta(eta + step).forward(dk)
                - _reduced_from_eta(eta - step).forward(dk)
            ) / (2 * h)
        np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(jac[:, 6:], 0.0)


def _empirical_sigma(eta_draws, p_cmd) -> np.ndarray:
    truth = ReducedModel(TRUTH_PARAMS)
    errors = np.array(
        [truth.forward(_reduced_from_eta(e).inverse(p_cmd)) - p_cmd for e in eta_draws]
    )
    return errors.std(axis=0)


@pytest.mark.slow
def test_sigma_matches_the_spread_of_parameter_draws(rng):
    sd = np.concatenate(
        [np.radians([0.015, 0.015, 0.0002, 0.015, 0.0002, 0.0002]), [1e-3, 2e-3, 1e-3, 0.0]]
    )
    corr_factor = rng.normal(size=(10, 10))
    corr = corr_factor @ corr_factor.T + 10 * np.eye(10)
    corr /= np.sqrt(np.outer(np.diag(corr), np.diag(corr)))
    cov = corr * np.outer(sd, sd)
    eta0 = ReducedModel(TRUTH_PARAMS).eta
    draws = rng.multivariate_normal(eta0, cov, size=3000)
    p_cmd = ReducedModel(TRUTH_PARAMS).forward(random_readings(rng, 20))  # held-out poses
    predicted = eta_position_sigma_mm(TRUTH_PARAMS, cov, ReducedModel(TRUTH_PARAMS).inverse(p_cmd))
    np.testing.assert_allclose(_empirical_sigma(draws, p_cmd), predicted, rtol=0.07)
    # a 6x6 β′ covariance gives the same (positions do not depend on δq, δl)
    np.testing.assert_allclose(
        eta_position_sigma_mm(TRUTH_PARAMS, cov[:6, :6], np.zeros(3)),
        eta_position_sigma_mm(TRUTH_PARAMS, cov, np.zeros(3)),
    )


def _ballbar_poses() -> np.ndarray:
    """32 readings on spheres of radius 100 and 150 mm about q̄ (nominal positions)."""
    k = np.arange(16) + 0.5
    z = 1 - 2 * k / 16
    az = np.pi * (1 + 5**0.5) * k
    s = np.column_stack([np.sqrt(1 - z**2) * np.cos(az), np.sqrt(1 - z**2) * np.sin(az), z])
    points = np.vstack([BALL_CENTER_MM + 100.0 * s, BALL_CENTER_MM + 150.0 * s])
    return points - np.array(D0_MM)


def _bar_lengths(eta9, d) -> np.ndarray:
    """Eq. 15 in numpy (δl fixed at 0 as in the paper) [mm]."""
    return paper_bar_lengths(eta9, d, BALL_CENTER_MM, D0_MM)


def _bar_jacobian(eta9, d) -> np.ndarray:
    cols = []
    for j in range(9):
        h = 1e-7 if j < 6 else 1e-5
        step = np.zeros(9)
        step[j] = h
        cols.append((_bar_lengths(eta9 + step, d) - _bar_lengths(eta9 - step, d)) / (2 * h))
    return np.column_stack(cols)


@pytest.mark.slow
def test_sigma_matches_the_spread_of_simulated_ballbar_calibrations(rng):
    noise_mm = 0.5e-3
    d = _ballbar_poses()
    eta_true = ReducedModel(TRUTH_PARAMS).eta[:9]
    l_true = _bar_lengths(eta_true, d)
    jac = _bar_jacobian(eta_true, d)
    cov = np.zeros((10, 10))
    cov[:9, :9] = noise_mm**2 * np.linalg.inv(jac.T @ jac)
    fits = []
    for _ in range(250):
        measured = l_true + rng.normal(0.0, noise_mm, l_true.shape)
        eta = eta_true.copy()
        for _ in range(4):  # Gauss–Newton from the truth
            j = _bar_jacobian(eta, d)
            eta = eta + np.linalg.lstsq(j, measured - _bar_lengths(eta, d), rcond=None)[0]
        fits.append(np.append(eta, 0.0))
    p_cmd = ReducedModel(TRUTH_PARAMS).forward(random_readings(rng, 15))  # held-out poses
    predicted = eta_position_sigma_mm(TRUTH_PARAMS, cov, ReducedModel(TRUTH_PARAMS).inverse(p_cmd))
    empirical = _empirical_sigma(fits, p_cmd)
    # 250 fits: the standard deviation of an estimated σ is ≈ 4.5 %
    np.testing.assert_allclose(empirical, predicted, rtol=0.2)
    assert np.mean(empirical / predicted) == pytest.approx(1.0, abs=0.06)


@pytest.mark.slow
def test_slices_png(tmp_path):
    before = position_error_map(
        ReducedModel(default_truth()), NOMINAL, spacing_mm=100.0, strokes_mm=STROKES_MM, d0_mm=D0_MM
    )
    centred = position_error_map(
        ReducedModel(default_truth()),
        NOMINAL,
        spacing_mm=100.0,
        align="centre",
        strokes_mm=STROKES_MM,
        d0_mm=D0_MM,
    )
    assert before.value_um.shape == (5, 5, 4)
    path = save_map_slices_png([before, centred], tmp_path / "maps.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(InputError, match="exists"):
        save_map_slices_png([before], path)
    assert commanded_grid_mm(stroke_grid(200.0, strokes_mm=STROKES_MM), d0_mm=D0_MM).shape == (
        3,
        3,
        3,
        3,
    )
