"""How much of a guide's straightness reaches the platform through the closed chain.

For each guide i and each of the two base axes perpendicular to it, a parabolic bow of
1 µm sag over the stroke (`cpm_model.joint_errors.guide_errors.GuideStraightness`) is propagated
through the compliant closed chain (`cpm_model.joint_errors.guide_errors.GuideResponse`, first
order) over a grid of the stroke box. Reported per case [µm of platform displacement
per µm of sag]:

- ``max_um_per_um``: max |δP| over the grid, and per base axis;
- ``lateral_only_max_um_per_um``: the same with the carriage's lateral offset alone
  (no rotation);
- ``after_affine_max_um_per_um``: max |δP| left after the best affine function of the
  readings (least squares over the grid), a lower bound of what a calibration of the
  reduced model (whose positions are affine in d) leaves.

The error budget (`analysis.accuracy.error_budget.straightness_mm`) drives its straightness
term through the same response (its `cartesian_straightness_mm` is the serial
Cartesian machine's 1 µm per µm along the next axis, for comparison).
Assumptions: guides imposed rigid (the carriage follows the rail), the machine's
geometry at nominal, the bearings (and links) of `stiffness`; with one bearing value
for every bending DOF the result does not depend on that value.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.joint_errors.guide_errors import GuideResponse, GuideStraightness
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.machines.machine_file import MachineSpec
from cpm_model.machines.stiffness import ChainStiffness

__all__ = ["straightness_transfer", "straightness_transfer_sentence"]

_AXES = "XYZ"


def _bow_directions(geometry: FullGeometry, guide: int, axis: int) -> np.ndarray:
    """Directions [3 x 3]: guide `guide` bows along base axis `axis` (⟂ its axis)."""
    out = []
    for i, limb in enumerate(geometry.limbs):
        u = np.asarray(limb.prismatic_axis, dtype=float)
        n = np.eye(3)[axis if i == guide else (i + 1) % 3]
        n = n - (n @ u) * u
        out.append(n / np.linalg.norm(n))
    return np.array(out)


def _after_affine(d: np.ndarray, dp: np.ndarray) -> float:
    basis = np.hstack([np.ones((d.shape[0], 1)), d])
    coef = np.linalg.lstsq(basis, dp, rcond=None)[0]
    return float(np.linalg.norm(dp - basis @ coef, axis=1).max())


def straightness_transfer(
    machine: MachineSpec,
    stiffness: ChainStiffness,
    grid: int = 5,
    stress_free_mm: ArrayLike | None = None,
) -> dict[str, Any]:
    """The transfer of 1 µm of guide bow to the platform (module docstring), JSON-ready.

    grid: points per axis of the stroke-box grid (≥ 2); stress_free_mm [3]: readings
    of the stress-free assembly (default: the stiffness's).
    """
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    if int(grid) != grid or grid < 2:
        raise InputError(f"grid: expected an integer ≥ 2 points per axis, got {grid!r}")
    geometry = machine.geometry()
    strokes = np.array(machine.strokes_mm, dtype=float)
    d = np.array(list(itertools.product(*[np.linspace(0.0, 1.0, int(grid)) * s for s in strokes])))
    response = GuideResponse(geometry, stiffness)
    sf = stiffness.stress_free_mm if stress_free_mm is None else stress_free_mm
    d_sf = np.asarray(sf, dtype=float)
    mats = response.matrices(d, d_sf)
    cases = []
    for guide in range(3):
        for axis in range(3):
            if axis == guide:
                continue
            sag = np.zeros(3)
            sag[guide] = 1.0
            bow = GuideStraightness(sag, strokes, _bow_directions(geometry, guide, axis))
            g = bow.carriage_errors(geometry, d)
            g_sf = bow.carriage_errors(geometry, d_sf)[0]
            lateral = np.zeros(12, dtype=bool)
            lateral[[4 * guide, 4 * guide + 1]] = True

            def platform_um(
                mask: np.ndarray, g: np.ndarray = g, g_sf: np.ndarray = g_sf
            ) -> np.ndarray:
                return 1e3 * np.array(
                    [
                        a @ (gk * mask) + b @ (g_sf * mask)
                        for (a, b), gk in zip(mats, g, strict=True)
                    ]
                )

            dp = platform_um(np.ones(12))
            cases.append(
                {
                    "guide": guide + 1,
                    "bow_along": _AXES[axis],
                    "max_um_per_um": float(np.linalg.norm(dp, axis=1).max()),
                    "max_per_axis_um_per_um": np.abs(dp).max(axis=0).tolist(),
                    "lateral_only_max_um_per_um": float(
                        np.linalg.norm(platform_um(lateral.astype(float)), axis=1).max()
                    ),
                    "after_affine_max_um_per_um": _after_affine(d, dp),
                    "budget_model_um_per_um": 1.0 if axis == (guide + 1) % 3 else 0.0,
                }
            )
    return {
        "machine": machine.name,
        "grid_points": int(d.shape[0]),
        "stress_free_mm": d_sf.tolist(),
        "stiffness": stiffness.summary(geometry),
        "cases": cases,
    }


def straightness_transfer_sentence(result: dict) -> str:
    """One report sentence with the figures of `straightness_transfer`'s dict."""
    cases = result["cases"]
    lo = min(c["max_um_per_um"] for c in cases)
    hi = max(c["max_um_per_um"] for c in cases)
    lateral = max(c["lateral_only_max_um_per_um"] for c in cases)
    affine_lo = min(c["after_affine_max_um_per_um"] for c in cases)
    affine_hi = max(c["after_affine_max_um_per_um"] for c in cases)
    return (
        f"Through the closed chain, 1 µm of guide bow moves the platform by up to "
        f"{lo:.2g}–{hi:.2g} µm (per guide and bow direction, {result['grid_points']} "
        f"readings over the stroke box, stress-free at {result['stress_free_mm']} mm), "
        f"almost all of it from the carriage's pitch and yaw acting through their arms: the "
        f"lateral offset alone reaches {lateral:.1g} µm. After the best affine function of "
        f"the readings {affine_lo:.2g}–{affine_hi:.2g} µm remain. The error budget adds the "
        f"bow as 1 µm along one axis."
    )
