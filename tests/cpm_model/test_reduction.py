"""Plane → reduced map (section 4.2): ball-bar lengths are invariant."""

from __future__ import annotations

import numpy as np
import pytest

from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.plane_to_reduced import reduce_plane
from cpm_model.kinematics.reduced_model import ReducedModel
from tests.helpers import random_plane, random_readings

Q_NOMINAL = np.array([430.0, 430.0, -530.0])


@pytest.mark.parametrize("seed", range(10))
def test_bar_lengths_equal_through_plane_and_reduced(seed):
    rng = np.random.default_rng(seed)
    plane = random_plane(rng, angle_deg=1.0, n_mm=3.0)
    q_actual = Q_NOMINAL + rng.uniform(-2, 2, 3)
    reduced, frame = reduce_plane(plane, ball_center_base_mm=q_actual, ball_nominal_mm=Q_NOMINAL)
    d = random_readings(rng, 200)
    via_plane = np.linalg.norm(PlaneModel(plane).forward(d) - q_actual, axis=1)
    via_reduced = ReducedModel(reduced).bar_length(d, Q_NOMINAL)
    assert np.max(np.abs(via_plane - via_reduced)) <= 1e-9


def test_reduced_frame_maps_points_exactly(rng):
    plane = random_plane(rng, angle_deg=1.0, n_mm=3.0)
    reduced, frame = reduce_plane(plane)
    d = random_readings(rng, 50)
    p_base = PlaneModel(plane).forward(d)
    p_red = ReducedModel(reduced).forward(d)
    np.testing.assert_allclose(frame.to_reduced(p_base), p_red, atol=1e-9)
    np.testing.assert_allclose(frame.to_base(p_red), p_base, atol=1e-9)


def test_reduced_frame_definition(rng):
    plane = random_plane(rng, angle_deg=1.0)
    _, frame = reduce_plane(plane)
    u_red = plane.normals @ frame.rotation.T
    np.testing.assert_allclose(u_red[0], [1, 0, 0], atol=1e-15)
    assert abs(u_red[1, 2]) < 1e-15 and u_red[1, 1] > 0
    # The new origin lies on the three planes u_i2ᵀ p = n_i.
    np.testing.assert_allclose(plane.normals @ frame.origin_base_mm, plane.n_mm, atol=1e-12)


def test_gamma_is_unchanged_and_offsets_vanish(rng):
    plane = random_plane(rng)
    reduced, _ = reduce_plane(plane)
    np.testing.assert_array_equal(reduced.gamma_rad, plane.gamma_rad)
    np.testing.assert_array_equal(reduced.to_plane().n_mm, np.zeros(3))
