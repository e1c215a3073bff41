"""Plausibility limits of parameter sets, actuator readings and fit results.

Two levels, both named by the parameter-file key they concern:

- *impossible*: no assembled machine of this design can have it (a rail 10° off
  its axis, a reading scale off 1 by 1 − cos 10° = 1.5 %, an offset of 100 m,
  readings 100 m long, normals that leave the platform nearly undetermined).
  Refused (InputError, one line naming the file and key) unless the caller
  overrides (the CLI's ``--allow-implausible``), in which case it is reported
  like an implausible finding.
- *implausible*: possible, but far outside what a real machine shows (assembly
  angles above 1°: the paper's identified angles are ≤ 0.13°; a reading scale k
  off 1 by more than 1 − cos 1° = 152 ppm; offsets above
  10 m; readings outside the strokes; a ball-bar pivot 10 mm from its nominal
  centre). Reported as flags (the CLI prints them on stderr as
  "cpm: warning: ..." and adds them to the report's flags).

The strokes are an argument (the machine's), so a
machine description can supply its own.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.params import PlaneParams, ReducedParams

__all__ = [
    "Finding",
    "IMPLAUSIBLE_ANGLE_DEG",
    "IMPLAUSIBLE_CENTRE_ERROR_MM",
    "IMPLAUSIBLE_LENGTH_MM",
    "IMPLAUSIBLE_READING_MARGIN",
    "IMPOSSIBLE_ANGLE_DEG",
    "IMPOSSIBLE_CENTRE_ERROR_MM",
    "IMPOSSIBLE_LENGTH_MM",
    "INCH_MM",
    "MAX_NOISE_UM",
    "centre_findings",
    "check_findings",
    "params_findings",
    "readings_findings",
    "scale_findings",
]

IMPOSSIBLE_ANGLE_DEG = 10.0
"""|γ_i|, |θ_k| and each revolute axis's angle from its nominal direction at or above
this: impossible [deg] (a 10° assembly error is a 17 % reading error; a real
machine's are hundredths to tenths of a degree)."""

IMPLAUSIBLE_ANGLE_DEG = 1.0
"""Above this: implausible [deg] (ten times the paper's largest identified angle)."""

IMPOSSIBLE_LENGTH_MM = 1.0e5
"""|d̄0_i|, |n_i|, |δq_k|, |δl| at or above this (100 m): impossible [mm]."""

IMPLAUSIBLE_LENGTH_MM = 1.0e4
"""|d̄0_i|, |n_i| above this (10 m, 25 strokes): implausible [mm]."""

IMPLAUSIBLE_READING_MARGIN = 0.1
"""Readings further than this fraction of the stroke outside [0, Δd_i]: implausible."""

IMPOSSIBLE_CENTRE_ERROR_MM = 100.0
"""A fitted ball-bar pivot error |δq| at or above this: impossible [mm] (the bars are
100-150 mm long; the --center given is then not the pivot)."""

IMPLAUSIBLE_CENTRE_ERROR_MM = 10.0
"""|δq| above this: implausible [mm] (a pivot is set up to about a millimetre)."""

MAX_NOISE_UM = 1.0e4
"""Largest simulated measurement noise [µm] (10 mm: no instrument of the campaigns)."""

INCH_MM = 25.4
"""One inch [mm]: a fitted cos γ ≈ 1/25.4 on every limb means positions in inches."""


@dataclass(frozen=True)
class Finding:
    """One plausibility finding: the key it concerns (e.g. "gamma_deg[1]"), what is
    wrong, and whether it is impossible (refused) or only implausible (flagged)."""

    key: str
    message: str
    impossible: bool


def _angle_findings(values_rad: ArrayLike, key: str) -> list[Finding]:
    out = []
    for k, value in enumerate(np.degrees(np.asarray(values_rad, dtype=float))):
        name = f"{key}[{k}]"
        if abs(value) >= IMPOSSIBLE_ANGLE_DEG:
            out.append(
                Finding(name, f"{value:g} deg; |angle| >= {IMPOSSIBLE_ANGLE_DEG:g} deg", True)
            )
        elif abs(value) > IMPLAUSIBLE_ANGLE_DEG:
            out.append(
                Finding(name, f"{value:g} deg; |angle| > {IMPLAUSIBLE_ANGLE_DEG:g} deg", False)
            )
    return out


def _length_findings(values_mm: ArrayLike, key: str, implausible_mm: float | None) -> list[Finding]:
    out = []
    for k, value in enumerate(np.atleast_1d(np.asarray(values_mm, dtype=float))):
        name = key if np.ndim(values_mm) == 0 else f"{key}[{k}]"
        if abs(value) >= IMPOSSIBLE_LENGTH_MM:
            out.append(Finding(name, f"{value:g} mm; |value| >= {IMPOSSIBLE_LENGTH_MM:g} mm", True))
        elif implausible_mm is not None and abs(value) > implausible_mm:
            out.append(Finding(name, f"{value:g} mm; |value| > {implausible_mm:g} mm", False))
    return out


_SCALES = (
    (1.0 / INCH_MM, "the positions (x_mm, y_mm, z_mm) look like inches, expected mm"),
    (INCH_MM, "the readings (d1_mm, d2_mm, d3_mm) look like inches, expected mm"),
    (1.0e-3, "the positions (x_mm, y_mm, z_mm) look like metres, expected mm"),
    (1.0e3, "the readings (d1_mm, d2_mm, d3_mm) look like metres, expected mm"),
)


def scale_findings(cos_gamma: ArrayLike, key: str = "limbs[*].gamma_deg") -> list[Finding]:
    """Fitted cos γ_i of a position calibration (before any clamping to 1): the same
    factor 1/25.4, 25.4, 1/1000 or 1000 on every limb (within 2 %) is a unit error;
    any other cos γ_i beyond 1.01 or below cos IMPOSSIBLE_ANGLE_DEG is impossible."""
    cos = np.asarray(cos_gamma, dtype=float)
    shown = ", ".join(f"{c:.6g}" for c in cos)
    for factor, what in _SCALES:
        if np.all(np.abs(cos / factor - 1.0) < 0.02):
            return [Finding(key, f"cos gamma = {shown} on every limb: {what}", True)]
    low = math.cos(math.radians(IMPOSSIBLE_ANGLE_DEG))
    if np.any(cos > 1.01) or np.any(cos < low):
        return [
            Finding(
                key,
                f"cos gamma = {shown}; expected {low:.4f} to 1 (readings and positions "
                "in different units?)",
                True,
            )
        ]
    return []


_AXES = "XYZ"


def _normal_findings(normals: ArrayLike, actuator_axes: ArrayLike | None = None) -> list[Finding]:
    """Each revolute axis u_i2 near its nominal direction e_i and not reversed against
    its actuator's direction u_i1 (rows of `actuator_axes`, base frame; None: e_i, the
    convention of these checks): u_i2 · u_i1 < 0 means +d_i moves the platform
    backwards (an axis or a column negated); the normals independent."""
    normals = np.asarray(normals, dtype=float)
    axes = np.eye(3) if actuator_axes is None else np.asarray(actuator_axes, dtype=float)
    sigma_min = float(np.linalg.svd(normals, compute_uv=False)[-1])
    # two unit rows at 90° − α have singular values √(1 ± sin α)
    worst = math.sqrt(1.0 - math.sin(math.radians(IMPOSSIBLE_ANGLE_DEG)))
    if sigma_min < worst:
        return [
            Finding(
                "limbs[*].u",
                f"nearly parallel normals (smallest singular value {sigma_min:.3g} < {worst:.3g})",
                True,
            )
        ]
    out = []
    for i, u in enumerate(normals):
        cos = min(abs(u[i]) / max(np.linalg.norm(u), 1e-300), 1.0)
        angle = math.degrees(math.acos(cos))
        name = f"limbs[{i}].u"
        closest = int(np.argmax(np.abs(u)))
        if closest != i:
            out.append(
                Finding(
                    name,
                    f"limb {i + 1}'s axis is along {_AXES[closest]}, expected {_AXES[i]} "
                    "(columns swapped?)",
                    True,
                )
            )
        elif float(np.dot(u, axes[i])) < 0.0:
            shown = ", ".join(f"{v:.6g}" for v in u)
            out.append(
                Finding(
                    name,
                    f"limb {i + 1}'s axis ({shown}) points against its actuator's direction: "
                    f"+d{i + 1} would move the platform backwards (axis reversed or a "
                    "column negated?)",
                    True,
                )
            )
        elif angle >= IMPOSSIBLE_ANGLE_DEG:
            out.append(Finding(name, f"{angle:.3g} deg from {_AXES[i]}", True))
        elif angle > IMPLAUSIBLE_ANGLE_DEG:
            out.append(Finding(name, f"{angle:.3g} deg from {_AXES[i]}", False))
    return out


def _scale_findings(scale: ArrayLike) -> list[Finding]:
    """Per-axis reading scales k_i: a k off 1 by what a γ beyond the angle limits does."""
    impossible = 1.0 - math.cos(math.radians(IMPOSSIBLE_ANGLE_DEG))
    implausible = 1.0 - math.cos(math.radians(IMPLAUSIBLE_ANGLE_DEG))
    out = []
    for k, value in enumerate(np.asarray(scale, dtype=float)):
        ppm = (value - 1.0) * 1e6
        if abs(value - 1.0) >= impossible:
            out.append(
                Finding(f"scale[{k}]", f"k - 1 = {ppm:+.0f} ppm; |k - 1| >= {impossible:.4g}", True)
            )
        elif abs(value - 1.0) > implausible:
            out.append(
                Finding(
                    f"scale[{k}]",
                    f"k - 1 = {ppm:+.0f} ppm; |k - 1| > {implausible * 1e6:.0f} ppm",
                    False,
                )
            )
    return out


def params_findings(
    params: PlaneParams | ReducedParams, actuator_axes: ArrayLike | None = None
) -> list[Finding]:
    """Every finding about a parameter set (reduced or plane), keys as in its file;
    actuator_axes [3 x 3]: the machine's prismatic axes u_i1 (base frame) for the
    reversed-axis check of a plane set (None: e_i). A family without checks of its
    own (`cpm_model.kinematics.families`) gets the d0_mm check only."""
    own = _FAMILY_FINDINGS.get(family_of(params).name)
    out = [] if own is None else own(params, actuator_axes)
    out += _length_findings(params.d0_mm, "d0_mm", IMPLAUSIBLE_LENGTH_MM)
    return out


def _reduced_findings(params: ReducedParams, actuator_axes: ArrayLike | None) -> list[Finding]:
    out = _angle_findings(params.gamma_rad, "gamma_deg")
    out += _angle_findings(params.theta_rad, "theta_deg")
    out += _length_findings(params.dq_mm, "dq_mm", None)
    out += _length_findings(params.dl_mm, "dl_mm", None)
    if getattr(params, "scale", None) is not None:
        out += _scale_findings(params.scale)
    return out


def _plane_findings(params: PlaneParams, actuator_axes: ArrayLike | None) -> list[Finding]:
    out = [
        Finding(f"limbs[{i}].gamma_deg", f.message, f.impossible)
        for i, f in enumerate(_angle_findings(params.gamma_rad, "gamma_deg"))
    ]
    out += _normal_findings(params.normals, actuator_axes)
    out += _length_findings(params.n_mm, "limbs[*].n_mm", IMPLAUSIBLE_LENGTH_MM)
    return out


_FAMILY_FINDINGS: dict[str, Callable[[Any, ArrayLike | None], list[Finding]]] = {
    "reduced": _reduced_findings,
    "plane": _plane_findings,
}
"""The findings on each family's own file keys (the d0_mm check is common)."""


def readings_findings(
    d_mm: ArrayLike, strokes_mm: Iterable[float], key: str = "D"
) -> list[Finding]:
    """Actuator readings [mm, from d̄0]: impossible beyond 100 m, implausible when more
    than IMPLAUSIBLE_READING_MARGIN of the stroke outside [0, Δd_i]."""
    out = []
    for i, (d, stroke) in enumerate(zip(np.asarray(d_mm, dtype=float), strokes_mm, strict=True)):
        name = f"{key}{i + 1}"
        margin = IMPLAUSIBLE_READING_MARGIN * stroke
        if not math.isfinite(d) or abs(d) >= IMPOSSIBLE_LENGTH_MM:
            out.append(Finding(name, f"{d:g} mm; |reading| >= {IMPOSSIBLE_LENGTH_MM:g} mm", True))
        elif d < -margin or d > stroke + margin:
            out.append(Finding(name, f"{d:g} mm, outside the stroke [0, {stroke:g}] mm", False))
    return out


def centre_findings(dq_mm: ArrayLike, key: str = "dq_mm") -> list[Finding]:
    """A fitted ball-bar pivot error δq [mm]: the given centre is not the pivot."""
    size = float(np.linalg.norm(np.asarray(dq_mm, dtype=float)))
    if size >= IMPOSSIBLE_CENTRE_ERROR_MM:
        return [
            Finding(key, f"the fitted pivot is {size:.4g} mm from it (>= "
                    f"{IMPOSSIBLE_CENTRE_ERROR_MM:g} mm): not the pivot of this campaign", True)
        ]  # fmt: skip
    if size > IMPLAUSIBLE_CENTRE_ERROR_MM:
        return [
            Finding(key, f"the fitted pivot is {size:.4g} mm from it (> "
                    f"{IMPLAUSIBLE_CENTRE_ERROR_MM:g} mm)", False)
        ]  # fmt: skip
    return []


def check_findings(
    findings: list[Finding], source: str | None, allow_implausible: bool
) -> list[str]:
    """Refuse the first impossible finding (InputError "SOURCE: key 'KEY': ...", or
    "KEY: ..." when `source` is None, e.g. for an option), unless `allow_implausible`;
    return the one-line flags of all the others."""
    flags = []
    for f in findings:
        line = (
            f"{f.key}: {f.message}" if source is None else f"{source}: key '{f.key}': {f.message}"
        )
        if f.impossible and not allow_implausible:
            raise InputError(
                f"{line}: impossible for a real machine (pass --allow-implausible to use it)"
            )
        flags.append(f"{line}: implausible" if not f.impossible else f"{line}: impossible")
    return flags
