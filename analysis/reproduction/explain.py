"""What could make the paper's XY circle read 534 µm before and 128 µm after calibration.

A search over stated combinations, nothing fitted to the two figures:

- kinematics: the default truth (the paper's identified β′ and δq);
- calibrated controller: the fit of a simulated 32-pose campaign of that truth
  (seed given) with the ball where the scenario puts it;
- set-up and centring (:data:`SCENARIOS`): where the ball bar's pivot is for the
  test before (nominal controller, circle commanded about q̄) and after (calibrated
  controller, circle commanded about q̄ or about the identified ball q̄ + δq̂);
- non-kinematic errors, the same before and after (:mod:`analysis.circle_tests.error_sources`):
  backlash b on X and Y, a servo mismatch (following error of X at the feed, Y
  none), a periodic screw error of amplitude a and 10 mm pitch on X and Y, each over
  a stated grid;
- three readings of "maximum absolute error" (:data:`METRICS`): about the pivot (no
  centring removed), about the least-squares centre (ISO 230-4 centring removed,
  about the nominal radius), and the bidirectional circular deviation G(b).

A combination reproduces the paper when both figures are within ``tolerance`` (10 %
by default) of 534 and 128 µm. The grid is finite: a count of reproducing points
is a search result, not an exclusion of what lies between or beyond its points.
:func:`required_offsets` gives, separately, the in-plane pivot offset that a centred
test would need to read 534 µm (before) and 128 µm (after) about the pivot, and
what the test reads at those offsets: centring alone reproduces both figures.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from analysis.circle_tests.centring import repivot
from analysis.circle_tests.error_sources import Backlash, CyclicError, ErrorSources, ServoLag
from analysis.circle_tests.metrics import ls_circle
from analysis.circle_tests.simulation import CircleSpec, CircleTest, run_circle_test
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.campaigns.instrument_setup import setup_truth
from calibration.campaigns.simulation import simulate_ballbar
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import (
    CIRCLE_RADIUS_MM,
    PAPER_AFTER_UM,
    PAPER_BEFORE_UM,
    default_truth,
)
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "BACKLASH_GRID_UM",
    "ExplanationSearch",
    "METRICS",
    "PERIODIC_GRID_UM",
    "SCENARIOS",
    "SERVO_GRID_UM",
    "explanation_paragraph",
    "explanation_search",
    "required_offsets",
]

SCENARIOS = {
    "recentred": "ball re-centred with the controller in use before each test (no centring error)",
    "paper_ball_q": "ball at q̄ + δq of the paper, left in place; after: circle about q̄",
    "paper_ball_ball": "ball at q̄ + δq of the paper, left in place; after: circle about q̄ + δq̂",
    "setup_ball_q": "ball centred with the nominal controller at q̄ (set-up), left in place; "
    "after: circle about q̄",
    "setup_ball_ball": "ball centred with the nominal controller at q̄ (set-up), left in place; "
    "after: circle about q̄ + δq̂",
}
"""Set-up and centring scenarios (key → description)."""

METRICS = {
    "about_pivot": "max |radial error| about the pivot (no centring removed)",
    "about_ls_centre": "max |radial error| about the least-squares centre (ISO 230-4)",
    "bidirectional_G": "bidirectional circular deviation G(b) (range about the LS centre)",
}
"""Readings of the paper's "maximum absolute error" (key → description)."""

BACKLASH_GRID_UM = (0.0, 10.0, 20.0, 40.0)
"""Backlash b of X and Y searched [µm]."""

SERVO_GRID_UM = (0.0, 20.0, 40.0, 80.0)
"""Following error of X at the test feed (Y: none), i.e. the servo mismatch [µm]."""

PERIODIC_GRID_UM = (0.0, 5.0, 10.0)
"""Periodic screw error amplitude of X and Y (10 mm pitch) [µm]."""

_PITCH_MM = 10.0


def _metrics(test: CircleTest) -> dict[str, float]:
    phi = np.concatenate([t.angle_rad for t in test.traces])
    dr = np.concatenate([t.radial_um for t in test.traces])
    _, _, dist = ls_circle(phi, dr, test.spec.radius_mm)
    return {
        "about_pivot": float(np.max(np.abs(dr))),
        "about_ls_centre": float(np.max(np.abs(dist))),
        "bidirectional_G": float(np.ptp(dist)),
    }


@dataclass(frozen=True)
class ExplanationSearch:
    """Every combination's before / after figures, and which reproduce the paper.

    rows: one dict a combination (units in the keys); tolerance: relative tolerance
    of a reproduction; paper_before_um, paper_after_um: the targets.
    """

    rows: tuple[dict, ...]
    tolerance: float
    paper_before_um: float
    paper_after_um: float

    @property
    def reproducing(self) -> tuple[dict, ...]:
        """Rows whose before and after are both within the tolerance of the paper."""
        return tuple(r for r in self.rows if r["reproduces"])

    def best(self, count: int = 10) -> list[dict]:
        """The count rows nearest to the paper (largest relative miss of the two, ascending)."""
        return sorted(self.rows, key=lambda r: r["worst_relative_miss"])[:count]

    def summary(self) -> dict:
        """Before / after ranges [µm] and reproduction counts per scenario and metric."""
        out: dict = {"combinations": len(self.rows), "reproducing": len(self.reproducing)}
        for key in SCENARIOS:
            for metric in METRICS:
                sub = [r for r in self.rows if r["scenario"] == key and r["metric"] == metric]
                before = [r["before_um"] for r in sub]
                after = [r["after_um"] for r in sub]
                out[f"{key}/{metric}"] = {
                    "before_um_range": [min(before), max(before)],
                    "after_um_range": [min(after), max(after)],
                    "reproducing": sum(r["reproduces"] for r in sub),
                }
        return out


def _fits(
    machine: MachineSpec, seed: int
) -> tuple[ReducedParams, dict[str, tuple[np.ndarray, ReducedModel, np.ndarray]]]:
    """(truth, ball of each scenario, calibrated controller and identified ball per ball):
    the paper's identified result on the machine's d̄0, its pivot q̄."""
    truth = dataclasses.replace(default_truth(), d0_mm=np.array(machine.d0_mm))
    q = np.array(machine.ballbar.pivot_mm)
    placed = setup_truth(truth, None, q)
    out = {}
    for name, t in (("paper", truth), ("setup", placed)):
        fit = fit_ballbar(simulate_ballbar(t, machine, seed=seed), q, t.d0_mm)
        out[name] = (q + t.dq_mm, ReducedModel(fit.params), q + fit.params.dq_mm)
    return truth, out


def explanation_search(
    machine: MachineSpec,
    seed: int = 0,
    backlash_um: Iterable[float] = BACKLASH_GRID_UM,
    servo_um: Iterable[float] = SERVO_GRID_UM,
    periodic_um: Iterable[float] = PERIODIC_GRID_UM,
    tolerance: float = 0.10,
    points: int = 360,
) -> ExplanationSearch:
    """Evaluate every scenario × metric × non-kinematic combination (module docstring)
    on `machine` (the paper's figures belong to the built-in prototype)."""
    if not 0 < float(tolerance) < 1:
        raise InputError(f"tolerance: expected a fraction in (0, 1), got {tolerance!r}")
    truth, balls = _fits(machine, seed)
    truth_model = ReducedModel(truth)
    nominal = NominalModel(machine.nominal_params())
    q = np.array(machine.ballbar.pivot_mm)
    spec_q = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=q, plane="XY", points=points)
    rows = []
    for b, e, a in itertools.product(backlash_um, servo_um, periodic_um):
        sources = ErrorSources(
            backlash=Backlash(np.array([b, b, 0.0])),
            servo_lag=ServoLag(np.array([e, 0.0, 0.0])),
            cyclic=CyclicError(np.array([a, a, 0.0]), np.full(3, _PITCH_MM)),
        )
        before = run_circle_test(truth_model, nominal, spec_q, sources, machine=machine)
        after_tests = {}
        for ball_name, (_, ctrl, identified) in balls.items():
            spec_b = CircleSpec(CIRCLE_RADIUS_MM, identified, "XY", points)
            for key, sp in (("q", spec_q), ("ball", spec_b)):
                test = run_circle_test(truth_model, ctrl, sp, sources, machine=machine)
                after_tests[ball_name, key] = test
        for scenario in SCENARIOS:
            if scenario == "recentred":
                pair = (before, after_tests["paper", "q"])
            else:
                ball_name, _, centre = scenario.split("_")
                pivot = balls[ball_name][0]
                pair = (repivot(before, pivot), repivot(after_tests[ball_name, centre], pivot))
            m_before, m_after = (_metrics(t) for t in pair)
            for metric in METRICS:
                bef, aft = m_before[metric], m_after[metric]
                miss = max(abs(bef / PAPER_BEFORE_UM - 1), abs(aft / PAPER_AFTER_UM - 1))
                rows.append(
                    {
                        "scenario": scenario,
                        "metric": metric,
                        "backlash_um": float(b),
                        "servo_mismatch_um": float(e),
                        "periodic_um": float(a),
                        "before_um": bef,
                        "after_um": aft,
                        "drop_um": bef - aft,
                        "worst_relative_miss": float(miss),
                        "reproduces": bool(miss <= tolerance),
                    }
                )
    return ExplanationSearch(tuple(rows), float(tolerance), PAPER_BEFORE_UM, PAPER_AFTER_UM)


def required_offsets(
    machine: MachineSpec, seed: int = 0, points: int = 360, step_um: float = 0.5
) -> dict:
    """In-plane pivot offsets that make a centred test read the paper's figures about the pivot.

    Before (nominal controller) the offset runs along the in-plane direction of the
    paper ball's offset from the nominal landing point; after (calibrated controller)
    the worst direction is taken (the magnitude that first reaches 128 µm over 36
    directions). Scanned from 0 to 2 mm in 10 µm steps, then in step_um steps within
    the first bracket that reaches the figure; kinematics only. before_at_offset_um,
    after_at_offset_um: max |radial error| about the pivot at those offsets [µm].
    """
    truth, balls = _fits(machine, seed)
    truth_model = ReducedModel(truth)
    q = np.array(machine.ballbar.pivot_mm)
    spec = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=q, plane="XY", points=points)
    nominal = NominalModel(machine.nominal_params())
    before = run_circle_test(truth_model, nominal, spec, machine=machine)
    after = run_circle_test(truth_model, balls["paper"][1], spec, machine=machine)
    direction = balls["paper"][0] - before.center_actual_mm
    direction[2] = 0.0
    direction /= np.linalg.norm(direction)

    def first_reaching(test: CircleTest, unit: np.ndarray, target_um: float) -> float:
        def reading(mag_um: float) -> float:
            moved = repivot(test, test.center_actual_mm + unit * mag_um / 1000.0)
            return _metrics(moved)["about_pivot"]

        coarse = np.arange(0.0, 2000.0 + 10.0, 10.0)
        for k, mag in enumerate(coarse):
            if reading(mag) >= target_um:
                if k == 0:
                    return 0.0
                fine = np.arange(coarse[k - 1], mag + step_um, step_um)
                return float(next(m for m in fine if reading(m) >= target_um))
        return float("nan")

    def reading_at(test: CircleTest, unit: np.ndarray, mag_um: float) -> float:
        moved = repivot(test, test.center_actual_mm + unit * mag_um / 1000.0)
        return _metrics(moved)["about_pivot"]

    need_before = first_reaching(before, direction, PAPER_BEFORE_UM)
    worst_after, worst_unit = np.inf, direction
    for angle in np.radians(np.arange(0.0, 360.0, 10.0)):
        unit = np.array([np.cos(angle), np.sin(angle), 0.0])
        need = first_reaching(after, unit, PAPER_AFTER_UM)
        if need < worst_after:
            worst_after, worst_unit = need, unit
    nominal_landing = balls["paper"][0] - before.center_actual_mm
    return {
        "before_centred_um": _metrics(before)["about_pivot"],
        "after_centred_um": _metrics(after)["about_pivot"],
        "offset_for_534_before_um": need_before,
        "offset_for_128_after_um": float(worst_after),
        "before_at_offset_um": reading_at(before, direction, need_before),
        "after_at_offset_um": reading_at(after, worst_unit, float(worst_after)),
        "paper_ball_in_plane_offset_um": float(np.linalg.norm(nominal_landing[:2]) * 1000.0),
        "step_um": float(step_um),
    }


def explanation_paragraph(search: ExplanationSearch, offsets: dict) -> str:
    """A report paragraph stating what the search found, with its numbers.

    offsets: :func:`required_offsets`' dict.
    """
    s = search.summary()
    kin = offsets["before_centred_um"]
    tol = search.tolerance
    reads_b, reads_a = offsets["before_at_offset_um"], offsets["after_at_offset_um"]
    both = (
        abs(reads_b / search.paper_before_um - 1) <= tol
        and abs(reads_a / search.paper_after_um - 1) <= tol
    )

    def rng(key: str, which: str) -> str:
        lo, hi = s[key][f"{which}_um_range"]
        return f"{lo:.0f}–{hi:.0f}"

    centring = (
        f"Centring alone suffices: with the kinematics only, a pivot offset of "
        f"{offsets['offset_for_534_before_um']:.0f} µm in the plane before and "
        f"{offsets['offset_for_128_after_um']:.0f} µm after reads {reads_b:.0f} µm and "
        f"{reads_a:.0f} µm about the pivot, both within {tol:.0%} of the paper's figures. "
        if both
        else f"With the kinematics only, a pivot offset of "
        f"{offsets['offset_for_534_before_um']:.0f} µm before and "
        f"{offsets['offset_for_128_after_um']:.0f} µm after reads {reads_b:.0f} µm and "
        f"{reads_a:.0f} µm about the pivot. "
    )
    return (
        f"The paper measured {search.paper_before_um:.0f} µm before and "
        f"{search.paper_after_um:.0f} µm after calibration. The default truth's kinematics "
        f"alone give {kin:.1f} µm before and {offsets['after_centred_um']:.2f} µm after with the "
        f"ball bar centred on the machine. Errors present in both tests cannot make the drop "
        f"exceed the kinematic correction. A grid search over {s['combinations']} combinations "
        f"of pivot placement ({len(SCENARIOS)} scenarios), reading of the figure "
        f"({len(METRICS)}) and backlash {list(BACKLASH_GRID_UM)} µm, servo mismatch "
        f"{list(SERVO_GRID_UM)} µm and periodic error {list(PERIODIC_GRID_UM)} µm found "
        f"{s['reproducing']} of {s['combinations']} that reproduce both figures within "
        f"{tol:.0%}; a finite grid, it excludes nothing between or beyond its points. With the "
        f"ball re-centred, max |radial error| reads {rng('recentred/about_pivot', 'before')} µm "
        f"before and {rng('recentred/about_pivot', 'after')} µm after; with the ball left at the "
        f"paper's q̄ + δq, the nominal circle about q̄ is "
        f"{offsets['paper_ball_in_plane_offset_um']:.0f} µm off-centre in the plane and reads "
        f"{rng('paper_ball_q/about_pivot', 'before')} µm before. {centring}None of the "
        f"searched set-ups implies that pair of offsets, but the paper reports neither where "
        f"the ball was in either test nor how its figure was read, so it does not report enough "
        f"to decide between centring, errors outside the grid and other causes."
    )
