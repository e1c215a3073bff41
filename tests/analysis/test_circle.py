"""Circular-test simulation against independent computations.

The plane and reduced models are affine, so p_act − c_act = A (p_cmd − c_cmd) with
A = N_t⁻¹ C_t C_c⁻¹ N_c (N: rows u_i2, C = diag cos γ; truth t, controller c). A
is built from the parameters directly (tests/helpers.py, normals written from the
section 4.2 formulas), and the radial trace R (‖A u(φ)‖ − 1) compared with the
simulation.
"""

from __future__ import annotations

import numpy as np
import pytest

from analysis.circle_tests.error_sources import Backlash, CyclicError, ErrorSources, ServoLag
from analysis.circle_tests.simulation import PLANES, CircleSpec, check_strokes, run_circle_test
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import (
    BALL_CENTER_MM,
    default_truth,
    nominal_params,
)
from tests.helpers import (
    BUILTIN,
    analytic_radial_um,
    plane_linear_parts,
    random_plane,
    random_reduced,
    reduced_circle_matrix,
)

R_MM = 150.0
NOMINAL = NominalModel(nominal_params())


@pytest.mark.parametrize("plane", sorted(PLANES))
def test_trace_equals_the_analytic_affine_trace(plane):
    test = run_circle_test(
        ReducedModel(default_truth()),
        NOMINAL,
        CircleSpec(plane=plane, radius_mm=150.0, center_mm=BALL_CENTER_MM),
        machine=BUILTIN,
    )
    a_mat = reduced_circle_matrix()
    # |‖(I + E)u‖ − 1 − uᵀEu| ≤ ‖E‖² (1 + O(‖E‖)) for a unit u
    bound = 1.01 * R_MM * np.linalg.norm(a_mat - np.eye(3), 2) ** 2 * 1000.0
    for tr in test.traces:
        exact, first = analytic_radial_um(a_mat, plane, tr.angle_rad)
        np.testing.assert_allclose(tr.radial_um, exact, atol=1e-6)
        assert np.max(np.abs(tr.radial_um - first)) < bound


def test_trace_with_plane_models_on_both_sides(rng):
    truth, ctrl = random_plane(rng), random_plane(rng)
    spec = CircleSpec(plane="ZX", radius_mm=100.0, points=90, center_mm=BALL_CENTER_MM)
    test = run_circle_test(PlaneModel(truth), PlaneModel(ctrl), spec, machine=None)
    fwd_t, _ = plane_linear_parts(truth.normals, truth.gamma_rad)
    _, inv_c = plane_linear_parts(ctrl.normals, ctrl.gamma_rad)
    for tr in test.traces:
        exact, _ = analytic_radial_um(fwd_t @ inv_c, "ZX", tr.angle_rad, 100.0)
        np.testing.assert_allclose(tr.radial_um, exact, atol=1e-6)


@pytest.mark.parametrize("plane", sorted(PLANES))
def test_perfect_compensation_leaves_nothing(plane, rng):
    truth = ReducedModel(default_truth())
    # YZ and ZX circles about q̄ need d3 ≈ 301.5 mm from the truth's own IK: smaller radius.
    spec = CircleSpec(
        plane=plane, radius_mm=R_MM if plane == "XY" else 140.0, center_mm=BALL_CENTER_MM
    )
    test = run_circle_test(truth, truth, spec, machine=BUILTIN)
    assert max(np.max(np.abs(tr.radial_um)) for tr in test.traces) < 0.01
    plane_truth = PlaneModel(random_plane(rng))
    test = run_circle_test(plane_truth, plane_truth, spec, machine=None)
    assert max(np.max(np.abs(tr.radial_um)) for tr in test.traces) < 0.01


def test_pivot_is_the_actual_centre_and_points_are_commanded():
    truth = ReducedModel(default_truth())
    test = run_circle_test(
        truth, NOMINAL, spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM), machine=BUILTIN
    )
    c = np.array(BALL_CENTER_MM)
    np.testing.assert_allclose(test.center_actual_mm, truth.forward(c - nominal_params().d0_mm))
    ccw, cw = test.traces
    np.testing.assert_allclose(ccw.angle_rad[:3], np.radians([0.0, 1.0, 2.0]))
    np.testing.assert_allclose(cw.angle_rad[:3], np.radians([0.0, 359.0, 358.0]))
    np.testing.assert_allclose(ccw.p_cmd_mm[90], c + [0.0, R_MM, 0.0], atol=1e-12)
    np.testing.assert_allclose(ccw.p_act_mm, truth.forward(ccw.p_cmd_mm - nominal_params().d0_mm))


def test_circle_outside_the_strokes_names_the_first_point():
    spec = CircleSpec(radius_mm=210.0, center_mm=BALL_CENTER_MM)  # x reading spans 205 ± 210 mm
    with pytest.raises(InputError, match=r"point 0 at 0\.000 deg.*d1 = 415\.0000 mm.*\[0, 400\]"):
        check_strokes(NOMINAL, spec, machine=BUILTIN)
    # YZ about z = -520: d3 = 160 + 150 sin φ first exceeds 300 at φ = 69° (160 + 140.0371 mm).
    spec = CircleSpec(plane="YZ", center_mm=(430.0, 430.0, -520.0), radius_mm=150.0)
    with pytest.raises(InputError, match=r"point 69 at 69\.000 deg.*d3 = 300\.0371 mm"):
        run_circle_test(ReducedModel(default_truth()), NOMINAL, spec, machine=BUILTIN)


@pytest.mark.parametrize(
    "kwargs, fragment",
    [
        ({"plane": "XZ"}, "plane"),
        ({"radius_mm": -1.0}, "radius"),
        ({"radius_mm": float("nan")}, "radius"),
        ({"center_mm": (1.0, 2.0)}, "center"),
        ({"points": 4}, "points"),
        ({"points": 10.5}, "points"),
    ],
)
def test_bad_circle_specs_raise(kwargs, fragment):
    with pytest.raises(InputError, match=fragment):
        CircleSpec(**{"radius_mm": 150.0, "center_mm": BALL_CENTER_MM, **kwargs})


def test_backlash_is_a_centred_play():
    t = np.linspace(0.0, 1.0, 400, endpoint=False)
    u = np.zeros((400, 3))
    u[:, 0] = 10.0 * np.sin(2 * np.pi * t)  # mm
    x = Backlash((100.0, 0.0, 0.0)).apply(u)  # 0.1 mm play
    rising = np.cos(2 * np.pi * t) > 0.2  # past the dead band
    falling = np.cos(2 * np.pi * t) < -0.2
    np.testing.assert_allclose(x[rising, 0], u[rising, 0] - 0.05, atol=1e-12)
    np.testing.assert_allclose(x[falling, 0], u[falling, 0] + 0.05, atol=1e-12)
    np.testing.assert_array_equal(x[:, 1:], u[:, 1:])
    # After the top reversal the carriage stands still at max(u) - b/2.
    top = int(np.argmax(u[:, 0]))
    assert x[top + 1, 0] == pytest.approx(u[top, 0] - 0.05)


def test_servo_lag_is_a_first_order_loop():
    n, e_um = 256, 500.0
    phi = 2 * np.pi * np.arange(n) / n
    d = np.column_stack([R_MM * np.cos(phi), R_MM * np.sin(phi), np.full(n, 7.0)])
    out = ServoLag((e_um, e_um, 0.0)).apply(d, R_MM)
    wt = e_um / 1000.0 / R_MM
    gain, lag = 1.0 / np.hypot(1.0, wt), np.arctan(wt)
    np.testing.assert_allclose(out[:, 0], gain * R_MM * np.cos(phi - lag), atol=1e-9)
    np.testing.assert_allclose(out[:, 1], gain * R_MM * np.sin(phi - lag), atol=1e-9)
    np.testing.assert_allclose(out[:, 2], 7.0, atol=1e-12)
    lag_s = ServoLag.from_time_constants((10.0, 20.0, 0.0), feed_mm_per_min=600.0)
    np.testing.assert_allclose(lag_s.following_error_um, [100.0, 200.0, 0.0])


def _default_truth_circles(sources: ErrorSources):
    """The 150 mm circular test of the default truth (nominal controller): without and
    with the error sources."""
    truth = ReducedModel(default_truth())
    spec = CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM)
    base = run_circle_test(truth, NOMINAL, spec=spec, machine=BUILTIN)
    return base, run_circle_test(truth, NOMINAL, sources=sources, spec=spec, machine=BUILTIN)


def test_equal_servo_lags_shrink_the_radius_by_the_first_order_gain():
    e_um = 300.0
    base, lagged = _default_truth_circles(ErrorSources(servo_lag=ServoLag((e_um,) * 3)))
    shrink_um = R_MM * (1.0 / np.hypot(1.0, e_um / 1000.0 / R_MM) - 1.0) * 1000.0  # -0.3 µm
    for a, b in zip(base.traces, lagged.traces, strict=True):
        # the trace is the base trace rotated by the lag angle and scaled: compare means
        assert np.mean(b.radial_um) - np.mean(a.radial_um) == pytest.approx(shrink_um, abs=0.02)


def test_cyclic_error_is_bounded_by_its_amplitude():
    cyc = CyclicError(amplitude_um=(2.0, 3.0, 0.0), pitch_mm=(5.0, 8.0, 1.0))
    d = np.array([[1.25, 2.0, 0.3]])
    np.testing.assert_allclose(cyc.apply(d), [[1.25 + 0.002, 2.0 + 0.003, 0.3]], atol=1e-12)
    base, cyclic = _default_truth_circles(ErrorSources(cyclic=cyc))
    for a, b in zip(base.traces, cyclic.traces, strict=True):
        diff = b.radial_um - a.radial_um
        assert 1.0 < np.max(np.abs(diff)) <= np.hypot(2.0, 3.0) + 1e-3


def test_random_reduced_truth_against_analytic(rng):
    params = random_reduced(rng, angle_deg=0.2)
    spec = CircleSpec(plane="YZ", radius_mm=120.0, points=64, center_mm=BALL_CENTER_MM)
    test = run_circle_test(ReducedModel(params), NOMINAL, spec, machine=BUILTIN)
    fwd = reduced_circle_matrix(np.degrees(params.beta_rad))
    exact, _ = analytic_radial_um(fwd, "YZ", test.cw.angle_rad, 120.0)
    np.testing.assert_allclose(test.cw.radial_um, exact, atol=1e-6)


def test_models_must_have_forward_and_inverse():
    with pytest.raises(InputError, match="truth"):
        run_circle_test(
            object(),
            NOMINAL,
            spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
            machine=BUILTIN,
        )
    with pytest.raises(InputError, match="controller"):
        run_circle_test(
            NOMINAL,
            "nominal",
            spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
            machine=BUILTIN,
        )
