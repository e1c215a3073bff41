"""Files of the twist study: twist.json, twist.md and PNG figures, written all or nothing."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cpm_model.files import write_files

from .plots import figure_png_bytes, new_figure
from .twist_study import TwistStudy

__all__ = ["FIGURES", "twist_markdown", "write_twist_study"]

FIGURES = ("twist_sweep.png", "twist_map.png")
"""PNG figures of the study."""


def _sweep_png(study: TwistStudy) -> bytes:
    fig = new_figure(9, 3.6)
    ax1, ax2 = fig.subplots(1, 2)
    t = np.concatenate([[0.0], study.sweep_twist_deg])
    ax1.plot(t, np.concatenate([[0.0], study.sweep_rigid_mm]) * 1e3, "o-", label="rigid LS closure")
    ax1.plot(
        t, np.concatenate([[0.0], study.sweep_position_mm]) * 1e3, "s-", label="compliant |ΔP| max"
    )
    ax1.set_xlabel("twist (all six) [deg]")
    ax1.set_ylabel("[µm]")
    ax1.legend()
    ax1.grid(True, alpha=0.3)
    ax2.plot(t, np.concatenate([[0.0], study.sweep_torque_Nm]), "o-", color="tab:red")
    ax2.set_xlabel("twist (all six) [deg]")
    ax2.set_ylabel("max joint bending torque [N·m]")
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    return figure_png_bytes(fig)


def _map_png(study: TwistStudy) -> bytes:
    grid = study.grid_d_mm
    z_top = grid[:, 2].max()
    sel = np.isclose(grid[:, 2], z_top)
    fig = new_figure(9, 3.8)
    axes = fig.subplots(1, 2)
    t = study.sweep_twist_deg[-1]
    for ax, values, title in zip(
        axes,
        (study.rigid_map_mm, study.compliant_map_mm),
        (f"rigid LS closure residual [µm], τ={t:g}°", f"compliant |ΔP| [µm], τ={t:g}°"),
        strict=True,
    ):
        sc = ax.scatter(grid[sel, 0], grid[sel, 1], c=values[sel] * 1e3, s=120, cmap="viridis")
        fig.colorbar(sc, ax=ax)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("d1 [mm]")
        ax.set_ylabel(f"d2 [mm] (d3 = {z_top:g} mm)")
    fig.tight_layout()
    return figure_png_bytes(fig)


def _calibration_lines(cal: dict | None) -> list[str]:
    """The "Calibration with twist" section (empty without that key)."""
    if not cal:
        return []
    lin = cal["linearisation_error_max_um"]
    stiff = cal["stiffness"]
    ratio = stiff["ratio_truth_uniform_fit"]
    lines = [
        "## Calibration with twist",
        "",
        "Model: p(d; x, τ) = p_reduced(d; x) + G(d) τ, G = ∂p/∂τ by central differences of "
        "the compliant model at the geometry of the standard fit, recomputed once at the "
        "extended fit; Gauss–Newton on x (9) and the observable twist combinations, from the "
        "standard fit. Truth: the default truth as a full geometry with τ = "
        + ", ".join(f"{v:.3g}" for v in cal["twist_true_deg"])
        + f"° (τ11, τ12, τ21, …), full compliant model, QC10 noise ±{cal['noise_um']} µm "
        f"(σ = {cal['noise_sigma_um']:.3f} µm). Linearisation error of the bars (true x, τ; "
        f"twist displacement up to {lin['twist_displacement_max_um']:.0f} µm): "
        f"{lin['truth_geometry']:.2f} µm with G at the true geometry (second-order term "
        f"{lin['second_order_term']:.2f} µm), {lin['nominal_geometry']:.2f} µm with G at the "
        "nominal geometry (hence G at the fitted geometry).",
        "",
        "| poses | standard RMS [µm] | extended RMS [µm] | combinations fitted | σ of the "
        "combinations [deg] | σ of τ [deg] | max \\|z\\| τ |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in cal["campaigns"]:
        lines.append(
            f"| {c['poses']} | {c['standard_rms_um']:.2f} | {c['extended_rms_um']:.3f} | "
            f"{c['fitted_combinations']} of 6 | "
            f"{min(c['combination_sigma_deg']):.1e}–{max(c['combination_sigma_deg']):.1e} | "
            f"{min(c['twist_sigma_deg']):.1e}–{max(c['twist_sigma_deg']):.1e} | "
            f"{c['max_abs_z_twists']:.1f} |"
        )
    first = cal["campaigns"][0]
    lines += [
        "",
        "Recovered τ [deg] ("
        f"{first['poses']} poses): "
        + ", ".join(
            f"{f:.4f} ± {e:.4f} (true {t:.3g})"
            for f, e, t in zip(
                first["twist_fitted_deg"],
                first["twist_sigma_deg"],
                first["twist_true_deg"],
                strict=True,
            )
        )
        + ". "
        + (
            "The residual drops to the noise level, so the first-order model is adequate; "
            if first["extended_rms_um"] <= 1.5 * cal["noise_sigma_um"]
            else "The residual does NOT drop to the noise level: the first-order model is not "
            "adequate at this twist size; "
        )
        + f"{first['fitted_combinations']} of 6 combinations are fitted, individual twists "
        "at σ ≈ "
        f"{min(first['twist_sigma_deg']):.4f}–{max(first['twist_sigma_deg']):.4f}°. "
        "Stiffness: a uniform scale changes nothing (×10: "
        f"{stiff['uniform_scale_x10_max_change_um']:.1e} µm); the ratio "
        + "/".join(f"{k} {v:g}" for k, v in stiff["ratio_factors"].items())
        + f" moves the twisted platform by up to {stiff['ratio_displacement_change_max_um']:.0f}"
        " µm, and data of that machine fitted with the uniform-k G leave "
        f"{ratio['extended_rms_um']:.2f} µm RMS with twists off by up to "
        f"{ratio['max_abs_z_twists']:.0f} σ: the stiffness ratios must be known (or fitted).",
        "",
    ]
    return lines


def twist_markdown(study: TwistStudy) -> str:
    """The short study report (conclusions with their numbers)."""
    s = study.summary
    per = s["per_0_01_deg"]
    obs = s["observability"]
    last = s["sweep"][-1]
    at01 = min(s["sweep"], key=lambda r: abs(r["twist_deg"] - 0.01))
    lines = [
        "# Twist-angle error model of the CPM (paper section 6)",
        "",
        f"Machine: the default prototype; all six twists equal to τ (A–M about the link A→M, "
        f"M–B about M→B); stress-free at home d = 0; bending stiffness "
        f"k = {s['stiffness_Nm_per_rad']:.3g} N·m/rad per bending DOF (two per revolute joint); "
        f"{s['grid_points']} readings on a grid of the stroke box. Rigid residual metric: "
        f"√(Σ‖v‖² + L²‖ω‖²) with L = {s['length_scale_mm']:g} mm.",
        "",
        "## Checks",
        "",
        f"- Zero twist: compliant platform vs plane model max "
        f"{s['zero_twist']['max_position_error_mm']:.2e} mm, torque "
        f"{s['zero_twist']['max_joint_torque_Nm']:.1e} N·m.",
        f"- Rigid least squares, Pinocchio vs CasADi/IPOPT: max difference "
        f"{max(r['pinocchio_casadi_max_difference_mm'] for r in s['sweep']):.1e} mm.",
        f"- Linearity in τ of the compliant error: max relative deviation "
        f"{per['linearity_max_relative_deviation']:.1e}.",
        "",
        "## Sweep",
        "",
        "| τ [deg] | rigid residual max [µm] | compliant \\|ΔP\\| max [µm] | torque max [N·m] "
        "| platform rotation max [deg] |",
        "|---|---|---|---|---|",
    ]
    for r in s["sweep"]:
        lines.append(
            f"| {r['twist_deg']:.4g} | {r['rigid_closure_residual_mm'] * 1e3:.2f} | "
            f"{r['compliant_max_position_error_mm'] * 1e3:.1f} | {r['max_joint_torque_Nm']:.3f} | "
            f"{r['max_platform_rotation_deg']:.4f} |"
        )
    lines += [
        "",
        "## Conclusions",
        "",
        f"1. The rigid twisted chain binds: the least-squares closure residual is 0 at home and "
        f"grows linearly with τ and with the distance from home: "
        f"{per['rigid_closure_residual_mm'] * 1e3:.1f} µm per 0.01° of twist (workspace max).",
        f"2. With compliant joints the platform moves off the plane-model point by "
        f"{per['compliant_max_position_error_mm'] * 1e3:.0f} µm per 0.01° "
        f"({at01['compliant_max_position_error_mm'] * 1e3:.0f} µm at {at01['twist_deg']:.3g}°, "
        f"{last['compliant_max_position_error_mm'] * 1e3:.0f} µm at {last['twist_deg']:.3g}°), "
        f"with a parasitic platform rotation up to {last['max_platform_rotation_deg']:.3f}°. "
        "This geometry does not depend on the stiffness (uniform k); only the internal "
        f"torques do: {at01['max_joint_torque_Nm']:.2f} N·m at {at01['twist_deg']:.3g}° and "
        f"{last['max_joint_torque_Nm']:.2f} N·m at {last['twist_deg']:.3g}°.",
        f"3. Ball-bar ({obs['poses']} poses, ±{obs['noise_um']} µm): twists of "
        f"≤ {obs['plausible_twist_deg']}° change the bar lengths by up to "
        f"{obs['bar_signal_max_um']:.0f} µm, but most of it is absorbed by β′ and δq "
        f"(unabsorbed share {obs['unabsorbed_share_min']:.0%}–{obs['unabsorbed_share_max']:.0%}); "
        "the residual left after the β′/δq fit is up to "
        f"{obs['bar_residual_after_fit_max_um']:.1f} µm "
        f"(uniform twist: {obs['uniform_bar_residual_after_fit_max_um']:.1f} µm). Singular values "
        "of the twist columns after projecting out [β′, δq] (scaled to "
        f"{obs['plausible_twist_deg']}°): "
        + ", ".join(f"{v:.2g}" for v in obs["twist_singular_values_after_fit_um"])
        + f" µm: {obs['observable_twist_combinations']} of 6 combinations rise above the noise "
        "(first order, noise-free pattern; the weakest is ~"
        f"{obs['twist_singular_values_after_fit_um'][-1] / obs['noise_um']:.0f}× the noise).",
        f"4. Against the paper's {s['paper_residual_um']:.0f} µm after calibration: the platform "
        f"position change due to ≤ {obs['plausible_twist_deg']}° twists reaches "
        f"{obs['pattern_position_change_max_um']:.0f} µm over the ball-bar pattern (worst sign "
        "pattern of the six twists) and "
        f"{last['compliant_max_position_error_mm'] * 1e3:.0f} µm over the stroke box (all equal), "
        "so raw "
        "twists of that size could explain it; but the part a β′/δq calibration cannot absorb "
        f"shows in the bars as ≤ {obs['bar_residual_after_fit_max_um']:.0f} µm. Twists of "
        "≤ 0.05° are therefore a plausible contributor to, not a sole explanation of, the "
        "128 µm (which is a circular-test radial error and includes servo and backlash).",
        "",
        *_calibration_lines(s.get("calibration_with_twist")),
        "Limits: one twist pattern in the sweep (all equal); linear observability analysis at "
        "the default truth (its γ1, γ2, γ3 ≈ 0 make the γ columns vanish: the near-zero "
        "singular values of the extended Jacobian); home d = 0 as the stress-free assembly.",
        "",
    ]
    return "\n".join(lines)


def write_twist_study(study: TwistStudy, directory, force: bool = False) -> list[Path]:
    """Write twist.json, twist.md and FIGURES into `directory`, all or nothing."""
    texts: dict[str, str | bytes] = {
        "twist.json": json.dumps(study.summary, indent=2, allow_nan=False) + "\n",
        "twist.md": twist_markdown(study),
    }
    texts[FIGURES[0]] = _sweep_png(study)
    texts[FIGURES[1]] = _map_png(study)
    return write_files(directory, texts, force=force)
