"""Check the Pinocchio full-chain solver against the plane model (eq. 3–5).

Random actual machines (`perturb_design` of the default designs), random
actuator readings over the whole stroke box; the platform point P from the
closed-loop solve (URDF route, warm-started along the poses of a geometry, and
a subset through the independent MJCF route, cold-started) is compared with
``PlaneModel(geometry.plane_params()).forward(d)``. All positions in the base
frame [mm]. A solve that raises ConvergenceError counts as a failure.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable
from dataclasses import asdict, dataclass

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import ConvergenceError
from cpm_model.core.validation import integer
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.descriptions.generation import generate_mjcf
from cpm_model.kinematics.geometry import LimbDesign, assemble, perturb_design
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "TOLERANCE_MM",
    "VerifyReport",
    "chain_deviation_mm",
    "verify",
]

TOLERANCE_MM = 1e-9
"""Acceptance bound on |P_chain − P_plane| [mm]."""


@dataclass(frozen=True)
class VerifyReport:
    """Outcome of :func:`verify` (positions in mm, angles in rad, time in s).

    samples / geometries: poses solved (URDF route) and random machines used.
    max_position_error_mm: max over poses and axes of |P_chain − P_plane|.
    max_platform_rotation_rad: max rotation angle of the platform from identity.
    max_iterations / mean_iterations: Gauss-Newton steps per warm-started solve.
    failures: URDF-route solves that raised ConvergenceError.
    mjcf_*: the same for the MJCF route (every `mjcf_every`-th pose, cold start).
    passed: every error ≤ tolerance_mm and no failure.
    """

    samples: int
    geometries: int
    seed: int
    max_position_error_mm: float
    max_platform_rotation_rad: float
    max_iterations: int
    mean_iterations: float
    failures: int
    mjcf_samples: int
    mjcf_max_position_error_mm: float
    mjcf_failures: int
    tolerance_mm: float
    elapsed_s: float
    passed: bool

    def to_dict(self) -> dict:
        """Plain dict (JSON-ready), keys as the fields."""
        return asdict(self)


def verify(
    samples: int = 2000,
    seed: int = 0,
    poses_per_geometry: int = 20,
    mjcf_every: int = 1,
    angle_rad: float = math.radians(0.5),
    offset_mm: float = 2.0,
    length_mm: float = 1.0,
    tolerance_mm: float = TOLERANCE_MM,
    *,
    strokes_mm: ArrayLike,
    designs: Iterable[LimbDesign],
) -> VerifyReport:
    """Compare full-chain and plane-model forward kinematics on random machines.

    angle_rad, offset_mm, length_mm: perturbation bounds passed to
    `perturb_design`. mjcf_every: run one pose in that many through the MJCF
    route (0: never). strokes_mm: the stroke box [0, Δd] the readings span.
    tolerance_mm: the acceptance bound of `passed`. designs: the three nominal
    `LimbDesign` perturbed (a machine's `MachineSpec.designs()`).
    """
    samples = integer(samples, "samples")
    poses_per_geometry = integer(poses_per_geometry, "poses_per_geometry")
    mjcf_every = integer(mjcf_every, "mjcf_every", minimum=0)
    upper = np.array(strokes_mm, dtype=float)
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    designs = tuple(designs)
    done = geometries = failures = mjcf_samples = mjcf_failures = 0
    max_err = max_rot = mjcf_err = 0.0
    iterations: list[int] = []
    while done < samples:
        geometry = assemble(
            [perturb_design(ds, rng, angle_rad, offset_mm, length_mm) for ds in designs]
        )
        geometries += 1
        solver = ClosedLoopSolver.from_geometry(geometry, upper)
        mjcf = ClosedLoopSolver.from_mjcf(generate_mjcf(geometry, upper)) if mjcf_every else None
        count = min(poses_per_geometry, samples - done)
        d_all = rng.uniform(0.0, upper, size=(count, 3))
        p_plane = PlaneModel(geometry.plane_params()).forward(d_all)
        q = None
        for d, p_ref in zip(d_all, p_plane, strict=True):
            index, done = done, done + 1
            try:
                sol = solver.solve(d, q_init=q)
            except ConvergenceError:
                failures += 1
                q = None
                continue
            q = sol.q
            iterations.append(sol.iterations)
            max_err = max(max_err, float(np.max(np.abs(sol.platform_position_mm - p_ref))))
            max_rot = max(max_rot, float(np.linalg.norm(pin.log3(sol.platform_rotation))))
            if mjcf is not None and index % mjcf_every == 0:
                mjcf_samples += 1
                try:
                    msol = mjcf.solve(d)
                except ConvergenceError:
                    mjcf_failures += 1
                    continue
                err = float(np.max(np.abs(msol.platform_position_mm - p_ref)))
                mjcf_err = max(mjcf_err, err)
    passed = (
        failures == 0
        and mjcf_failures == 0
        and max_err <= tolerance_mm
        and mjcf_err <= tolerance_mm
    )
    return VerifyReport(
        samples=done,
        geometries=geometries,
        seed=int(seed),
        max_position_error_mm=max_err,
        max_platform_rotation_rad=max_rot,
        max_iterations=max(iterations, default=0),
        mean_iterations=float(np.mean(iterations)) if iterations else 0.0,
        failures=failures,
        mjcf_samples=mjcf_samples,
        mjcf_max_position_error_mm=mjcf_err,
        mjcf_failures=mjcf_failures,
        tolerance_mm=tolerance_mm,
        elapsed_s=time.perf_counter() - start,
        passed=passed,
    )


def chain_deviation_mm(spec: MachineSpec, d_mm: ArrayLike) -> float:
    """max |P_chain − P_plane| [mm] over readings d_mm [n x 3], the chain solved by
    Pinocchio's closed-loop solver (along the readings, in order) on the URDF
    generated from the machine's geometry (a `MachineSpec`)."""
    solver = ClosedLoopSolver.from_geometry(spec.geometry(), spec.strokes_mm)
    d_all = np.atleast_2d(np.asarray(d_mm, dtype=float))
    chain = solver.solve_path(d_all).platform_position_mm
    return float(np.max(np.abs(chain - spec.platform_mm(d_all))))
