"""CLI command `plan ballbar`: optimal ball-bar poses (see :mod:`calibration.planning`).

    cpm plan ballbar [--n 32] [--center X,Y,Z] [--radii 100,150] [--hemisphere upper|full]
                     [--criterion D|A|E] [--kinematic-only] [--truth FILE] [--seed S]
                     [--margin-mm 1] [--noise-um 0.5] [--length-scale-mm L]
                     [--candidates 2000] [--starts 4] [--fit-length-offset]
                     [--compare-monte-carlo N] [--figures] --out POSES.csv [--force]

Writes POSES.csv (``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm``: actuator commands and the
nominal base-frame points) and POSES.json beside it (predicted σ of every parameter
and the criteria for the plan and the paper-style pattern, their ratios, and with
``--compare-monte-carlo N`` the Monte Carlo comparison including the post-compensation
XY circle error); ``--figures`` adds POSES_poses.png and POSES_sigma.png. All files
are written together or not at all. Bad input exits 2 with one line, nothing written.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np

from calibration.cli_values import (
    center_mm,
    monte_carlo_runs,
    noise_um,
    nonnegative_float,
    positive_int,
    radii_mm,
    seed,
)
from cpm_model.errors import InputError
from cpm_model.files import check_output_path, write_files
from cpm_model.machine import BALL_CENTER_MM, BALL_RADII_MM, BALLBAR_ACCURACY_UM, BALLBAR_POSES
from cpm_model.param_files import load_params

from .circle import run_circle_test
from .circle_metrics import circle_metrics

__all__ = ["plan_report", "register", "xy_circle_error_um"]

_UNITS = {"s": ("1e-6", 1e6), "theta": ("deg", 180.0 / math.pi), "dq": ("um", 1e3)}
"""JSON unit of each fit-variable family and the factor from fit units (s in 1e-6)."""


def _unit(name: str) -> tuple[str, float]:
    if name.startswith("theta"):
        return _UNITS["theta"]
    if name.startswith("d"):
        return _UNITS["dq"]
    return _UNITS["s"]


def xy_circle_error_um(truth_model, controller_model) -> float:
    """Max |radial error| [µm] of the paper's XY circle (R = 150 mm about q̄, CW + CCW).

    ``run_circle_test`` + ``circle_metrics``; passed to the calibration library's
    ``compare_monte_carlo``, which does not depend on analysis.
    """

    return circle_metrics(run_circle_test(truth_model, controller_model)).max_abs_radial_error_um


def _summary(values) -> dict | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=float)
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def plan_report(plan, comparison=None, truth_label: str = "default (paper section 5)") -> dict:
    """The POSES.json object of a plan (and its Monte Carlo comparison)."""
    spec = plan.spec
    ref = plan.reference_stats
    params = []
    for k, name in enumerate(plan.names):
        unit, factor = _unit(name)
        row = {
            "name": name,
            "unit": unit,
            "sigma_plan": float(plan.stats.sigma[k] * factor),
            "sigma_reference": None if ref is None else float(ref.sigma[k] * factor),
            "ratio_reference_over_plan": None
            if ref is None
            else float(ref.sigma[k] / plan.stats.sigma[k]),
        }
        params.append(row)
    criteria = {
        key: {
            "plan": getattr(plan.stats, key),
            "reference": None if ref is None else getattr(ref, key),
        }
        for key in ("D", "A", "E")
    }
    improvement = None if ref is None else plan.stats.improvement_over(ref)
    if improvement is not None:
        improvement["D_sigma_equivalent"] = math.sqrt(improvement["D"])
    out = {
        "plan": {
            "n": spec.n,
            "criterion": spec.criterion,
            "kinematic_only": spec.kinematic_only,
            "hemisphere": spec.hemisphere,
            "center_mm": spec.center_mm.tolist(),
            "radii_mm": list(spec.radii_mm),
            "margin_mm": spec.margin_mm,
            "noise_um": spec.noise_um,
            "noise": "uniform +/-noise_um (QC10)",
            "length_scale_mm": spec.scale_length_mm,
            "fit_length_offset": spec.fit_length_offset,
            "candidates_per_sphere": spec.candidates_per_sphere,
            "n_candidates": plan.n_candidates,
            "starts": spec.starts,
            "seed": spec.seed,
            "winning_start": plan.exchange.start,
            "passes": plan.exchange.passes,
            "exchanges": len(plan.exchange.history) - 1,
            "objective_history": list(plan.exchange.history),
            "seconds": plan.seconds,
        },
        "linearisation": {
            "truth": truth_label,
            "x": dict(zip(plan.names, plan.x_lin.tolist(), strict=True)),
        },
        "reference": "paper-style even pattern, same n, radii and hemisphere"
        if plan.reference is not None
        else None,
        "reference_error": plan.reference_error,
        "parameters": params,
        "criteria": criteria,
        "improvement": improvement,
        "d_optimal_bound": plan.d_bound,
        "d_efficiency": plan.d_efficiency,
    }
    if comparison is not None:
        out["monte_carlo"] = _comparison_dict(plan, comparison)
    return out


def _spread_dict(names, spread) -> dict | None:
    if spread is None:
        return None
    rows = []
    for k, name in enumerate(names):
        unit, factor = _unit(name)
        rows.append(
            {
                "name": name,
                "unit": unit,
                "sigma_predicted": float(spread.sigma_predicted[k] * factor),
                "std_free": float(spread.std_free[k] * factor),
                "std_bounded": float(spread.std_bounded[k] * factor),
                "ratio_free": float(spread.std_free[k] / spread.sigma_predicted[k]),
            }
        )
    return {
        "parameters": rows,
        "circle_xy_max_abs_radial_error_um": _summary(spread.circle_error_um),
    }


def _comparison_dict(plan, comparison) -> dict:
    out = {
        "n_runs": comparison.n_runs,
        "seed": comparison.seed,
        "noise_um": comparison.noise_um,
        "estimators": "free: s_i unbounded; bounded: s_i >= 0 (fit_ballbar's)",
        "circle": "XY, R = 150 mm about q-bar, CW + CCW; truth = ReducedModel(truth), "
        "controller = ReducedModel(bounded refit)",
        "plan": _spread_dict(plan.names, comparison.plan),
        "reference": _spread_dict(plan.names, comparison.reference),
        "seconds": comparison.seconds,
    }
    if comparison.reference is not None:
        ratio = comparison.reference.std_free / comparison.plan.std_free
        out["std_ratio_reference_over_plan"] = ratio.tolist()
        out["std_ratio_geometric_mean"] = float(np.exp(np.mean(np.log(ratio))))
        if comparison.plan.circle_error_um is not None:
            out["circle_mean_ratio_reference_over_plan"] = float(
                comparison.reference.circle_error_um.mean() / comparison.plan.circle_error_um.mean()
            )
    return out


# --------------------------------------------------------------------------- figures


def _figures(plan, comparison) -> dict[str, bytes]:
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def png(fig) -> bytes:
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        return buf.getvalue()

    c = plan.spec.center_mm
    fig = Figure(figsize=(10, 5))
    FigureCanvasAgg(fig)
    designs = [("planned", plan.poses)]
    if plan.reference is not None:
        designs.append(("paper-style", plan.reference))
    for k, (label, pattern) in enumerate(designs):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        rel = pattern.p_mm - c
        ax.scatter(rel[:, 0], rel[:, 1], rel[:, 2], c=pattern.radius_mm, cmap="viridis", s=18)
        ax.scatter([0], [0], [0], marker="x", color="k")
        ax.set_title(f"{label} ({plan.spec.criterion}, {plan.spec.hemisphere}), n = {len(rel)}")
        ax.set_xlabel("x − q̄x [mm]")
        ax.set_ylabel("y − q̄y [mm]")
        ax.set_zlabel("z − q̄z [mm]")
    poses_png = png(fig)

    fig = Figure(figsize=(9, 4.5))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    x = np.arange(len(plan.names))
    ref = plan.reference_stats
    if ref is not None:
        ax.bar(x - 0.2, ref.sigma / plan.stats.sigma, 0.4, label="predicted σ_ref / σ_plan")
        if comparison is not None and comparison.reference is not None:
            mc = comparison.reference.std_free / comparison.plan.std_free
            ax.bar(x + 0.2, mc, 0.4, label=f"Monte Carlo ({comparison.n_runs} runs)")
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x, plan.names)
    ax.set_ylabel("σ improvement (paper-style / plan)")
    ax.set_title(f"ball-bar plan vs paper-style pattern ({plan.spec.criterion}-criterion)")
    ax.legend()
    return {"poses": poses_png, "sigma": png(fig)}


# --------------------------------------------------------------------------- command


_finite_nonneg = nonnegative_float("a finite number >= 0 mm")


def _criterion(text: str) -> str:
    value = text.strip().upper()
    if value not in ("A", "D", "E"):
        raise argparse.ArgumentTypeError(f"expected D, A or E, got {text!r}")
    return value


def _output_paths(out: str, figures: bool) -> dict[str, Path]:
    path = Path(out)
    if path.suffix.lower() != ".csv":
        raise InputError(f"{out}: expected a .csv path for the poses (POSES.csv)")
    paths = {"csv": path, "json": path.with_suffix(".json")}
    if figures:
        paths["poses"] = path.with_name(f"{path.stem}_poses.png")
        paths["sigma"] = path.with_name(f"{path.stem}_sigma.png")
    return paths


def _cmd_plan_ballbar(args) -> int:
    from calibration.plan_comparison import compare_monte_carlo
    from calibration.planning import PlanSpec, plan_ballbar, plan_csv_text
    from cpm_model.params import ReducedParams

    paths = _output_paths(args.out, args.figures)
    for path in paths.values():
        check_output_path(path, args.force)
    truth = None
    if args.truth is not None:
        truth = load_params(args.truth)
        if not isinstance(truth, ReducedParams):
            raise InputError(f"{args.truth}: expected a reduced parameter file for --truth")
    spec = PlanSpec(
        center_mm=args.center,
        radii_mm=args.radii,
        n=args.n,
        hemisphere=args.hemisphere,
        criterion=args.criterion,
        margin_mm=args.margin_mm,
        noise_um=args.noise_um,
        length_scale_mm=args.length_scale_mm,
        candidates_per_sphere=args.candidates,
        starts=args.starts,
        seed=args.seed,
        fit_length_offset=args.fit_length_offset,
        kinematic_only=args.kinematic_only,
    )
    plan = plan_ballbar(spec, truth)
    comparison = None
    if args.compare_monte_carlo is not None:
        comparison = compare_monte_carlo(
            plan, args.compare_monte_carlo, seed=args.seed, circle_error=xy_circle_error_um
        )
    label = "default (paper section 5)" if args.truth is None else args.truth
    report = plan_report(plan, comparison, truth_label=label)
    texts: dict[str, str | bytes] = {
        paths["csv"].name: plan_csv_text(plan),
        paths["json"].name: json.dumps(report, indent=2, allow_nan=False) + "\n",
    }
    if args.figures:
        for key, data in _figures(plan, comparison).items():
            texts[paths[key].name] = data
    write_files(paths["csv"].parent, texts, force=args.force)
    imp = report["improvement"]
    line = (
        f"wrote {paths['csv']} and {paths['json'].name}: {spec.n} poses "
        f"({spec.criterion}-optimal, {spec.hemisphere}, {plan.n_candidates} candidates, "
        f"{plan.seconds:.1f} s)"
    )
    if imp is not None:
        line += (
            f"; vs paper-style: D x{imp['D']:.3f}, A x{imp['A']:.3f}, E x{imp['E']:.3f}, "
            f"sigma ratio geometric mean {imp['sigma_ratio_geometric_mean']:.3f}"
        )
    print(line)
    if comparison is not None and "std_ratio_geometric_mean" in report["monte_carlo"]:
        mc = report["monte_carlo"]
        print(
            f"monte carlo ({comparison.n_runs} runs): std ratio geometric mean "
            f"{mc['std_ratio_geometric_mean']:.3f}; XY circle mean max|dr| "
            f"{mc['plan']['circle_xy_max_abs_radial_error_um']['mean']:.3f} um (plan) vs "
            f"{mc['reference']['circle_xy_max_abs_radial_error_um']['mean']:.3f} um (paper-style)"
        )
    return 0


def register(sub) -> None:
    """Add `plan` to the `cpm` subparsers."""
    plan = sub.add_parser("plan", help="plan a measurement campaign (optimal poses)")
    plan_sub = plan.add_subparsers(dest="campaign", metavar="CAMPAIGN")
    plan_sub.required = True
    p = plan_sub.add_parser("ballbar", help="optimal ball-bar poses (Fedorov exchange)")
    p.add_argument("--n", type=positive_int, default=BALLBAR_POSES, help="number of poses")
    p.add_argument(
        "--center", type=center_mm, default=list(BALL_CENTER_MM), help="pivot X,Y,Z [mm]"
    )
    p.add_argument("--radii", type=radii_mm, default=list(BALL_RADII_MM), help="bar lengths [mm]")
    p.add_argument("--hemisphere", choices=("upper", "full"), default="upper")
    p.add_argument("--criterion", type=_criterion, default="D", help="D, A or E")
    p.add_argument(
        "--kinematic-only", action="store_true", help="A/E on beta' only (dq, dl nuisance)"
    )
    p.add_argument("--truth", help="linearisation machine: reduced parameter file")
    p.add_argument("--seed", type=seed, default=0, help="random seed (starts, Monte Carlo)")
    p.add_argument("--margin-mm", type=_finite_nonneg, default=1.0, help="stroke-end margin [mm]")
    p.add_argument(
        "--noise-um", type=noise_um, default=BALLBAR_ACCURACY_UM, help="uniform ±noise [µm]"
    )
    p.add_argument("--length-scale-mm", type=float, help="A/E characteristic length [mm]")
    p.add_argument("--candidates", type=positive_int, default=2000, help="lattice per sphere")
    p.add_argument("--starts", type=positive_int, default=4, help="exchange starts")
    p.add_argument("--fit-length-offset", action="store_true", help="also identify δl")
    p.add_argument(
        "--compare-monte-carlo", type=monte_carlo_runs, metavar="N", help="Monte Carlo runs"
    )
    p.add_argument("--figures", action="store_true", help="also write the PNG figures")
    p.add_argument("--out", required=True, help="output POSES.csv (POSES.json beside it)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=_cmd_plan_ballbar)
