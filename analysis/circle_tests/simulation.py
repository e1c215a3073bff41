"""Simulated circular (ball-bar) tests: a commanded circle through a controller into a truth.

The controller is a kinematic model (the nominal model before calibration; the
identified model after, i.e. error compensation): its inverse turns the commanded
points into actuator readings. The simulated true machine is another model whose
forward kinematics turns the (optionally disturbed, see
:mod:`analysis.circle_tests.error_sources`) readings into the actual platform points. Any
object with vectorised ``forward(d_mm)`` / ``inverse(p_mm)`` on (..., 3) arrays
works: NominalModel, PlaneModel, ReducedModel.

Frames: the commanded circle, its centre and angles are in the controller's frame
(the base frame for the nominal controller). The actual points are in the truth's
frame; only distances between actual points are used, so the choice of the truth's
frame does not matter. As with a ball-bar, the pivot is the machine's actual
position for the commanded centre, c_act = truth.forward(controller.inverse(c_cmd))
(kinematics only: the machine at rest), and the radial deviation of point j is
radial_j = ‖p_act,j − c_act‖ − R.

Angles: for plane (a, b) ∈ {XY, YZ, ZX} the commanded point at angle φ is
c_cmd + R (cos φ e_a + sin φ e_b); CCW is φ increasing (right-handed about
e_a × e_b = +Z, +X, +Y), CW is φ decreasing. Both directions start at φ = 0 and
are sampled at the same angles 2π j / N; each trace is the periodic steady state
(as after a lead-in arc) and is stored in travel order.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike

from analysis.circle_tests.error_sources import ErrorSources, fine_samples_needed
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import shorten
from cpm_model.core.validation import check_fields, finite_float, read_only, vector3
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "CircleSpec",
    "CircleTest",
    "CircleTrace",
    "DIRECTIONS",
    "KinematicModel",
    "MAX_POINTS",
    "MIN_POINTS",
    "PLANES",
    "check_strokes",
    "run_circle_test",
]

PLANES: dict[str, tuple[int, int]] = {"XY": (0, 1), "YZ": (1, 2), "ZX": (2, 0)}
"""Plane name → indices (a, b) of its first and second axis; φ runs from e_a to e_b."""

DIRECTIONS = ("ccw", "cw")
"""Travel directions: CCW is φ increasing, CW is φ decreasing."""

MIN_POINTS = 16
"""Fewest points per revolution (the diagnostic fit has up to 4φ harmonics)."""

MAX_POINTS = 100_000
"""Most points per revolution."""

_UM_PER_MM = 1000.0


class KinematicModel(Protocol):
    """A kinematic model: vectorised forward and inverse kinematics in mm."""

    def forward(self, d_mm: ArrayLike) -> np.ndarray:
        """Actuator readings d_mm (..., 3) → platform points p_mm (..., 3)."""

    def inverse(self, p_mm: ArrayLike) -> np.ndarray:
        """Platform points p_mm (..., 3) → actuator readings d_mm (..., 3)."""


def _check_model(model: object, name: str) -> None:
    if not (
        callable(getattr(model, "forward", None)) and callable(getattr(model, "inverse", None))
    ):
        raise InputError(f"{name}: expected a model with forward() and inverse(), got {model!r}")


def _radius(value: Any, name: str) -> float:
    radius = finite_float(value, name)
    if radius <= 0:
        raise InputError(f"radius: expected a radius > 0 mm, got {radius:g}")
    return radius


def _plane(value: object, name: str) -> str:
    plane = str(value).upper()
    if plane not in PLANES:
        raise InputError(f"{name}: expected one of {sorted(PLANES)}, got {shorten(repr(value))}")
    return plane


def _points_a_revolution(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name}: expected an integer, got {shorten(repr(value))}")
    if not MIN_POINTS <= value <= MAX_POINTS:
        raise InputError(
            f"{name}: expected {MIN_POINTS} to {MAX_POINTS} points a revolution, got {value}"
        )
    return int(value)


def _read_only(value: ArrayLike, name: str) -> np.ndarray:
    return read_only(value)


@dataclass(frozen=True)
class CircleSpec:
    """A commanded circle, in the controller's frame.

    radius_mm: R > 0 [mm]; center_mm: c_cmd (3,) [mm] (the machine's ball-bar pivot
    in a ball-bar test); plane: "XY", "YZ" or "ZX" (see :data:`PLANES`); points: N
    samples a revolution.
    """

    radius_mm: float
    center_mm: np.ndarray
    plane: str = "XY"
    points: int = 360

    def __post_init__(self) -> None:
        check_fields(
            self, radius_mm=_radius, center_mm=vector3, plane=_plane, points=_points_a_revolution
        )

    @property
    def axes(self) -> tuple[int, int]:
        """Indices (a, b) of the plane's first and second axis."""
        return PLANES[self.plane]

    def angles_rad(self, direction: str, points: int | None = None) -> np.ndarray:
        """Angles φ_j in [0, 2π) in travel order: 2π j/N (CCW) or −2π j/N mod 2π (CW)."""
        if direction not in DIRECTIONS:
            raise InputError(f"direction: expected one of {DIRECTIONS}, got {direction!r}")
        n = self.points if points is None else points
        step = 2.0 * np.pi * np.arange(n) / n
        return step if direction == "ccw" else np.mod(-step, 2.0 * np.pi)

    def unit_vectors(self, angle_rad: ArrayLike) -> np.ndarray:
        """u(φ) = cos φ e_a + sin φ e_b, shape (..., 3)."""
        phi = np.asarray(angle_rad, dtype=float)
        a, b = self.axes
        u = np.zeros(phi.shape + (3,))
        u[..., a] = np.cos(phi)
        u[..., b] = np.sin(phi)
        return u

    def points_mm(self, angle_rad: ArrayLike) -> np.ndarray:
        """Commanded points c_cmd + R u(φ), shape (..., 3), controller frame [mm]."""
        return self.center_mm + self.radius_mm * self.unit_vectors(angle_rad)

    def to_dict(self) -> dict:
        """JSON-ready description (mm)."""
        return {
            "plane": self.plane,
            "radius_mm": self.radius_mm,
            "center_mm": self.center_mm.tolist(),
            "points": self.points,
        }


@dataclass(frozen=True)
class CircleTrace:
    """One direction of a circular test, N samples in travel order.

    angle_rad (N,): commanded angle φ in [0, 2π); radial_um (N,): ‖p_act − c_act‖ − R
    [µm]; p_cmd_mm (N, 3): commanded points, controller frame; p_act_mm (N, 3):
    actual points, truth frame.
    """

    direction: str
    angle_rad: np.ndarray
    radial_um: np.ndarray
    p_cmd_mm: np.ndarray
    p_act_mm: np.ndarray

    def __post_init__(self) -> None:
        if self.direction not in DIRECTIONS:
            raise InputError(f"direction: expected one of {DIRECTIONS}, got {self.direction!r}")
        check_fields(
            self, **dict.fromkeys(("angle_rad", "radial_um", "p_cmd_mm", "p_act_mm"), _read_only)
        )
        n = self.angle_rad.shape
        if self.angle_rad.ndim != 1 or self.radial_um.shape != n:
            raise InputError("CircleTrace: angle_rad and radial_um must be 1-D of equal length")
        if self.p_cmd_mm.shape != n + (3,) or self.p_act_mm.shape != n + (3,):
            raise InputError("CircleTrace: p_cmd_mm and p_act_mm must have shape (N, 3)")


@dataclass(frozen=True)
class CircleTest:
    """A simulated bidirectional circular test: spec, CCW and CW traces, pivot, sources.

    center_actual_mm: the pivot c_act (truth frame) [mm].
    """

    spec: CircleSpec
    ccw: CircleTrace
    cw: CircleTrace
    center_actual_mm: np.ndarray
    sources: ErrorSources | None = None

    def __post_init__(self) -> None:
        check_fields(self, center_actual_mm=_read_only)

    @property
    def traces(self) -> tuple[CircleTrace, CircleTrace]:
        """(CCW, CW)."""
        return self.ccw, self.cw


def check_strokes(controller: KinematicModel, spec: CircleSpec, machine: MachineSpec) -> None:
    """Raise InputError naming the first commanded point (CCW order) outside the strokes.

    The readings controller.inverse(p_cmd) must lie in the machine's stroke box
    (`MachineSpec.outside_strokes`).
    """
    _check_model(controller, "controller")
    strokes = machine.strokes_mm
    angle = spec.angles_rad("ccw")
    p_cmd = spec.points_mm(angle)
    d = np.asarray(controller.inverse(p_cmd), dtype=float)
    bad = machine.outside_strokes(d)
    if not np.any(bad):
        return
    j = int(np.argmax(np.any(bad, axis=1)))
    i = int(np.argmax(bad[j]))
    x, y, z = p_cmd[j]
    raise InputError(
        f"circle: point {j} at {math.degrees(angle[j]):.3f} deg, ({x:.3f}, {y:.3f}, {z:.3f}) mm "
        f"needs d{i + 1} = {d[j, i]:.4f} mm, outside the stroke [0, {strokes[i]:g}] mm "
        f"(reduce --radius or move --center)"
    )


def _readings(
    controller: KinematicModel, spec: CircleSpec, direction: str, sources: ErrorSources | None
) -> np.ndarray:
    """Carriage readings (N, 3) [mm] at the N samples of one direction."""
    n = spec.points
    if sources is None:
        return controller.inverse(spec.points_mm(spec.angles_rad(direction)))
    factor = 1
    if sources.needs_fine_sampling:
        factor = max(1, math.ceil(fine_samples_needed(spec.radius_mm) / n))
    fine = spec.angles_rad(direction, points=n * factor)
    d_cmd = np.asarray(controller.inverse(spec.points_mm(fine)), dtype=float)
    return sources.apply(d_cmd, spec.radius_mm)[::factor]


def run_circle_test(
    truth: KinematicModel,
    controller: KinematicModel,
    spec: CircleSpec,
    sources: ErrorSources | None = None,
    *,
    machine: MachineSpec | None,
) -> CircleTest:
    """Simulate a bidirectional circular test of `truth` driven by `controller`.

    truth, controller: kinematic models (see :class:`KinematicModel`).
    spec: the commanded circle. sources: non-kinematic error sources applied to the
    readings, or None. machine: the machine whose strokes the commanded readings
    must respect (InputError naming the first point outside), or None to skip the
    check (a model-only study).
    """
    if not isinstance(spec, CircleSpec):
        raise InputError(f"spec: expected a CircleSpec, got {type(spec).__name__}")
    _check_model(truth, "truth")
    _check_model(controller, "controller")
    if sources is not None and not isinstance(sources, ErrorSources):
        raise InputError(f"sources: expected ErrorSources or None, got {sources!r}")
    if machine is not None:
        check_strokes(controller, spec, machine)
    center_act = np.asarray(truth.forward(controller.inverse(spec.center_mm)), dtype=float)
    traces = {}
    for direction in DIRECTIONS:
        angle = spec.angles_rad(direction)
        d = _readings(controller, spec, direction, sources)
        p_act = np.asarray(truth.forward(d), dtype=float)
        radial_mm = np.linalg.norm(p_act - center_act, axis=-1) - spec.radius_mm
        traces[direction] = CircleTrace(
            direction=direction,
            angle_rad=angle,
            radial_um=radial_mm * _UM_PER_MM,
            p_cmd_mm=spec.points_mm(angle),
            p_act_mm=p_act,
        )
    return CircleTest(
        spec=spec,
        ccw=traces["ccw"],
        cw=traces["cw"],
        center_actual_mm=center_act,
        sources=sources,
    )
