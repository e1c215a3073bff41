"""Pivot placement of a circular test: centring contribution against first-order theory."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.circle_tests.centring import PivotPlacement, centring_analysis, repivot
from analysis.circle_tests.simulation import CircleSpec, run_circle_test
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, default_truth, nominal_params
from tests.helpers import BUILTIN

_TRUTH = ReducedModel(default_truth())
_NOMINAL = NominalModel(nominal_params())
_R = 150.0


@pytest.mark.parametrize("offset_um", [(30.0, -40.0, 0.0), (-5.0, 12.0, 0.0), (20.0, 0.0, 0.0)])
def test_centring_contribution_is_first_order_cosine(offset_um):
    """Δr ≈ −(e_a cos φ + e_b sin φ): error ≤ |e|²/R (second order), ptp 2|e|."""
    e = np.array(offset_um)
    ca = centring_analysis(
        _TRUTH,
        _NOMINAL,
        placement=PivotPlacement(offset_um=np.array(offset_um)),
        spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
    )
    bound_um = (np.linalg.norm(e) * 1e-3) ** 2 / _R * 1e3 + 0.02  # + angle error of p_act
    expected = np.vstack(
        [-(e[0] * np.cos(t.angle_rad) + e[1] * np.sin(t.angle_rad)) for t in ca.test.traces]
    )
    np.testing.assert_allclose(ca.contribution_um, expected, atol=bound_um + 0.1)
    assert ca.contribution_ptp_um == pytest.approx(2 * np.linalg.norm(e), rel=0.01)
    # ISO 230-4's least-squares centre recovers the pivot offset (sub-µm for these offsets)
    np.testing.assert_allclose(ca.iso_pivot_offset_um, e[:2], atol=0.2)
    np.testing.assert_allclose(ca.in_plane_um, e[:2], atol=1e-9)


def test_out_of_plane_offset_adds_e_squared_over_2r():
    """Second order: −e·û + (|e|² − (e·û)²)/(2R); the tilted path adds −e_n û_n."""
    e_n_um = 2000.0
    ca = centring_analysis(
        _TRUTH,
        _NOMINAL,
        placement=PivotPlacement(offset_um=np.array([0.0, 0.0, e_n_um])),
        spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
    )
    first = ca.first_order_um
    expected = first + ((e_n_um**2 - first**2) / (2 * _R * 1e3))
    # ρ = R + Δr (Δr ≤ 149 µm) instead of R: ≤ 13.3 µm · 1e-3
    np.testing.assert_allclose(ca.contribution_um, expected, atol=0.03)
    # without the tilt of the actual path the contribution would be e_n²/(2R) = 13.3 µm
    assert np.ptp(first) > 5.0


def test_pure_offset_on_a_perfect_machine_is_exact():
    """Truth = controller: the trace is exactly ‖R u − e‖ − R about an offset pivot."""
    ctrl = _NOMINAL
    test = run_circle_test(
        ctrl, ctrl, CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM), machine=BUILTIN
    )
    e = np.array([0.3, -0.2, 0.1])
    moved = repivot(test, np.array(BALL_CENTER_MM) + e)
    for trace in moved.traces:
        u = np.column_stack([np.cos(trace.angle_rad), np.sin(trace.angle_rad), 0 * trace.angle_rad])
        exact = np.linalg.norm(_R * u - e, axis=1) - _R
        np.testing.assert_allclose(trace.radial_um, exact * 1e3, atol=1e-8)


def test_placements_name_where_the_ball_is():
    spec = CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM)
    q = np.array(BALL_CENTER_MM)
    by_nominal = PivotPlacement("nominal", nominal=_NOMINAL).pivot_mm(_TRUTH, _TRUTH, spec)
    np.testing.assert_allclose(by_nominal, _TRUTH.forward(q - np.array(nominal_params().d0_mm)))
    by_self = PivotPlacement().pivot_mm(_TRUTH, _TRUTH, spec)
    np.testing.assert_allclose(by_self, q, atol=1e-9)  # a perfect controller lands on q̄
    by_calibrated = PivotPlacement("calibrated", calibrated=_TRUTH).pivot_mm(_TRUTH, _NOMINAL, spec)
    np.testing.assert_allclose(by_calibrated, q, atol=1e-9)  # not the controller under test
    fixed = PivotPlacement("fixed", fixed_mm=q, offset_um=np.array([1.0, 2.0, 3.0]))
    np.testing.assert_allclose(fixed.pivot_mm(_TRUTH, _TRUTH, spec), q + [0.001, 0.002, 0.003])
    with pytest.raises(InputError, match="placement"):
        PivotPlacement("by hand")
    with pytest.raises(InputError, match="calibrated controller"):
        PivotPlacement("calibrated")
    with pytest.raises(InputError, match="fixed_mm"):
        PivotPlacement("fixed")
    with pytest.raises(InputError, match="fixed_mm: applies to placement 'fixed' only"):
        PivotPlacement("nominal", nominal=_NOMINAL, fixed_mm=q)


def test_the_paper_ball_left_in_place_reads_909_um_before_calibration():
    """The ball at q̄ + δq of the paper, the nominal circle about q̄: ~909 µm, 832 of it offset."""
    truth = default_truth()
    ca = centring_analysis(
        _TRUTH,
        _NOMINAL,
        placement=PivotPlacement("fixed", fixed_mm=np.array(BALL_CENTER_MM) + truth.dq_mm),
        spec=CircleSpec(radius_mm=150.0, center_mm=BALL_CENTER_MM),
    )
    assert ca.centred_metrics.max_abs_radial_error_um == pytest.approx(148.6, abs=0.1)
    np.testing.assert_allclose(ca.in_plane_um, (-18.0, -831.9), atol=0.1)
    assert ca.metrics.max_abs_radial_error_um == pytest.approx(909, abs=1.0)
