"""
Research an error model
=======================

The plane model holds when the three revolute axes of each limb are parallel. A real
limb's axes are not: each can be twisted about the link that arrives at it and
tilted in the plane of that link. An error-model file declares which such per-joint
errors to study; ``analysis.error_studies.rigid_study`` then says, to first order and over the
stroke box, which of them the rigid chain can absorb (compatibility), how the
platform moves under them, which of these motions the plane model cannot represent,
and how many of them a ball-bar campaign identifies.

Angles are in degrees in files and reports, radians inside; offsets in mm; frame
``base``.
"""

# %%
# An error-model file
# -------------------
# One ``[[errors]]`` table selects joints by name pattern (the joint names of the
# generated URDF: ``limb{i}_P`` prismatic, ``limb{i}_A``, ``limb{i}_M``,
# ``limb{i}_B`` revolute) and parameters by group or name. This file selects the
# ``axis`` group, twist and tilt, of every revolute joint. It ships with cpm
# (``example_error_model_names`` lists the shipped files):
from cpm_model.joint_errors.model import example_error_model_path, load_error_model

path = example_error_model_path("revolute_parallelism")
print(path.read_text(encoding="utf-8"))
model = load_error_model(path)
print(f"{model.name}: {len(model)} parameters")
print(", ".join(model.labels))

# %%
# Compatibility and identifiability
# ---------------------------------
# ``run_error_study`` linearises the closed chain with these errors at a grid of
# readings over the stroke box, twice: at the machine's own design, where every
# incident angle γ is 0, and at a perturbed design off that point (at γ = 0 the γ
# directions have no first-order effect on lengths, so ranks counted there are low).
# Per point it reports
#
# - *binding*: the rank of the error directions that the rigid chain cannot follow
#   (they would have to bend the links); the rest are *compatible*;
# - *platform-moving*: the rank of the platform motions the compatible errors cause,
#   readings fixed, and how many of them lie *outside* what the plane model can
#   represent;
# - *identifiable*: the rank of the ball-bar length Jacobian (with the fixed-ball
#   centre error δq), beside that of the plane model alone.
from analysis.error_studies.rigid_study import run_error_study
from cpm_model.machines.machine_file import default_machine

study = run_error_study(default_machine(), model, measure="ballbar")
print(f"{'point':22s} params binding compatible platform outside identifiable plane-ident.")
for point in study.points:
    print(
        f"{point.label:22s} {point.n_parameters:6d} {point.binding_rank:7d} "
        f"{point.compatible_dimension:10d} {point.compatible_platform_rank:8d} "
        f"{point.plane_missing_rank:7d} {point.identifiable_rank:12d} "
        f"{point.plane_identifiable_rank:14d}"
    )

# %%
# The singular values behind the identifiable ranks: a gap of many decades
# separates the identifiable directions from the null space (the relative tolerance
# is ``RANK_RTOL``). At the design point the ball bar sees fewer directions than
# off it.
import matplotlib.pyplot as plt
import numpy as np

from analysis.error_studies.rigid_study import RANK_RTOL

fig, ax = plt.subplots(figsize=(6, 3.2))
for point in study.points:
    s = np.asarray(point.identifiable_singular_values, dtype=float)
    ax.semilogy(np.arange(1, s.size + 1), np.maximum(s, 1e-18), "o-", ms=4, label=point.label)
    ax.axhline(RANK_RTOL * s[0], color="grey", lw=0.8, ls=":")
ax.set_xlabel("index")
ax.set_ylabel("singular value [mm/mm]")
ax.set_title("ball-bar identification Jacobian")
ax.legend()
fig.tight_layout()

# %%
# Modes and base parameters
# -------------------------
# A mode is a combination of errors worth knowing about: compatible but outside the
# plane model at the design point, or nearly compatible (weakly binding) off it. The
# study sizes each to 0.01° and reports which joints carry it, how far it moves the
# platform, and what it does to ball-bar lengths before and after a plane-model fit.
# The base parameters are a set of error parameters (and δq) whose columns span the
# identifiable space, chosen by QR with column pivoting.
for point in study.points:
    print(f"{point.label}:")
    for mode in point.modes:
        carriers = ", ".join(f"{p['parameter']} {p['weight']:+.3f}" for p in mode["parameters"])
        print(f"  mode ({mode['kind']}): {carriers}")
        print(
            f"    platform shift <= {mode['max_platform_shift_um']:.1f} um, rotation <= "
            f"{mode['max_platform_rotation_urad']:.0f} urad; lengths "
            f"{mode['measurement_rms_um']:.2f} um RMS, "
            f"{mode['after_plane_fit_rms_um']:.3f} um RMS after a plane-model fit"
        )
    print("  base parameters:", ", ".join(point.base_parameters))

# %%
# ``error_study_markdown`` renders the same study as the report ``cpm errors study``
# writes; ``write_error_study`` writes it with its JSON record.
from analysis.error_studies.rigid_study import error_study_markdown

print(error_study_markdown(study).split("\n## ")[0])

# %%
# Beyond first order
# ------------------
# The ranks above are first-order statements. ``nonlinear_check`` assembles the chain
# with an error direction at finite sizes and returns the largest least-squares
# closure residual over a set of readings: near zero for a compatible direction,
# growing with the size for a binding one. Here a single twist, of the middle joint
# of limb 1, at three sizes over the corners of the stroke box:
from analysis.error_studies.rigid_study import compatibility_poses, nonlinear_check

machine = default_machine()
direction = np.array([1.0 if label == "limb1_M.twist" else 0.0 for label in model.labels])
sizes_rad = np.radians([0.01, 0.03, 0.1])
corners = compatibility_poses(machine.strokes_mm, n_per_axis=2)
residual_mm = nonlinear_check(machine.geometry(), model, direction, sizes_rad, corners)
for size, res in zip(np.degrees(sizes_rad), residual_mm, strict=True):
    print(f"limb1_M.twist = {size:.2f} deg: closure residual {1e3 * res:.2f} um")

# %%
# Compliance: what the binding errors do to a machine that is assembled anyway
# ----------------------------------------------------------------------------
# A real machine with binding errors is assembled all the same: the bearings and the
# links bend a little. The error model of ``cpm twist-study`` declares twist and
# in-plane tilt of the M and B axes, each relative to the previous axis of its limb,
# and a ``[stiffness]`` table: every value has its source (a bearing class, a
# material and a link section), and the stress-free assembly pose is a parameter.
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.machines.stiffness import load_stiffness

twist_path = example_error_model_path("twist")
twist_model = load_error_model(twist_path)
stiffness = load_stiffness(twist_path, machine)
print(twist_path.read_text(encoding="utf-8"))
summary = stiffness.summary(machine.geometry())
print(
    f"joint stiffness (bearing and link ends in series): "
    f"{summary['joint_stiffness_min_Nm_per_rad']:.3g} to "
    f"{summary['joint_stiffness_max_Nm_per_rad']:.3g} N·m/rad"
)

# %%
# ``CompliantErrorChain.solve`` finds the equilibrium at one set of readings: the
# platform displacement from the plane model [mm, base frame], the platform's
# rotation [rad, base frame] and the moment every joint carries [N·m]. Here every
# parameter at 0.01°, stress-free at the stroke box's corner d = 0:
compliant = CompliantErrorChain(ErrorChain(machine.geometry(), twist_model), stiffness)
e = np.full(len(twist_model), np.radians(0.01))
sol = compliant.solve(np.asarray(machine.strokes_mm) * 0.75, e, stress_free_mm=np.zeros(3))
print(f"readings {sol.d_mm} mm")
print(f"platform displacement {1e3 * sol.displacement_mm} um (base frame)")
print(f"platform rotation {1e6 * sol.platform_rotation_rad} urad (base frame)")
print(f"largest joint moment {sol.max_joint_moment_Nm:.3f} N·m, closure {sol.closure_mm:.1e} mm")

# %%
# ``run_compliance_study`` repeats this over a grid of readings, for the declared
# stiffness and for variants (bearings only, stiffer or softer links), and for the
# stress-free pose at the corner and at the box centre: which conclusions depend on
# the stiffness ratios and on the (unknown) stress-free pose?
from analysis.error_studies.compliance_study import run_compliance_study

section = run_compliance_study(machine, twist_model, stiffness, grid=2)
print(section["assumptions"])
print(
    f"{'stiffness':28s} {'stress-free':12s} {'|dP| um':>8s} {'from sf um':>10s} {'moment N·m':>10s}"
)
for row in section["cases"]:
    print(
        f"{row['stiffness']:28s} {row['stress_free']:12s} {row['max_displacement_um']:8.1f} "
        f"{row['max_displacement_from_stress_free_um']:10.1f} {row['max_joint_moment_Nm']:10.3f}"
    )

# %%
# Calibration with the extended model, and with mis-specified ones
# ----------------------------------------------------------------
# ``run_misspecification`` simulates a ball-bar campaign of the machine (its own
# pattern, 32 poses here) with this error model's errors (compliant equilibrium,
# the ball bar's noise), then fits it with the plane model alone, with the model that generated the
# data (plane model plus the error combinations the bars can see) and with wrong
# assumptions: stress-free pose, stiffness ratio, in-plane tilt left out of the fit.
# Each fitted parameter's bias is given in units of its σ.
from analysis.error_studies.misspecification import run_misspecification

misspec = run_misspecification(machine, twist_model, stiffness, grid=2)
for case in misspec["cases"]:
    print(
        f"{case['case']:40s} fitted combinations {case['fitted_combinations']:2d}  "
        f"RMS {case['rms_um']:.3f} um (noise-free)  max |bias| "
        f"{case['max_abs_bias_sigma']:.1f} sigma"
    )

fig, ax = plt.subplots(figsize=(6, 3.2))
names = [case["case"] for case in misspec["cases"]]
ax.barh(names, [case["max_abs_bias_sigma"] for case in misspec["cases"]])
ax.axvline(3.0, color="grey", lw=0.8, ls=":")
ax.set_xscale("log")
ax.set_xlabel("largest |bias| of a fitted parameter [sigma]")
ax.invert_yaxis()
fig.tight_layout()

# %%
# What the bars cannot see, an inclinometer can: the platform tilt that the truth's
# errors cause, about the base x and y axes, over the stroke box.
for name, signature in misspec["platform_tilt"].items():
    print(
        f"{name}: tilt about x varies by {signature['tilt_x_range_urad']:.0f} urad, about y "
        f"by {signature['tilt_y_range_urad']:.0f} urad over {signature['poses']} poses"
    )
# The same study from the command line, with its report.md and errors.json:
# ``cpm errors study --errors PATH --misspec --out DIR`` with PATH the file above
# (``error_models/twist.toml`` in a clone of the repository).

# sphinx_gallery_start_ignore
# Run on its own (``python docs/tutorials/plot_3_error_model.py``), the tutorial saves its
# figures as PNG files in a folder of the current directory and prints the folder;
# the documentation shows them instead.
import sys

if "sphinx_gallery" not in sys.modules:
    from analysis.circle_tests.plots import save_script_figures

    folder = save_script_figures(globals(), "cpm_tutorial_figures/plot_3_error_model")
# sphinx_gallery_end_ignore
