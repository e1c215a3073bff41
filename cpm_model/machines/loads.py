"""Loads of a machine: the weights of its moving bodies and of its payload.

Every moving body of the robot descriptions (`robot_shapes.BODY_NAMES` but the
fixed ``base_link``: carriages, links, axles, the platform) weighs what its shapes
weigh in the machine's material (`robot_shapes.body_inertia`, the inertials of the
generated URDF and MJCF), its centre of mass where theirs is; the payload
(``[payload]`` of the machine file, or given) is a point mass at its centre of mass
in the platform frame and moves with the platform. Gravity is the machine's
(``[gravity]``, default standard gravity along −Z of the base frame).

`MachineLoads.potential_J` is the weight's potential energy V = −Σ m_b g·c_b [J] of
the bodies' centres c_b [mm] moved by the chain's rigid motions
(`error_chain.ErrorChain.body_motions_expr`); the compliant equilibrium
(`error_compliance.CompliantErrorChain` with ``loads``) adds it to the elastic energy.
What is rigid, and where the stiffness comes from, is the compliant chain's
(`error_compliance` module docstring); rails and frame are rigid and fixed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import float_triple, frozen_vector
from cpm_model.machines.machine_file import MachineSpec

__all__ = ["BodyLoad", "MachineLoads", "machine_loads"]


@dataclass(frozen=True)
class BodyLoad:
    """One weight: body (its motion, `ErrorChain.body_motions_expr`), mass_kg,
    com_home_mm [3]: its centre of mass at the home configuration, base frame."""

    body: str
    mass_kg: float
    com_home_mm: tuple[float, float, float]


@dataclass(frozen=True)
class MachineLoads:
    """The weights a compliant equilibrium carries: gravity_m_s2 [3] (base frame)
    and the bodies' `BodyLoad`; assumptions: one line naming the sources."""

    gravity_m_s2: tuple[float, float, float]
    bodies: tuple[BodyLoad, ...]
    assumptions: str

    @property
    def total_mass_kg(self) -> float:
        """Moving mass carried [kg]."""
        return float(sum(b.mass_kg for b in self.bodies))

    @property
    def weight_N(self) -> np.ndarray:
        """Total weight [3, N], base frame."""
        return self.total_mass_kg * np.array(self.gravity_m_s2)

    def potential_J(self, motions: dict[str, tuple[Any, Any]]) -> Any:
        """V = −Σ m g·(R c_home + t) × 1e-3 [J] of the bodies moved by `motions`
        ({body: (R, t [mm])}, CasADi or numpy)."""
        g = np.array(self.gravity_m_s2)
        total = 0.0
        for load in self.bodies:
            rot, shift = motions[load.body]
            centre = rot @ np.array(load.com_home_mm) + shift
            total = total - load.mass_kg * 1e-3 * sum(g[k] * centre[k] for k in range(3))
        return total

    def scaled(self, factor: float) -> MachineLoads:
        """The same loads with every mass times `factor` (a load study)."""
        bodies = tuple(
            BodyLoad(b.body, b.mass_kg * float(factor), b.com_home_mm) for b in self.bodies
        )
        return MachineLoads(self.gravity_m_s2, bodies, f"{self.assumptions}; masses x {factor:g}")


def machine_loads(
    machine: MachineSpec,
    *,
    payload_kg: float | None = None,
    payload_com_mm: ArrayLike | None = None,
    bodies: bool = True,
) -> MachineLoads:
    """The loads of `machine`: its moving bodies (unless bodies is False) and its
    payload (payload_kg [kg] and payload_com_mm [3] in the platform frame replace the
    machine file's ``[payload]``), under the machine's gravity."""
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    from cpm_model.core.units import m_to_mm
    from cpm_model.machines.shapes import (
        BODY_NAMES,
        body_inertia,
        body_origins_m,
        machine_shapes,
    )

    geometry = machine.geometry()
    out = []
    if bodies:
        shapes = machine_shapes(geometry, machine.strokes_mm, machine.sections)
        origins = body_origins_m(geometry)
        for body in BODY_NAMES[1:]:
            inertia = body_inertia(shapes, body, machine.material)
            if inertia.mass > 0.0:
                com = m_to_mm(origins[body] + np.asarray(inertia.lever))
                out.append(BodyLoad(body, float(inertia.mass), float_triple(com)))
    pay = machine.payload
    mass = (0.0 if pay is None else pay.mass_kg) if payload_kg is None else float(payload_kg)
    if not (np.isfinite(mass) and mass >= 0.0):
        raise InputError(f"payload_kg: expected a mass >= 0 kg, got {payload_kg!r}")
    if payload_com_mm is None:
        com = np.zeros(3) if pay is None else np.array(pay.com_mm)
    else:
        com = np.array(frozen_vector(payload_com_mm, 3, "payload_com_mm"))
    if mass > 0.0:
        centre = np.asarray(geometry.home_platform_mm, dtype=float) + com
        out.append(BodyLoad("platform", mass, float_triple(centre)))
    what = (
        f"bodies from [material] density {machine.material.density_kg_m3:g} kg/m^3 and [sections]"
        if bodies
        else "bodies weightless"
    )
    where = ", ".join(f"{v:g}" for v in com)
    assumptions = (
        f"{what}; payload {mass:g} kg at ({where}) mm, platform frame; gravity "
        f"({', '.join(f'{v:g}' for v in machine.gravity_m_s2)}) m/s^2, base frame"
    )
    return MachineLoads(machine.gravity_m_s2, tuple(out), assumptions)
