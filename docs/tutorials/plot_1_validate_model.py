"""
Validate a model
================

Describe a machine in a machine file, build its full closed chain, verify numerically
that the plane model is exact for it against Pinocchio, and look at what the kinematic errors
of a real machine do over the workspace.

Everything here is in the ``base`` frame (the nominal machine frame, Z up), in
millimetres and degrees; metres appear only inside Pinocchio.
"""

# %%
# A machine file
# --------------
# A machine file states a 3-PRRR CPM in TOML: the strokes Δd, the nominal offsets
# d̄0 and, per limb, the rail, the prismatic axis u_i1, the revolute axis u_i2, the
# carriage, the two link lengths and the platform attachment point.
# ``default_machine_toml`` writes the embedded prototype, commented; it is what
# ``cpm machine init`` writes. Its head:
from cpm_model.machines.machine_file import default_machine_toml, example_machine_path, load_machine

print("\n".join(default_machine_toml().splitlines()[:16]))

# %%
# cpm ships example machines that differ from the prototype
# (``example_machine_names``); this one has shorter strokes, unequal links,
# asymmetric attachment points and axial offsets. ``example_machine_path`` gives the
# path of its file (to pass as ``cpm ... --machine PATH``), and ``load_machine``
# validates a file: a bad key is an ``InputError`` of one line that names the file
# and the key.
path = example_machine_path("unequal_links")
spec = load_machine(path)
print(spec.name, "strokes", spec.strokes_mm, "mm, d0", spec.d0_mm, "mm")

# %%
# Does the chain assemble over the whole stroke box? ``check_machine`` answers
# exactly (the extremes of each limb's reach are solved over the box, not only on a
# grid) and reports the singularity margins, the workspace and the ball-bar set-up;
# it is ``cpm machine check``.
from cpm_model.machines.machine_check import check_machine

check = check_machine(spec, grid=5)
print(check.text())

# %%
# The machine at the centre of its stroke box, drawn from the shapes of its robot
# description (the same shapes the URDF and MJCF carry):
import numpy as np

from analysis.drawings.machine_drawing import machine_figure

fig_machine = machine_figure(spec, 0.5 * np.array(spec.strokes_mm))

# %%
# The full chain and the plane model
# ----------------------------------
# ``spec.geometry()`` assembles the full chain: rails, sliders, the three revolute
# joints of each limb and the platform. ``ClosedLoopSolver`` loads its generated URDF
# into Pinocchio and closes the loops with 6D constraints: with the sliders at the
# readings d, the passive joints are solved by damped Gauss-Newton and the final
# closure residual is returned and checked.
#
# With parallel revolute axes in each limb, the platform point lies on one plane per
# limb, u_i2ᵀ p = (d_i + d̄0_i) cos γ_i + n_i, and the three planes give p by a 3 × 3
# linear solve: the plane model. ``spec.plane_params()`` computes its 12 parameters
# from the design, without assembling anything.
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.kinematics.plane_model import PlaneModel

solver = ClosedLoopSolver.from_geometry(spec.geometry(), spec.strokes_mm)
plane = PlaneModel(spec.plane_params())

rng = np.random.default_rng(0)
d_mm = rng.uniform(0.0, spec.strokes_mm, size=(60, 3))
chain_mm = np.array([solver.solve(d).platform_position_mm for d in d_mm])
plane_mm = plane.forward(d_mm)
deviation_mm = np.abs(chain_mm - plane_mm).max(axis=1)
print(f"max |P_chain - P_plane| over {len(d_mm)} readings: {deviation_mm.max():.2e} mm")

# %%
# The plane model is exact (to the solver's tolerance) for this nominal design.
# The claim is for every machine with parallel revolute axes in each limb, not only
# for nominal ones: ``verify`` draws random assembly errors (axis tilts up to 0.5°,
# offsets up to 2 mm, link-length errors up to 1 mm) around the machine's design and
# compares both routes to the full chain (URDF + loop YAML and the MJCF with its weld
# constraints, read by Pinocchio's own parser) with the plane model of each perturbed
# geometry. ``cpm verify`` runs the same check with 2000 samples.
from cpm_model.verification.plane_vs_closed_loop import verify

report = verify(
    samples=60, poses_per_geometry=20, designs=spec.designs(), strokes_mm=spec.strokes_mm
)
print(f"{report.samples} poses on {report.geometries} perturbed machines:")
print(f"  URDF route max error {report.max_position_error_mm:.2e} mm, failures {report.failures}")
print(
    f"  MJCF route max error {report.mjcf_max_position_error_mm:.2e} mm on "
    f"{report.mjcf_samples} poses, failures {report.mjcf_failures}"
)
print(
    f"  platform rotation max {report.max_platform_rotation_rad:.1e} rad; passed: {report.passed}"
)

# %%
# Where the deviations sit (on a log scale: all are at the solver's tolerance):
import matplotlib.pyplot as plt

fig, ax = plt.subplots(figsize=(6, 3))
ax.semilogy(np.arange(len(d_mm)), np.maximum(deviation_mm, 1e-16), "o", ms=3)
ax.axhline(report.tolerance_mm, color="tab:red", ls="--", label="verify tolerance")
ax.set_xlabel("reading sample")
ax.set_ylabel("max |P_chain - P_plane| [mm]")
ax.legend()
fig.tight_layout()

# %%
# Workspace error maps
# --------------------
# A real machine is not nominal. The default simulated truth of cpm is a reduced
# model with small axis misalignments (β′ of a fraction of a degree) identified on
# the prototype. Driving it with the nominal controller p = d + d̄0 (eq. 1), the
# position error :math:`\|p_{act} - p_{cmd}\|` over the stroke box is what a calibration
# removes.
# A ball bar cannot see a rigid motion of the whole workspace (and the reduced frame
# is not the base frame), so the map with ``align="rigid"`` is the part that matters
# for the shape of parts; ``align="none"`` keeps the offset between the frames.
from analysis.accuracy.workspace_map import map_slices_figure, position_error_map
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import D0_MM, STROKES_MM, default_truth, nominal_params

truth = ReducedModel(default_truth())
nominal = NominalModel(nominal_params())
raw = position_error_map(
    truth, nominal, spacing_mm=50.0, align="none", strokes_mm=STROKES_MM, d0_mm=D0_MM
)
rigid = position_error_map(
    truth, nominal, spacing_mm=50.0, align="rigid", strokes_mm=STROKES_MM, d0_mm=D0_MM
)
print(f"raw:   max {raw.max_um:8.1f} um, rms {raw.rms_um:8.1f} um")
print(f"rigid: max {rigid.max_um:8.1f} um, rms {rigid.rms_um:8.1f} um")
fig_maps = map_slices_figure([raw, rigid])

# %%
# After a calibration the controller is the fitted model; the map of the same truth
# driven by its own parameters is zero, and by a fit from measurements it is the
# residual error. Tutorial 2 fits one from a simulated ball-bar campaign.

# sphinx_gallery_start_ignore
# Run on its own (``python docs/tutorials/plot_1_validate_model.py``), the tutorial saves its
# figures as PNG files in a folder of the current directory and prints the folder;
# the documentation shows them instead.
import sys

if "sphinx_gallery" not in sys.modules:
    from analysis.circle_tests.plots import save_script_figures

    folder = save_script_figures(globals(), "cpm_tutorial_figures/plot_1_validate_model")
# sphinx_gallery_end_ignore
