"""Error budget of a ball-bar campaign: non-kinematic errors with declared magnitudes.

A real machine adds, to the kinematics the calibration identifies, errors the
reduced model does not hold. :class:`ErrorBudget` declares them (per axis i = the
X, Y, Z limbs' actuators; µm, mm, ppm/K, K as named):

- backlash_um: reversal lost motion b_i of the screw drive, the centred play of
  :class:`analysis.circle_tests.error_sources.Backlash` (the carriage lags b_i/2 behind the
  reading in the direction of the last move);
- periodic_amplitude_um, periodic_pitch_mm: a sinusoidal screw error a_i sin(2π d_i /
  λ_i + φ_i) (:class:`analysis.circle_tests.error_sources.CyclicError`), phase φ_i unknown;
- straightness_um: each guide bows by a parabola of sag A_i over its stroke,
  e_i(d_i) = 4 A_i u (1 − u), u = d_i / Δd_i, towards the next axis (X guide → Y,
  Y → Z, Z → X; `cpm_model.joint_errors.guide_errors.next_axis_directions`), sign unknown. The
  carriage follows the bow (its lateral offset and its pitch/yaw, the bow's slope) and
  the platform moves as the closed chain makes it (`straightness_mm`: first order,
  `cpm_model.joint_errors.guide_errors.GuideResponse` on the machine's nominal geometry, guides
  rigid, uniform bearings, whose value does not matter, stress-free at d = 0): up to
  4–8 µm per µm of sag over the stroke box (`analysis.error_studies.guide_transfer`), where a serial
  Cartesian machine moves 1 µm per µm (`cartesian_straightness_mm`, the model of
  earlier versions);
- thermal_ppm_per_K, thermal_delta_K: the screws warm up linearly in time over the
  campaign by ΔT, so the carriage of axis i is at d_i (1 + κ_i ΔT t) at time fraction
  t ∈ [0, 1] (the screw's fixed bearing at d_i = 0; t = 0 at the set-up, t = 1 at the
  last pose);
- noise_um: the instrument, uniform in ±noise_um (absent: the machine's
  ``[ballbar] accuracy_um``, ±0.5 µm for a QC10).

Servo following error does not enter: the ball bar is read with the machine at rest.

The campaign's motion sequence (it matters for backlash): the machine starts at the
set-up position (the readings of the located pivot, see
:mod:`calibration.campaigns.instrument_setup`)
and visits the poses in the pattern's order (hemisphere by hemisphere, spiral order),
moving straight from pose to pose (``approach = "direct"``), or approaching every
pose from below on every axis after an overtravel of 1 mm
(``approach = "unidirectional"``: the backlash is then a constant offset b_i/2,
which δq absorbs). Pose j of n is read at time fraction t_j = j / n.

Default magnitudes (:func:`default_error_budget`, typical catalogue and standard
values for a precision machine of this size):

- backlash 2 µm: lost motion of a preloaded ground ball screw with its support
  bearings (preload removes the play; friction and elastic lost motion remain,
  typically 1–3 µm);
- periodic error 3 µm amplitude at a 10 mm lead: a ground screw of accuracy class
  C3 (ISO 3408-3 / JIS B 1192) allows a travel variation within one revolution
  v_2π of 6 µm peak to peak (C5: 8 µm);
- straightness 3 µm over the stroke: precision-grade profile rail guides on ground
  mounting faces run straight to a few µm over 400 mm (of the order of 5–10 µm/m);
- thermal 11.5 ppm/K (steel ball screw; an aluminium frame would be 23 ppm/K) and
  a drift of 0.5 K over the campaign (a ~20 min campaign in a workshop drifting
  1–2 K/h);
- instrument ±0.5 µm (the QC10's accuracy).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from analysis.circle_tests.error_sources import Backlash, CyclicError, ErrorSources
from analysis.circle_tests.simulation import CircleSpec, run_circle_test
from calibration.ballbar_fits.batch import fit_ballbar_batch
from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.instrument_setup import setup_truth
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_pattern
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import read_input_toml
from cpm_model.core.validation import bounded_float, frozen_vector, integer, read_only
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, FitLayout
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.kinematics.report_units import report_rows
from cpm_model.machines.builtin import CIRCLE_RADIUS_MM
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "APPROACHES",
    "BudgetDraw",
    "BudgetMonteCarlo",
    "ErrorBudget",
    "budget_lengths_mm",
    "budget_measurements",
    "budget_monte_carlo",
    "campaign_sequence",
    "carriage_mm",
    "cartesian_straightness_mm",
    "default_error_budget",
    "error_budget_toml",
    "read_error_budget",
    "straightness_mm",
]

APPROACHES = ("direct", "unidirectional")
"""How the campaign approaches each pose (module docstring)."""

_UM_PER_MM = 1000.0
_OVERTRAVEL_MM = 1.0
_VECTOR_KEYS = (
    "backlash_um",
    "periodic_amplitude_um",
    "periodic_pitch_mm",
    "straightness_um",
    "thermal_ppm_per_K",
)
_SCALAR_KEYS = ("thermal_delta_K", "noise_um")


def _nonneg_vector(value, name: str) -> np.ndarray:
    arr = frozen_vector(value, 3, name)
    if np.any(arr < 0):
        raise InputError(f"{name}: expected 3 values >= 0, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class ErrorBudget:
    """Declared non-kinematic errors of a ball-bar campaign (module docstring)."""

    backlash_um: np.ndarray = field(default_factory=lambda: np.zeros(3))
    periodic_amplitude_um: np.ndarray = field(default_factory=lambda: np.zeros(3))
    periodic_pitch_mm: np.ndarray = field(default_factory=lambda: np.full(3, 10.0))
    straightness_um: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thermal_ppm_per_K: np.ndarray = field(default_factory=lambda: np.zeros(3))
    thermal_delta_K: float = 0.0
    noise_um: float | None = None
    approach: str = "direct"

    def __post_init__(self) -> None:
        for name in ("backlash_um", "periodic_amplitude_um", "straightness_um"):
            object.__setattr__(self, name, _nonneg_vector(getattr(self, name), name))
        pitch = frozen_vector(self.periodic_pitch_mm, 3, "periodic_pitch_mm")
        if np.any(pitch <= 0):
            raise InputError(f"periodic_pitch_mm: expected values > 0 mm, got {pitch.tolist()}")
        object.__setattr__(self, "periodic_pitch_mm", pitch)
        object.__setattr__(
            self, "thermal_ppm_per_K", frozen_vector(self.thermal_ppm_per_K, 3, "thermal_ppm_per_K")
        )
        delta = bounded_float(self.thermal_delta_K, "thermal_delta_K", -math.inf)
        object.__setattr__(self, "thermal_delta_K", delta)
        if self.noise_um is not None:
            object.__setattr__(self, "noise_um", bounded_float(self.noise_um, "noise_um", 0.0))
        if self.approach not in APPROACHES:
            raise InputError(f"approach: expected one of {APPROACHES}, got {self.approach!r}")

    @property
    def backlash(self) -> Backlash:
        """The backlash as an :class:`~analysis.circle_tests.error_sources.Backlash`."""
        return Backlash(self.backlash_um)

    def circle_sources(self) -> ErrorSources:
        """Backlash and periodic error as circular-test sources (the rest are not in time)."""
        return ErrorSources(
            backlash=self.backlash,
            cyclic=CyclicError(self.periodic_amplitude_um, self.periodic_pitch_mm),
        )

    def noise_of(self, machine: MachineSpec) -> float:
        """The instrument's half-width [µm]: noise_um, or the machine's accuracy_um."""
        return machine.ballbar.accuracy_um if self.noise_um is None else float(self.noise_um)

    def to_dict(self) -> dict:
        """JSON/TOML-ready description (units in the keys; noise_um None: the machine's)."""
        out = {key: getattr(self, key).tolist() for key in _VECTOR_KEYS}
        out.update({key: getattr(self, key) for key in _SCALAR_KEYS})
        out["approach"] = self.approach
        return out


def default_error_budget() -> ErrorBudget:
    """A realistic budget (sources in the module docstring); the noise is the
    machine's instrument accuracy."""
    return ErrorBudget(
        backlash_um=(2.0, 2.0, 2.0),
        periodic_amplitude_um=(3.0, 3.0, 3.0),
        periodic_pitch_mm=(10.0, 10.0, 10.0),
        straightness_um=(3.0, 3.0, 3.0),
        thermal_ppm_per_K=(11.5, 11.5, 11.5),
        thermal_delta_K=0.5,
        noise_um=None,
        approach="direct",
    )


def error_budget_toml(budget: ErrorBudget) -> str:
    """The budget as TOML text (top-level keys, units in the names)."""
    lines = []
    for key, value in budget.to_dict().items():
        if value is None:
            lines.append(f"# {key}: absent, the machine's [ballbar] accuracy_um")
        elif isinstance(value, list):
            lines.append(f"{key} = [{', '.join(repr(float(v)) for v in value)}]")
        elif isinstance(value, str):
            lines.append(f'{key} = "{value}"')
        else:
            lines.append(f"{key} = {float(value)!r}")
    return "\n".join(lines) + "\n"


def read_error_budget(path) -> ErrorBudget:
    """An ErrorBudget from a TOML file; keys not given keep their default (zero; the
    noise: the machine's accuracy).

    Read by the guarded input layer (`cpm_model.core.guarded_files.read_input_toml`: regular
    file, size cap, UTF-8, nesting cap) and checked by the schema
    (`analysis.accuracy.error_budget_schema.ErrorBudgetFile`): one-line InputError naming the
    file and the key for unknown keys, wrong types or values out of range.
    """
    from analysis.accuracy.error_budget_schema import ErrorBudgetFile
    from cpm_model.core.schema import validate

    path = Path(path)
    checked = validate(
        ErrorBudgetFile, read_input_toml(path, "a UTF-8 TOML error budget"), str(path)
    )
    try:
        return ErrorBudget(**checked.model_dump(exclude_unset=True))
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from None


@dataclass(frozen=True)
class BudgetDraw:
    """The unknowns of one campaign: periodic phases φ_i [rad] and bow signs ±1."""

    periodic_phase_rad: np.ndarray = field(default_factory=lambda: np.zeros(3))
    straightness_sign: np.ndarray = field(default_factory=lambda: np.ones(3))

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "periodic_phase_rad", frozen_vector(self.periodic_phase_rad, 3, "phase")
        )
        sign = frozen_vector(self.straightness_sign, 3, "straightness_sign")
        if not np.all(np.isin(sign, (-1.0, 1.0))):
            raise InputError(f"straightness_sign: expected ±1 per axis, got {sign.tolist()}")
        object.__setattr__(self, "straightness_sign", sign)


def campaign_sequence(d_mm, start_mm, approach: str = "direct") -> tuple[np.ndarray, np.ndarray]:
    """Readings in visiting order and the index of each pose in them.

    d_mm [n x 3] the poses in visiting order, start_mm [3] the set-up position.
    Returns (path [M x 3] starting at start_mm, index [n] of pose j in path). With
    ``unidirectional`` every pose is preceded by a point 1 mm below it on every axis.
    """
    d = np.asarray(d_mm, dtype=float)
    start = frozen_vector(start_mm, 3, "start_mm")
    if approach not in APPROACHES:
        raise InputError(f"approach: expected one of {APPROACHES}, got {approach!r}")
    if approach == "direct":
        return np.vstack([start, d]), np.arange(1, d.shape[0] + 1)
    path = np.empty((2 * d.shape[0] + 1, 3))
    path[0] = start
    path[1::2] = d - _OVERTRAVEL_MM
    path[2::2] = d
    return path, np.arange(2, path.shape[0], 2)


def carriage_mm(
    budget: ErrorBudget,
    d_mm,
    start_mm,
    draw: BudgetDraw | None = None,
) -> np.ndarray:
    """Carriage positions [n x 3] [mm] of the poses d_mm [n x 3] read in visiting order.

    d + backlash (the play along the campaign's path) + periodic error (phase from
    draw) + thermal growth d κ ΔT t_j, t_j = j / n.
    """
    draw = BudgetDraw() if draw is None else draw
    d = np.asarray(d_mm, dtype=float)
    n = d.shape[0]
    path, index = campaign_sequence(d, start_mm, budget.approach)
    out = budget.backlash.apply(path)[index] if np.any(budget.backlash_um) else d.copy()
    shift = draw.periodic_phase_rad * budget.periodic_pitch_mm / (2.0 * np.pi)
    cyclic = CyclicError(budget.periodic_amplitude_um, budget.periodic_pitch_mm)
    out = out + (cyclic.apply(d + shift) - (d + shift))
    t = np.arange(1, n + 1)[:, None] / n
    return out + d * budget.thermal_ppm_per_K * 1e-6 * budget.thermal_delta_K * t


def cartesian_straightness_mm(
    budget: ErrorBudget, d_mm, strokes_mm, draw: BudgetDraw | None = None
) -> np.ndarray:
    """Platform displacement [..., 3] [mm] of the guides' bows at readings d_mm [..., 3]
    as on a serial Cartesian machine: bow i along axis i + 1, 1 µm per µm (over each
    stroke Δd_i [mm]). The budget uses `straightness_mm`; this is for comparison."""
    draw = BudgetDraw() if draw is None else draw
    d = np.asarray(d_mm, dtype=float)
    u = np.clip(d / np.array(strokes_mm, dtype=float), 0.0, 1.0)
    bow = 4.0 * u * (1.0 - u) * budget.straightness_um * draw.straightness_sign / _UM_PER_MM
    return np.roll(bow, 1, axis=-1)  # bow of axis i acts along axis i + 1


@functools.lru_cache(maxsize=32)
def _unit_bow_responses(machine: MachineSpec, d_bytes: bytes) -> np.ndarray:
    """[3 guides x n x 3] platform displacement [mm] of 1 µm of sag of each guide alone
    at the readings (d_bytes: the float64 [n x 3] readings)."""
    from cpm_model.joint_errors.guide_errors import (
        GuideResponse,
        GuideStraightness,
        next_axis_directions,
    )
    from cpm_model.machines.stiffness import ChainStiffness

    d = np.frombuffer(d_bytes, dtype=float).reshape(-1, 3)
    geometry = machine.geometry()
    response = GuideResponse(geometry, ChainStiffness(5e4, "uniform: its value does not matter"))
    directions = next_axis_directions(geometry)
    out = np.empty((3,) + d.shape)
    for i in range(3):
        bow = GuideStraightness(np.eye(3)[i], machine.strokes_mm, directions)
        out[i] = response.displacement_mm(bow, d, np.zeros(3))
    out.setflags(write=False)
    return out


def straightness_mm(
    budget: ErrorBudget, d_mm, machine: MachineSpec, draw: BudgetDraw | None = None
) -> np.ndarray:
    """Platform displacement [n x 3] [mm] (base frame) of the guides' bows at readings
    d_mm [n x 3], through the closed chain of `machine` (module docstring): the sum over
    the guides of sag_i × sign_i × the response to 1 µm of sag of guide i alone (the
    first-order response is linear in the sags)."""
    draw = BudgetDraw() if draw is None else draw
    d = np.ascontiguousarray(np.atleast_2d(np.asarray(d_mm, dtype=float)))
    sag_um = budget.straightness_um * draw.straightness_sign
    if not np.any(sag_um):
        return np.zeros(d.shape)
    unit = _unit_bow_responses(machine, d.tobytes())
    return np.tensordot(sag_um, unit, axes=1)


def budget_lengths_mm(
    truth: ReducedParams,
    budget: ErrorBudget,
    d_mm,
    center_mm,
    machine: MachineSpec,
    start_mm=None,
    draw: BudgetDraw | None = None,
    deflection_mm=None,
) -> np.ndarray:
    """Noise-free bar lengths [n] [mm] under the budget, poses d_mm read in order.

    truth: the true machine with its located pivot q̄ + δq (reduced frame); center_mm:
    q̄ [mm]; machine: its `MachineSpec` (the guides' bows through its chain); start_mm:
    the set-up position
    (default: the first pose); deflection_mm: the platform's deflection [n x 3] (e.g.
    under gravity, `cpm_model.weight.deflection`), truth frame, added at every pose.
    """
    if not isinstance(truth, ReducedParams):
        raise InputError(f"truth: expected ReducedParams, got {type(truth).__name__}")
    d = np.asarray(d_mm, dtype=float)
    start = d[0] if start_mm is None else start_mm
    carriage = carriage_mm(budget, d, start, draw)
    p = ReducedModel(truth).forward(carriage) + straightness_mm(budget, d, machine, draw)
    if deflection_mm is not None:
        p = p + np.asarray(deflection_mm, dtype=float).reshape(p.shape)
    pivot = np.asarray(center_mm, dtype=float) + truth.dq_mm
    return np.linalg.norm(p - pivot, axis=-1) - truth.dl_mm


# --------------------------------------------------------------------------- Monte Carlo
_GRAVITY_ROUNDS = 3
"""Rounds of length correction and batch refit in a gravity-aware budget Monte Carlo
(the correction settles to 1e-9 mm in two or three, `calibration.ballbar_fits.loaded_fit`)."""


@dataclass(frozen=True)
class BudgetMonteCarlo:
    """Campaigns simulated under a budget, each calibrated (fit units, ``names`` order).

    truth: the true machine with its located pivot; x_true [p]; x [k x p] the
    converged refits; rms_um [k] their residual RMS; sigma_instrument [p] the
    linearised σ with the instrument's noise only (uniform ±noise_um, σ = noise/√3);
    sigma_residual [p] the linearised σ scaled by each fit's residual
    √(SSR/(m − p)), averaged over the runs (what a report of one campaign states);
    circle_max_um [k] max |radial error| of the R = 150 mm XY circle after
    compensation with each fit (kinematic part: pivot at the machine's centre);
    lengths_mm [k x m] the converged runs' readings; kinematic_lengths_mm [m] the
    truth's lengths without the budget's errors and noise.
    """

    budget: ErrorBudget
    truth: ReducedParams
    names: tuple[str, ...]
    x_true: np.ndarray
    x: np.ndarray
    rms_um: np.ndarray
    sigma_instrument: np.ndarray
    sigma_residual: np.ndarray
    circle_max_um: np.ndarray
    n_failed: int
    seed: int | None
    lengths_mm: np.ndarray | None = None
    kinematic_lengths_mm: np.ndarray | None = None

    @property
    def bias(self) -> np.ndarray:
        """[p] mean of the refits minus the truth."""
        return self.x.mean(axis=0) - self.x_true

    @property
    def std(self) -> np.ndarray:
        """[p] sample standard deviation (ddof = 1) of the refits."""
        return self.x.std(axis=0, ddof=1)

    @property
    def rms_error(self) -> np.ndarray:
        """[p] root mean square of (refit − truth)."""
        return np.sqrt(np.mean((self.x - self.x_true) ** 2, axis=0))

    def rows(self) -> list[dict]:
        """One dict a parameter: value, bias, spread, RMS error and both σ in ``unit``
        (`cpm_model.kinematics.report_units`)."""
        columns = {
            "truth": self.x_true,
            "bias": self.bias,
            "std": self.std,
            "rms_error": self.rms_error,
            "sigma_instrument": self.sigma_instrument,
            "sigma_residual": self.sigma_residual,
        }
        return report_rows(self.names, "parameter", columns)

    def summary(self) -> dict:
        """Residuals and the post-compensation circle error over the runs [µm]."""
        circle = self.circle_max_um
        return {
            "n_runs": int(self.x.shape[0]),
            "n_failed": self.n_failed,
            "residual_rms_um_mean": float(np.mean(self.rms_um)),
            "circle_after_max_abs_radial_error_um_mean": float(np.mean(circle)),
            "circle_after_max_abs_radial_error_um_p95": float(np.percentile(circle, 95)),
            "budget": self.budget.to_dict(),
        }


def _sigma_unit(jacobian: np.ndarray, names) -> np.ndarray:
    """√diag((JᵀJ)⁻¹) through the report's linearised statistics (σ of the residual = 1)."""
    m, p = jacobian.shape
    unit = np.full(m, math.sqrt((m - p) / m))
    return linearised_statistics(jacobian, unit, names).std


def _campaign(
    truth,
    machine,
    controller,
    center_mm,
    radii_mm,
    n,
    d_mm,
    locate_pivot,
    centring_um=None,
    order=("spiral", 0, 0),
):
    """(truth with its pivot, poses d [n x 3] in visiting order, set-up position [mm])."""
    if not isinstance(truth, ReducedParams):
        raise InputError(f"truth: expected ReducedParams, got {type(truth).__name__}")
    if locate_pivot:
        centring = (0.0, 0.0, 0.0) if centring_um is None else centring_um
        truth = setup_truth(truth, controller, center_mm, centring)
    if d_mm is None:
        kind, repeats, seed = order
        d = ballbar_pattern(
            machine, center_mm, radii_mm, n, truth.d0_mm, order=kind, repeats=repeats, seed=seed
        ).d_mm
    else:
        d = np.array(d_mm, dtype=float)
        if d.ndim != 2 or d.shape[1] != 3 or not np.all(np.isfinite(d)):
            raise InputError(f"d_mm: expected finite [n x 3] readings, got shape {d.shape}")
    centre = np.asarray(center_mm, dtype=float)
    start = centre - truth.d0_mm if controller is None else controller.inverse(centre)
    return truth, d, np.asarray(start, dtype=float)


def _draw_run(rng, noise_um: float, m: int) -> tuple[BudgetDraw, np.ndarray]:
    """One run's unknowns: phases, bow signs, noise [m] [mm], in this order from rng."""
    phases = rng.uniform(0.0, 2.0 * np.pi, 3)
    signs = rng.choice([-1.0, 1.0], 3)
    noise = rng.uniform(-noise_um, noise_um, m) / _UM_PER_MM
    return BudgetDraw(phases, signs), noise


def budget_monte_carlo(
    budget: ErrorBudget,
    truth: ReducedParams,
    machine: MachineSpec,
    n_runs: int = 200,
    seed: int | None = 0,
    controller=None,
    center_mm=None,
    radii_mm=None,
    n: int | None = None,
    bounded: bool | None = None,
    circle_points: int = 360,
    d_mm=None,
    locate_pivot: bool = True,
    layout: FitLayout = FIT_LAYOUT,
    deflection_mm=None,
    gravity_fit: bool = False,
) -> BudgetMonteCarlo:
    """Simulate n_runs campaigns on `machine` under the budget and calibrate each
    (module docstring); center_mm, radii_mm, n: None for the machine's ``[ballbar]``.
    deflection_mm: the platform's deflection at every pose [n x 3] mm (e.g. under
    gravity, `cpm_model.weight.deflection`), truth frame, in every run; gravity_fit: each run is
    fitted with it in the model, as `calibration.ballbar_fits.loaded_fit` does (the length
    correction at each run's fit, `_GRAVITY_ROUNDS` rounds of the batch fit).

    The pivot is located with ``controller`` (default nominal) as in
    :func:`calibration.campaigns.instrument_setup.setup_truth` (locate_pivot=False keeps truth's
    δq: the
    Monte Carlo about a fitted machine); d_mm: the poses [n x 3] in visiting order
    (default the pattern of center_mm, radii_mm, n; e.g. a measured file's readings,
    in file order); the machine starts at controller.inverse(q̄). Each run draws the periodic phases
    (uniform), the bow signs (±1) and the instrument noise from ``default_rng(seed)``;
    the fits are the batch Gauss–Newton of :func:`calibration.ballbar_fits.batch.fit_ballbar_batch`
    from the nominal machine, in ``layout`` (FIT_LAYOUT: the paper's γ model;
    SCALE_LAYOUT: per-axis scale), bounded as the layout is unless ``bounded`` says
    otherwise. circle_points = 0 skips the circle tests.
    """
    if not isinstance(budget, ErrorBudget):
        raise InputError(f"budget: expected ErrorBudget, got {budget!r}")
    n_runs = integer(n_runs, "n_runs", minimum=2)
    center_mm = machine.ballbar.pivot_mm if center_mm is None else center_mm
    truth, d, start = _campaign(
        truth, machine, controller, center_mm, radii_mm, n, d_mm, locate_pivot
    )
    m = d.shape[0]
    noise_um = budget.noise_of(machine)
    rng = np.random.default_rng(seed)
    lengths = np.empty((n_runs, m))
    sag = None if deflection_mm is None else np.asarray(deflection_mm, dtype=float)
    if sag is not None and sag.shape != (m, 3):
        raise InputError(f"deflection_mm: expected [{m} x 3] mm, got shape {sag.shape}")
    for k in range(n_runs):
        draw, noise = _draw_run(rng, noise_um, m)
        lengths[k] = (
            budget_lengths_mm(truth, budget, d, center_mm, machine, start, draw, sag) + noise
        )
    fits = fit_ballbar_batch(d, lengths, center_mm, truth.d0_mm, bounded=bounded, layout=layout)
    if sag is not None and gravity_fit:
        from calibration.ballbar_fits.loaded_fit import length_correction_mm

        for _ in range(_GRAVITY_ROUNDS):
            correction = np.array(
                [
                    length_correction_mm(layout.to_params(x_k, truth.d0_mm), d, center_mm, sag)
                    if np.all(np.isfinite(x_k))
                    else np.zeros(m)
                    for x_k in np.asarray(fits.x)
                ]
            )
            fits = fit_ballbar_batch(
                d, lengths - correction, center_mm, truth.d0_mm, bounded=bounded, layout=layout
            )
    ok = np.asarray(fits.converged)
    x = np.array(fits.x)[ok]
    x_true = layout.from_params(truth, False)
    problem = build_ballbar_problem(m, False, layout)
    _, jac = problem.jacobian(x_true, d.T, np.zeros(m), np.asarray(center_mm), truth.d0_mm)
    unit_sigma = _sigma_unit(np.array(jac), problem.names)
    p = x_true.size
    rms_um = np.asarray(fits.rms_um)[ok]
    sigma_res = np.mean(rms_um[:, None] * math.sqrt(m / (m - p)) / _UM_PER_MM, axis=0)
    circle = np.full(x.shape[0], np.nan)
    if circle_points:
        truth_model = ReducedModel(truth)
        spec = CircleSpec(
            radius_mm=CIRCLE_RADIUS_MM,
            center_mm=machine.ballbar.pivot_mm,
            points=integer(circle_points, "circle_points", minimum=16),
        )
        for k in range(x.shape[0]):
            ctrl = ReducedModel(layout.to_params(x[k], truth.d0_mm))
            try:
                test = run_circle_test(truth_model, ctrl, spec, machine=machine)
            except InputError as exc:  # a refit so far off that the circle leaves the strokes
                why = str(exc).removesuffix(" (reduce --radius or move --center)")
                raise InputError(
                    f"run {k + 1}: the compensated R = {CIRCLE_RADIUS_MM:g} mm XY circle about "
                    f"the pivot cannot be run: {why}; the budget's errors are too large"
                ) from None
            circle[k] = max(np.max(np.abs(t.radial_um)) for t in test.traces)
    return BudgetMonteCarlo(
        budget=dataclasses.replace(budget, noise_um=noise_um),  # the noise used
        truth=truth,
        names=problem.names,
        x_true=read_only(x_true),
        x=read_only(x),
        rms_um=read_only(rms_um),
        sigma_instrument=read_only(unit_sigma * noise_um / math.sqrt(3.0) / _UM_PER_MM),
        sigma_residual=read_only(unit_sigma * sigma_res),
        circle_max_um=read_only(circle),
        n_failed=int(np.sum(~ok)),
        seed=seed,
        lengths_mm=read_only(lengths[ok]),
        kinematic_lengths_mm=read_only(
            budget_lengths_mm(truth, ErrorBudget(), d, center_mm, machine, start)
        ),
    )


def budget_measurements(
    budget: ErrorBudget,
    truth: ReducedParams,
    machine: MachineSpec,
    seed: int | None = 0,
    controller=None,
    center_mm=None,
    radii_mm=None,
    n: int | None = None,
    locate_pivot: bool = True,
    centring_error_um=(0.0, 0.0, 0.0),
    order: str = "spiral",
    repeats: int = 0,
    deflection=None,
) -> tuple[BallbarMeasurements, ReducedParams]:
    """One simulated campaign under the budget: (measurements, truth with its pivot).

    order, repeats: the pattern's visiting order and repeated reference poses
    (:func:`calibration.campaigns.simulation.ballbar_pattern`; a random order drawn with `seed`);
    pose j of the rows is read at time fraction j / n.

    The same draws as run 0 of :func:`budget_monte_carlo` with this seed. The pivot is
    located with ``controller`` plus the operator's centring_error_um [µm] (truth
    frame) as in :func:`calibration.campaigns.instrument_setup.setup_truth`; locate_pivot=False
    keeps
    truth's δq (the ball at q̄ + δq). deflection: None or a function readings [n x 3]
    → platform deflection [n x 3] mm (truth frame) added at every pose; a located
    ball also sits where the deflected platform put it.
    """
    center_mm = machine.ballbar.pivot_mm if center_mm is None else center_mm
    truth, d, start = _campaign(
        truth,
        machine,
        controller,
        center_mm,
        radii_mm,
        n,
        None,
        locate_pivot,
        centring_error_um,
        (order, repeats, seed),
    )
    sag = None
    if deflection is not None:
        if locate_pivot:
            q = np.asarray(center_mm, dtype=float)
            d_q = q - np.asarray(truth.d0_mm) if controller is None else controller.inverse(q)
            at_pivot = deflection(np.reshape(d_q, (1, 3)))[0]
            truth = dataclasses.replace(truth, dq_mm=np.asarray(truth.dq_mm) + at_pivot)
        sag = deflection(d)  # last: what a caller reports of the campaign
    rng = np.random.default_rng(seed)
    draw, noise = _draw_run(rng, budget.noise_of(machine), d.shape[0])
    lengths = budget_lengths_mm(truth, budget, d, center_mm, machine, start, draw, sag) + noise
    return BallbarMeasurements(d_mm=d, length_mm=lengths), truth
