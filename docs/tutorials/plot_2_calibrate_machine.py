"""
Calibrate your machine
======================

Plan the poses of a ball-bar campaign, simulate the campaign on a known machine with
a budget of the errors a real one has, calibrate it with the per-axis scale model,
read the report, and run the circular test before and after compensation.

The machine here is simulated so that every identified number can be compared with
the truth; with a real machine the campaign CSV comes from the instrument
(``calibration.campaigns.measurements.read_ballbar_csv``) and the rest is the same.
Frames: ``base`` for commanded nominal points, ``reduced`` for a ball-bar
calibration (lengths fix the shape of the workspace, not its placement).
"""

# %%
# Plan the poses
# --------------
# ``plan_ballbar`` chooses n poses on the spheres about the fixed ball (the bar
# lengths, 100 and 150 mm by default) that maximise the information of the
# identification (here the D criterion), and compares them with the evenly spread
# pattern of the same size. A small candidate lattice keeps this example fast;
# ``cpm plan`` uses 2000 candidates a sphere.
from calibration.plans.planning import PlanSpec, plan_ballbar
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.machine_file import default_machine

machine = default_machine()  # or cpm_model.machines.machine_file.load_machine("my_machine.toml")
spec = PlanSpec(machine, n=32, candidates_per_sphere=300, starts=2)
plan = plan_ballbar(spec, default_truth())
gain = plan.stats.improvement_over(plan.reference_stats)
print(f"{plan.poses.d_mm.shape[0]} poses chosen from {plan.n_candidates} candidates")
print(f"D criterion: {gain['D']:.2f} x the even pattern's")
ratio = gain["sigma_ratio_geometric_mean"]
print(f"predicted sigma, geometric mean over the parameters: {ratio:.2f} x smaller")

# %%
# Where the planned poses are, beside the even pattern, in the base frame:
import matplotlib.pyplot as plt
import numpy as np

fig = plt.figure(figsize=(9, 4))
for k, (label, pattern) in enumerate([("planned", plan.poses), ("even", plan.reference)]):
    ax = fig.add_subplot(1, 2, k + 1, projection="3d")
    ax.scatter(*pattern.p_mm.T, c=pattern.radius_mm, cmap="viridis", s=12)
    ax.set_title(f"{label}: {pattern.p_mm.shape[0]} poses")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
fig.tight_layout()

# %%
# A simulated campaign with an error budget
# -----------------------------------------
# The true machine: the default simulated truth (small axis misalignments) whose
# lead screws are 30, −20 and 10 ppm off. The error budget adds what a kinematic
# model does not hold: backlash, periodic screw error, guide straightness, thermal
# drift over the campaign and the instrument's noise (the default budget is what
# ``cpm simulate budget`` writes). The fixed ball is located with the machine before
# the run, as on a real machine: the nominal controller is driven to the nominal
# pivot q̄ and the ball clamped there, so the true pivot is where the truth puts
# that command.
import dataclasses

from analysis.accuracy.error_budget import budget_measurements, default_error_budget
from cpm_model.machines.builtin import default_truth

budget = default_error_budget()
truth0 = dataclasses.replace(default_truth(), scale=(1 + 30e-6, 1 - 20e-6, 1 + 10e-6))
meas, truth = budget_measurements(budget, truth0, machine, seed=1)
for key, value in budget.to_dict().items():
    print(f"  {key:22s} {value}")
print(
    f"{meas.n_poses} readings, lengths {meas.length_mm.min():.3f} .. {meas.length_mm.max():.3f} mm"
)

# %%
# Calibrate with scale
# --------------------
# A ball bar measures only lengths: in the reduced model the reading d_i enters as
# (d_i + d̄0_i) cos γ_i, so lengths identify the product k_i cos γ_i of a per-axis
# scale k_i and an incident angle γ_i, never the two apart. The scale model
# (``SCALE_LAYOUT``, the default of ``cpm calibrate ballbar``) fits that product as a
# scale and leaves γ = 0; it can be > 1, which the paper's γ model cannot represent.
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.reports.fit_report import ballbar_report, format_summary
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.param_files import params_to_dict

fit = fit_ballbar(meas, machine.ballbar.pivot_mm, machine.d0_mm, layout=SCALE_LAYOUT)
report = ballbar_report(fit, accuracy_um=machine.ballbar.accuracy_um)
print(format_summary(report, params_to_dict(fit.params)))

# %%
# Reading the report
# ------------------
# The report gives, per parameter, the linearised standard deviation σ (from the
# residuals and the Jacobian), the condition number and observability indices of
# the campaign, and flags for anything a user must know. Because this campaign is
# simulated, the error of each identified value against the truth can be set beside
# its σ: differences larger than a few σ are the bias of the budget's
# non-kinematic errors, which the σ of a kinematic fit does not contain
# (``cpm calibrate ballbar --monte-carlo N --error-budget FILE`` estimates it).
true_k = np.array(truth.scale) * np.cos(truth.gamma_rad)
fit_k = np.array(fit.params.scale) * np.cos(fit.params.gamma_rad)
sigma_k = np.array(report["sigma"]["scale"], dtype=float)
print("axis  k_true - 1 [ppm]  k_fit - 1 [ppm]  sigma [ppm]")
for i in range(3):
    true_ppm, fit_ppm, sigma_ppm = 1e6 * (true_k[i] - 1), 1e6 * (fit_k[i] - 1), 1e6 * sigma_k[i]
    print(f"  {i + 1}   {true_ppm:14.2f}  {fit_ppm:15.2f}  {sigma_ppm:10.2f}")
theta_err = np.degrees(fit.params.theta_rad - truth.theta_rad)
print("theta error [deg]:", np.round(theta_err, 5), "sigma:", report["sigma"]["theta_deg"])
print("flags:", report["flags"] or "none")

# %%
# The circular test before and after
# ----------------------------------
# A 150 mm circle in the XY plane about q̄, commanded CCW and CW, first with the
# nominal controller, then with the calibrated one; the ball bar reads the radial
# error at the pivot. The budget's backlash and periodic screw error act on the
# readings during the test too (``budget.circle_sources()``): the calibration removes
# the kinematic part only. ``circle_metrics`` gives the ISO 230-4 figures.
from analysis.circle_tests.metrics import circle_metrics
from analysis.circle_tests.plots import polar_figure
from analysis.circle_tests.simulation import CircleSpec, run_circle_test
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.reduced_model import ReducedModel

true_model = ReducedModel(truth)
controllers = {
    "nominal": NominalModel(machine.nominal_params()),
    "calibrated": ReducedModel(fit.params),
}
circle = CircleSpec(radius_mm=150.0, center_mm=machine.ballbar.pivot_mm, plane="XY")
metrics = {}
for name, controller in controllers.items():
    test = run_circle_test(true_model, controller, circle, budget.circle_sources(), machine=machine)
    metrics[name] = circle_metrics(test)
    print(
        f"{name:10s}: max |radial error| {metrics[name].max_abs_radial_error_um:7.2f} um, "
        f"G {metrics[name].circular_deviation_G_um:7.2f} um"
    )
    if name == "nominal":
        fig_before = polar_figure(test, metrics[name], title="nominal controller")
    else:
        fig_after = polar_figure(test, metrics[name], title="calibrated controller")

# %%
# A machine with weight
# ---------------------
# A real platform carries a spindle, a probe or a print head, and its links weigh
# kilograms: through the bearings' compliance the platform sags. The machine file
# states what the model needs (``[stiffness]`` with its source, ``[payload]``,
# optionally ``[gravity]``); here 30 N at the platform point on 5e4 N·m/rad bearings
# (links and guides rigid, the links' own weight left out to isolate the payload).
# ``gravity_deflection`` solves the compliant equilibrium at every reading: the
# platform's position minus the weightless one, base frame.
import dataclasses
import json

from calibration.ballbar_fits.fit import fit_ballbar
from calibration.ballbar_fits.gravity_signature import gravity_signature_test
from calibration.ballbar_fits.loaded_fit import fit_ballbar_loaded
from calibration.campaigns.instrument_setup import simulate_located_campaign
from cpm_model.kinematics.fit_layout import SCALE_LAYOUT
from cpm_model.machines.loads import machine_loads
from cpm_model.weight.deflection import gravity_deflection

stiffness = {"bearing_Nm_per_rad": 5.0e4, "bearing_source": "preloaded pair class"}
heavy = dataclasses.replace(machine, stiffness_table=json.dumps(stiffness))
loads = machine_loads(heavy, payload_kg=30.0 / 9.80665, bodies=False)


def sag(d_mm):
    return gravity_deflection(heavy, d_mm, loads=loads).position_mm


# the sag map over the XY plane of the readings at mid-Z stroke
xs = np.linspace(0.0, machine.strokes_mm[0], 9)
ys = np.linspace(0.0, machine.strokes_mm[1], 9)
grid = np.array([[x, y, machine.strokes_mm[2] / 2] for y in ys for x in xs])
sag_um = sag(grid).reshape(len(ys), len(xs), 3) * 1e3
fig_sag, axes = plt.subplots(1, 2, figsize=(9, 3.6))
for ax, values, title in (
    (axes[0], -sag_um[..., 2], "sag -dz [um]"),
    (axes[1], np.hypot(sag_um[..., 0], sag_um[..., 1]), "horizontal |dxy| [um]"),
):
    image = ax.pcolormesh(xs, ys, values, shading="auto", cmap="viridis")
    fig_sag.colorbar(image, ax=ax)
    ax.set_title(title)
    ax.set_xlabel("d1 [mm]")
    ax.set_ylabel("d2 [mm]")
fig_sag.tight_layout()
horizontal = np.hypot(sag_um[..., 0], sag_um[..., 1]).max()
print(
    f"sag at mid-Z: {np.abs(sag_um[..., 2]).min():.0f} to {np.abs(sag_um[..., 2]).max():.0f} um"
    f" down, up to {horizontal:.0f} um horizontally"
)

# %%
# The same campaign on the loaded machine, fitted twice: the kinematic-only fit
# absorbs the sag into biased parameters and still shows a near-perfect residual; the
# gravity-aware fit (``cpm calibrate ballbar --gravity``) puts the predicted
# deflection in the model and recovers the weightless kinematics. The
# gravity-signature test (run by ``cpm calibrate ballbar`` whenever the machine
# declares ``[stiffness]`` or ``[payload]``, or with ``--gravity-check``) flags the
# first. Box errors: the controller's prediction against the loaded machine over the
# stroke box's corners and centre, after the best rigid motion (two reduced frames).
from scipy.spatial.transform import Rotation

plain = dict(center_mm=machine.ballbar.pivot_mm, radii_mm=machine.ballbar.lengths_mm, seed=0)
loaded = simulate_located_campaign(
    default_truth(), heavy, n=32, noise_um=0.5, deflection=sag, **plain
)
kinematic = fit_ballbar(
    loaded, center_mm=machine.ballbar.pivot_mm, d0_mm=machine.d0_mm, layout=SCALE_LAYOUT
)
aware = fit_ballbar_loaded(
    loaded, machine.ballbar.pivot_mm, machine.d0_mm, sag(loaded.d_mm), layout=SCALE_LAYOUT
).fit
corners = np.array(
    [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)] + [[0.5, 0.5, 0.5]]
) * np.array(machine.strokes_mm)
actual = ReducedModel(default_truth()).forward(corners) + sag(corners)


def box_error_um(predicted):
    rot, _ = Rotation.align_vectors(actual - actual.mean(0), predicted - predicted.mean(0))
    moved = rot.apply(predicted - predicted.mean(0)) + actual.mean(0)
    return np.linalg.norm(moved - actual, axis=1).max() * 1e3


for name, f, offset in (("kinematic only", kinematic, 0.0), ("gravity-aware", aware, 1.0)):
    predicted = ReducedModel(f.params).forward(corners) + offset * sag(corners)
    flagged = gravity_signature_test(f, heavy).flagged
    print(
        f"{name:15s}: residual RMS {f.rms_um:.2f} um, k - 1 = "
        f"{np.round((f.scale - 1) * 1e6, 1)} ppm, box error {box_error_um(predicted):.1f} um, "
        f"flagged {flagged}"
    )

# sphinx_gallery_start_ignore
# Run on its own (``python docs/tutorials/plot_2_calibrate_machine.py``), the tutorial saves its
# figures as PNG files in a folder of the current directory and prints the folder;
# the documentation shows them instead.
import sys

if "sphinx_gallery" not in sys.modules:
    from analysis.circle_tests.plots import save_script_figures

    folder = save_script_figures(globals(), "cpm_tutorial_figures/plot_2_calibrate_machine")
# sphinx_gallery_end_ignore
