"""A machine's gravity deflection tabulated over its stroke box, for the controller.

`deflection_map` solves the full compliant equilibrium (`gravity.gravity_deflection`)
on a grid of readings covering the stroke box [0, Δd] (denser towards the stroke
ends) and keeps two tables, both platform-point deflections [mm] in the base frame
(loaded minus weightless):

- bodies(d): under the weight of the moving bodies alone (no payload);
- per_kg(d) = (δ(bodies + m_ref payload) − bodies(d)) / m_ref: the payload's share
  per kg, a chord through the reference mass m_ref (the machine's payload, or 1 kg
  when it has none) at the payload's centre of mass (fixed when the map is built).

so that δ(d, m) = bodies(d) + m · per_kg(d): exact (to the interpolation) at m = 0 and
m = m_ref, first order in the payload elsewhere (the superposition error grows as
m · |m − m_ref| · the curvature of the response; `superposition_error_um` measures it
against the full equilibrium). Between grid points a cubic B-spline
(``casadi.interpolant`` ``bspline``, which CasADi's code generator supports)
interpolates each table; the readings are clamped to the stroke box first, so outside
it the map holds its edge value. The same CasADi expression (`DeflectionMap.function`)
serves numpy evaluation and the generated C.

Assumptions are those of `gravity.gravity_deflection` (stiffness, loads, nominal
chain, weightless stress-free pose), stated in `DeflectionMap.assumptions`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import float_triple, read_only
from cpm_model.machines.loads import machine_loads
from cpm_model.machines.machine_file import MachineSpec
from cpm_model.weight.deflection import gravity_deflection, stiffness_of

__all__ = [
    "DEFAULT_SPACING_MM",
    "DeflectionMap",
    "checked_payload_kg",
    "deflection_map",
    "interpolation_error_um",
    "superposition_error_um",
]

DEFAULT_SPACING_MM = 35.0
"""Mean grid spacing of `deflection_map` by default [mm] (ceil(Δd / spacing) + 1
points an axis): on the built-in machine with 5e4 N·m/rad bearings (links rigid,
11.1 kg moving, 3 kg payload) the cubic B-spline then stays within 0.1 µm of the full
equilibrium at off-grid readings (measured: docs/guide/linuxcnc.md)."""

_MAX_POINTS = 20_000
"""Most grid points a map may have (each is two equilibria, ~7 ms each compiled)."""


@dataclass(frozen=True, eq=False)
class DeflectionMap:
    """Tabulated gravity deflection (module docstring).

    grid_mm: three increasing reading vectors [mm] spanning [0, Δd_i];
    bodies_mm, per_kg_mm: [n1 x n2 x n3 x 3] platform deflection [mm, mm/kg], base
    frame; reference_kg: the chord's payload mass m_ref [kg]; payload_com_mm [3]: the
    payload's centre of mass, platform frame; assumptions: one line.
    """

    grid_mm: tuple[np.ndarray, ...]
    bodies_mm: np.ndarray
    per_kg_mm: np.ndarray
    reference_kg: float
    payload_com_mm: tuple[float, float, float]
    assumptions: str

    def __post_init__(self) -> None:
        shape = tuple(len(g) for g in self.grid_mm)
        for name in ("bodies_mm", "per_kg_mm"):
            arr = getattr(self, name)
            if arr.shape != (*shape, 3) or not np.all(np.isfinite(arr)):
                raise InputError(f"{name}: expected finite values [{shape} x 3], got {arr.shape}")
        for i, g in enumerate(self.grid_mm):
            if len(g) < 4 or not np.all(np.diff(g) > 0):
                raise InputError(f"grid_mm[{i}]: expected >= 4 increasing readings, got {g}")

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid points per axis."""
        return tuple(len(g) for g in self.grid_mm)

    @property
    def spacing_mm(self) -> np.ndarray:
        """Largest grid spacing per axis [mm]."""
        return np.array([np.diff(g).max() for g in self.grid_mm])

    @cached_property
    def function(self) -> ca.Function:
        """casadi.Function ``gravity_deflection`` (d_mm [3], payload_kg) → delta_mm [3]:
        bodies(d) + payload_kg · per_kg(d), base frame, d clamped to the stroke box."""
        values = np.concatenate([self.bodies_mm, self.per_kg_mm], axis=3)
        flat = values.transpose(2, 1, 0, 3).ravel()  # first grid index fastest, outputs inner
        table = ca.interpolant("gravity_table", "bspline", [list(g) for g in self.grid_mm], flat)
        d = ca.MX.sym("d_mm", 3)
        mass = ca.MX.sym("payload_kg")
        low = ca.DM([g[0] for g in self.grid_mm])
        high = ca.DM([g[-1] for g in self.grid_mm])
        both = table(ca.fmin(ca.fmax(d, low), high))
        delta = both[0:3] + mass * both[3:6]
        return ca.Function(
            "gravity_deflection", [d, mass], [delta], ["d_mm", "payload_kg"], ["delta_mm"]
        )

    def deflection_mm(self, d_rows_mm: ArrayLike, payload_kg: float) -> np.ndarray:
        """δ(d, m) [n x 3] mm, base frame, at the rows of d_rows_mm [n x 3] [mm]."""
        d = np.atleast_2d(np.asarray(d_rows_mm, dtype=float))
        if d.ndim != 2 or d.shape[1] != 3:
            raise InputError(f"d_rows_mm: expected readings [n x 3] mm, got shape {d.shape}")
        mass = checked_payload_kg(payload_kg)
        if len(d) == 0:
            return np.zeros((0, 3))
        out = self.function.map(len(d))(d.T, mass)
        return np.array(out).T

    def contraction(self, payload_kg: float) -> float:
        """max of the spectral norm of ∂δ/∂d at payload_kg [1] over the grid points and
        the cells' centres: the rate of the fixed point of `loaded_kinematics` (times
        |∂d/∂p| of the model)."""
        mass = checked_payload_kg(payload_kg)
        d = ca.MX.sym("d", 3)
        jac = ca.Function("d_delta_dd", [d], [ca.jacobian(self.function(d, mass), d)])
        # at the grid points (moved 1e-6 of a cell inwards: the clamp has no derivative
        # on the box faces) and the cells' centres
        axes = []
        for g in self.grid_mm:
            inward = np.clip(g, g[0] + 1e-6 * (g[1] - g[0]), g[-1] - 1e-6 * (g[-1] - g[-2]))
            axes.append(np.sort(np.concatenate([inward, 0.5 * (g[1:] + g[:-1])])))
        points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        jacobians = np.array(jac.map(len(points))(points.T)).T.reshape(len(points), 3, 3)
        return float(np.linalg.norm(jacobians, ord=2, axis=(1, 2)).max())

    def max_deflection_mm(self, payload_kg: float) -> float:
        """max |δ(d, m)| over the grid [mm]."""
        total = self.bodies_mm + checked_payload_kg(payload_kg) * self.per_kg_mm
        return float(np.linalg.norm(total, axis=3).max())


def checked_payload_kg(payload_kg: Any) -> float:
    """payload_kg as a finite mass >= 0 [kg]; InputError otherwise."""
    try:
        mass = float(payload_kg)
    except (TypeError, ValueError):
        raise InputError(f"payload_kg: expected a mass >= 0 kg, got {payload_kg!r}") from None
    if not (math.isfinite(mass) and mass >= 0.0):
        raise InputError(f"payload_kg: expected a mass >= 0 kg, got {payload_kg!r}")
    return mass


def _axis(stroke_mm: float, points: int) -> np.ndarray:
    """Readings [mm] on [0, stroke]: the mean of a uniform and a Chebyshev–Lobatto
    spacing (denser towards the stroke ends, where the deflection curves most)."""
    u = np.linspace(0.0, 1.0, points)
    return stroke_mm * (0.5 * u + 0.25 * (1.0 - np.cos(np.pi * u)))


def _grid(machine: MachineSpec, spacing_mm: float) -> tuple[np.ndarray, ...]:
    if not (math.isfinite(spacing_mm) and spacing_mm > 0):
        raise InputError(f"spacing_mm: expected a spacing > 0 mm, got {spacing_mm!r}")
    grids = tuple(
        _axis(s, max(4, math.ceil(s / spacing_mm - 1e-9) + 1)) for s in machine.strokes_mm
    )
    if math.prod(len(g) for g in grids) > _MAX_POINTS:
        raise InputError(
            f"spacing_mm: {spacing_mm:g} mm gives more than {_MAX_POINTS} grid points over "
            f"the strokes {machine.strokes_mm} mm; choose a larger spacing"
        )
    return grids


def deflection_map(
    machine: MachineSpec,
    *,
    spacing_mm: float = DEFAULT_SPACING_MM,
    payload_com_mm: ArrayLike | None = None,
    reference_kg: float | None = None,
) -> DeflectionMap:
    """The `DeflectionMap` of `machine` (its ``[stiffness]`` required: InputError naming
    the file) on a grid of at most spacing_mm [mm] (at least 4 points an axis), the
    payload at payload_com_mm [3] (platform frame; default the machine's ``[payload]``
    centre of mass, else P), the chord through reference_kg [kg] (default the machine's
    payload mass, or 1 kg without one)."""
    stiffness_of(machine)
    grids = _grid(machine, float(spacing_mm))
    if reference_kg is None:
        reference_kg = machine.payload_kg if machine.payload_kg > 0 else 1.0
    reference_kg = checked_payload_kg(reference_kg)
    if reference_kg <= 0:
        raise InputError(f"reference_kg: expected a mass > 0 kg, got {reference_kg!r}")
    bodies = machine_loads(machine, payload_kg=0.0)
    loaded = machine_loads(machine, payload_kg=reference_kg, payload_com_mm=payload_com_mm)
    points = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1).reshape(-1, 3)
    shape = (*(len(g) for g in grids), 3)
    sag_bodies = gravity_deflection(machine, points, loads=bodies)
    sag_loaded = gravity_deflection(machine, points, loads=loaded)
    table_bodies = np.asarray(sag_bodies.position_mm).reshape(shape)
    per_kg = (np.asarray(sag_loaded.position_mm).reshape(shape) - table_bodies) / reference_kg
    com = machine_loads(machine, payload_kg=1.0, payload_com_mm=payload_com_mm, bodies=False)
    centre = np.array(com.bodies[0].com_home_mm) - machine.geometry().home_platform_mm
    spacing = ", ".join(f"{g[-1] / (len(g) - 1):.4g}" for g in grids)
    loads_text = sag_loaded.assumptions.replace(f"payload {reference_kg:g} kg", "payload m kg")
    assumptions = (
        f"{loads_text}; tabulated on {'x'.join(str(len(g)) for g in grids)} "
        f"readings (mean spacing {spacing} mm), cubic B-spline; the payload's share per kg "
        f"from the equilibria at 0 and {reference_kg:g} kg"
    )
    return DeflectionMap(
        grid_mm=tuple(read_only(g) for g in grids),
        bodies_mm=read_only(table_bodies),
        per_kg_mm=read_only(per_kg),
        reference_kg=reference_kg,
        payload_com_mm=float_triple(centre),
        assumptions=assumptions,
    )


def interpolation_error_um(
    machine: MachineSpec, table: DeflectionMap, d_rows_mm: ArrayLike, payload_kg: float
) -> float:
    """max |δ_map(d, m) − δ_full(d, m)| [µm] at the rows of d_rows_mm [n x 3] [mm], the
    full equilibrium with the bodies and payload_kg [kg] at the map's centre of mass."""
    loads = machine_loads(machine, payload_kg=payload_kg, payload_com_mm=table.payload_com_mm)
    full = gravity_deflection(machine, d_rows_mm, loads=loads).position_mm
    return float(np.abs(table.deflection_mm(d_rows_mm, payload_kg) - full).max() * 1e3)


def superposition_error_um(machine: MachineSpec, table: DeflectionMap, payload_kg: float) -> float:
    """max over the map's grid of |bodies + m · per_kg − δ_full(bodies + m payload)|
    [µm] at m = payload_kg [kg]: the error of the per-kg superposition alone (no
    interpolation: on the grid points)."""
    points = np.stack(np.meshgrid(*table.grid_mm, indexing="ij"), axis=-1).reshape(-1, 3)
    loads = machine_loads(machine, payload_kg=payload_kg, payload_com_mm=table.payload_com_mm)
    full = gravity_deflection(machine, points, loads=loads).position_mm
    superposed = (table.bodies_mm + payload_kg * table.per_kg_mm).reshape(-1, 3)
    return float(np.abs(superposed - full).max() * 1e3)
