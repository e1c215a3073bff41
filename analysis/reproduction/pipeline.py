"""`cpm reproduce`: the paper's experiment (section 5) end to end, in simulation.

On the embedded default machine (or a machine file's): verify the plane model against
the full chain,
simulate the 32-pose QC10 ball-bar campaign on the default truth (the paper's
identified machine), calibrate with IPOPT, tabulate β′ and δq beside the paper's
values with σ, run XY circular tests (R = 150 mm, CW and CCW) before (nominal
controller) and after (calibrated controller) compensation, and write
`report.md`, `report.html`, the figures and the data into one folder.
"""

from __future__ import annotations

import html
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from analysis.accuracy.workspace_map import (
    WorkspaceMap,
    fit_sigma_map,
    map_slices_figure,
    position_error_map,
)
from analysis.circle_tests.centring import CentringAnalysis, PivotPlacement, centring_analysis
from analysis.circle_tests.metrics import CircleMetrics, circle_metrics
from analysis.circle_tests.plots import figure_png_bytes, polar_figure
from analysis.circle_tests.simulation import (
    CircleSpec,
    CircleTest,
    KinematicModel,
    run_circle_test,
)
from analysis.reproduction.explain import (
    explanation_paragraph,
    explanation_search,
    required_offsets,
)
from calibration.ballbar_fits.fit import BallbarFit, fit_ballbar
from calibration.campaigns.instrument_setup import BallbarInstrument, simulate_ballbar_setup
from calibration.campaigns.measurements import BallbarMeasurements, ballbar_csv_text
from calibration.campaigns.simulation import simulate_ballbar
from calibration.reports.fit_report import ballbar_report
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import json_text, write_files
from cpm_model.kinematics.eta_slots import BETA_SYMBOLS, GAMMA_SLOTS, beta_items
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import (
    CIRCLE_RADIUS_MM,
    PAPER_AFTER_UM,
    PAPER_BEFORE_UM,
    PAPER_BETA_DEG,
    PAPER_DQ_MM,
    default_truth,
)
from cpm_model.machines.machine_file import MachineSpec
from cpm_model.machines.param_files import params_to_dict
from cpm_model.verification.plane_vs_closed_loop import VerifyReport, verify

__all__ = [
    "OUTPUT_FILES",
    "PAPER_AFTER_UM",
    "PAPER_BEFORE_UM",
    "Reproduction",
    "kinematic_correction_um",
    "paper_ball_pivot",
    "reproduce",
    "setup_variant",
    "write_reproduction",
]

OUTPUT_FILES = (
    "ballbar.csv",
    "fit.json",
    "polar_after.png",
    "polar_before.png",
    "report.html",
    "report.md",
    "summary.json",
    "workspace_error.png",
)
"""Files `write_reproduction` writes into its folder."""


_MAP_SPACING_MM = 25.0
_BETA_LABELS = tuple(f"{symbol} [deg]" for symbol in BETA_SYMBOLS)
_DQ_LABELS = ("δq_x [mm]", "δq_y [mm]", "δq_z [mm]")


@dataclass(frozen=True)
class Reproduction:
    """Everything `cpm reproduce` computed (units in the field names of each part)."""

    verification: VerifyReport
    measurements: BallbarMeasurements
    fit: BallbarFit
    report: dict
    before: tuple[CircleTest, CircleMetrics]
    after: tuple[CircleTest, CircleMetrics]
    workspace: tuple[WorkspaceMap, ...]
    seed: int
    elapsed_s: float
    centring: tuple[CentringAnalysis, ...] | None = None
    placement: dict | None = None
    setup_variant: dict | None = None
    paper_ball: dict | None = None
    explanation: dict | None = None
    machine: MachineSpec | None = None

    def parameter_rows(self) -> list[tuple[str, float, float | None, float, str, float]]:
        """(label, paper, |paper| or None, identified, σ text, identified − compared) in deg or mm.

        paper: the paper's signed value; γ_i are compared in magnitude (|paper|, the third
        item; None for the other parameters): their sign cannot be identified from
        lengths; where γ_i is not distinguishable from zero its σ is replaced by the
        95 % bound.
        """
        sigma = self.report["sigma"]
        beta = np.degrees(self.fit.params.beta_rad)
        gamma_sd, theta_sd = sigma["gamma_deg"], sigma["theta_deg"]
        beta_sd = beta_items(gamma_sd, theta_sd)
        rows = []
        for k, label in enumerate(_BETA_LABELS):
            paper = PAPER_BETA_DEG[k]
            magnitude = abs(paper) if k in GAMMA_SLOTS else None
            compared = paper if magnitude is None else magnitude
            if beta_sd[k] is not None:
                sd = f"{beta_sd[k]:.5f}"
            else:
                upper = self.report["gamma_upper_95_deg"][GAMMA_SLOTS.index(k)]
                sd = f"γ ≤ {upper:.4f} (95 %)"
            rows.append((label, paper, magnitude, float(beta[k]), sd, float(beta[k]) - compared))
        for k, label in enumerate(_DQ_LABELS):
            value = float(self.fit.params.dq_mm[k])
            sd = f"{sigma['dq_mm'][k]:.5f}"
            rows.append((label, PAPER_DQ_MM[k], None, value, sd, value - PAPER_DQ_MM[k]))
        return rows

    def summary(self) -> dict:
        """Key figures, JSON-ready."""
        assert self.machine is not None  # `reproduce` sets it
        before, after = self.before[1], self.after[1]
        return {
            "machine": {
                **self.machine.record(),
                "source": self.machine.source,
                "strokes_mm": list(self.machine.strokes_mm),
                "d0_mm": list(self.machine.d0_mm),
                "frame": "base",
            },
            "verify": {
                "samples": self.verification.samples,
                "max_position_error_mm": self.verification.max_position_error_mm,
                "failures": self.verification.failures,
                "passed": self.verification.passed,
            },
            "calibration": {
                "n_poses": self.fit.n_poses,
                "rms_um": self.fit.rms_um,
                "solver_status": self.fit.status,
                "iterations": self.fit.iterations,
            },
            "circle_xy_before": before.to_dict(),
            "circle_xy_after": after.to_dict(),
            "workspace_max_error_um": {
                "before": float(self.workspace[0].value_um.max()),
                "after": float(self.workspace[1].value_um.max()),
                "predicted_sigma_after": float(self.workspace[2].value_um.max()),
                "alignment": "best rigid motion removed (the ball bar cannot see it)",
                "grid_spacing_mm": _MAP_SPACING_MM,
            },
            "paper_max_abs_radial_error_um": {"before": PAPER_BEFORE_UM, "after": PAPER_AFTER_UM},
            **self._setup_summary(),
            "frames": {
                "fit": "reduced",
                "circle_commanded": "nominal controller: base; calibrated: reduced",
                "pivots_and_centring": "truth frame (reduced)",
            },
            "seed": self.seed,
            "elapsed_s": self.elapsed_s,
        }

    def _setup_summary(self) -> dict:
        """The centring diagnostics, the set-up variant, the paper's ball and the search."""
        out: dict = {"kinematic_correction_max_um": kinematic_correction_um(self)}
        if self.centring is not None:
            out["centring"] = {
                "placement": self.placement,
                "before": self.centring[0].to_dict(),
                "after": self.centring[1].to_dict(),
            }
        if self.setup_variant is not None:
            out["setup_variant"] = self.setup_variant
        if self.paper_ball is not None:
            out["paper_ball_pivot"] = self.paper_ball
        if self.explanation is not None:
            out["explanation_search"] = self.explanation
        return out


def _circle(
    truth_model: KinematicModel, controller: KinematicModel, machine: MachineSpec
) -> tuple[CircleTest, CircleMetrics]:
    spec = CircleSpec(
        radius_mm=CIRCLE_RADIUS_MM, center_mm=np.array(machine.ballbar.pivot_mm), plane="XY"
    )
    test = run_circle_test(truth_model, controller, spec, machine=machine)
    return test, circle_metrics(test)


def reproduce(
    seed: int = 0,
    verify_samples: int = 500,
    pivot: str = "controller",
    pivot_offset_um: Sequence[float] = (0.0, 0.0, 0.0),
    pivot_at_mm: Sequence[float] | None = None,
    explain: bool = False,
    *,
    machine: MachineSpec,
) -> Reproduction:
    """Run the paper's experiment in simulation on `machine` (a `MachineSpec`): its
    designs and strokes, its ball-bar set-up, and the paper's identified errors on
    its d̄0 as the truth.

    The campaign keeps the paper's data convention (the ball at q̄ + δq of the paper);
    the set-up variant (:func:`setup_variant`) is computed beside it. pivot,
    pivot_offset_um [µm], pivot_at_mm [mm] (truth frame): where the ball bar's pivot is
    in the two circular tests (:mod:`analysis.circle_tests.centring`; "nominal": the ball centred
    with the nominal controller at q̄ and left in place for both, "calibrated": centred
    with the calibrated controller, "fixed": at pivot_at_mm); the circle metrics are
    read at that pivot. explain: also run the 534 → 128 µm search of
    :mod:`analysis.reproduction.explain` (about a minute).
    """
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    start = time.perf_counter()
    verification = verify(
        samples=verify_samples,
        seed=seed,
        strokes_mm=machine.strokes_mm,
        designs=machine.designs(),
    )
    truth = replace(default_truth(), d0_mm=np.array(machine.d0_mm))
    bb = machine.ballbar
    meas = simulate_ballbar(truth, machine, seed=seed)
    fit = fit_ballbar(meas, center_mm=bb.pivot_mm, d0_mm=truth.d0_mm)
    report = ballbar_report(fit, accuracy_um=bb.accuracy_um)
    truth_model = ReducedModel(truth)
    nominal, calibrated = NominalModel(machine.nominal_params()), ReducedModel(fit.params)
    before = _circle(truth_model, nominal, machine)
    after = _circle(truth_model, calibrated, machine)
    box = {"strokes_mm": machine.strokes_mm, "d0_mm": machine.d0_mm}
    placement = {
        "pivot": pivot,
        "pivot_offset_um": [float(v) for v in pivot_offset_um],
        "pivot_at_mm": None if pivot_at_mm is None else [float(v) for v in pivot_at_mm],
        "frame": "truth (reduced)",
    }
    fixed_mm = None if pivot_at_mm is None else np.asarray(pivot_at_mm, dtype=float)
    offset_um = np.asarray(pivot_offset_um, dtype=float)
    where = PivotPlacement(pivot, nominal, calibrated, fixed_mm, offset_um)
    centring = tuple(
        centring_analysis(truth_model, ctrl, test.spec, placement=where, test=test)
        for ctrl, (test, _) in ((nominal, before), (calibrated, after))
    )
    before = (centring[0].test, centring[0].metrics)
    after = (centring[1].test, centring[1].metrics)
    workspace = tuple(
        position_error_map(truth_model, ctrl, _MAP_SPACING_MM, align="rigid", label=label, **box)
        for ctrl, label in ((nominal, "before: |p_act - p_cmd|"), (calibrated, "after"))
    ) + (fit_sigma_map(fit, _MAP_SPACING_MM, label="after: predicted σ of p − p_centre", **box),)
    variant = setup_variant(truth, machine, seed)
    paper_ball = paper_ball_pivot(truth_model, nominal, calibrated, machine)
    explanation = _explanation(machine, seed) if explain else None
    return Reproduction(
        verification=verification,
        measurements=meas,
        fit=fit,
        report=report,
        before=before,
        after=after,
        workspace=workspace,
        seed=seed,
        elapsed_s=time.perf_counter() - start,
        centring=centring,
        placement=placement,
        setup_variant=variant,
        paper_ball=paper_ball,
        explanation=explanation,
        machine=machine,
    )


def setup_variant(truth: ReducedParams, machine: MachineSpec, seed: int = 0) -> dict[str, Any]:
    """The same experiment with the pivot located as a real campaign does (JSON-ready).

    The ball is located with the nominal controller at q̄ before the campaign
    (:func:`calibration.campaigns.instrument_setup.simulate_ballbar_setup`: every reading within
    the bar's
    range), the campaign is calibrated, and the XY circle is run before (nominal
    controller about q̄, the ball where it was located) and after (calibrated
    controller about the identified ball q̄ + δq̂, the ball not moved). Lengths [mm],
    errors [µm]; positions in the truth (reduced) frame.
    """
    instrument = BallbarInstrument.of(machine)
    meas, placed = simulate_ballbar_setup(truth, machine, instrument=instrument, seed=seed)
    q = np.array(machine.ballbar.pivot_mm)
    fit = fit_ballbar(meas, center_mm=q, d0_mm=truth.d0_mm)
    ball = q + placed.dq_mm
    truth_model = ReducedModel(truth)
    nominal, calibrated = NominalModel(machine.nominal_params()), ReducedModel(fit.params)
    spec_q = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=q, plane="XY")
    spec_ball = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=q + fit.params.dq_mm, plane="XY")
    at_ball = PivotPlacement("fixed", fixed_mm=ball)
    before = centring_analysis(truth_model, nominal, spec_q, placement=at_ball)
    after = centring_analysis(truth_model, calibrated, spec_ball, placement=at_ball)
    return {
        "procedure": "ball located with the nominal controller at q before the run "
        "(calibration.campaigns.instrument_setup); after calibration the circle is commanded "
        "about the "
        "identified ball q + dq_hat and the ball is not moved",
        "bar_range_mm": instrument.range_mm,
        "max_abs_length_deviation_mm": float(
            np.max(np.abs(instrument.deviation_mm(meas.length_mm)))
        ),
        "located_ball_mm": ball.tolist(),
        "dq_true_mm": placed.dq_mm.tolist(),
        "fit": {
            "rms_um": fit.rms_um,
            "theta_deg": np.degrees(fit.params.theta_rad).tolist(),
            "dq_mm": fit.params.dq_mm.tolist(),
            "dq_error_um": ((fit.params.dq_mm - placed.dq_mm) * 1e3).tolist(),
        },
        "circle_xy_before": before.to_dict(),
        "circle_xy_after": after.to_dict(),
    }


def paper_ball_pivot(
    truth_model: KinematicModel,
    nominal: KinematicModel,
    calibrated: KinematicModel,
    machine: MachineSpec,
) -> dict[str, Any]:
    """The XY circles read with the ball at the paper's q̄ + δq, left in place (JSON-ready).

    Before: nominal controller about q̄; after: calibrated controller about q̄. This is
    where the paper's data convention puts the ball; its offset from where the nominal
    controller lands is centring error a real set-up does not have.
    """
    q = np.array(machine.ballbar.pivot_mm)
    ball = q + np.array(PAPER_DQ_MM)
    spec = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=q, plane="XY")
    at_ball = PivotPlacement("fixed", fixed_mm=ball)
    before = centring_analysis(truth_model, nominal, spec, placement=at_ball)
    after = centring_analysis(truth_model, calibrated, spec, placement=at_ball)
    return {"ball_mm": ball.tolist(), "before": before.to_dict(), "after": after.to_dict()}


def _explanation(machine: MachineSpec, seed: int) -> dict:
    """The search of :mod:`analysis.reproduction.explain` and the required offsets (JSON-ready)."""
    search = explanation_search(machine, seed=seed)
    offsets = required_offsets(machine, seed=seed)
    return {
        "paragraph": explanation_paragraph(search, offsets),
        "summary": search.summary(),
        "best": search.best(10),
        "required_offsets": offsets,
        "tolerance": search.tolerance,
    }


def _fmt(value: float, digits: int = 4) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:+.{digits}f}"


def _tables(rep: Reproduction) -> tuple[list[str], list[list[str]], list[str], list[list[str]]]:
    par_head = [
        "parameter",
        "paper (simulated truth)",
        "|paper|",
        "identified",
        "σ",
        "identified − paper (|γ| for γ)",
    ]
    par_rows = [
        [label, f"{paper:+.3f}", "" if mag is None else f"{mag:.3f}", _fmt(value), sd, _fmt(err, 5)]
        for label, paper, mag, value, sd, err in rep.parameter_rows()
    ]
    b, a = rep.before[1], rep.after[1]
    circ_head = ["XY circle, R = 150 mm", "before", "after", "paper before", "paper after"]
    circ_rows = [
        [
            "max |radial error| [µm]",
            f"{b.max_abs_radial_error_um:.2f}",
            f"{a.max_abs_radial_error_um:.3f}",
            f"{PAPER_BEFORE_UM:.0f}",
            f"{PAPER_AFTER_UM:.0f}",
        ],
        ["circular deviation G [µm]", f"{b.circular_deviation_G_um:.2f}",
         f"{a.circular_deviation_G_um:.3f}", "", ""],
        ["bidirectional G(b) [µm]", f"{b.bidirectional_G_um:.2f}",
         f"{a.bidirectional_G_um:.3f}", "", ""],
        ["hysteresis H [µm]", f"{b.hysteresis_H_um:.3f}", f"{a.hysteresis_H_um:.3f}", "", ""],
        ["squareness [µm/m]", f"{b.squareness_um_per_m:.1f}",
         f"{a.squareness_um_per_m:.2f}", "", ""],
    ]  # fmt: skip
    return par_head, par_rows, circ_head, circ_rows


def _setup_table(rep: Reproduction) -> tuple[list[str], list[list[str]]]:
    """Pivot placements: before / after max |radial error| and the centring part [µm]."""
    head = [
        "XY circle, pivot",
        "before [µm]",
        "after [µm]",
        "centring before [µm]",
        "centring after [µm]",
        "ISO 230-4 centre offset before / after [µm]",
    ]
    rows = []

    def row(label: str, before: dict, after: dict) -> list[str]:
        iso = [before["iso_centre_pivot_offset_um"], after["iso_centre_pivot_offset_um"]]
        return [
            label,
            f"{before['max_abs_radial_error_um']:.2f}",
            f"{after['max_abs_radial_error_um']:.2f}",
            f"{before['centring_contribution_max_abs_um']:.2f}",
            f"{after['centring_contribution_max_abs_um']:.2f}",
            " / ".join(f"({round(a, 1) + 0.0:.1f}, {round(b, 1) + 0.0:.1f})" for a, b in iso),
        ]

    if rep.centring is not None:
        label = f"this run: {rep.placement['pivot'] if rep.placement else 'controller'}"
        rows.append(row(label, rep.centring[0].to_dict(), rep.centring[1].to_dict()))
    if rep.setup_variant is not None:
        sv = rep.setup_variant
        rows.append(row("set-up variant: ball located by the machine", sv["circle_xy_before"],
                        sv["circle_xy_after"]))  # fmt: skip
    if rep.paper_ball is not None:
        rows.append(row("ball at the paper's q̄ + δq", rep.paper_ball["before"],
                        rep.paper_ball["after"]))  # fmt: skip
    return head, rows


def _explain_markdown(
    rep: Reproduction, table: Callable[[Sequence[str], Sequence[Sequence[str]]], str]
) -> list[str]:
    """The --explain search as markdown lines (nothing without it)."""
    if rep.explanation is None:
        return []
    (head, rows), (best_head, best) = _explain_tables(rep)
    return [
        "### Search",
        "",
        rep.explanation["paragraph"],
        "",
        "Ranges over the non-kinematic grid, per pivot scenario and reading of the figure:",
        "",
        table(head, rows),
        "",
        "The ten combinations nearest to the paper (miss: the larger relative miss of the two):",
        "",
        table(best_head, best),
        "",
    ]


def _explain_tables(rep: Reproduction) -> list[tuple[list[str], list[list[str]]]]:
    """The --explain search: ranges per scenario and reading, and the nearest rows."""
    if rep.explanation is None:
        return []
    summary = rep.explanation["summary"]
    head = ["scenario / reading", "before range [µm]", "after range [µm]", "reproducing"]
    rows = []
    for key, value in summary.items():
        if not isinstance(value, dict):
            continue
        lo_b, hi_b = value["before_um_range"]
        lo_a, hi_a = value["after_um_range"]
        rows.append([key, f"{lo_b:.0f}–{hi_b:.0f}", f"{lo_a:.1f}–{hi_a:.1f}",
                     str(value["reproducing"])])  # fmt: skip
    best_head = ["scenario", "reading", "backlash", "servo", "periodic", "before", "after", "miss"]
    best = [
        [r["scenario"], r["metric"], f"{r['backlash_um']:g}", f"{r['servo_mismatch_um']:g}",
         f"{r['periodic_um']:g}", f"{r['before_um']:.0f}", f"{r['after_um']:.1f}",
         f"{r['worst_relative_miss']:.0%}"]
        for r in rep.explanation["best"]
    ]  # fmt: skip
    return [(head, rows), (best_head, best)]


def kinematic_correction_um(rep: Reproduction) -> float:
    """max over the circle of |Δr_before − Δr_after| of the centred tests [µm].

    By the triangle inequality max|before| − max|after| cannot exceed it for errors
    that are the same in both tests.
    """
    if rep.centring is None:
        traces = [
            (b.radial_um, a.radial_um)
            for b, a in zip(rep.before[0].traces, rep.after[0].traces, strict=True)
        ]
    else:
        cb, ca = rep.centring
        traces = [
            (tb.radial_um - kb, ta.radial_um - ka)
            for tb, kb, ta, ka in zip(
                cb.test.traces, cb.contribution_um, ca.test.traces, ca.contribution_um, strict=True
            )
        ]
    return float(max(np.max(np.abs(b - a)) for b, a in traces))


def _comparison_paragraph(rep: Reproduction) -> str:
    if rep.centring is None:
        b, a = rep.before[1].max_abs_radial_error_um, rep.after[1].max_abs_radial_error_um
    else:
        b = rep.centring[0].centred_metrics.max_abs_radial_error_um
        a = rep.centring[1].centred_metrics.max_abs_radial_error_um
    corr = kinematic_correction_um(rep)
    text = (
        f"The paper measured a maximum radial error of {PAPER_BEFORE_UM:.0f} µm before and "
        f"{PAPER_AFTER_UM:.0f} µm after calibration, a drop of "
        f"{PAPER_BEFORE_UM - PAPER_AFTER_UM:.0f} µm. In this simulation the true machine is the "
        f"paper's identified kinematics and nothing else: with the ball bar centred on the "
        f"machine the XY circle reads {b:.1f} µm before (mostly the squareness θz = "
        f"{PAPER_BETA_DEG[2]:.3f}° of the X and Y axes, a 45° ellipse) and {a:.2f} µm after "
        f"(the ±0.5 µm QC10 noise of the 32-pose campaign). Calibration changes the reading at "
        f"no point of the circle by more than {corr:.1f} µm, so errors present in both tests "
        f"(servo mismatch, backlash, periodic screw error, twist, compliance, thermal drift) "
        f"cannot make max|before| − max|after| exceed {corr:.1f} µm."
    )
    pb = rep.paper_ball
    if pb is not None:
        off_a, off_b = pb["before"]["in_plane_offset_um"]
        text += (
            f" Centring is not the same in both tests: with the ball left at the paper's "
            f"q̄ + δq, the nominal circle about q̄ runs {float(np.hypot(off_a, off_b)):.0f} µm off "
            f"the ball in the plane and reads {pb['before']['max_abs_radial_error_um']:.0f} µm "
            f"before, of which {pb['before']['centring_contribution_max_abs_um']:.0f} µm is "
            f"centring (the ISO 230-4 least-squares circle removes it), and the "
            f"calibrated circle about q̄ reads {pb['after']['max_abs_radial_error_um']:.0f} µm "
            f"after: neither pair is 534 / 128 µm."
        )
    sv = rep.setup_variant
    if sv is not None:
        text += (
            f" With the ball located by the machine as a real set-up does (all readings within "
            f"{sv['max_abs_length_deviation_mm']:.3f} mm of the bar's nominal lengths, range "
            f"±{sv['bar_range_mm']:g} mm), the test reads "
            f"{sv['circle_xy_before']['max_abs_radial_error_um']:.1f} µm before and "
            f"{sv['circle_xy_after']['max_abs_radial_error_um']:.2f} µm after (circle about the "
            f"identified ball, the ball not moved)."
        )
    if rep.explanation is not None:
        text += " The search below (analysis/reproduction/explain.py) covers the combinations."
    else:
        text += (
            " `cpm reproduce --explain` adds the search over pivot placement, reading of the "
            "figure and non-kinematic errors (analysis/reproduction/explain.py, about a minute)."
        )
    return text + " The simulation is not tuned to the paper's figures."


def _workspace_sentence(rep: Reproduction) -> str:
    before, after, sigma = (float(m.value_um.max()) for m in rep.workspace)
    assert rep.machine is not None  # `reproduce` sets it
    return (
        f"Over the whole {rep.machine.stroke_box_text()} stroke box of machine "
        f"{rep.machine.name!r} (grid {_MAP_SPACING_MM:g} mm, best "
        f"rigid motion removed), the max position error |p_act − p_cmd| is {before:.0f} µm "
        f"before and {after:.2f} µm after compensation; the calibration's covariance "
        f"predicts a standard deviation of the compensated displacement from the box "
        f"centre of at most {sigma:.2f} µm."
    )


def _lengths(values: Iterable[float]) -> str:
    text = [f"{v:g}" for v in values]
    return text[0] if len(text) == 1 else ", ".join(text[:-1]) + " and " + text[-1]


def _markdown(rep: Reproduction) -> str:
    ph, pr, ch, cr = _tables(rep)
    v = rep.verification
    machine = rep.machine
    assert machine is not None  # `reproduce` sets it
    bb = machine.ballbar

    def table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
        return "\n".join(lines)

    return "\n".join(
        [
            "# cpm reproduce — the paper's ball-bar calibration in simulation",
            "",
            f"Machine: {machine.name!r} ({machine.source}, fingerprint "
            f"{machine.fingerprint()}), strokes {machine.stroke_box_text()}, base frame.",
            ""
            f"Full chain vs plane model: {v.samples} poses on {v.geometries} perturbed "
            f"geometries, max |P_chain − P_plane| = {v.max_position_error_mm:.2e} mm, "
            f"{v.failures} failures ({'PASS' if v.passed else 'FAIL'}).",
            "",
            f"Campaign: {rep.fit.n_poses} poses on the upper hemispheres of radius "
            f"{_lengths(bb.lengths_mm)} mm about q̄ = {list(bb.pivot_mm)} mm, QC10 noise "
            f"±{bb.accuracy_um:g} µm, seed {rep.seed}. "
            f"IPOPT: {rep.fit.status}, {rep.fit.iterations} iterations, residual RMS "
            f"{rep.fit.rms_um:.3f} µm.",
            "",
            "## Identified parameters (reduced frame)",
            "",
            table(ph, pr),
            "",
            "The sign of γ_i cannot be identified from lengths (cos γ is even): |γ| is "
            "compared. σ: linearised standard deviations from the residual variance.",
            "",
            "## Circular test before and after compensation",
            "",
            table(ch, cr),
            "",
            "![before](polar_before.png) ![after](polar_after.png)",
            "",
            _workspace_sentence(rep),
            "",
            "![workspace error](workspace_error.png)",
            "",
            "## Set-up, centring and the paper's 534 → 128 µm",
            "",
            table(*_setup_table(rep)),
            "",
            "Centring: the largest change of the radial trace caused by the pivot's offset "
            "from the machine's own centre (first order −e·u); ISO 230-4 centre offset: the "
            "pivot offset its least-squares circle reports (plane axes, truth frame).",
            "",
            _comparison_paragraph(rep),
            "",
            *_explain_markdown(rep, table),
            f"Elapsed: {rep.elapsed_s:.1f} s.",
            "",
        ]
    )


def _html(rep: Reproduction) -> str:
    ph, pr, ch, cr = _tables(rep)

    def table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
        cells = "".join(f"<th>{html.escape(h)}</th>" for h in head)
        body = "".join(
            "<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>" for r in rows
        )
        return f"<table><tr>{cells}</tr>{body}</table>"

    v = rep.verification
    return (
        "<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>cpm reproduce</title>"
        "<style>body{font-family:sans-serif;max-width:60em;margin:auto}"
        "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 8px;"
        "text-align:right}img{width:45%}</style></head><body>"
        "<h1>cpm reproduce — the paper's ball-bar calibration in simulation</h1>"
        f"<p>Full chain vs plane model: {v.samples} poses, max error "
        f"{v.max_position_error_mm:.2e} mm, {v.failures} failures.</p>"
        f"<p>Campaign: {rep.fit.n_poses} poses, QC10 noise ±0.5 µm, seed {rep.seed}; IPOPT "
        f"{html.escape(rep.fit.status)}, residual RMS {rep.fit.rms_um:.3f} µm.</p>"
        "<h2>Identified parameters (reduced frame)</h2>"
        + table(ph, pr)
        + "<p>The sign of γ<sub>i</sub> cannot be identified from lengths: |γ| is compared.</p>"
        "<h2>Circular test before and after compensation</h2>"
        + table(ch, cr)
        + "<p><img src='polar_before.png' alt='before'> <img src='polar_after.png' "
        "alt='after'></p>"
        f"<p>{html.escape(_workspace_sentence(rep))}</p>"
        "<p><img style='width:90%' src='workspace_error.png' alt='workspace error'></p>"
        "<h2>Set-up, centring and the paper's 534 → 128 µm</h2>"
        + table(*_setup_table(rep))
        + f"<p>{html.escape(_comparison_paragraph(rep))}</p>"
        + (
            ""
            if rep.explanation is None
            else f"<h3>Search</h3><p>{html.escape(rep.explanation['paragraph'])}</p>"
        )
        + "".join(table(*t) for t in _explain_tables(rep))
        + "</body></html>\n"
    )


def write_reproduction(rep: Reproduction, directory: str | Path, force: bool = False) -> list[Path]:
    """Write report.md, report.html, the polar plots, fit.json, ballbar.csv, summary.json."""
    files: dict[str, str | bytes] = {
        "report.md": _markdown(rep),
        "report.html": _html(rep),
        "polar_before.png": figure_png_bytes(
            polar_figure(*rep.before, title="XY circle before calibration (nominal controller)")
        ),
        "polar_after.png": figure_png_bytes(
            polar_figure(*rep.after, title="XY circle after calibration (compensated)")
        ),
        "fit.json": json_text(params_to_dict(rep.fit.params, rep.report, rep.machine), "fit.json"),
        "ballbar.csv": ballbar_csv_text(rep.measurements, rep.machine),
        "summary.json": json_text(rep.summary(), "summary.json"),
        "workspace_error.png": figure_png_bytes(map_slices_figure(rep.workspace)),
    }
    return write_files(directory, files, force=force)
