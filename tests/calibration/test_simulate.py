"""Simulated campaigns: the paper's pattern, true lengths, noise, stroke checks."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.campaigns.simulation import ballbar_pattern, simulate_ballbar, simulate_position
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import PlaneParams
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, STROKES_MM, default_truth
from tests.helpers import BUILTIN, eta_of, paper_bar_lengths, random_plane


def test_default_pattern_is_the_papers_campaign():
    pat = ballbar_pattern(BUILTIN)
    centre = np.array(BALL_CENTER_MM)
    assert pat.p_mm.shape == (32, 3)
    radius = np.linalg.norm(pat.p_mm - centre, axis=1)
    np.testing.assert_allclose(np.sort(radius), [100.0] * 16 + [150.0] * 16)
    assert np.all(pat.p_mm[:, 2] >= centre[2])  # upper hemispheres
    np.testing.assert_allclose(pat.d_mm, pat.p_mm - np.array(D0_MM))  # nominal IK, eq. 1
    assert np.all(pat.d_mm >= 0) and np.all(pat.d_mm <= np.array(STROKES_MM))
    for r in (100.0, 150.0):
        on = pat.radius_mm == r
        assert np.ptp(pat.elevation_deg[on]) > 60  # from near the equator to near the pole
        gaps = np.diff(np.sort(pat.azimuth_deg[on]))
        assert gaps.max() < 60  # no empty azimuth sector
    assert len({tuple(np.round(p, 6)) for p in pat.p_mm}) == 32


def test_reduced_truth_lengths_follow_eq15():
    truth = default_truth()
    meas = simulate_ballbar(truth, noise_um=0.0, machine=BUILTIN)
    expected = paper_bar_lengths(eta_of(truth, with_dl=True), meas.d_mm)
    np.testing.assert_allclose(meas.length_mm, expected, rtol=0, atol=1e-10)


def test_plane_truth_lengths_are_distances_to_the_fixed_ball():
    truth = random_plane(np.random.default_rng(1))
    meas = simulate_ballbar(truth, noise_um=0.0, machine=BUILTIN)
    rhs = (meas.d_mm + truth.d0_mm) * np.cos(truth.gamma_rad) + truth.n_mm
    p = np.linalg.solve(truth.normals, rhs.T).T
    expected = np.linalg.norm(p - np.array(BALL_CENTER_MM), axis=1)
    np.testing.assert_allclose(meas.length_mm, expected, rtol=0, atol=1e-10)


def test_noise_is_uniform_bounded_and_seeded():
    exact = simulate_ballbar(default_truth(), noise_um=0.0, machine=BUILTIN).length_mm
    noise_um = np.concatenate(
        [
            (simulate_ballbar(default_truth(), seed=s, machine=BUILTIN).length_mm - exact) * 1e3
            for s in range(50)
        ]
    )
    assert np.all(np.abs(noise_um) <= 0.5)
    assert abs(np.std(noise_um) - 0.5 / np.sqrt(3)) < 0.02  # uniform ±0.5: std 0.289
    a, b = (
        simulate_ballbar(default_truth(), seed=4, machine=BUILTIN),
        simulate_ballbar(default_truth(), seed=4, machine=BUILTIN),
    )
    np.testing.assert_array_equal(a.length_mm, b.length_mm)
    assert not np.array_equal(
        a.length_mm, simulate_ballbar(default_truth(), seed=5, machine=BUILTIN).length_mm
    )


def test_pose_outside_the_strokes_is_named():
    with pytest.raises(InputError, match=r"pose \d+ \(radius 150 mm.*d3 = .* outside the stroke"):
        simulate_ballbar(default_truth(), center_mm=(430, 430, -480), machine=BUILTIN)
    with pytest.raises(InputError, match=r"pose \d+ .*: d1 = -"):
        ballbar_pattern(BUILTIN, center_mm=(300, 430, -530), radii_mm=(100,), n=8)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"center_mm": (1, 2)}, "center"),
        ({"radii_mm": (-100, 150)}, "radii"),
        ({"radii_mm": (5,)}, "radii"),
        ({"n": 0}, "n: expected a positive integer"),
        ({"noise_um": -1}, "noise_um"),
    ],
)
def test_bad_simulation_arguments(kwargs, fragment):
    with pytest.raises(InputError, match=fragment):
        simulate_ballbar(default_truth(), BUILTIN, **kwargs)


def test_uneven_pose_counts_are_split_over_the_radii():
    pat = ballbar_pattern(BUILTIN, n=33)
    assert np.sum(pat.radius_mm == 100) == 17 and np.sum(pat.radius_mm == 150) == 16


def test_position_campaign_uses_the_true_model_and_its_noise():
    truth = PlaneParams(np.eye(3), np.radians([0.1, 0.2, 0.3]), [1.0, 2.0, 3.0], D0_MM)
    exact = simulate_position(truth, n=500, noise_um=0.0, seed=2, machine=BUILTIN)
    expected = (exact.d_mm + D0_MM) * np.cos(truth.gamma_rad) + truth.n_mm  # normals = I
    np.testing.assert_allclose(exact.p_mm, expected, atol=1e-12)
    assert np.all(exact.d_mm >= 0) and np.all(exact.d_mm <= np.array(STROKES_MM))
    gauss = simulate_position(truth, n=500, noise_um=10.0, seed=2, machine=BUILTIN)
    err = (gauss.p_mm - exact.p_mm) * 1e3
    assert abs(err.std() - 10.0) < 0.5
    uni = simulate_position(truth, n=500, noise_um=10.0, noise="uniform", seed=2, machine=BUILTIN)
    err = (uni.p_mm - exact.p_mm) * 1e3
    assert np.all(np.abs(err) <= 10.0) and abs(err.std() - 10 / np.sqrt(3)) < 0.3
    with pytest.raises(InputError, match="noise"):
        simulate_position(truth, noise="laplace", machine=BUILTIN)
