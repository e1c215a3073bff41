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
import json
import time
from dataclasses import dataclass, replace

import numpy as np

from calibration.ballbar import BallbarFit, fit_ballbar
from calibration.measurements import BallbarMeasurements, ballbar_csv_text
from calibration.report import ballbar_report
from calibration.simulate import simulate_ballbar
from cpm_model.files import write_files
from cpm_model.fit_layout import BETA_SYMBOLS, GAMMA_SLOTS, beta_items
from cpm_model.machine import CIRCLE_RADIUS_MM, PAPER_BETA_DEG, PAPER_DQ_MM, default_truth
from cpm_model.machine_file import MachineSpec, default_machine
from cpm_model.nominal import NominalModel
from cpm_model.param_files import params_to_dict
from cpm_model.reduced import ReducedModel
from cpm_model.verify import VerifyReport, verify

from .circle import CircleSpec, CircleTest, run_circle_test
from .circle_metrics import CircleMetrics, circle_metrics
from .error_map import WorkspaceMap, fit_sigma_map, map_slices_figure, position_error_map
from .plots import figure_png_bytes, polar_figure

__all__ = [
    "OUTPUT_FILES",
    "PAPER_AFTER_UM",
    "PAPER_BEFORE_UM",
    "Reproduction",
    "reproduce",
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

PAPER_BEFORE_UM = 534.0
"""Max |radial error| of the paper's XY circle before calibration (Fig. 7) [µm]."""

PAPER_AFTER_UM = 128.0
"""Max |radial error| of the paper's XY circle after calibration (Fig. 8) [µm]."""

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
    workspace: tuple[WorkspaceMap, WorkspaceMap, WorkspaceMap]
    seed: int
    elapsed_s: float
    machine: MachineSpec | None = None

    def parameter_rows(self) -> list[tuple[str, float, float, str, float]]:
        """(label, paper, identified, σ text, identified − paper) in deg or mm.

        γ_i are compared in magnitude: their sign cannot be identified from lengths;
        where γ_i is not distinguishable from zero its σ is replaced by the 95 % bound.
        """
        sigma = self.report["sigma"]
        beta = np.degrees(self.fit.params.beta_rad)
        gamma_sd, theta_sd = sigma["gamma_deg"], sigma["theta_deg"]
        beta_sd = beta_items(gamma_sd, theta_sd)
        rows = []
        for k, label in enumerate(_BETA_LABELS):
            paper = PAPER_BETA_DEG[k]
            if k in GAMMA_SLOTS:
                paper = abs(paper)
            if beta_sd[k] is not None:
                sd = f"{beta_sd[k]:.5f}"
            else:
                upper = self.report["gamma_upper_95_deg"][GAMMA_SLOTS.index(k)]
                sd = f"γ ≤ {upper:.4f} (95 %)"
            rows.append((label, paper, float(beta[k]), sd, float(beta[k]) - paper))
        for k, label in enumerate(_DQ_LABELS):
            value = float(self.fit.params.dq_mm[k])
            sd = f"{sigma['dq_mm'][k]:.5f}"
            rows.append((label, PAPER_DQ_MM[k], value, sd, value - PAPER_DQ_MM[k]))
        return rows

    def summary(self) -> dict:
        """Key figures, JSON-ready."""
        before, after = self.before[1], self.after[1]
        return {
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
            "seed": self.seed,
            "elapsed_s": self.elapsed_s,
        }


def _circle(truth_model, controller, machine) -> tuple[CircleTest, CircleMetrics]:
    spec = CircleSpec(radius_mm=CIRCLE_RADIUS_MM, center_mm=machine.ballbar.pivot_mm, plane="XY")
    test = run_circle_test(truth_model, controller, spec, strokes_mm=machine.strokes_mm)
    return test, circle_metrics(test)


def reproduce(seed: int = 0, verify_samples: int = 500, machine=None) -> Reproduction:
    """Run the paper's experiment in simulation on `machine` (a `MachineSpec`; None:
    the embedded default): its designs and strokes, its ball-bar set-up, and the
    paper's identified errors on its d̄0 as the truth."""
    machine = default_machine() if machine is None else machine
    start = time.perf_counter()
    verification = verify(
        samples=verify_samples,
        seed=seed,
        strokes_mm=machine.strokes_mm,
        designs=machine.designs(),
    )
    truth = replace(default_truth(), d0_mm=machine.d0_mm)
    bb = machine.ballbar
    meas = simulate_ballbar(
        truth,
        bb.pivot_mm,
        bb.lengths_mm,
        bb.poses,
        noise_um=bb.accuracy_um,
        seed=seed,
        strokes_mm=machine.strokes_mm,
    )
    fit = fit_ballbar(meas, center_mm=bb.pivot_mm, d0_mm=truth.d0_mm)
    report = ballbar_report(fit)
    truth_model = ReducedModel(truth)
    nominal, calibrated = NominalModel(machine.nominal_params()), ReducedModel(fit.params)
    before = _circle(truth_model, nominal, machine)
    after = _circle(truth_model, calibrated, machine)
    box = {"strokes_mm": machine.strokes_mm, "d0_mm": machine.d0_mm}
    workspace = tuple(
        position_error_map(truth_model, ctrl, _MAP_SPACING_MM, align="rigid", label=label, **box)
        for ctrl, label in ((nominal, "before: |p_act - p_cmd|"), (calibrated, "after"))
    ) + (fit_sigma_map(fit, _MAP_SPACING_MM, label="after: predicted σ of p − p_centre", **box),)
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
        machine=machine,
    )


def _fmt(value: float, digits: int = 4) -> str:
    return "n/a" if value is None or not np.isfinite(value) else f"{value:+.{digits}f}"


def _tables(rep: Reproduction) -> tuple[list[str], list[list[str]], list[str], list[list[str]]]:
    par_head = ["parameter", "paper (simulated truth)", "identified", "σ", "identified − paper"]
    par_rows = [
        [label, f"{paper:+.3f}", _fmt(value), sd, _fmt(err, 5)]
        for label, paper, value, sd, err in rep.parameter_rows()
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


def _comparison_paragraph(rep: Reproduction) -> str:
    b = rep.before[1].max_abs_radial_error_um
    a = rep.after[1].max_abs_radial_error_um
    return (
        f"The paper measured a maximum radial error of {PAPER_BEFORE_UM:.0f} µm before and "
        f"{PAPER_AFTER_UM:.0f} µm after calibration. In this simulation the true machine "
        f"is the paper's identified kinematics and nothing else, so the error before "
        f"compensation is the kinematic part alone, {b:.1f} µm (mostly the squareness θz "
        f"= {PAPER_BETA_DEG[2]:.3f}° of the X and Y axes, which gives a 45° ellipse), and "
        f"compensation with the identified parameters leaves {a:.2f} µm, set by the ±0.5 µm "
        f"QC10 noise of the 32-pose campaign. The measured {PAPER_BEFORE_UM:.0f} µm and "
        f"{PAPER_AFTER_UM:.0f} µm also contain errors the kinematic model does not hold — "
        f"servo following error, backlash, twist between revolute axes, compliance, thermal "
        f"drift — which calibration of β′ cannot remove (see `cpm circle-test --backlash-um` "
        f"and `cpm twist-study`). The simulation is not tuned to the paper's figures."
    )


def _workspace_sentence(rep: Reproduction) -> str:
    before, after, sigma = (float(m.value_um.max()) for m in rep.workspace)
    return (
        f"Over the whole 400 × 400 × 300 mm stroke box (grid {_MAP_SPACING_MM:g} mm, best "
        f"rigid motion removed), the max position error |p_act − p_cmd| is {before:.0f} µm "
        f"before and {after:.2f} µm after compensation; the calibration's covariance "
        f"predicts a standard deviation of the compensated displacement from the box "
        f"centre of at most {sigma:.2f} µm."
    )


def _lengths(values) -> str:
    text = [f"{v:g}" for v in values]
    return text[0] if len(text) == 1 else ", ".join(text[:-1]) + " and " + text[-1]


def _markdown(rep: Reproduction) -> str:
    ph, pr, ch, cr = _tables(rep)
    v = rep.verification
    machine = default_machine() if rep.machine is None else rep.machine
    bb = machine.ballbar

    def table(head, rows):
        lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        lines += ["| " + " | ".join(c.replace("|", "\\|") for c in r) + " |" for r in rows]
        return "\n".join(lines)

    return "\n".join(
        [
            "# cpm reproduce — the paper's ball-bar calibration in simulation",
            "",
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
            _comparison_paragraph(rep),
            "",
            f"Elapsed: {rep.elapsed_s:.1f} s.",
            "",
        ]
    )


def _html(rep: Reproduction) -> str:
    ph, pr, ch, cr = _tables(rep)

    def table(head, rows):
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
        f"<p>{html.escape(_comparison_paragraph(rep))}</p></body></html>\n"
    )


def write_reproduction(rep: Reproduction, directory, force: bool = False):
    """Write report.md, report.html, the polar plots, fit.json, ballbar.csv, summary.json."""
    files = {
        "report.md": _markdown(rep),
        "report.html": _html(rep),
        "polar_before.png": figure_png_bytes(
            polar_figure(*rep.before, title="XY circle before calibration (nominal controller)")
        ),
        "polar_after.png": figure_png_bytes(
            polar_figure(*rep.after, title="XY circle after calibration (compensated)")
        ),
        "fit.json": json.dumps(params_to_dict(rep.fit.params, rep.report, rep.machine), indent=2)
        + "\n",
        "ballbar.csv": ballbar_csv_text(rep.measurements, rep.machine),
        "summary.json": json.dumps(rep.summary(), indent=2, allow_nan=False) + "\n",
        "workspace_error.png": figure_png_bytes(map_slices_figure(rep.workspace)),
    }
    return write_files(directory, files, force=force)
