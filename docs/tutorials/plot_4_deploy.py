"""
Deploy
======

Ship a calibrated model to a controller: generate its kinematics as plain C with
CasADi's code generator, compile and test that C against the Python models, and
generate the LinuxCNC 2.9 kinematics component.

Units and frames of the generated code: lengths in millimetres, angles in radians.
The joint values are the actuator readings d_i measured from the nominal offsets
d̄0_i (the project's convention); positions are in the frame of the parameter set,
``reduced`` for a ball-bar calibration (a reduced parameter set) and ``base`` for a
plane one.
"""

# %%
# The parameter set
# -----------------
# A calibration result is a parameter file (``FIT.json``); here the default
# simulated truth stands in for one. ``load_params`` would read a file.
import numpy as np

from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import STROKES_MM, default_truth

params = default_truth()
model = ReducedModel(params)
print("beta' [deg]:", np.round(np.degrees(params.beta_rad), 4), "d0 [mm]:", params.d0_mm)

# %%
# C code
# ------
# ``write_sources`` writes ``cpm_kinematics.c`` and ``.h`` (forward and inverse
# kinematics with the parameters baked in, the same with the parameters as an input,
# and the ball-bar residual and Jacobian), an example program and a README with the
# calling convention; it is ``cpm codegen --params FIT.json --out DIR``. Every
# function has CasADi's interface: ``f(arg, res, iw, w, mem)`` with work vectors
# sized by ``f_work``.
import tempfile
from pathlib import Path

from analysis.deployment.c_code import FUNCTION_NAMES, write_sources

work = Path(tempfile.mkdtemp(prefix="cpm-deploy-"))
written = write_sources(params, work / "c", source="default truth")
print("files:", ", ".join(p.name for p in written))
print("functions:", ", ".join(FUNCTION_NAMES))
readme = (work / "c" / "README.md").read_text(encoding="utf-8")
units = readme.split("## Units and frames", 1)[1].split("\n## ", 1)[0]
print("Units and frames (from the generated README):" + units)

# %%
# Test it
# -------
# The sources build with the system C compiler and nothing else
# (``cc -O2 *.c -lm``). A small driver reads readings on standard input and prints
# ``cpm_fk`` of each; the C results are compared with the numpy model on random
# readings over the stroke box. This is how ``tests/analysis/test_codegen.py`` tests
# every generated function (to 1e-12 mm).
import shutil
import subprocess

DRIVER_C = r"""
#include <stdio.h>
#include "cpm_kinematics.h"
int main(void) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  double d[3], p[3];
  const casadi_real* arg[8];
  casadi_real* res[8];
  casadi_int iw[64];
  casadi_real w[256];
  if (cpm_fk_work(&sz_arg, &sz_res, &sz_iw, &sz_w) || sz_arg > 8 || sz_res > 8 ||
      sz_iw > 64 || sz_w > 256) return 2;
  while (scanf("%lf %lf %lf", &d[0], &d[1], &d[2]) == 3) {
    arg[0] = d;
    res[0] = p;
    if (cpm_fk(arg, res, iw, w, 0)) return 1;
    printf("%.17g %.17g %.17g\n", p[0], p[1], p[2]);
  }
  return 0;
}
"""

rng = np.random.default_rng(0)
d_mm = rng.uniform(0.0, STROKES_MM, size=(200, 3))
compiler = shutil.which("cc")
if compiler is None:
    print("no C compiler on this machine (shutil.which('cc') is None): the C test is not run")
else:
    (work / "c" / "driver.c").write_text(DRIVER_C, encoding="utf-8")
    exe = work / "c" / "driver"
    subprocess.run(
        [compiler, "-O2", "cpm_kinematics.c", "driver.c", "-lm", "-o", str(exe)],
        cwd=work / "c",
        check=True,
    )
    stdin = "\n".join(" ".join(repr(float(v)) for v in row) for row in d_mm)
    done = subprocess.run([str(exe)], input=stdin, capture_output=True, text=True, check=True)
    p_c_mm = np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])
    error_mm = np.abs(p_c_mm - model.forward(d_mm)).max(axis=1)
    print(f"C vs numpy over {len(d_mm)} readings: max |difference| {error_mm.max():.2e} mm")

    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.semilogy(np.maximum(error_mm, 1e-17), ".")
    ax.set_xlabel("reading sample")
    ax.set_ylabel("max |p_C - p_numpy| [mm]")
    ax.set_title("generated cpm_fk against ReducedModel.forward")
    fig.tight_layout()

# %%
# The LinuxCNC component
# ----------------------
# ``write_linuxcnc_component`` writes ``cpmkins.comp`` for ``halcompile`` (the same
# CasADi expressions inlined into LinuxCNC's ``kinematicsForward`` and
# ``kinematicsInverse``), a README, and a headless sim configuration whose joint
# limits are the strokes; it is ``cpm codegen --target linuxcnc``. A non-finite or
# singular input makes the component return an error, never NaN joints.
from analysis.deployment.linuxcnc import write_linuxcnc_component

component = write_linuxcnc_component(params, work / "kins", strokes_mm=STROKES_MM)
print("files:", ", ".join(p.name for p in component))
ini = (work / "kins" / "cpmkins_sim.ini").read_text(encoding="utf-8")
print(
    "\n".join(
        line for line in ini.splitlines() if line.startswith(("[KINS]", "KINEMATICS", "JOINTS"))
    )
)

# %%
# To run it: install LinuxCNC 2.9 (``sudo .ci/install-linuxcnc``), then
# ``sudo halcompile --install cpmkins.comp`` in the folder and start the sim as an
# ordinary user (``rtapi_app`` refuses root): ``su cnc -c 'linuxcnc cpmkins_sim.ini'``.
# ``python -m pytest -m linuxcnc`` builds the component, starts LinuxCNC headless,
# homes, drives a grid and the 150 mm circle in MDI and compares the joint and world
# positions with cpm's kinematics (to 1e-6 mm).
shutil.rmtree(work)

# sphinx_gallery_start_ignore
# Run on its own (``python docs/tutorials/plot_4_deploy.py``), the tutorial saves its
# figures as PNG files in a folder of the current directory and prints the folder;
# the documentation shows them instead.
import sys

if "sphinx_gallery" not in sys.modules:
    from analysis.circle_tests.plots import save_script_figures

    folder = save_script_figures(globals(), "cpm_tutorial_figures/plot_4_deploy")
# sphinx_gallery_end_ignore
