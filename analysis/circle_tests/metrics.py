"""Circular-test metrics (ISO 230-4) and ball-bar diagnostics of a bidirectional test.

Everything is computed from the ball-bar data alone: the commanded angle φ and the
radial deviation Δr (µm) of each sample. The measured point in the plane of the
test is q = (R + Δr)(cos φ, sin φ) about the pivot [plane axes (a, b), controller
frame].

ISO 230-4 quantities:

- max |radial error| = max |Δr| over both directions (the paper's figure);
- circular deviation G: range of ‖q − c_LS‖ about the least-squares circle centre
  c_LS, per direction; the summary value is the larger of the two;
- bidirectional circular deviation G(b): the same over CW and CCW together, about
  their common least-squares centre;
- circular hysteresis H: max |Δr_CW(φ) − Δr_CCW(φ)| at the same angle;
- radial deviation F_max / F_min: max / min of Δr, i.e. about the pivot and the
  nominal radius.

Diagnostics: one linear least-squares fit of Δr on both directions together, with
s = +1 (CCW) / −1 (CW),

  Δr ≈ r0 + x0 cos φ + y0 sin φ + m cos 2φ + q sin 2φ + Σ_{k=3,4} (a_k cos kφ + b_k sin kφ)
       + v s sin 2φ + h_a s sgn(sin φ⁻) cos φ − h_b s sgn(cos φ⁻) sin φ,

where φ⁻ is φ approached in travel order (a sample at an axis reversal counts in the
direction it arrives in).

- r0: radius offset (mean scale error R (ε_a + ε_b)/2);
- (x0, y0): centre offset along e_a, e_b;
- m: scale mismatch; an axis scale error ε_a, ε_b gives m = R (ε_a − ε_b)/2, reported
  also as ε_a − ε_b in µm/m;
- q: squareness. Sign convention: α > 0 when the actual motions of the two axes
  are at 90° − α (closed up). Then the 45° diagonal lengthens and, to first order,
  Δr = (R α / 2) sin 2φ, so α = 2 q / R, reported in µm/m (µrad);
- 3φ, 4φ amplitudes √(a_k² + b_k²);
- v: servo mismatch. Following errors e_a, e_b at the feed give v = (e_a − e_b)/2;
  reported as e_a − e_b [µm];
- h_a, h_b: direction-reversal steps. A centred backlash b_i (carriage lagging by
  b_i/2 behind the command) gives h_i = b_i/2; reported as b_i [µm]. The step
  model ignores the dead band after each reversal (the carriage stands still for
  about √(2 b_i / R) rad of travel): samples inside it leak slightly into the
  other terms.

The terms in s are odd in the direction and the others even, so on the common
angle grid of the two directions the fit separates them exactly: backlash and servo
mismatch show in H and in v, h, not in the kinematic (scale, squareness) terms.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import ArrayLike

from analysis.circle_tests.simulation import (
    CircleSpec,
    CircleTest,
    KinematicModel,
    run_circle_test,
)
from cpm_model.core.exceptions import InputError
from cpm_model.machines.builtin import CIRCLE_RADIUS_MM
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "CircleDiagnostics",
    "CircleMetrics",
    "DirectionMetrics",
    "circle_metrics",
    "fit_diagnostics",
    "hysteresis_um",
    "ls_circle",
    "trace_metrics",
    "xy_circle_error_um",
]

_UM_PER_MM = 1000.0
_AXIS = "XYZ"
_SIGN_OFFSET_RAD = 1e-9


def _trace(angle_rad: ArrayLike, radial_um: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    phi = np.asarray(angle_rad, dtype=float).reshape(-1)
    dr = np.asarray(radial_um, dtype=float).reshape(-1)
    if phi.shape != dr.shape or phi.size < 3:
        raise InputError(
            f"trace: expected equal-length angle and radial arrays (>= 3), got "
            f"{phi.shape} and {dr.shape}"
        )
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(dr))):
        raise InputError("trace: expected finite angles and radial deviations")
    return phi, dr


def _plane_points_mm(phi: np.ndarray, dr_um: np.ndarray, radius_mm: float) -> np.ndarray:
    rho = radius_mm + dr_um / _UM_PER_MM
    return np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=-1)


def ls_circle(
    angle_rad: ArrayLike, radial_um: ArrayLike, radius_mm: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """Geometric least-squares circle of ball-bar samples.

    Returns (centre_um (2,) along e_a, e_b relative to the pivot, radius_mm,
    distances_um (N,) of the samples from the centre minus R). Gauss–Newton on
    Σ (‖q_j − c‖ − ρ)², started at the pivot and the nominal radius.
    """
    phi, dr = _trace(angle_rad, radial_um)
    q = _plane_points_mm(phi, dr, radius_mm)
    centre = np.zeros(2)
    rho = float(radius_mm)
    for _ in range(50):
        diff = q - centre
        dist = np.linalg.norm(diff, axis=1)
        res = dist - rho
        jac = np.column_stack([-diff / dist[:, None], -np.ones_like(dist)])
        step = np.linalg.lstsq(jac, -res, rcond=None)[0]
        centre = centre + step[:2]
        rho += float(step[2])
        if np.max(np.abs(step)) < 1e-13 * max(1.0, radius_mm):
            break
    dist = np.linalg.norm(q - centre, axis=1)
    return centre * _UM_PER_MM, rho, (dist - radius_mm) * _UM_PER_MM


@dataclass(frozen=True)
class DirectionMetrics:
    """ISO 230-4 metrics of one direction [µm]; ls_center_um along e_a, e_b from the pivot."""

    max_abs_radial_error_um: float
    circular_deviation_G_um: float
    F_max_um: float
    F_min_um: float
    ls_center_um: tuple[float, float]

    def to_dict(self) -> dict:
        """JSON-ready values, in field order."""
        return {**asdict(self), "ls_center_um": list(self.ls_center_um)}


def trace_metrics(angle_rad: ArrayLike, radial_um: ArrayLike, radius_mm: float) -> DirectionMetrics:
    """Max |Δr|, G about the LS centre and F_max / F_min of one direction."""
    phi, dr = _trace(angle_rad, radial_um)
    centre_um, _, dist_um = ls_circle(phi, dr, radius_mm)
    return DirectionMetrics(
        max_abs_radial_error_um=float(np.max(np.abs(dr))),
        circular_deviation_G_um=float(np.ptp(dist_um)),
        F_max_um=float(np.max(dr)),
        F_min_um=float(np.min(dr)),
        ls_center_um=(float(centre_um[0]), float(centre_um[1])),
    )


def _sorted_by_angle(phi: np.ndarray, dr: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    phi = np.mod(phi, 2.0 * np.pi)
    order = np.argsort(phi)
    return phi[order], dr[order]


def hysteresis_um(
    ccw_angle_rad: ArrayLike,
    ccw_radial_um: ArrayLike,
    cw_angle_rad: ArrayLike,
    cw_radial_um: ArrayLike,
) -> float:
    """Circular hysteresis H: max |Δr_CW − Δr_CCW| at the same angle [µm].

    On a common angle grid the samples are compared directly; otherwise the CW
    trace is interpolated (periodically, linearly) at the CCW angles.
    """
    phi1, dr1 = _sorted_by_angle(*_trace(ccw_angle_rad, ccw_radial_um))
    phi2, dr2 = _sorted_by_angle(*_trace(cw_angle_rad, cw_radial_um))
    if phi1.shape == phi2.shape and np.allclose(phi1, phi2, rtol=0, atol=1e-9):
        other = dr2
    else:
        other = np.interp(phi1, phi2, dr2, period=2.0 * np.pi)
    return float(np.max(np.abs(other - dr1)))


@dataclass(frozen=True)
class CircleDiagnostics:
    """Joint harmonic fit of both directions (see the module docstring for the model).

    Plane axes (a, b) are named in `axes` (e.g. ("X", "Y")); all values in µm except
    the ``*_um_per_m`` ones (µm/m = µrad).
    """

    axes: tuple[str, str]
    radius_offset_um: float
    centre_offset_um: tuple[float, float]
    scale_mismatch_um: float
    scale_mismatch_um_per_m: float
    squareness_um: float
    squareness_um_per_m: float
    harmonic3_um: float
    harmonic4_um: float
    servo_mismatch_um: float
    reversal_um: tuple[float, float]
    residual_rms_um: float

    def to_dict(self) -> dict:
        """JSON-ready values; per-axis values keyed by axis name."""
        a, b = self.axes
        return {
            "radius_offset_um": self.radius_offset_um,
            "centre_offset_um": {a: self.centre_offset_um[0], b: self.centre_offset_um[1]},
            "scale_mismatch_um": self.scale_mismatch_um,
            "scale_mismatch_um_per_m": self.scale_mismatch_um_per_m,
            "squareness_um": self.squareness_um,
            "squareness_um_per_m": self.squareness_um_per_m,
            "harmonic3_um": self.harmonic3_um,
            "harmonic4_um": self.harmonic4_um,
            "servo_mismatch_um": self.servo_mismatch_um,
            "reversal_um": {a: self.reversal_um[0], b: self.reversal_um[1]},
            "residual_rms_um": self.residual_rms_um,
        }


def _design(phi: np.ndarray, s: float) -> np.ndarray:
    c, sn = np.cos, np.sin
    # velocity signs just before φ in travel order, so a sample at a reversal takes the
    # value of the direction it arrives in (and sgn(sin π) is not left to rounding)
    before = phi - s * _SIGN_OFFSET_RAD
    return np.column_stack(
        [
            np.ones_like(phi),
            c(phi),
            sn(phi),
            c(2 * phi),
            sn(2 * phi),
            c(3 * phi),
            sn(3 * phi),
            c(4 * phi),
            sn(4 * phi),
            s * sn(2 * phi),
            s * np.sign(sn(before)) * c(phi),
            -s * np.sign(c(before)) * sn(phi),
        ]
    )


def fit_diagnostics(
    ccw_angle_rad: ArrayLike,
    ccw_radial_um: ArrayLike,
    cw_angle_rad: ArrayLike,
    cw_radial_um: ArrayLike,
    radius_mm: float,
    axes: tuple[str, str] = ("X", "Y"),
) -> CircleDiagnostics:
    """Joint linear least-squares diagnostics of a CCW and a CW trace."""
    phi1, dr1 = _trace(ccw_angle_rad, ccw_radial_um)
    phi2, dr2 = _trace(cw_angle_rad, cw_radial_um)
    design = np.vstack([_design(phi1, 1.0), _design(phi2, -1.0)])
    rhs = np.concatenate([dr1, dr2])
    coef, *_ = np.linalg.lstsq(design, rhs, rcond=None)
    resid = rhs - design @ coef
    per_m = 2.0 * _UM_PER_MM / radius_mm
    return CircleDiagnostics(
        axes=(str(axes[0]), str(axes[1])),
        radius_offset_um=float(coef[0]),
        centre_offset_um=(float(coef[1]), float(coef[2])),
        scale_mismatch_um=float(coef[3]),
        scale_mismatch_um_per_m=float(coef[3] * per_m),
        squareness_um=float(coef[4]),
        squareness_um_per_m=float(coef[4] * per_m),
        harmonic3_um=float(np.hypot(coef[5], coef[6])),
        harmonic4_um=float(np.hypot(coef[7], coef[8])),
        servo_mismatch_um=float(2.0 * coef[9]),
        reversal_um=(float(2.0 * coef[10]), float(2.0 * coef[11])),
        residual_rms_um=float(np.sqrt(np.mean(resid**2))),
    )


@dataclass(frozen=True)
class CircleMetrics:
    """ISO 230-4 metrics of a bidirectional circular test and its diagnostics [µm].

    circular_deviation_G_um is the larger of the per-direction values; F_max_um /
    F_min_um are over both directions.
    """

    plane: str
    radius_mm: float
    ccw: DirectionMetrics
    cw: DirectionMetrics
    max_abs_radial_error_um: float
    circular_deviation_G_um: float
    bidirectional_G_um: float
    hysteresis_H_um: float
    F_max_um: float
    F_min_um: float
    diagnostics: CircleDiagnostics

    @property
    def squareness_um_per_m(self) -> float:
        """Squareness α of the plane's axes [µm/m], α > 0 when closed up (see module)."""
        return self.diagnostics.squareness_um_per_m

    def to_dict(self) -> dict:
        """JSON-ready summary, per-direction values and diagnostics."""
        return {
            "plane": self.plane,
            "radius_mm": self.radius_mm,
            "max_abs_radial_error_um": self.max_abs_radial_error_um,
            "circular_deviation_G_um": self.circular_deviation_G_um,
            "bidirectional_G_um": self.bidirectional_G_um,
            "hysteresis_H_um": self.hysteresis_H_um,
            "F_max_um": self.F_max_um,
            "F_min_um": self.F_min_um,
            "squareness_um_per_m": self.squareness_um_per_m,
            "per_direction": {"ccw": self.ccw.to_dict(), "cw": self.cw.to_dict()},
            "diagnostics": self.diagnostics.to_dict(),
        }


def circle_metrics(test: CircleTest) -> CircleMetrics:
    """All metrics of a simulated (or measured) bidirectional circular test."""
    if not isinstance(test, CircleTest):
        raise InputError(f"circle_metrics: expected a CircleTest, got {type(test).__name__}")
    spec = test.spec
    radius = spec.radius_mm
    ccw, cw = test.ccw, test.cw
    m_ccw = trace_metrics(ccw.angle_rad, ccw.radial_um, radius)
    m_cw = trace_metrics(cw.angle_rad, cw.radial_um, radius)
    phi = np.concatenate([ccw.angle_rad, cw.angle_rad])
    dr = np.concatenate([ccw.radial_um, cw.radial_um])
    _, _, dist_both = ls_circle(phi, dr, radius)
    a, b = spec.axes
    return CircleMetrics(
        plane=spec.plane,
        radius_mm=radius,
        ccw=m_ccw,
        cw=m_cw,
        max_abs_radial_error_um=max(m_ccw.max_abs_radial_error_um, m_cw.max_abs_radial_error_um),
        circular_deviation_G_um=max(m_ccw.circular_deviation_G_um, m_cw.circular_deviation_G_um),
        bidirectional_G_um=float(np.ptp(dist_both)),
        hysteresis_H_um=hysteresis_um(ccw.angle_rad, ccw.radial_um, cw.angle_rad, cw.radial_um),
        F_max_um=max(m_ccw.F_max_um, m_cw.F_max_um),
        F_min_um=min(m_ccw.F_min_um, m_cw.F_min_um),
        diagnostics=fit_diagnostics(
            ccw.angle_rad, ccw.radial_um, cw.angle_rad, cw.radial_um, radius, (_AXIS[a], _AXIS[b])
        ),
    )


def xy_circle_error_um(
    truth_model: KinematicModel, controller_model: KinematicModel, machine: MachineSpec
) -> float:
    """Max |radial error| [µm] of the paper's XY circle (R = `CIRCLE_RADIUS_MM` about
    the machine's ball-bar pivot, CW + CCW, inside its strokes).

    ``run_circle_test`` + ``circle_metrics``; with the machine bound (functools.partial)
    the circle error that ``calibration.plans.comparison.compare_monte_carlo`` is given
    (the calibration package does not depend on analysis).
    """
    spec = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=np.array(machine.ballbar.pivot_mm))
    test = run_circle_test(truth_model, controller_model, spec, machine=machine)
    return circle_metrics(test).max_abs_radial_error_um
