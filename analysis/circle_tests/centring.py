"""Where the ball bar's pivot is during a circular test, and what centring contributes.

:func:`analysis.circle_tests.simulation.run_circle_test` pivots the bar at the machine's own
position for the commanded centre, c_act = truth.forward(controller.inverse(c_cmd)):
a ball centred with the controller under test just before the test. A real pivot
may sit elsewhere:

- ``"controller"``: centred with the controller under test (c_act, no centring error);
- ``"nominal"``: centred with the nominal controller at c_cmd (a ball set up before
  calibration and left in place), truth.forward(nominal.inverse(c_cmd));
- ``"calibrated"``: centred with a given calibrated controller at c_cmd;
- ``"fixed"``: a given true position (truth frame), e.g. the ball of a calibration
  campaign at q̄ + δq;

each plus an optional operator offset [µm] (truth frame).

Centring contribution. With the pivot at c_act + e and the actual point at
c_act + ρ u (u the unit direction in the plane of the test), the bar reads
‖ρ u − e‖ = ρ − e·u + (|e|² − (e·u)²)/(2ρ) + O(|e|³/ρ²): to first order the radial
trace changes by −e·u = −(e_a cos φ + e_b sin φ), a once-per-revolution term of
peak-to-valley 2 |e_ab|, and an out-of-plane e_n adds e_n²/(2R) (and −e_n u_n where
the actual path tilts out of the plane, u_n ≈ the tilt). ISO 230-4 removes it
by the least-squares circle: the path's least-squares centre relative to the pivot
is −e_ab, reported here as the pivot's offset e_ab (plane axes e_a, e_b, truth frame).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike

from analysis.circle_tests.error_sources import ErrorSources
from analysis.circle_tests.metrics import CircleMetrics, circle_metrics, ls_circle
from analysis.circle_tests.simulation import (
    CircleSpec,
    CircleTest,
    KinematicModel,
    run_circle_test,
)
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import frozen_vector

__all__ = [
    "CentringAnalysis",
    "PLACEMENTS",
    "PivotPlacement",
    "centring_analysis",
    "repivot",
]

PLACEMENTS = ("controller", "nominal", "calibrated", "fixed")
"""How the pivot was placed (module docstring)."""

_UM_PER_MM = 1000.0


@dataclass(frozen=True)
class PivotPlacement:
    """Where the bar's pivot is (module docstring): `how` is one of `PLACEMENTS`;
    nominal, calibrated: the controller a ``"nominal"`` or ``"calibrated"`` placement
    centres the ball with; fixed_mm [3]: the true position of a ``"fixed"`` one [mm];
    offset_um [3]: the operator's offset added to any of them [µm] (truth frame)."""

    how: str = "controller"
    nominal: KinematicModel | None = None
    calibrated: KinematicModel | None = None
    fixed_mm: np.ndarray | None = None
    offset_um: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset_um", frozen_vector(self.offset_um, 3, "offset_um"))
        if self.how == "fixed":
            if self.fixed_mm is None:
                raise InputError("placement 'fixed': give the pivot's true position fixed_mm")
            object.__setattr__(self, "fixed_mm", frozen_vector(self.fixed_mm, 3, "fixed_mm"))
        elif self.how not in PLACEMENTS:
            raise InputError(f"placement: expected one of {PLACEMENTS}, got {self.how!r}")
        elif self.fixed_mm is not None:
            raise InputError(f"fixed_mm: applies to placement 'fixed' only, not {self.how!r}")
        elif self.how != "controller" and getattr(self, self.how) is None:
            raise InputError(f"placement {self.how!r}: give the {self.how} controller")

    def pivot_mm(
        self, truth: KinematicModel, controller: KinematicModel, spec: CircleSpec
    ) -> np.ndarray:
        """The true pivot [3] [mm] (truth frame) of a test of `controller` on `truth`."""
        offset = self.offset_um / _UM_PER_MM
        models = {"controller": controller, "nominal": self.nominal, "calibrated": self.calibrated}
        model = models.get(self.how)
        if model is None:  # "fixed" (__post_init__ checked the controllers of the others)
            return np.asarray(self.fixed_mm) + offset
        d = np.asarray(model.inverse(spec.center_mm), dtype=float)
        return np.asarray(truth.forward(d), dtype=float) + offset


def repivot(test: CircleTest, pivot_mm: ArrayLike) -> CircleTest:
    """The same test read by a bar pivoting at pivot_mm (truth frame): radial = ‖p − pivot‖ − R."""
    pivot = frozen_vector(pivot_mm, 3, "pivot_mm")
    traces = []
    for trace in test.traces:
        radial = np.linalg.norm(trace.p_act_mm - pivot, axis=-1) - test.spec.radius_mm
        traces.append(dataclasses.replace(trace, radial_um=radial * _UM_PER_MM))
    return dataclasses.replace(test, ccw=traces[0], cw=traces[1], center_actual_mm=pivot)


@dataclass(frozen=True)
class CentringAnalysis:
    """A circular test read at a placed pivot, beside the same test centred.

    test, metrics: at the placed pivot; centred_metrics: with the pivot at the
    machine's own centre c_act; pivot_offset_mm [3]: e = pivot − c_act (truth frame);
    in_plane_um (e_a, e_b), out_of_plane_um e_n [µm]; contribution_um [2 x N]: the
    change of the radial traces (CCW, CW) caused by the offset; first_order_um [2 x N]:
    −e·û, û the unit direction of p_act − c_act (≈ −(e_a cos φ + e_b sin φ) when the
    path lies in the plane of the test); iso_pivot_offset_um: the offset ISO 230-4's
    least-squares centre gives (−LS centre of both directions) [µm].
    """

    test: CircleTest
    metrics: CircleMetrics
    centred_metrics: CircleMetrics
    pivot_offset_mm: np.ndarray
    in_plane_um: tuple[float, float]
    out_of_plane_um: float
    contribution_um: np.ndarray
    first_order_um: np.ndarray
    iso_pivot_offset_um: tuple[float, float]

    @property
    def contribution_ptp_um(self) -> float:
        """Peak-to-valley of the centring contribution [µm] (≈ 2 |e_ab|)."""
        return float(np.ptp(self.contribution_um))

    def to_dict(self) -> dict:
        """JSON-ready summary (µm, mm; truth frame, plane axes of the test)."""
        return {
            "pivot_offset_mm": self.pivot_offset_mm.tolist(),
            "pivot_offset_frame": "truth",
            "in_plane_offset_um": list(self.in_plane_um),
            "out_of_plane_offset_um": self.out_of_plane_um,
            "iso_centre_pivot_offset_um": list(self.iso_pivot_offset_um),
            "centring_contribution_max_abs_um": float(np.max(np.abs(self.contribution_um))),
            "centring_contribution_ptp_um": self.contribution_ptp_um,
            "max_abs_radial_error_um": self.metrics.max_abs_radial_error_um,
            "max_abs_radial_error_centred_um": self.centred_metrics.max_abs_radial_error_um,
            "circular_deviation_G_um": self.metrics.circular_deviation_G_um,
        }


def centring_analysis(
    truth: KinematicModel,
    controller: KinematicModel,
    spec: CircleSpec,
    sources: ErrorSources | None = None,
    placement: PivotPlacement | None = None,
    test: CircleTest | None = None,
) -> CentringAnalysis:
    """Run (or take) a circular test and read it at the pivot of `placement` (None: the
    ball centred with the controller under test; module docstring); the test is run
    without a stroke check (give `test` to read a checked one)."""
    if placement is None:
        placement = PivotPlacement()
    if test is None:
        test = run_circle_test(truth, controller, spec, sources, machine=None)
    pivot = placement.pivot_mm(truth, controller, test.spec)
    placed = repivot(test, pivot)
    e = pivot - test.center_actual_mm
    a, b = test.spec.axes
    normal = 3 - a - b
    contribution = np.vstack(
        [p.radial_um - c.radial_um for p, c in zip(placed.traces, test.traces, strict=True)]
    )
    first_rows = []
    for trace in test.traces:
        rel = trace.p_act_mm - test.center_actual_mm
        first_rows.append(-(rel @ e) / np.linalg.norm(rel, axis=-1))
    first = np.vstack(first_rows)
    phi = np.concatenate([t.angle_rad for t in placed.traces])
    dr = np.concatenate([t.radial_um for t in placed.traces])
    centre_um, _, _ = ls_circle(phi, dr, test.spec.radius_mm)
    return CentringAnalysis(
        test=placed,
        metrics=circle_metrics(placed),
        centred_metrics=circle_metrics(test),
        pivot_offset_mm=e,
        in_plane_um=(float(e[a] * _UM_PER_MM), float(e[b] * _UM_PER_MM)),
        out_of_plane_um=float(e[normal] * _UM_PER_MM),
        contribution_um=contribution,
        first_order_um=first * _UM_PER_MM,
        iso_pivot_offset_um=(float(-centre_um[0]), float(-centre_um[1])),
    )
