"""Optimal ball-bar measurement planning: poses that maximise the identification information.

Candidates. For each bar length R (the sphere radius, default the machine's
``[ballbar] lengths_mm``) about the fixed-ball pivot q̄ (default its ``pivot_mm``), a Fibonacci
lattice of ``candidates_per_sphere`` directions over the whole sphere (≈ equal
area each, 12 mm apart for 2000 points on R = 150 mm); ``hemisphere="upper"``
keeps the directions with z ≥ z_q̄ (the paper's), ``"full"`` keeps all. A
candidate is commanded with the nominal inverse kinematics d = p − d̄0 (eq. 1) and
kept only if every reading lies in [margin, Δd_i − margin] (default margin 1 mm
from each stroke end: the poles of the 150 mm sphere leave the 300 mm Z stroke).

Linearisation point. x of the true machine (``truth``; the CLI's default is the
paper's section 5 result on the machine's d̄0). It is *not* hit by the γ = 0
saddle of the γ parameterisation (∂h/∂γ_i = 0 there, cos γ being even): in s the
residual is regular at s = 0 (∂h/∂s_i = −(d_i + d̄0_i)·∂‖·‖/∂rhs_i ≠ 0), only the
map s → γ is singular there. The rows
depend on x only through the plane normals and cos γ_i, i.e. to O(θ, s) ≈ 1e-3
relative for the small errors of a real machine, so a plan made for any such
machine is practically the plan for every other (the tests plan at the nominal
machine x = 0 and at the default truth and compare).

Reference: the paper-style even pattern with the same n, radii and hemisphere
(upper: :func:`calibration.campaigns.simulation.ballbar_pattern`; full: the same equal-area
golden-angle spiral over the whole sphere, elevation asin(2(k + ½)/c − 1)).

The information, criteria and exchange are in :mod:`calibration.plans.optimal_design`;
the proof by simulation in :mod:`calibration.plans.comparison`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.measurements import MIN_LENGTH_MM
from calibration.campaigns.simulation import BallbarPattern, ballbar_pattern
from calibration.plans.optimal_design import (
    CRITERIA,
    DEFAULT_STARTS,
    UNITLESS_SLOTS,
    DesignStats,
    ExchangeResult,
    d_optimal_bound,
    design_stats,
    exchange,
    parameter_scale,
    pose_jacobian,
)
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import shorten
from cpm_model.core.validation import bounded_float, check_fields, integer, point_mm
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "BallbarPlan",
    "DEFAULT_CANDIDATES_PER_SPHERE",
    "DEFAULT_MARGIN_MM",
    "HEMISPHERES",
    "PlanSpec",
    "candidate_poses",
    "even_pattern",
    "plan_ballbar",
    "plan_csv_text",
    "plan_visiting_rows",
]


HEMISPHERES = ("full", "upper")
"""Candidate regions: the whole sphere, or z ≥ z_q̄ (the paper's)."""

DEFAULT_MARGIN_MM = 1.0
"""Planned readings keep this distance from both ends of every stroke [mm]."""

DEFAULT_CANDIDATES_PER_SPHERE = 2000
"""Fibonacci-lattice directions per full sphere (≈ 12 mm apart on R = 150 mm)."""


_GOLDEN_ANGLE_RAD = math.pi * (3.0 - math.sqrt(5.0))


# --------------------------------------------------------------------------- inputs


def _radii(value: Any, name: str) -> tuple[float, ...]:
    try:
        radii = tuple(float(r) for r in np.array(value, dtype=float).reshape(-1))
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected radii in mm, got {shorten(repr(value))}") from None
    if not radii or not all(math.isfinite(r) and r >= MIN_LENGTH_MM for r in radii):
        raise InputError(
            f"{name}: expected finite bar lengths >= {MIN_LENGTH_MM:g} mm, "
            f"got {shorten(repr(value))}"
        )
    if len(set(radii)) != len(radii):
        raise InputError(f"{name}: expected distinct bar lengths, got {shorten(repr(value))}")
    return radii


def _flag(value: object, name: str) -> bool:
    return bool(value)


@dataclass(frozen=True)
class PlanSpec:
    """What to plan: n poses on the spheres of the given bar lengths about the pivot.

    machine: the `MachineSpec` planned for (its strokes bound the readings; its
    ``[ballbar]`` gives what the next four leave None):
    center_mm: pivot q̄ (base frame) [mm]; radii_mm: bar lengths [mm] (>= 10 mm);
    n: poses (> number of identified parameters); hemisphere: "upper" | "full";
    criterion: "D" | "A" | "E"; margin_mm: distance kept from both stroke ends [mm];
    noise_um: instrument half-width, noise uniform in ±noise_um [µm] (> 0);
    length_scale_mm: characteristic length L of the A/E scaling (None: max radius);
    candidates_per_sphere: lattice size per full sphere; starts: exchange starts;
    seed: random starts; fit_length_offset: also identify δl (10 parameters);
    kinematic_only: A and E on the six β′ variables only (δq, δl as nuisance).
    """

    # center_mm, radii_mm, n, noise_um: None is replaced by the machine's [ballbar]
    # value in __post_init__, so the fields hold the type declared
    machine: MachineSpec
    center_mm: np.ndarray = None  # type: ignore[assignment]
    radii_mm: tuple[float, ...] = None  # type: ignore[assignment]
    n: int = None  # type: ignore[assignment]
    hemisphere: str = "upper"
    criterion: str = "D"
    margin_mm: float = DEFAULT_MARGIN_MM
    noise_um: float = None  # type: ignore[assignment]
    length_scale_mm: float | None = None
    candidates_per_sphere: int = DEFAULT_CANDIDATES_PER_SPHERE
    starts: int = DEFAULT_STARTS
    seed: int = 0
    fit_length_offset: bool = False
    kinematic_only: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.machine, MachineSpec):
            raise InputError(f"machine: expected a MachineSpec, got {type(self.machine).__name__}")
        bb = self.machine.ballbar
        for key, value in (
            ("center_mm", bb.pivot_mm),
            ("radii_mm", bb.lengths_mm),
            ("n", bb.poses),
            ("noise_um", bb.accuracy_um),
        ):
            if getattr(self, key) is None:
                object.__setattr__(self, key, value)
        check_fields(
            self, center_mm=(point_mm, "center"), radii_mm=(_radii, "radii"), n=self._pose_count
        )
        if self.hemisphere not in HEMISPHERES:
            raise InputError(
                f"hemisphere: expected one of {', '.join(HEMISPHERES)}, got {self.hemisphere!r}"
            )
        if self.criterion not in CRITERIA:
            raise InputError(
                f"criterion: expected one of {', '.join(CRITERIA)}, got {self.criterion!r}"
            )
        positive = partial(bounded_float, low=0.0, strict=True)
        check_fields(self, margin_mm=partial(bounded_float, low=0.0), noise_um=positive)
        if self.length_scale_mm is not None:
            check_fields(self, length_scale_mm=positive)
        check_fields(
            self,
            candidates_per_sphere=(partial(integer, minimum=16), "candidates"),
            starts=integer,
            seed=partial(integer, minimum=0),
            fit_length_offset=_flag,
            kinematic_only=_flag,
        )

    @property
    def strokes_mm(self) -> tuple[float, float, float]:
        """The machine's strokes Δd the readings lie in [mm]."""
        return self.machine.strokes_mm

    def _pose_count(self, value: Any, name: str) -> int:
        n = integer(value, name, 1)
        p = self.n_params
        if n <= p:
            raise InputError(
                f"{name}: {n} poses for {p} parameters; at least {p + 1} are needed (redundancy)"
            )
        return n

    @property
    def n_params(self) -> int:
        """Identified parameters p (9, or 10 with δl)."""
        return FIT_LAYOUT.size(self.fit_length_offset)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the identified fit variables."""
        return FIT_LAYOUT.names(self.fit_length_offset)

    @property
    def subset(self) -> list[int] | None:
        """Parameter indices of the A and E criteria: the β′ slots, or None (all)."""
        return list(UNITLESS_SLOTS) if self.kinematic_only else None

    @property
    def scale_length_mm(self) -> float:
        """The characteristic length L of the A/E scaling [mm]."""
        return max(self.radii_mm) if self.length_scale_mm is None else self.length_scale_mm

    @property
    def noise_sigma_mm(self) -> float:
        """Standard deviation of the uniform ±noise_um noise [mm]."""
        return self.noise_um / math.sqrt(3.0) * 1e-3


# --------------------------------------------------------------------------- poses


def _fibonacci_directions(count: int) -> np.ndarray:
    """[count x 3] unit vectors of the Fibonacci lattice, z = 1 − 2(k + ½)/count."""
    k = np.arange(count)
    z = 1.0 - 2.0 * (k + 0.5) / count
    az = np.mod(k * _GOLDEN_ANGLE_RAD, 2 * np.pi)
    r = np.sqrt(1.0 - z * z)
    return np.column_stack([r * np.cos(az), r * np.sin(az), z])


def _inside(d_mm: np.ndarray, margin_mm: float, machine: MachineSpec) -> np.ndarray:
    return machine.in_strokes(d_mm, margin_mm)


def candidate_poses(spec: PlanSpec, d0_mm: ArrayLike) -> BallbarPattern:
    """The candidate set (module docstring): lattice points inside the strokes with the margin.

    Raises InputError if fewer than n candidates remain.
    """
    d0 = point_mm(d0_mm, "d0_mm")
    unit = _fibonacci_directions(spec.candidates_per_sphere)
    if spec.hemisphere == "upper":
        unit = unit[unit[:, 2] >= 0.0]
    rad = np.repeat(np.array(spec.radii_mm), unit.shape[0])
    direction = np.tile(unit, (len(spec.radii_mm), 1))
    p = spec.center_mm + rad[:, None] * direction
    d = p - d0
    keep = _inside(d, spec.margin_mm, spec.machine)
    if np.count_nonzero(keep) < spec.n:
        raise InputError(
            f"only {np.count_nonzero(keep)} candidate poses on the {spec.hemisphere} spheres of "
            f"radius {', '.join(f'{r:g}' for r in spec.radii_mm)} mm are inside the strokes with "
            f"a {spec.margin_mm:g} mm margin, {spec.n} are needed; move the centre or shrink the "
            "radii"
        )
    return _pattern(p[keep], d[keep], rad[keep], direction[keep])


def _pattern(
    p: np.ndarray, d: np.ndarray, rad: np.ndarray, direction: np.ndarray
) -> BallbarPattern:
    el = np.degrees(np.arcsin(np.clip(direction[:, 2], -1.0, 1.0)))
    az = np.degrees(np.mod(np.arctan2(direction[:, 1], direction[:, 0]), 2 * np.pi))
    return BallbarPattern(p_mm=p, d_mm=d, radius_mm=rad, azimuth_deg=az, elevation_deg=el)


def even_pattern(spec: PlanSpec, d0_mm: ArrayLike) -> BallbarPattern:
    """The paper-style even pattern for the spec's n, radii, centre and hemisphere.

    upper: :func:`calibration.campaigns.simulation.ballbar_pattern` (the paper's); full: the same
    golden-angle spiral with elevation asin(2(k + ½)/c − 1). Raises InputError if a
    pose leaves the strokes [0, Δd] (no margin: it is the reference, not the plan).
    """
    d0 = point_mm(d0_mm, "d0_mm")
    if spec.hemisphere == "upper":
        return ballbar_pattern(spec.machine, spec.center_mm, spec.radii_mm, spec.n, d0_mm=d0)
    radii = spec.radii_mm
    counts = [spec.n // len(radii) + (k < spec.n % len(radii)) for k in range(len(radii))]
    ps, rs, dirs = [], [], []
    for r_index, (radius, count) in enumerate(zip(radii, counts, strict=True)):
        k = np.arange(count)
        el = np.arcsin(2.0 * (k + 0.5) / count - 1.0)
        az = np.mod(k * _GOLDEN_ANGLE_RAD + r_index * np.pi / count, 2 * np.pi)
        u = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
        dirs.append(u)
        rs.append(np.full(count, radius))
        ps.append(spec.center_mm + radius * u)
    p, rad, direction = np.vstack(ps), np.concatenate(rs), np.vstack(dirs)
    d = p - d0
    if not np.all(_inside(d, 0.0, spec.machine)):
        j = int(np.argmin(_inside(d, 0.0, spec.machine)))
        raise InputError(
            f"paper-style full-sphere pattern: pose {j + 1} (radius {rad[j]:g} mm) needs "
            f"readings {np.round(d[j], 3).tolist()} mm outside the strokes "
            f"{list(spec.strokes_mm)} mm"
        )
    return _pattern(p, d, rad, direction)


# --------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class BallbarPlan:
    """A planned ball-bar campaign and its predicted statistics.

    poses: the planned poses (nominal base-frame points p_mm, readings d_mm = p − d̄0),
    sorted by radius then azimuth; jacobian: [n x p] rows at the linearisation point;
    stats: predicted σ and criteria; reference / reference_stats: the paper-style even
    pattern of the same n, radii and hemisphere (None if it leaves the strokes, then
    reference_error says why); truth: the linearisation machine, x_lin its fit
    variables; n_candidates: candidate poses; exchange: the exchange outcome (indices
    into the candidate set, before sorting); d_bound: upper bound on the D value of any
    n-pose design on the candidates, in the units of ``stats.D``; seconds: wall time.
    """

    spec: PlanSpec
    truth: ReducedParams
    x_lin: np.ndarray
    poses: BallbarPattern
    jacobian: np.ndarray
    stats: DesignStats
    reference: BallbarPattern | None
    reference_jacobian: np.ndarray | None
    reference_stats: DesignStats | None
    reference_error: str | None
    n_candidates: int
    exchange: ExchangeResult
    d_bound: float
    seconds: float

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the identified fit variables."""
        return self.spec.names

    @property
    def d_efficiency(self) -> float:
        """The plan's D value over the bound (≤ 1)."""
        return self.stats.D / self.d_bound


def _snap(candidates: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """Distinct nearest candidates of the targets (greedy, in target order)."""
    used: set[int] = set()
    out = []
    for t in targets:
        order = np.argsort(np.linalg.norm(candidates - t, axis=1))
        j = next(int(k) for k in order if int(k) not in used)
        used.add(j)
        out.append(j)
    return np.array(out)


def _check_truth(truth: object) -> ReducedParams:
    if not isinstance(truth, ReducedParams):
        raise InputError(
            f"truth: expected reduced parameters (the ball-bar model), got {type(truth).__name__}"
        )
    return truth


def plan_ballbar(spec: PlanSpec, truth: ReducedParams) -> BallbarPlan:
    """Plan n ball-bar poses maximising the spec's criterion, linearised at ``truth``.

    truth: the machine the information is computed for (reduced parameters).
    """
    start_time = time.perf_counter()
    if not isinstance(spec, PlanSpec):
        raise InputError(f"spec: expected a PlanSpec, got {type(spec).__name__}")
    truth = _check_truth(truth)
    d0 = np.asarray(truth.d0_mm, dtype=float)
    x_lin = FIT_LAYOUT.from_params(truth, spec.fit_length_offset)
    cand = candidate_poses(spec, d0)
    rows = pose_jacobian(x_lin, cand.d_mm, spec.center_mm, d0, spec.fit_length_offset)
    scale = parameter_scale(spec.n_params, spec.scale_length_mm)
    scaled = rows / scale
    try:
        reference = even_pattern(spec, d0)
        ref_rows = pose_jacobian(x_lin, reference.d_mm, spec.center_mm, d0, spec.fit_length_offset)
        ref_stats = design_stats(ref_rows, spec.noise_sigma_mm, spec.scale_length_mm, spec.subset)
        ref_error = None
        initial = _snap(cand.p_mm, reference.p_mm)
    except InputError as exc:
        reference, ref_rows, ref_stats, ref_error, initial = None, None, None, str(exc), None
    result = exchange(scaled, spec.n, spec.criterion, spec.starts, spec.seed, initial, spec.subset)
    idx = np.array(result.indices)
    order = np.lexsort((cand.azimuth_deg[idx], cand.radius_mm[idx]))
    idx = idx[order]
    poses = BallbarPattern(
        p_mm=cand.p_mm[idx],
        d_mm=cand.d_mm[idx],
        radius_mm=cand.radius_mm[idx],
        azimuth_deg=cand.azimuth_deg[idx],
        elevation_deg=cand.elevation_deg[idx],
    )
    bound, _ = d_optimal_bound(scaled)
    d_bound = bound * spec.n / spec.noise_sigma_mm**2
    return BallbarPlan(
        spec=spec,
        truth=truth,
        x_lin=x_lin,
        poses=poses,
        jacobian=rows[idx],
        stats=design_stats(rows[idx], spec.noise_sigma_mm, spec.scale_length_mm, spec.subset),
        reference=reference,
        reference_jacobian=ref_rows,
        reference_stats=ref_stats,
        reference_error=ref_error,
        n_candidates=int(cand.d_mm.shape[0]),
        exchange=result,
        d_bound=d_bound,
        seconds=time.perf_counter() - start_time,
    )


def plan_visiting_rows(
    plan: BallbarPlan, order: str = "spiral", repeats: int = 0, seed: int | None = 0
) -> np.ndarray:
    """Indices into ``plan.poses`` in visiting order (:mod:`calibration.plans.pose_order`).

    ``spiral`` keeps the plan's sorted order (radius, then azimuth); ``balanced`` is
    computed on the plan's Jacobian rows; repeats: reference poses read again in the
    middle and at the end.
    """
    from calibration.plans.pose_order import thermal_drift_columns, visiting_rows

    d = plan.poses.d_mm
    drift = thermal_drift_columns(d, plan.spec.center_mm, plan.truth.d0_mm)
    return visiting_rows(d, order, repeats, seed, jacobian=plan.jacobian, drift=drift)


def plan_csv_text(
    plan: BallbarPlan, order: str = "spiral", repeats: int = 0, seed: int | None = 0
) -> str:
    """POSES.csv: ``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm`` (commands, nominal base-frame points)
    after a first comment line ``# frame: base`` (the position readers skip it), in the
    visiting order of :func:`plan_visiting_rows` (the default: the plan's own order)."""
    rows = ["# frame: base (x_mm,y_mm,z_mm: nominal points)", "d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm"]
    index = plan_visiting_rows(plan, order, repeats, seed)
    for d, p in zip(plan.poses.d_mm[index], plan.poses.p_mm[index], strict=True):
        rows.append(",".join(repr(round(float(v), 6)) for v in (*d, *p)))
    return "\n".join(rows) + "\n"
