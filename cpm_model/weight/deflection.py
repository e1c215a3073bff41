"""Deflection of a machine under its own weight and its payload.

`gravity_deflection` solves the compliant equilibrium of the machine's nominal chain
(`error_compliance.CompliantErrorChain` with the `loads.MachineLoads` of the machine)
at every reading and returns the platform's deflection: its position minus the
weightless position at the same readings (the plane model of the machine, exact for
the nominal chain), and its rotation vector, both in the base frame.

Assumptions, stated in `GravityDeflection.assumptions` and in every report that uses
it: the stiffness is the machine file's ``[stiffness]`` (or the one given) with its
source; the chain is the nominal one (the kinematic errors change the deflection only
at second order: |δ| · |error angle|, below 0.5 µm for 300 µm sag and 0.1° errors);
the stress-free pose is the weightless chain; rails and frame are rigid, and so are
the actuators and guides unless ``[stiffness.guides]`` declares them; loads and
gravity as `loads.machine_loads` (module docstring).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import read_only
from cpm_model.machines.loads import MachineLoads, machine_loads
from cpm_model.machines.machine_file import MachineSpec

if TYPE_CHECKING:
    from cpm_model.joint_errors.compliance import CompliantErrorChain
    from cpm_model.machines.stiffness import ChainStiffness

__all__ = ["GravityDeflection", "compliant_machine", "gravity_deflection", "stiffness_of"]

_COMPILE_FROM_POSES = 500


@dataclass(frozen=True)
class GravityDeflection:
    """Platform deflection under gravity at readings d_mm [n x 3]: position_mm
    [n x 3] (platform point P, loaded minus weightless, base frame), rotation_rad
    [n x 3] (rotation vector, base frame); total_mass_kg carried; assumptions: one
    line naming stiffness source, loads, gravity and what is rigid."""

    d_mm: np.ndarray
    position_mm: np.ndarray
    rotation_rad: np.ndarray
    total_mass_kg: float
    assumptions: str

    @property
    def position_um(self) -> np.ndarray:
        """position_mm in µm."""
        return self.position_mm * 1e3


def stiffness_of(machine: MachineSpec) -> ChainStiffness:
    """The machine's `ChainStiffness`; InputError naming the file when it has none."""
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    stiffness = machine.stiffness()
    if stiffness is None:
        raise InputError(
            f"{machine.source}: machine {machine.name!r} declares no [stiffness]: a rigid "
            "machine does not deflect under gravity; add [stiffness] with bearing_Nm_per_rad "
            "and bearing_source (docs: machine files)"
        )
    return stiffness


def compliant_machine(
    machine: MachineSpec, loads: MachineLoads | None = None
) -> CompliantErrorChain:
    """The `CompliantErrorChain` of the machine's nominal chain with its stiffness and
    `loads` (default: `machine_loads(machine)`), built once per content
    (`error_compliance.compliant_chain`)."""
    from cpm_model.joint_errors.compliance import compliant_chain
    from cpm_model.joint_errors.model import ErrorModel, ErrorParameter

    # the nominal chain: one error parameter (the CasADi chain needs one), held at 0
    model = ErrorModel("nominal", (ErrorParameter("limb1_A", "twist"),))
    loads = machine_loads(machine) if loads is None else loads
    return compliant_chain(machine.geometry(), model, stiffness_of(machine), loads)


def gravity_deflection(
    machine: MachineSpec,
    d_rows_mm: ArrayLike,
    *,
    loads: MachineLoads | None = None,
    compiled: bool | None = None,
    first_order: bool = False,
) -> GravityDeflection:
    """The platform's deflection under `loads` (default: the machine's bodies and
    payload, `machine_loads`) at every row of d_rows_mm [n x 3] [mm] (module
    docstring): the full equilibrium (`CompliantErrorChain.equilibria`; compiled None:
    generated C from `_COMPILE_FROM_POSES` readings when a C compiler works, else the
    reference Newton solve), or with first_order its linearisation in the loads
    (`CompliantErrorChain.weight_responses`: ~1e-4 relative at 300 µm, 10× faster)."""
    loads = machine_loads(machine) if loads is None else loads
    d = np.atleast_2d(np.asarray(d_rows_mm, dtype=float))
    if d.ndim != 2 or d.shape[1] != 3 or not np.all(np.isfinite(d)):
        raise InputError(f"d_rows_mm: expected finite readings [n x 3] mm, got shape {d.shape}")
    chain = compliant_machine(machine, loads)
    if len(d) == 0:
        empty = np.zeros((0, 3))
        return GravityDeflection(
            read_only(d), read_only(empty), read_only(empty.copy()), loads.total_mass_kg, ""
        )
    if first_order:
        pairs = chain.weight_responses(d)
        position = np.array([p for p, _ in pairs])
        rotation = np.array([w for _, w in pairs])
    else:
        if compiled is None:  # C pays for its build (5–30 s) from a few hundred poses
            compiled = len(d) >= _COMPILE_FROM_POSES and chain.equilibrium_function() is not None
        sols = chain.equilibria(d, compiled=compiled)
        position = np.array([s.displacement_mm for s in sols])
        rotation = np.array([s.platform_rotation_rad for s in sols])
    stiffness = chain.stiffness
    links = "links rigid" if stiffness.material is None else "links bending and torsion"
    guides = (
        "actuators and guides rigid"
        if not stiffness.guide_slots()
        else f"guides/actuators {stiffness.guide_source}"
    )
    assumptions = (
        f"stiffness: bearings {stiffness.bearing_Nm_per_rad:g} N*m/rad "
        f"({stiffness.bearing_source}), {links}, {guides}; loads: {loads.assumptions}; "
        "nominal chain, weightless stress-free pose, rails and frame rigid"
        + ("; first order in the loads" if first_order else "")
    )
    return GravityDeflection(
        d_mm=read_only(d),
        position_mm=read_only(position),
        rotation_rad=read_only(rotation),
        total_mass_kg=loads.total_mass_kg,
        assumptions=assumptions,
    )
