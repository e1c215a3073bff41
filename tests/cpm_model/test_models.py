"""Nominal, plane and reduced models: equations, numpy vs CasADi, round trips."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import PlaneParams, ReducedParams, reduced_normals
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel, bar_length_expr
from cpm_model.machines.builtin import D0_MM, default_truth, nominal_params
from tests.helpers import random_plane, random_readings, random_reduced


def _eval(fun: ca.Function, rows: np.ndarray) -> np.ndarray:
    return np.array(fun.map(rows.shape[0])(rows.T)).T


def test_nominal_is_eq1(rng):
    d = random_readings(rng, 50)
    model = NominalModel(nominal_params())
    np.testing.assert_array_equal(model.forward(d), d + np.array(D0_MM))
    np.testing.assert_allclose(model.inverse(model.forward(d)), d, atol=1e-12)
    np.testing.assert_allclose(_eval(model.forward_fun(), d), model.forward(d), atol=1e-12)
    np.testing.assert_allclose(_eval(model.inverse_fun(), d), model.inverse(d), atol=1e-12)


def test_plane_forward_satisfies_each_plane_equation(rng):
    for _ in range(20):
        prm = random_plane(rng)
        d = random_readings(rng, 40)
        p = PlaneModel(prm).forward(d)
        lhs = p @ prm.normals.T
        rhs = (d + prm.d0_mm) * np.cos(prm.gamma_rad) + prm.n_mm
        np.testing.assert_allclose(lhs, rhs, atol=1e-10)


def test_plane_inverse_is_eq7_and_round_trips(rng):
    prm = random_plane(rng)
    model = PlaneModel(prm)
    d = random_readings(rng, 100)
    np.testing.assert_allclose(model.inverse(model.forward(d)), d, atol=1e-10)
    p = model.forward(d)
    expected = np.array(
        [
            (prm.normals[i] @ p.T - prm.n_mm[i]) / np.cos(prm.gamma_rad[i]) - D0_MM[i]
            for i in range(3)
        ]
    ).T
    np.testing.assert_allclose(model.inverse(p), expected, atol=1e-12)


def test_plane_vectorised_over_leading_shape(rng):
    model = PlaneModel(random_plane(rng))
    d = random_readings(rng, 24).reshape(2, 3, 4, 3)
    p = model.forward(d)
    assert p.shape == d.shape
    np.testing.assert_allclose(p[1, 2, 3], model.forward(d[1, 2, 3]), atol=1e-12)
    assert model.inverse(p).shape == d.shape


def test_nominal_plane_equals_nominal_model(rng):
    prm = PlaneParams(normals=np.eye(3), gamma_rad=np.zeros(3), n_mm=np.zeros(3), d0_mm=D0_MM)
    d = random_readings(rng, 20)
    np.testing.assert_allclose(
        PlaneModel(prm).forward(d), NominalModel(nominal_params()).forward(d), atol=1e-12
    )


@pytest.mark.parametrize("seed", range(5))
def test_plane_casadi_matches_numpy(seed):
    rng = np.random.default_rng(seed)
    model = PlaneModel(random_plane(rng, angle_deg=2.0, n_mm=5.0))
    d = random_readings(rng, 200)
    p = model.forward(d)
    assert np.max(np.abs(_eval(model.forward_fun(), d) - p)) <= 1e-12
    assert np.max(np.abs(_eval(model.inverse_fun(), p) - model.inverse(p))) <= 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_reduced_casadi_matches_numpy(seed):
    rng = np.random.default_rng(100 + seed)
    prm = random_reduced(rng, angle_deg=2.0)
    model = ReducedModel(prm)
    d = random_readings(rng, 200)
    p = model.forward(d)
    assert np.max(np.abs(_eval(model.forward_fun(), d) - p)) <= 1e-12
    assert np.max(np.abs(_eval(model.inverse_fun(), p) - model.inverse(p))) <= 1e-12
    q = np.array([430.0, 430.0, -530.0])
    lengths = _eval(model.bar_length_fun(q), d).ravel()
    assert np.max(np.abs(lengths - model.bar_length(d, q))) <= 1e-12


def test_reduced_normals_are_the_reduced_frame_axes_rotated(rng):
    """u12 = X′; u22 = Y′ turned by θz about Z′ (in the X′Y′ plane); u32 = Z′ turned by
    θx about X′, then by θy about Y′ (rotations from Pinocchio's exp3)."""
    ex, ey, ez = np.eye(3)
    for theta in rng.uniform(-0.05, 0.05, (10, 3)):
        tx, ty, tz = theta
        u = reduced_normals(theta)
        np.testing.assert_array_equal(u[0], ex)
        np.testing.assert_allclose(u[1], pin.exp3(tz * ez) @ ey, rtol=0, atol=1e-15)
        u3 = pin.exp3(ty * ey) @ pin.exp3(tx * ex) @ ez
        np.testing.assert_allclose(u[2], u3, rtol=0, atol=1e-15)


def test_beta_order_is_eq14():
    prm = ReducedParams(gamma_rad=(1e-3, 2e-3, 3e-3), theta_rad=(4e-3, 5e-3, 6e-3), d0_mm=D0_MM)
    np.testing.assert_array_equal(prm.beta_rad, [1e-3, 2e-3, 6e-3, 3e-3, 4e-3, 5e-3])
    back = ReducedParams.from_beta(prm.beta_rad, d0_mm=D0_MM)
    np.testing.assert_array_equal(back.gamma_rad, prm.gamma_rad)
    np.testing.assert_array_equal(back.theta_rad, prm.theta_rad)


def test_bar_length_is_eq15(rng):
    prm = random_reduced(rng)
    model = ReducedModel(prm)
    q = np.array([430.0, 430.0, -530.0])
    d = random_readings(rng, 30)
    expected = np.linalg.norm(model.forward(d) - (q + prm.dq_mm), axis=1) - prm.dl_mm
    np.testing.assert_allclose(model.bar_length(d, q), expected, atol=1e-12)


def test_bar_length_expr_jacobian_matches_finite_differences(rng):
    prm = random_reduced(rng)
    eta = ca.SX.sym("eta", 10)
    d = ca.SX.sym("d", 3)
    q = ca.DM([430.0, 430.0, -530.0])
    expr = bar_length_expr(eta, ca.DM(D0_MM), q, d)
    jac = ca.Function("j", [eta, d], [ca.jacobian(expr, eta)])
    val = ca.Function("v", [eta, d], [expr])
    x0 = ReducedModel(prm).eta
    for di in random_readings(rng, 5):
        analytic = np.array(jac(x0, di)).ravel()
        fd = np.zeros(10)
        for k in range(10):
            h = 1e-7 if k < 6 else 1e-5
            e = np.zeros(10)
            e[k] = h
            fd[k] = (float(val(x0 + e, di)) - float(val(x0 - e, di))) / (2 * h)
        np.testing.assert_allclose(analytic, fd, rtol=1e-6, atol=1e-6)


def test_default_truth_is_the_papers_result():
    truth = default_truth()
    np.testing.assert_allclose(
        np.degrees(truth.beta_rad), [0.000, -0.001, 0.113, -0.006, -0.061, 0.133], atol=1e-12
    )
    np.testing.assert_allclose(truth.dq_mm, [-0.018, 0.017, 1.030])
    assert truth.dl_mm == 0.0


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"gamma_rad": (0, 0), "theta_rad": (0, 0, 0)}, "gamma_rad"),
        ({"gamma_rad": (0, 0, np.nan), "theta_rad": (0, 0, 0)}, "gamma_rad"),
        ({"gamma_rad": (0, 0, 2.0), "theta_rad": (0, 0, 0)}, "gamma"),
        ({"gamma_rad": (0, 0, 0), "theta_rad": (0, 0, 1.0)}, "theta"),
    ],
)
def test_reduced_params_reject_bad_values(kwargs, key):
    with pytest.raises(InputError, match=key):
        ReducedParams(d0_mm=D0_MM, **kwargs)


def test_plane_params_reject_non_unit_and_coplanar():
    with pytest.raises(InputError, match="unit"):
        PlaneParams(normals=2 * np.eye(3), gamma_rad=np.zeros(3), n_mm=np.zeros(3), d0_mm=D0_MM)
    coplanar = np.array([[1, 0, 0], [0, 1, 0], [np.sqrt(0.5), np.sqrt(0.5), 0]])
    with pytest.raises(InputError, match="coplanar"):
        PlaneParams(normals=coplanar, gamma_rad=np.zeros(3), n_mm=np.zeros(3), d0_mm=D0_MM)


def test_params_are_immutable():
    truth = default_truth()
    with pytest.raises(ValueError):
        truth.gamma_rad[0] = 1.0
