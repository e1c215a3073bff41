"""The report of a ball-bar plan: the POSES.json object and the PNG figures.

`plan_report` gives the predicted σ of every fit variable (file units: s in 1e-6,
θ in deg, δq in µm), the D/A/E criteria of the plan and of the paper-style
pattern, their ratios and, with a Monte Carlo comparison, its spreads;
`plan_figures` draws the poses (base frame, relative to the pivot q̄) and the
σ improvements.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.kinematics.report_units import report_rows

if TYPE_CHECKING:
    from calibration.plans.comparison import MonteCarloSpread, PlanComparison
    from calibration.plans.planning import BallbarPlan

__all__ = ["plan_figures", "plan_report"]


def _summary(values: ArrayLike | None) -> dict[str, Any] | None:
    if values is None:
        return None
    v = np.asarray(values, dtype=float)
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
    }


def plan_report(
    plan: BallbarPlan,
    comparison: PlanComparison | None = None,
    truth_label: str = "default (paper section 5)",
) -> dict[str, Any]:
    """The POSES.json object of a plan (and its Monte Carlo comparison)."""
    spec = plan.spec
    ref = plan.reference_stats
    params = report_rows(
        plan.names,
        "name",
        {"sigma_plan": plan.stats.sigma, "sigma_reference": None if ref is None else ref.sigma},
    )
    for k, row in enumerate(params):
        row["ratio_reference_over_plan"] = (
            None if ref is None else float(ref.sigma[k] / plan.stats.sigma[k])
        )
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


def _spread_dict(names: Sequence[str], spread: MonteCarloSpread | None) -> dict[str, Any] | None:
    if spread is None:
        return None
    columns = {
        "sigma_predicted": spread.sigma_predicted,
        "std_free": spread.std_free,
        "std_bounded": spread.std_bounded,
    }
    rows = report_rows(names, "name", columns)
    for row, ratio in zip(rows, spread.std_free / spread.sigma_predicted, strict=True):
        row["ratio_free"] = float(ratio)
    return {
        "parameters": rows,
        "circle_xy_max_abs_radial_error_um": _summary(spread.circle_error_um),
    }


def _comparison_dict(plan: BallbarPlan, comparison: PlanComparison) -> dict[str, Any]:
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
        if (
            comparison.plan.circle_error_um is not None
            and comparison.reference.circle_error_um is not None
        ):
            out["circle_mean_ratio_reference_over_plan"] = float(
                comparison.reference.circle_error_um.mean() / comparison.plan.circle_error_um.mean()
            )
    return out


def plan_figures(plan: BallbarPlan, comparison: PlanComparison | None = None) -> dict[str, bytes]:
    """PNG bytes of the figures: {"poses": the poses, "sigma": the σ improvements}."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    def png(fig: Figure) -> bytes:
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
