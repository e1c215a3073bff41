"""Kinematics of a parameter set with the gravity deflection of a payload applied.

With δ(d, m) the tabulated deflection (`deflection_map.DeflectionMap`, bodies' weight
plus m kg of payload):

- forward: fk_loaded(d, m) = fk(d) + δ(d, m);
- inverse: the readings d with fk_loaded(d, m) = p, by a fixed number of fixed-point
  steps d ← ik(p − δ(d, m)) from d = ik(p). Each step shrinks the error by at most
  c = |∂d/∂p| · |∂δ/∂d| (~1e-3: hundreds of µm of sag varying over hundreds of mm),
  so `ik_steps` is the fewest steps with c^k · |∂d/∂p| · max|δ| ≤ `IK_TOLERANCE_MM`
  up to `max_payload_kg`, plus one for margin (the contraction is measured at the
  map's cell centres).

Frame: δ is a base-frame deflection. A plane parameter set works in the base frame,
so fk_loaded is exact (to the map). A reduced set works in its reduced frame, a
rotation of the base frame by about its θ angles (~0.1°), which the parameters do
not fix; δ is added there unrotated, an error ≤ |θ| · |δ| (`frame_error_um`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.param_files import model_of
from cpm_model.weight.deflection_map import DeflectionMap, checked_payload_kg

__all__ = ["IK_TOLERANCE_MM", "LoadedKinematics", "MAX_IK_STEPS", "loaded_kinematics"]

IK_TOLERANCE_MM = 1e-9
"""Fixed-point error the inverse's step count is chosen for [mm]."""

MAX_IK_STEPS = 12
"""Most fixed-point steps of the inverse (a machine needing more is refused)."""


@dataclass(frozen=True, eq=False)
class LoadedKinematics:
    """A parameter set's kinematics with a `DeflectionMap` (module docstring):
    ik_steps fixed-point steps, designed for payloads up to max_payload_kg [kg] with
    contraction [1] measured there."""

    params: PlaneParams | ReducedParams
    table: DeflectionMap
    ik_steps: int
    max_payload_kg: float
    contraction: float

    @property
    def frame(self) -> str:
        """The frame of positions: "reduced" or "base" (as the parameter set's)."""
        return family_of(self.params).frame

    def frame_error_um(self, payload_kg: float) -> float:
        """Bound on the error of adding the base-frame δ in the parameter set's frame
        [µm]: tilt · max|δ(·, payload_kg)|, the tilt of its frame
        (`ParameterFamily.frame_tilt_rad`: |θ| for a reduced set, 0 for a plane one)."""
        tilt = family_of(self.params).frame_tilt_rad(self.params)
        if tilt == 0.0:
            return 0.0
        return tilt * self.table.max_deflection_mm(payload_kg) * 1e3

    @cached_property
    def forward_fun(self) -> ca.Function:
        """casadi.Function ``cpm_fk_loaded`` (d_mm [3], payload_kg) → p_mm [3]."""
        d, mass = ca.MX.sym("d_mm", 3), ca.MX.sym("payload_kg")
        p = model_of(self.params).forward_fun()(d) + self.table.function(d, mass)
        return ca.Function("cpm_fk_loaded", [d, mass], [p], ["d_mm", "payload_kg"], ["p_mm"])

    @cached_property
    def inverse_fun(self) -> ca.Function:
        """casadi.Function ``cpm_ik_loaded`` (p_mm [3], payload_kg) → d_mm [3]:
        ik_steps fixed-point steps."""
        p, mass = ca.MX.sym("p_mm", 3), ca.MX.sym("payload_kg")
        ik = model_of(self.params).inverse_fun()
        d = ik(p)
        for _ in range(self.ik_steps):
            d = ik(p - self.table.function(d, mass))
        return ca.Function("cpm_ik_loaded", [p, mass], [d], ["p_mm", "payload_kg"], ["d_mm"])

    def forward(self, d_rows_mm, payload_kg: float) -> np.ndarray:
        """fk_loaded [n x 3] mm (the parameter set's frame) at readings [n x 3] mm."""
        return _rows(self.forward_fun, d_rows_mm, payload_kg, "d_rows_mm")

    def inverse(self, p_rows_mm, payload_kg: float) -> np.ndarray:
        """ik_loaded [n x 3] mm at points [n x 3] mm (the parameter set's frame)."""
        return _rows(self.inverse_fun, p_rows_mm, payload_kg, "p_rows_mm")


def _rows(fun: ca.Function, rows, payload_kg, name: str) -> np.ndarray:
    x = np.atleast_2d(np.asarray(rows, dtype=float))
    if x.ndim != 2 or x.shape[1] != 3 or not np.all(np.isfinite(x)):
        raise InputError(f"{name}: expected finite rows [n x 3] mm, got shape {x.shape}")
    mass = checked_payload_kg(payload_kg)
    if len(x) == 0:
        return np.zeros((0, 3))
    return np.array(fun.map(len(x))(x.T, mass)).T


def loaded_kinematics(
    params: PlaneParams | ReducedParams,
    table: DeflectionMap,
    *,
    max_payload_kg: float | None = None,
    tolerance_mm: float = IK_TOLERANCE_MM,
) -> LoadedKinematics:
    """`LoadedKinematics` of `params` with `table`; the inverse's steps chosen for
    payloads up to max_payload_kg [kg] (default twice the map's reference mass) to
    tolerance_mm [mm] (InputError when that needs more than `MAX_IK_STEPS`)."""
    family_of(params)  # InputError unless a registered parameter family
    if not isinstance(table, DeflectionMap):
        raise InputError(f"table: expected a DeflectionMap, got {type(table).__name__}")
    mass = checked_payload_kg(
        2.0 * table.reference_kg if max_payload_kg is None else max_payload_kg
    )
    ik = model_of(params).inverse_fun()
    p = ca.MX.sym("p", 3)
    jacobian = ca.Function("d_ik_dp", [p], [ca.jacobian(ik(p), p)])(np.zeros(3))
    gain = float(np.linalg.norm(np.array(jacobian), 2))
    rate = gain * table.contraction(mass)
    start = gain * table.max_deflection_mm(mass)
    if rate >= 0.5:
        raise InputError(
            f"gravity deflection: contraction {rate:.3g} of the loaded inverse at "
            f"{mass:g} kg is >= 0.5; the machine is too compliant for the fixed-point inverse"
        )
    needed = (
        1 if start <= tolerance_mm else math.ceil(math.log(tolerance_mm / start) / math.log(rate))
    )
    steps = max(1, needed) + 1
    if steps > MAX_IK_STEPS:
        raise InputError(
            f"gravity deflection: the loaded inverse needs {steps} fixed-point steps at "
            f"{mass:g} kg (at most {MAX_IK_STEPS})"
        )
    return LoadedKinematics(params, table, steps, mass, rate)
