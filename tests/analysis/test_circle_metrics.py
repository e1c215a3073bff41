"""ISO 230-4 metrics and diagnostics against traces whose answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.circle_tests.error_sources import Backlash, ErrorSources, ServoLag
from analysis.circle_tests.metrics import (
    circle_metrics,
    fit_diagnostics,
    hysteresis_um,
    ls_circle,
    trace_metrics,
)
from analysis.circle_tests.simulation import PLANES, CircleSpec, run_circle_test
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import PlaneParams
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth, nominal_params
from tests.helpers import BUILTIN, reduced_circle_matrix

R_MM = 150.0
NOMINAL = NominalModel(nominal_params())
TRUTH = ReducedModel(default_truth())


def _squareness_plane(alpha_rad: float) -> PlaneModel:
    """Plane model whose Y-limb normal u22 is tilted by α in the XY plane."""
    normals = [[1.0, 0.0, 0.0], [-np.sin(alpha_rad), np.cos(alpha_rad), 0.0], [0.0, 0.0, 1.0]]
    return PlaneModel(
        PlaneParams(normals=normals, gamma_rad=np.zeros(3), n_mm=np.zeros(3), d0_mm=D0_MM)
    )


@pytest.mark.parametrize("plane", sorted(PLANES))
def test_metrics_of_the_affine_trace(plane):
    n = 360
    metrics = circle_metrics(
        run_circle_test(
            TRUTH,
            NOMINAL,
            CircleSpec(plane=plane, points=n, radius_mm=150.0, center_mm=BALL_CENTER_MM),
            machine=BUILTIN,
        )
    )
    a, b = PLANES[plane]
    phi = 2 * np.pi * np.arange(n) / n
    u = np.zeros((n, 3))
    u[:, a], u[:, b] = np.cos(phi), np.sin(phi)
    a_mat = reduced_circle_matrix()
    exact = R_MM * (np.linalg.norm(u @ a_mat.T, axis=1) - 1.0) * 1000.0
    # The trace is even under φ → φ + π, so the LS centre is the pivot and G is its range.
    assert metrics.max_abs_radial_error_um == pytest.approx(np.max(np.abs(exact)), abs=1e-6)
    for m in (metrics.ccw, metrics.cw):
        assert m.circular_deviation_G_um == pytest.approx(np.ptp(exact), abs=1e-6)
        assert m.F_max_um == pytest.approx(exact.max(), abs=1e-6)
        assert m.F_min_um == pytest.approx(exact.min(), abs=1e-6)
        assert np.max(np.abs(m.ls_center_um)) < 1e-6
    assert metrics.bidirectional_G_um == pytest.approx(np.ptp(exact), abs=1e-6)
    assert metrics.hysteresis_H_um < 1e-6
    # squareness = 2 q / R with q the sin 2φ Fourier coefficient of the trace
    q_um = 2.0 / n * np.sum(exact * np.sin(2 * phi))
    assert metrics.squareness_um_per_m == pytest.approx(2000.0 * q_um / R_MM, abs=1e-6)
    # and, to first order, α = E_ab + E_ba of E = A − I
    e = a_mat - np.eye(3)
    first = 1e6 * (e[a, b] + e[b, a])
    assert abs(metrics.squareness_um_per_m - first) < 2e6 * np.linalg.norm(e, 2) ** 2
    m_cos = 2.0 / n * np.sum(exact * np.cos(2 * phi))
    assert metrics.diagnostics.scale_mismatch_um == pytest.approx(m_cos, abs=1e-6)


@pytest.mark.parametrize("alpha_urad", [200.0, -350.0])
def test_pure_squareness(alpha_urad):
    alpha = alpha_urad * 1e-6
    truth = _squareness_plane(alpha)
    # the actual motions of the X and Y actuators are at 90° − α (closed up for α > 0)
    ex = truth.forward([1.0, 0.0, 0.0]) - truth.forward([0.0, 0.0, 0.0])
    ey = truth.forward([0.0, 1.0, 0.0]) - truth.forward([0.0, 0.0, 0.0])
    angle = np.arccos(ex @ ey / np.linalg.norm(ex) / np.linalg.norm(ey))
    assert np.pi / 2 - angle == pytest.approx(alpha, rel=1e-9)
    test = run_circle_test(
        truth, NOMINAL, spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM), machine=BUILTIN
    )
    for tr in test.traces:
        expected = R_MM * 1000.0 * alpha / 2 * np.sin(2 * tr.angle_rad)
        np.testing.assert_allclose(tr.radial_um, expected, atol=0.01)
    metrics = circle_metrics(test)
    diag = metrics.diagnostics
    assert metrics.squareness_um_per_m == pytest.approx(alpha_urad, abs=0.05)
    assert diag.squareness_um == pytest.approx(R_MM * 1000.0 * alpha / 2, abs=0.005)
    assert abs(diag.scale_mismatch_um_per_m) < 0.1
    assert diag.servo_mismatch_um == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(diag.reversal_um, 0.0, atol=1e-9)
    assert metrics.max_abs_radial_error_um == pytest.approx(abs(alpha) * R_MM * 500.0, abs=0.01)


def test_scale_error_of_one_axis():
    gamma1 = np.radians(1.0)  # the X limb's plane moves cos γ1 per mm of reading
    truth = PlaneModel(
        PlaneParams(normals=np.eye(3), gamma_rad=(gamma1, 0.0, 0.0), n_mm=np.zeros(3), d0_mm=D0_MM)
    )
    eps = np.cos(gamma1) - 1.0
    diag = circle_metrics(
        run_circle_test(
            truth,
            NOMINAL,
            spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
            machine=BUILTIN,
        )
    ).diagnostics
    assert diag.scale_mismatch_um_per_m == pytest.approx(eps * 1e6, abs=0.2)
    assert diag.radius_offset_um == pytest.approx(R_MM * 1000.0 * eps / 2, abs=0.01)
    assert abs(diag.squareness_um_per_m) < 1e-6


def test_ls_circle_finds_an_offset_circle():
    n, e_um, dr_um = 720, np.array([3.0, -2.0]), 5.0
    phi = 2 * np.pi * np.arange(n) / n
    # a true circle of radius R + 5 µm about e, sampled by a ball-bar pivoting at 0
    q = e_um / 1000.0 + (R_MM + dr_um / 1000.0) * np.column_stack([np.cos(phi), np.sin(phi)])
    radial = (np.linalg.norm(q, axis=1) - R_MM) * 1000.0
    centre, rho, dist = ls_circle(phi, radial, R_MM)
    np.testing.assert_allclose(centre, e_um, atol=1e-3)
    # the ball-bar reconstruction (R + Δr) u(φ) is off the true circle by O(|e|²/R)
    assert rho == pytest.approx(R_MM + dr_um / 1000.0, abs=np.sum((e_um / 1000.0) ** 2) / R_MM)
    m = trace_metrics(phi, radial, R_MM)
    assert m.circular_deviation_G_um < 1e-3
    assert m.F_max_um == pytest.approx(dr_um + np.hypot(*e_um), abs=1e-3)
    assert m.F_min_um == pytest.approx(dr_um - np.hypot(*e_um), abs=1e-3)


def test_hysteresis_is_the_largest_difference_at_equal_angles():
    n = 360
    phi = 2 * np.pi * np.arange(n) / n
    base = 4.0 * np.sin(2 * phi)
    bump = 3.0 * np.exp(-(((phi - 1.0) / 0.1) ** 2))
    cw_phi = np.mod(-phi, 2 * np.pi)  # CW travel order, same angles
    cw = 4.0 * np.sin(2 * cw_phi) + 3.0 * np.exp(-(((cw_phi - 1.0) / 0.1) ** 2))
    assert hysteresis_um(phi, base, cw_phi, cw) == pytest.approx(np.max(bump), abs=1e-12)
    # different grids (CW shifted by half a step): linear interpolation, whose error is
    # at most h²/8 max|f''| with f'' ≤ 3·2/0.1² (bump) + 16 (base)
    half = phi + np.pi / n
    cw2 = 4.0 * np.sin(2 * half) + 3.0 * np.exp(-(((half - 1.0) / 0.1) ** 2))
    h = 2 * np.pi / n
    tol = h**2 / 8 * (600.0 + 16.0)
    assert hysteresis_um(phi, base, half, cw2) == pytest.approx(np.max(bump), abs=tol)


def test_fit_recovers_known_coefficients():
    n = 180
    phi = 2 * np.pi * np.arange(n) / n

    def trace(s):
        arriving = phi - s * 1e-6  # at a reversal sample: the direction it arrives in
        return (
            0.7
            + 1.5 * np.cos(phi)
            - 2.5 * np.sin(phi)
            + 3.0 * np.cos(2 * phi)
            - 4.0 * np.sin(2 * phi)
            + 0.3 * np.cos(3 * phi)
            + 0.4 * np.sin(3 * phi)
            + 0.5 * np.sin(4 * phi)
            + s * 2.0 * np.sin(2 * phi)
            + s * 3.5 * np.sign(np.sin(arriving)) * np.cos(phi)
            - s * 1.5 * np.sign(np.cos(arriving)) * np.sin(phi)
        )

    d = fit_diagnostics(phi, trace(1.0), phi, trace(-1.0), 100.0, ("Y", "Z"))
    assert d.radius_offset_um == pytest.approx(0.7)
    assert d.centre_offset_um == pytest.approx((1.5, -2.5))
    assert d.scale_mismatch_um == pytest.approx(3.0)
    assert d.scale_mismatch_um_per_m == pytest.approx(60.0)
    assert d.squareness_um_per_m == pytest.approx(-80.0)
    assert d.harmonic3_um == pytest.approx(0.5)
    assert d.harmonic4_um == pytest.approx(0.5)
    assert d.servo_mismatch_um == pytest.approx(4.0)
    assert d.reversal_um == pytest.approx((7.0, 3.0))
    assert d.residual_rms_um < 1e-9
    assert set(d.to_dict()["reversal_um"]) == {"Y", "Z"}


def _backlash_first_order_um(phi, s, b_um):
    """Radial error of a centred play b (X, Y) at φ, travelling CCW (s = +1) or CW (s = −1).

    The carriage lags by b/2 against the velocity it arrives with; to first order the
    radial error is e_x cos φ + e_y sin φ (nominal axes, A ≈ I).
    """
    arriving = phi - s * 1e-9
    v_x, v_y = -s * np.sin(arriving), s * np.cos(arriving)
    e_x, e_y = -b_um[0] / 2 * np.sign(v_x), -b_um[1] / 2 * np.sign(v_y)
    return e_x * np.cos(phi) + e_y * np.sin(phi)


def test_backlash_shows_in_h_and_not_in_the_kinematic_terms():
    b_um = (12.0, 8.0, 0.0)
    base_test = run_circle_test(
        TRUTH, NOMINAL, spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM), machine=BUILTIN
    )
    base = circle_metrics(base_test)
    test = run_circle_test(
        TRUTH,
        NOMINAL,
        sources=ErrorSources(backlash=Backlash(b_um)),
        spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
        machine=BUILTIN,
    )
    with_b = circle_metrics(test)
    phi = 2 * np.pi * np.arange(360) / 360
    diff = _backlash_first_order_um(phi, 1.0, b_um) - _backlash_first_order_um(phi, -1.0, b_um)
    # ≈ 11.86 µm (12 cos 1° − 8 sin 1°): at the reversal sample itself both directions agree
    assert with_b.hysteresis_H_um == pytest.approx(np.max(np.abs(diff)), abs=0.05)
    for tr0, tr, s in zip(base_test.traces, test.traces, (1.0, -1.0), strict=True):
        expected = _backlash_first_order_um(tr.angle_rad, s, b_um)
        np.testing.assert_allclose(tr.radial_um - tr0.radial_um, expected, atol=0.05)
    assert with_b.diagnostics.reversal_um == pytest.approx((12.0, 8.0), rel=1e-3)
    # The reversal terms are odd in the direction, the kinematic ones even: unchanged.
    # (A play wider than √(2b/R) rad of travel, the dead band, would leak a little.)
    d0, d1 = base.diagnostics, with_b.diagnostics
    assert abs(d1.squareness_um - d0.squareness_um) < 0.005
    assert abs(d1.scale_mismatch_um - d0.scale_mismatch_um) < 0.005
    assert abs(d1.harmonic4_um - d0.harmonic4_um) < 0.005
    assert base.hysteresis_H_um < 1e-6


def test_servo_mismatch_is_direction_dependent_sin_2phi():
    e_um = 20.0  # X follows 20 µm late at the feed, Y not at all
    base = run_circle_test(
        TRUTH, NOMINAL, spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM), machine=BUILTIN
    )
    test = run_circle_test(
        TRUTH,
        NOMINAL,
        sources=ErrorSources(servo_lag=ServoLag((e_um, 0, 0))),
        spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
        machine=BUILTIN,
    )
    for tr0, tr, s in zip(base.traces, test.traces, (1.0, -1.0), strict=True):
        expected = s * e_um / 2 * np.sin(2 * tr.angle_rad)
        np.testing.assert_allclose(tr.radial_um - tr0.radial_um, expected, atol=0.1)
    m0, m = circle_metrics(base), circle_metrics(test)
    assert m.diagnostics.servo_mismatch_um == pytest.approx(e_um, rel=0.01)
    assert m.hysteresis_H_um == pytest.approx(e_um, rel=0.01)
    assert m.squareness_um_per_m == pytest.approx(m0.squareness_um_per_m, abs=0.01)


def test_metrics_dict_keys():
    out = circle_metrics(
        run_circle_test(
            TRUTH,
            NOMINAL,
            CircleSpec(points=64, radius_mm=150.0, center_mm=BALL_CENTER_MM),
            machine=BUILTIN,
        )
    ).to_dict()
    for key in (
        "max_abs_radial_error_um",
        "circular_deviation_G_um",
        "bidirectional_G_um",
        "hysteresis_H_um",
        "squareness_um_per_m",
        "F_max_um",
        "F_min_um",
    ):
        assert isinstance(out[key], float)
    assert set(out["per_direction"]) == {"ccw", "cw"}
    assert "circular_deviation_G_um" in out["per_direction"]["cw"]
    assert {"squareness_um", "scale_mismatch_um_per_m", "reversal_um"} <= set(out["diagnostics"])
