"""Files of the parallelism (twist and tilt) study: twist.json, twist.md and PNG figures,
written all or nothing."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from analysis.circle_tests.plots import figure_png_bytes, new_figure
from analysis.error_studies.parallelism_study import ParallelismStudy
from cpm_model.core.guarded_files import json_text, write_files

__all__ = ["FIGURES", "twist_markdown", "write_twist_study"]

FIGURES = ("twist_sweep.png", "twist_map.png")
"""PNG figures of the study."""


def _sweep_png(study: ParallelismStudy) -> bytes:
    fig = new_figure(9, 3.6)
    ax1, ax2 = fig.subplots(1, 2)
    t = np.concatenate([[0.0], study.sweep_twist_deg])

    def zero(values):
        return np.concatenate([[0.0], values])

    ax1.plot(t, zero(study.sweep_rigid_mm) * 1e3, "o-", label="twist: rigid LS closure")
    ax1.plot(t, zero(study.sweep_position_mm) * 1e3, "s-", label="twist: compliant |ΔP| max")
    if study.tilt_position_mm.size:
        ax1.plot(t, zero(study.tilt_position_mm) * 1e3, "s--", label="tilt: compliant |ΔP| max")
    ax1.set_xlabel("angle (all six equal) [deg]")
    ax1.set_ylabel("[µm]")
    ax1.legend(fontsize=8)
    ax1.grid(True, alpha=0.3)
    ax2.plot(t, zero(study.sweep_torque_Nm), "o-", color="tab:red", label="twist")
    if study.tilt_torque_Nm.size:
        ax2.plot(t, zero(study.tilt_torque_Nm), "o--", color="tab:purple", label="tilt")
        ax2.set_yscale("symlog", linthresh=0.1)
    ax2.set_xlabel("angle (all six equal) [deg]")
    ax2.set_ylabel("max joint bending moment [N·m]")
    ax2.legend(fontsize=8)
    ax2.grid(True, alpha=0.3)
    fig.tight_layout()
    return figure_png_bytes(fig)


def _map_png(study: ParallelismStudy) -> bytes:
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


def _campaign_row(label: str, c: dict) -> str:
    return (
        f"| {label} | {c['poses']} | {c['standard_rms_um']:.2f} | {c['extended_rms_um']:.3f} | "
        f"{c['fitted_combinations']} of {len(c['combination_sigma_deg'])} | "
        f"{min(c['combination_sigma_deg']):.1e}–{max(c['combination_sigma_deg']):.1e} | "
        f"{min(c['twist_sigma_deg']):.1e}–{max(c['twist_sigma_deg']):.1e} | "
        f"{c['max_abs_z_twists']:.1f} |"
    )


def _calibration_lines(cal: dict | None) -> list[str]:
    """The "Calibration with twist" section (empty without that key)."""
    if not cal:
        return []
    lin = cal["linearisation_error_max_um"]
    stiff = cal["stiffness"]
    mis = cal["misspecified"]
    first = cal["campaigns"][0]
    lines = [
        "## Calibration with twist",
        "",
        "Model: p(d; x, τ) = p_reduced(d; x) + G(d) τ, G = ∂P/∂τ the first-order response of "
        "the compliant error chain at the geometry of the standard fit, recomputed once at "
        "the extended fit; Gauss–Newton on x (9) and the observable twist combinations, from "
        "the standard fit. Truth: the paper's identified β′ and δq on the machine's d̄0, as "
        "a full geometry of the machine, with τ = "
        + ", ".join(f"{v:.3g}" for v in cal["twist_true_deg"])
        + "° ("
        + ", ".join(cal["twist_labels"][:2])
        + ", …), nonlinear compliant equilibrium (bearings only, stress-free at d = 0), "
        f"ball-bar noise ±{cal['noise_um']} µm (σ = {cal['noise_sigma_um']:.3f} µm); readings "
        f"of the {first['poses']}-pose campaign d = {_span(first)} mm, inside the stroke box. "
        "Linearisation "
        f"error of the bars (true x, τ; twist displacement up to "
        f"{lin['twist_displacement_max_um']:.0f} µm): {lin['truth_geometry']:.2f} µm with G "
        f"at the true geometry (remainder of the first-order model "
        f"{lin['second_order_term']:.2f} µm), {lin['nominal_geometry']:.2f} µm with G at the "
        "nominal geometry (hence G at the fitted geometry).",
        "",
        "| truth | poses | standard RMS [µm] | extended RMS [µm] | combinations fitted | σ of "
        "the combinations [deg] | σ of τ [deg] | max \\|z\\| τ |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [_campaign_row("as the fit", c) for c in cal["campaigns"]]
    labels = {
        "links_truth_bearings_fit": "links compliant",
        "stress_free_centre_truth_corner_fit": "stress-free at the centre",
        "tilt_in_truth_twist_fit": "with in-plane tilt",
    }
    lines.append(_campaign_row("bearing ratio", stiff["ratio_truth_uniform_fit"]))
    lines += [_campaign_row(text, mis[key]) for key, text in labels.items()]
    tilt = mis["tilt_in_truth_twist_fit"]
    centre = mis["stress_free_centre_truth_corner_fit"]
    links = stiff["links_truth_bearings_fit"]
    ratio = stiff["ratio_truth_uniform_fit"]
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
        + f"{first['fitted_combinations']} of {len(first['twist_fitted_deg'])} combinations are "
        "fitted, individual twists at σ ≈ "
        f"{min(first['twist_sigma_deg']):.4f}–{max(first['twist_sigma_deg']):.4f}°. "
        "Stiffness: a uniform scale of the bearings changes nothing (×10: "
        f"{stiff['uniform_scale_x10_max_change_um']:.1e} µm); the bearing ratio "
        + "/".join(f"{k} {v:g}" for k, v in stiff["ratio_factors"].items())
        + f" moves the twisted platform by up to {stiff['ratio_displacement_change_max_um']:.0f}"
        " µm, and data of that machine fitted with the uniform G leave "
        f"{ratio['extended_rms_um']:.2f} µm RMS with twists off by up to "
        f"{ratio['max_abs_z_twists']:.0f} σ; the links' beam stiffness moves "
        f"the twisted platform by up to {stiff['links_displacement_change_max_um']:.0f} µm, "
        f"and data of that machine fitted with the bearings-only G leave "
        f"{links['extended_rms_um']:.2f} µm RMS with twists off by up to "
        f"{links['max_abs_z_twists']:.0f} σ. A truth stress-free at the box centre fitted "
        f"with the corner model: {centre['extended_rms_um']:.2f} µm RMS, twists off by up to "
        f"{centre['max_abs_z_twists']:.0f} σ. In-plane tilts of ≤ "
        f"{max(abs(v) for v in mis['tilt_true_deg']):.3g}° in the truth, absent from the fit: "
        f"{tilt['extended_rms_um']:.2f} µm RMS, twists off by up to "
        f"{tilt['max_abs_z_twists']:.0f} σ. "
        + _verdict(
            {
                "the bearing ratio": ratio,
                "the links' compliance": links,
                "the stress-free pose": centre,
                "the in-plane tilts": tilt,
            },
            first,
        ),
        "",
    ]
    return lines


def _span(campaign: dict) -> str:
    """The readings' range per axis, "[a, b] × [c, d] × [e, f]" [mm]."""
    return " × ".join(
        f"[{lo:.0f}, {hi:.0f}]"
        for lo, hi in zip(campaign["readings_min_mm"], campaign["readings_max_mm"], strict=True)
    )


def _machine_line(m: dict) -> str:
    """The machine a study ran on, its stroke box and ball-bar set-up."""
    return (
        f"Machine: {m['name']!r} ({m['source']}, fingerprint {m['fingerprint']}), strokes "
        + " × ".join(f"{v:g}" for v in m["strokes_mm"])
        + " mm, d̄0 = "
        + ", ".join(f"{v:g}" for v in m["d0_mm"])
        + " mm, ball-bar pivot q̄ = "
        + ", ".join(f"{v:g}" for v in m["ballbar_pivot_mm"])
        + " mm (base frame), bars "
        + ", ".join(f"{v:g}" for v in m["ballbar_lengths_mm"])
        + f" mm, ±{m['ballbar_accuracy_um']:g} µm."
    )


def _join(names: list[str]) -> str:
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]


def _verdict(cases: dict, reference: dict) -> str:
    """Which mis-specifications bias the twists by more than 3 σ, judged by the twists
    of this first-order twist-only model on one noisy campaign; what those within 3 σ
    do to the kinematic parameters, beside the correctly modelled `reference` campaign."""
    biased = [name for name, c in cases.items() if c["max_abs_z_twists"] > 3.0]
    absorbed = [name for name, c in cases.items() if c["max_abs_z_twists"] <= 3.0]
    out = []
    if biased:
        out.append(_join(biased) + " must be known or fitted (twists off by more than 3 σ)")
    if absorbed:
        worst_theta = max(cases[n]["kinematic_error_max_abs"]["theta_deg"] for n in absorbed)
        worst_dq = max(cases[n]["kinematic_error_max_abs"]["dq_um"] for n in absorbed)
        ref = reference["kinematic_error_max_abs"]
        out.append(
            f"{_join(absorbed)} left out keeps the twists within 3 σ but moves the kinematic "
            f"parameters by up to {worst_theta:.2g}° (θ) and {worst_dq:.2g} µm (δq) from the "
            f"truth's rigid reduced parameters "
            f"({ref['theta_deg']:.2g}° and {ref['dq_um']:.2g} µm when the fit model is "
            f"the truth's)"
        )
    text = "; ".join(out)
    scope = (
        f"Judged by the twists of this first-order, twist-only model ({reference['poses']} "
        f"poses, one noisy campaign, seed {reference['seed']}): "
    )
    return (
        scope
        + text
        + ". A different error model judges differently: the mis-specification table of "
        "`cpm errors study --errors FILE --misspec` gives the bias in σ of every parameter, "
        "kinematic ones included, for the nonlinear compliant fit of the whole error model "
        "(tilts and twists) on noise-free lengths."
    )


def _sensitivity_lines(s: dict) -> list[str]:
    sens = s["sensitivity"]
    stiff = s["stiffness"]["bearings_and_links"]
    a = sens["angle_deg"]
    lines = [
        "## Stiffness and stress-free pose",
        "",
        f"At {a:g}° (all six equal). Bearings: {s['stiffness']['bearings_only']['bearing_source']}"
        f" ({s['stiffness_Nm_per_rad']:.3g} N·m/rad).",
    ]
    links = stiff.get("links")
    if links:
        eil = ", ".join(f"{v:.2g}" for v in links["EI_over_L_Nm_per_rad"].values())
        lines[-1] += (
            f" Links: {links['material']} (E = {links['E_GPa']:g} GPa; {links['material_source']}"
            f"), {links['shape']} {links['width_mm']:g} × {links['depth_mm']:g} mm, EI/L = "
            f"{eil} N·m/rad: the same order as the bearings, so the joint stiffness becomes "
            f"{stiff['joint_stiffness_min_Nm_per_rad']:.2g}–"
            f"{stiff['joint_stiffness_max_Nm_per_rad']:.2g} N·m/rad, no longer uniform."
        )
    lines += [
        "",
        "| pattern | stiffness | stress-free readings [mm] | \\|ΔP\\| max [µm] | \\|ΔP\\| from the "
        "stress-free pose max [µm] | moment max [N·m] | platform rotation max [deg] |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in sens["stiffness"]:
        for label, c in sens["stiffness"][name].items():
            lines.append(
                f"| {name} | {label.replace('_', ' ')} | 0, 0, 0 | "
                f"{c['compliant_max_position_error_mm'] * 1e3:.1f} | "
                f"{c['compliant_max_position_error_mm'] * 1e3:.1f} | "
                f"{c['max_joint_torque_Nm']:.3f} | {c['max_platform_rotation_deg']:.4f} |"
            )
        for c in sens["stress_free_pose"][name].values():
            if not any(c["stress_free_mm"]):
                continue
            lines.append(
                f"| {name} | bearings only | {', '.join(f'{v:g}' for v in c['stress_free_mm'])} | "
                f"{c['compliant_max_position_error_mm'] * 1e3:.1f} | "
                f"{c['max_position_change_from_stress_free_mm'] * 1e3:.1f} | "
                f"{c['max_joint_torque_Nm']:.3f} | {c['max_platform_rotation_deg']:.4f} |"
            )
    lines += [
        "",
        'ΔP is measured from the error-free plane model; "from the stress-free pose" '
        "removes the platform offset the rigid assembly has at the stress-free readings "
        "(zero at d = 0, where axis errors close exactly), which a calibration of the offsets "
        "absorbs. Where the machine was assembled stress-free is not known on a real machine: "
        "the table is the spread of that unknown.",
        "",
    ]
    return lines


def _model_line(model: dict) -> str:
    labels = model["parameters"]
    joints = sorted({label.split(".")[0] for label in labels})
    names = sorted({label.split(".")[1] for label in labels})
    reference = (
        "each relative to the previous axis"
        if model["axis_reference"] == "previous"
        else "each relative to its home axis"
    )
    return f"{len(labels)} parameters: {', '.join(names)} of {', '.join(joints)}, {reference}"


def _links_change(s: dict) -> str:
    cal = s.get("calibration_with_twist")
    if not cal:
        return "?"
    return f"{cal['stiffness']['links_displacement_change_max_um']:.0f}"


def twist_markdown(study: ParallelismStudy) -> str:
    """The short study report (conclusions with their numbers)."""
    s = study.summary
    per = s["per_0_01_deg"]
    tilt = s["tilt"]
    obs = s["observability"]
    last = s["sweep"][-1]
    at01 = min(s["sweep"], key=lambda r: abs(r["twist_deg"] - 0.01))
    t01 = min(tilt["sweep"], key=lambda r: abs(r["twist_deg"] - 0.01))
    gam = obs["gamma_columns_for_comparison"]
    links = s["sensitivity"]["stiffness"]["twist"]["bearings_and_links"]
    centre = s["sensitivity"]["stress_free_pose"]["twist"]["box_centre"]
    lines = [
        "# Twist-angle error model of the CPM (paper section 6)",
        "",
        _machine_line(s["machine"]),
        "",
        f"Error model `{s['error_model']['name']}` "
        f"({_model_line(s['error_model'])}); all six twists equal to τ (A–M about "
        "the link A→M, M–B about M→B), and separately all six tilts; stress-free at home "
        f"d = 0; bending stiffness k = {s['stiffness_Nm_per_rad']:.3g} N·m/rad per bending DOF "
        f"(two per revolute joint; links rigid unless stated); {s['grid_points']} readings on a "
        "grid of the stroke box "
        + " × ".join(f"[0, {v:g}]" for v in s["machine"]["strokes_mm"])
        + " mm. Rigid residual metric: √(Σ‖v‖² + L²‖ω‖²) with "
        f"L = {s['length_scale_mm']:g} mm.",
        "",
        "## Checks",
        "",
        f"- Zero twist: compliant platform vs plane model max "
        f"{s['zero_twist']['max_position_error_mm']:.2e} mm, torque "
        f"{s['zero_twist']['max_joint_torque_Nm']:.1e} N·m.",
        f"- Rigid least squares, Pinocchio (URDF with the actual axes) vs CasADi error chain: "
        f"max difference "
        f"{max(r['pinocchio_casadi_max_difference_mm'] for r in s['sweep']):.1e} mm (twist), "
        f"{max(r['pinocchio_casadi_max_difference_mm'] for r in tilt['sweep']):.1e} mm (tilt).",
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
        "## In-plane tilt",
        "",
        "| tilt [deg] | rigid residual max [µm] | compliant \\|ΔP\\| max [µm] | torque max [N·m] "
        "| platform rotation max [deg] |",
        "|---|---|---|---|---|",
    ]
    for r in tilt["sweep"]:
        lines.append(
            f"| {r['twist_deg']:.4g} | {r['rigid_closure_residual_mm'] * 1e3:.1f} | "
            f"{r['compliant_max_position_error_mm'] * 1e3:.1f} | {r['max_joint_torque_Nm']:.3f} | "
            f"{r['max_platform_rotation_deg']:.4f} |"
        )
    lines += [
        "",
        *_sensitivity_lines(s),
        "## Conclusions",
        "",
        f"1. The rigid twisted chain binds: the least-squares closure residual is 0 at home and "
        f"grows linearly with τ and with the distance from home: "
        f"{per['rigid_closure_residual_mm'] * 1e3:.1f} µm per 0.01° of twist (workspace max). "
        f"The other parallelism component, the in-plane tilt, binds "
        f"{t01['rigid_closure_residual_mm'] / at01['rigid_closure_residual_mm']:.0f}× harder: "
        f"{t01['rigid_closure_residual_mm'] * 1e3:.0f} µm and "
        f"{t01['max_joint_torque_Nm']:.1f} N·m at {t01['twist_deg']:.3g}°.",
        f"2. With compliant joints the platform moves off the plane-model point by "
        f"{per['compliant_max_position_error_mm'] * 1e3:.0f} µm per 0.01° "
        f"({at01['compliant_max_position_error_mm'] * 1e3:.0f} µm at {at01['twist_deg']:.3g}°, "
        f"{last['compliant_max_position_error_mm'] * 1e3:.0f} µm at {last['twist_deg']:.3g}°), "
        f"with a parasitic platform rotation up to {last['max_platform_rotation_deg']:.3f}°. "
        "With one stiffness for every bending DOF this geometry does not depend on its value; "
        f"only the internal torques do: {at01['max_joint_torque_Nm']:.2f} N·m at "
        f"{at01['twist_deg']:.3g}° and {last['max_joint_torque_Nm']:.2f} N·m at "
        f"{last['twist_deg']:.3g}°. That independence is an artefact of the uniform value: "
        f"with the links' beam stiffness (same order as the bearings) the moment is "
        f"{links['max_joint_torque_Nm']:.3f} N·m and |ΔP| "
        f"{links['compliant_max_position_error_mm'] * 1e3:.1f} µm at "
        f"{s['sensitivity']['angle_deg']:g}°, with another pattern over the workspace "
        f"(calibration section: up to {_links_change(s)} µm change of the displacement); "
        "stress-free at the box centre instead of the corner: "
        f"{centre['max_position_change_from_stress_free_mm'] * 1e3:.1f} µm from the "
        f"stress-free pose ({centre['compliant_max_position_error_mm'] * 1e3:.1f} µm from the "
        f"plane model), {centre['max_joint_torque_Nm']:.3f} N·m.",
        f"3. Ball-bar ({obs['poses']} poses, ±{obs['noise_um']} µm), first order in the fit's "
        f"own variables ({', '.join(obs['fit_variables'])}): twists of "
        f"≤ {obs['plausible_twist_deg']}° change the bar lengths by up to "
        f"{obs['bar_signal_max_um']:.0f} µm, but most of it is absorbed by the standard fit "
        f"(unabsorbed share {obs['unabsorbed_share_min']:.0%}–{obs['unabsorbed_share_max']:.0%}); "
        "the residual left after the standard (s, θ, δq) fit is up to "
        f"{obs['bar_residual_after_fit_max_um']:.1f} µm "
        f"(uniform twist: {obs['uniform_bar_residual_after_fit_max_um']:.1f} µm). Singular values "
        "of the twist columns after projecting out the fit's columns (scaled to "
        f"{obs['plausible_twist_deg']}°): "
        + ", ".join(f"{v:.3g}" for v in obs["twist_singular_values_after_fit_um"])
        + f" µm: {obs['observable_twist_combinations']} of "
        f"{len(obs['twist_singular_values_after_fit_um'])} combinations rise above the noise "
        "(first order, noise-free pattern; the weakest is ~"
        f"{obs['twist_singular_values_after_fit_um'][-1] / obs['noise_um']:.0f}× the noise). "
        "Projecting out the γ columns instead (zero at γ ≈ 0, so rank "
        f"{gam['fit_rank']}) overstates both: "
        + ", ".join(f"{v:.3g}" for v in gam["twist_singular_values_after_fit_um"])
        + f" µm and {gam['bar_residual_after_fit_max_um']:.1f} µm. In-plane tilts of the same "
        f"size leave up to {obs['tilt']['bar_residual_after_fit_max_um']:.0f} µm "
        "(singular values "
        + ", ".join(f"{v:.3g}" for v in obs["tilt"]["singular_values_after_fit_um"])
        + " µm).",
        f"4. Against the paper's {s['paper_residual_um']:.0f} µm after calibration: the platform "
        f"position change due to ≤ {obs['plausible_twist_deg']}° twists reaches "
        f"{obs['pattern_position_change_max_um']:.0f} µm over the ball-bar pattern (worst sign "
        "pattern of the six twists) and "
        f"{last['compliant_max_position_error_mm'] * 1e3:.0f} µm over the stroke box (all equal), "
        "so raw "
        "twists of that size could explain it; but the part a β′/δq calibration cannot absorb "
        f"shows in the bars as ≤ {obs['bar_residual_after_fit_max_um']:.0f} µm. Twists of "
        f"≤ {obs['plausible_twist_deg']}° are therefore a plausible contributor to, not a "
        "sole explanation of, the "
        "128 µm (which is a circular-test radial error and includes servo and backlash).",
        "",
        *_calibration_lines(s.get("calibration_with_twist")),
        "Limits: the sweep patterns are all-equal twists or tilts; linear observability "
        "analysis at the simulated truth (the paper's β′ and δq on this machine's d̄0); "
        "carriages, guides, actuators and platform rigid; no "
        "gravity; the stress-free pose is swept, not fitted.",
        "",
    ]
    return "\n".join(lines)


def write_twist_study(study: ParallelismStudy, directory, force: bool = False) -> list[Path]:
    """Write twist.json, twist.md and FIGURES into `directory`, all or nothing."""
    texts: dict[str, str | bytes] = {
        "twist.json": json_text(study.summary, "twist.json"),
        "twist.md": twist_markdown(study),
    }
    texts[FIGURES[0]] = _sweep_png(study)
    texts[FIGURES[1]] = _map_png(study)
    return write_files(directory, texts, force=force)
