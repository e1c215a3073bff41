"""A LinuxCNC 2.9 kinematics component of a parameter set (`cpm codegen --target linuxcnc`).

The component is one ``.comp`` file for ``halcompile``: the CasADi C of the
same expressions as ``cpm_fk`` / ``cpm_ik`` of :mod:`analysis.deployment.c_code` (the
parameters baked in as constants) is inlined into its C section, and the
kinematics entry points of LinuxCNC 2.9 wrap it:

- ``kinematicsForward``: joints (d_1, d_2, d_3) [mm] → world X, Y, Z [mm];
- ``kinematicsInverse``: world X, Y, Z [mm] → joints [mm];
- ``kinematicsType``: ``KINEMATICS_BOTH``; not switchable (``KINS_NOT_SWITCHABLE``).

Joint i is the actuator reading d_i measured from the nominal offset d̄0_i (the
project's convention), the world frame is the frame of the parameter set
(``reduced`` for a reduced set, ``base`` for a plane one). Both models are linear
in d, so no configuration is singular (the parameter checks exclude coplanar
normals and |γ| ≥ 90°): a call fails (returns -1, outputs untouched) only when
an input or a result is not finite. Stroke limits are LinuxCNC's joint limits
(``[JOINT_n]MIN_LIMIT/MAX_LIMIT``): the component computes readings outside the
stroke like any other, and LinuxCNC refuses the moves that would reach them.

With a `cpm_model.weight.loaded_kinematics.LoadedKinematics` (``cpm codegen --target linuxcnc
--gravity``) both entry points are its ``cpm_fk_loaded`` / ``cpm_ik_loaded`` instead,
and the HAL input pin ``payload-kg`` (float, default 0) is their payload mass [kg]:
the bodies' weight is always compensated, the payload's as the pin says; a pin value
that is not finite, negative or above the map's design payload makes the calls fail.

Beside the component the folder gets a README (units, frames, homing, the INI
``[KINS]`` lines), a sample headless sim configuration (INI + HAL) and the campaign's
HAL logging configuration (`analysis.deployment.linuxcnc_log`).
"""

from __future__ import annotations

import os
import re
import string
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

from analysis.deployment.c_code import codegen_functions, source_label
from analysis.deployment.linuxcnc_log import LOG_FILES, log_files
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import read_input_text, write_files
from cpm_model.core.validation import frozen_vector
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.param_files import model_of

__all__ = [
    "COMPONENT_NAME",
    "SIM_HOME_FRACTION",
    "component_files",
    "generate_component",
    "sim_limits_mm",
    "write_linuxcnc_component",
]

COMPONENT_NAME = "cpmkins"
"""Default component (and module) name: ``[KINS]KINEMATICS = cpmkins``."""

SIM_HOME_FRACTION = 0.5
"""Home of the sample configuration: this fraction of each stroke (mid-stroke)."""

_NAME_RE = re.compile(r"^[a-z][a-z0-9_]{0,30}$")
_AXES = "XYZ"


def component_files(name: str = COMPONENT_NAME) -> tuple[str, ...]:
    """File names written for component `name`, in the order written."""
    return (f"{name}.comp", "README.md", f"{name}_sim.ini", f"{name}_sim.hal", *LOG_FILES)


def _check_name(name: str) -> str:
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise InputError(
            f"component name: expected lower-case letters, digits and '_' starting with a "
            f"letter (at most 31), got {name!r}"
        )
    return name


def sim_limits_mm(params, strokes_mm) -> tuple[np.ndarray, np.ndarray]:
    """World-axis limits (lower, upper) [mm] of the sample configuration.

    The bounding box, in the parameter set's frame, of the forward image of the
    stroke box [0, Δd]; LinuxCNC's joint limits then cut it down to the stroke.
    """
    strokes = frozen_vector(strokes_mm, 3, "strokes_mm")
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]) * strokes
    world = model_of(params).forward(corners)
    return world.min(axis=0), world.max(axis=0)


def _casadi_source(
    params, name: str, loaded=None
) -> tuple[str, dict[str, tuple[int, int, int, int]]]:
    """C text of {name}_fk / {name}_ik (the cpm_fk / cpm_ik expressions, or with
    `loaded` cpm_fk_loaded / cpm_ik_loaded: a second input, payload_kg) and work sizes."""
    if loaded is not None:
        x, mass = ca.MX.sym("x_mm", 3), ca.MX.sym("payload_kg")
        fk, ik = loaded.forward_fun, loaded.inverse_fun
        functions = {
            f"{name}_fk": ca.Function(f"{name}_fk", [x, mass], [fk(x, mass)]),
            f"{name}_ik": ca.Function(f"{name}_ik", [x, mass], [ik(x, mass)]),
        }
        return _generated(functions, name)
    base = codegen_functions(params)
    d = ca.SX.sym("d_mm", 3)
    p = ca.SX.sym("p_mm", 3)
    functions = {
        f"{name}_fk": ca.Function(f"{name}_fk", [d], [base["cpm_fk"](d)], ["d_mm"], ["p_mm"]),
        f"{name}_ik": ca.Function(f"{name}_ik", [p], [base["cpm_ik"](p)], ["p_mm"], ["d_mm"]),
    }
    return _generated(functions, name)


def _generated(functions: dict, name: str) -> tuple[str, dict[str, tuple[int, int, int, int]]]:
    generator = ca.CodeGenerator(f"{name}_casadi.c", {"with_header": False, "with_mem": False})
    for function in functions.values():
        generator.add(function)
    with tempfile.TemporaryDirectory(prefix="cpm_linuxcnc_") as tmp:
        generator.generate(tmp + os.sep)
        text = read_input_text(Path(tmp) / f"{name}_casadi.c", "generated C text")
    sizes = {
        key: (f.sz_arg(), f.sz_res(), max(f.sz_iw(), 1), max(f.sz_w(), 1))
        for key, f in functions.items()
    }
    return text, sizes


_COMP = string.Template(
    r"""component $name "Calibrated kinematics of the 3-PRRR CPM ($model model), generated by cpm";

description
$tq
Kinematics module generated by `cpm codegen --target linuxcnc` from $source
(CasADi $casadi_version). Joints 0, 1, 2 are the actuator readings d1, d2, d3 [mm],
measured from the nominal offsets d0 = ($d0_mm) mm; world X, Y, Z [mm] are in the
$frame frame of the parameter set. kinematicsForward and kinematicsInverse return
-1 (outputs untouched) when an input or a result is not finite; the model is linear
in the joints, so there is no singular configuration. Joint travel is limited by
LinuxCNC's [JOINT_n]MIN_LIMIT/MAX_LIMIT, not by this module.

[KINS]KINEMATICS = $name, [KINS]JOINTS = 3, [TRAJ]COORDINATES = XYZ.
$tq;
pin out u32 forward_errors "kinematicsForward calls refused (a non-finite joint or result)";
pin out u32 inverse_errors "kinematicsInverse calls refused (a non-finite pose or result)";
${payload_pin}option singleton yes;
option extra_setup yes;
option period no;
license "GPL";
author "generated by cpm";
;;

#include "kinematics.h"
#include "rtapi_math.h"

/* ---- CasADi-generated code (the expressions of cpm_fk / cpm_ik) ---------------- */
$casadi
/* ---- end of CasADi-generated code ------------------------------------------------ */

static struct __comp_state *${name}_inst; /* set once at load, for the error pins */

EXTRA_SETUP() {
    (void)prefix;
    (void)extra_arg;
    ${name}_inst = __comp_inst;
    return 0;
}

/* Work arrays sized for the generated functions (no allocation in the servo thread). */
static int ${name}_eval(int inverse, const double in[3], double out[3]) {
    const casadi_real *arg[$sz_arg];
    casadi_real *res[$sz_res];
    casadi_int iw[$sz_iw];
    casadi_real w[$sz_w];
    arg[0] = in;
    res[0] = out;${payload_arg}
    return inverse ? ${name}_ik(arg, res, iw, w, 0) : ${name}_fk(arg, res, iw, w, 0);
}

static int ${name}_finite3(const double v[3]) {
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

KINS_NOT_SWITCHABLE
EXPORT_SYMBOL(kinematicsType);
EXPORT_SYMBOL(kinematicsForward);
EXPORT_SYMBOL(kinematicsInverse);

KINEMATICS_TYPE kinematicsType(void) {
    return KINEMATICS_BOTH;
}

/* joints[0..2] = d [mm] -> pos->tran = p [mm] ($frame frame); -1 if not finite. */
int kinematicsForward(const double *joints, EmcPose *pos,
                      const KINEMATICS_FORWARD_FLAGS *fflags,
                      KINEMATICS_INVERSE_FLAGS *iflags) {
    double d[3], p[3];
    (void)fflags;
    (void)iflags;
    d[0] = joints[0];
    d[1] = joints[1];
    d[2] = joints[2];
    if (!${name}_finite3(d) || ${name}_eval(0, d, p) || !${name}_finite3(p)) {
        struct __comp_state *__comp_inst = ${name}_inst;
        if (__comp_inst) forward_errors++;
        return -1;
    }
    pos->tran.x = p[0];
    pos->tran.y = p[1];
    pos->tran.z = p[2];
    pos->a = pos->b = pos->c = 0.0;
    pos->u = pos->v = pos->w = 0.0;
    return 0;
}

/* pos->tran = p [mm] ($frame frame) -> joints[0..2] = d [mm]; -1 if not finite. */
int kinematicsInverse(const EmcPose *pos, double *joints,
                      const KINEMATICS_INVERSE_FLAGS *iflags,
                      KINEMATICS_FORWARD_FLAGS *fflags) {
    double p[3], d[3];
    (void)iflags;
    (void)fflags;
    p[0] = pos->tran.x;
    p[1] = pos->tran.y;
    p[2] = pos->tran.z;
    if (!${name}_finite3(p) || ${name}_eval(1, p, d) || !${name}_finite3(d)) {
        struct __comp_state *__comp_inst = ${name}_inst;
        if (__comp_inst) inverse_errors++;
        return -1;
    }
    joints[0] = d[0];
    joints[1] = d[1];
    joints[2] = d[2];
    return 0;
}
"""
)


def _payload_parts(name: str, loaded) -> dict[str, str]:
    """Template parts of the payload-kg pin (empty without `loaded`)."""
    if loaded is None:
        return {"payload_pin": "", "payload_arg": ""}
    pin = (
        'pin in float payload_kg "payload mass [kg] of the gravity compensation (0: none; the '
        f"bodies' weight is always compensated; refused when not finite, < 0 or > "
        f'{loaded.max_payload_kg:g})";\n'
    )
    arg = f"""
    struct __comp_state *__comp_inst = {name}_inst; /* the payload-kg pin, 0 before load */
    double payload = __comp_inst ? payload_kg : 0.0;
    if (!isfinite(payload) || payload < 0.0 || payload > {loaded.max_payload_kg!r}) return 1;
    arg[1] = &payload;"""
    return {"payload_pin": pin, "payload_arg": arg}


def _payload_readme(name: str, loaded) -> str:
    from analysis.deployment.c_code import loaded_readme_section

    return f"""
## Gravity compensation: the `{name}.payload-kg` pin

Generated with `--gravity`: `kinematicsForward` and `kinematicsInverse` are
`cpm_fk_loaded` / `cpm_ik_loaded` of `cpm codegen --gravity`, with the HAL input pin
`{name}.payload-kg` (float, default 0) as their payload mass [kg]. Set it before
homing and whenever the tool changes, e.g. `halcmd setp {name}.payload-kg 3.0` or
`net tool-mass some.signal => {name}.payload-kg`. The weight of the machine's own
moving bodies is compensated at every value. A value that is not finite, below 0 or
above {loaded.max_payload_kg:g} kg makes both calls fail (counted by the error pins).
{loaded_readme_section(loaded).split(chr(10), 2)[2]}"""


def _ini_number(value: float) -> str:
    return f"{float(value):.6f}"


def _sim_ini(name: str, params, strokes, home, margin_mm: float = 0.0) -> str:
    lower, upper = sim_limits_mm(params, strokes)
    lower, upper = lower - margin_mm, upper + margin_mm  # the loaded platform's reach
    lines = [
        "# Sample headless sim configuration for the generated kinematics module.",
        f"# Build and install the module first: halcompile --install {name}.comp",
        f"# Run (as an ordinary user): linuxcnc {name}_sim.ini; the linuxcncrsh server",
        "# listens on port 5007 (hello EMC x 1.0). For a GUI set DISPLAY = axis.",
        "[EMC]",
        "VERSION = 1.1",
        f"MACHINE = cpm-{name}",
        "[DISPLAY]",
        "DISPLAY = linuxcncrsh",
        "POSITION_FEEDBACK = ACTUAL",
        "[TASK]",
        "TASK = milltask",
        "CYCLE_TIME = 0.001",
        "[RS274NGC]",
        f"PARAMETER_FILE = {name}_sim.var",
        "[EMCMOT]",
        "EMCMOT = motmod",
        "COMM_TIMEOUT = 1.0",
        "SERVO_PERIOD = 1000000",
        "[EMCIO]",
        "EMCIO = io",
        "CYCLE_TIME = 0.100",
        "[HAL]",
        f"HALFILE = {name}_sim.hal",
        "[TRAJ]",
        "COORDINATES = XYZ",
        "LINEAR_UNITS = mm",
        "ANGULAR_UNITS = degree",
        "DEFAULT_LINEAR_VELOCITY = 100",
        "MAX_LINEAR_VELOCITY = 500",
        "DEFAULT_LINEAR_ACCELERATION = 5000",
        "MAX_LINEAR_ACCELERATION = 5000",
        "[KINS]",
        f"KINEMATICS = {name}",
        "JOINTS = 3",
    ]
    for i, axis in enumerate(_AXES):
        lines += [
            f"[AXIS_{axis}]",
            "MAX_VELOCITY = 500",
            "MAX_ACCELERATION = 5000",
            f"MIN_LIMIT = {_ini_number(np.floor(lower[i] * 1e6) / 1e6)}",
            f"MAX_LIMIT = {_ini_number(np.ceil(upper[i] * 1e6) / 1e6)}",
        ]
    for i in range(3):
        lines += [
            f"[JOINT_{i}]",
            "TYPE = LINEAR",
            f"# d{i + 1}: reading from the nominal offset d0_{i + 1}; the stroke is the limit",
            "MIN_LIMIT = 0.0",
            f"MAX_LIMIT = {_ini_number(strokes[i])}",
            "MAX_VELOCITY = 500",
            "MAX_ACCELERATION = 5000",
            "FERROR = 1.0",
            "MIN_FERROR = 0.1",
            "# sim homing: no switch, the joint is set to HOME_OFFSET where it stands",
            f"HOME = {_ini_number(home[i])}",
            f"HOME_OFFSET = {_ini_number(home[i])}",
            "HOME_SEARCH_VEL = 0.0",
            "HOME_LATCH_VEL = 0.0",
            "HOME_SEQUENCE = 0",
        ]
    return "\n".join(lines) + "\n"


_SIM_HAL = string.Template(
    """# Sample sim HAL file: the kinematics module, motion, and joints looped back
# (motor-pos-cmd -> motor-pos-fb), as in LinuxCNC's own sim configurations.
loadrt [KINS]KINEMATICS
loadrt [EMCMOT]EMCMOT servo_period_nsec=[EMCMOT]SERVO_PERIOD num_joints=[KINS]JOINTS
addf motion-command-handler servo-thread
addf motion-controller servo-thread
net j0-pos joint.0.motor-pos-cmd => joint.0.motor-pos-fb
net j1-pos joint.1.motor-pos-cmd => joint.1.motor-pos-fb
net j2-pos joint.2.motor-pos-cmd => joint.2.motor-pos-fb
net estop-loop iocontrol.0.user-enable-out => iocontrol.0.emc-enable-in
net tool-prep-loop iocontrol.0.tool-prepare => iocontrol.0.tool-prepared
net tool-change-loop iocontrol.0.tool-change => iocontrol.0.tool-changed
"""
)

_README = string.Template(
    r"""# LinuxCNC kinematics of the 3-PRRR CPM ($model model)

`$name.comp` is a LinuxCNC 2.9 kinematics module generated by
`cpm codegen --target linuxcnc` from $source_md. Its C section holds the
CasADi-generated code of the same expressions as `cpm_fk` / `cpm_ik` of
`cpm codegen` (CasADi $casadi_version), the parameters baked in as constants.

```sh
halcompile --install $name.comp       # as root; or --compile for $name.so here
linuxcnc ${name}_sim.ini              # as an ordinary user (rtapi_app refuses root)
```

## Units and frames

- Joints 0, 1, 2 are the actuator readings d1, d2, d3 in **mm**, measured from the
  nominal offsets d̄0 = ($d0_mm) mm, as in every cpm file (a reading of 0 is the
  start of the stroke). Strokes of this configuration: ($strokes_mm) mm.
- World X, Y, Z are in **mm** in the **$frame** frame ($frame_note).
  G-code machine coordinates are therefore $frame-frame coordinates; a work
  offset (G54, G92) moves the program origin as usual.

## Entry points

| function | does |
|---|---|
| `kinematicsForward` | joints d [mm] → world p [mm]: `${name}_fk` (= `cpm_fk`) |
| `kinematicsInverse` | world p [mm] → joints d [mm]: `${name}_ik` (= `cpm_ik`) |
| `kinematicsType` | `KINEMATICS_BOTH` |
| `kinematicsSwitchable`, `kinematicsSwitch` | not switchable (`KINS_NOT_SWITCHABLE`) |

Both calls return -1 and leave their outputs untouched when an input or a result is
not finite (NaN, ±inf, overflow); they never return NaN joints. LinuxCNC 2.9 then
refuses a planned move ("... fails kinematicsInverse") or, in motion, reports
"kinematicsInverse failed" and drops the machine out of the enabled state. The HAL
pins `$name.forward-errors` and `$name.inverse-errors` count the refused calls.

The model is linear in the joints (the planes of eq. 5 with constant normals), so
no configuration is singular; the parameter checks exclude coplanar normals and
|γ| ≥ 90°.

**Stroke limits.** The module computes readings outside the stroke like any
other (the linear model extends beyond it); the stroke is enforced by LinuxCNC's
joint limits `[JOINT_n]MIN_LIMIT = 0`, `MAX_LIMIT = stroke`: a move whose end
needs a reading beyond them is refused ("would exceed joint N's positive limit").
LinuxCNC compares with no tolerance, and the inverse of a point computed from a
reading exactly at a stroke end can land ~1e-13 mm outside it by rounding: such a
move may be refused. Program 1 µm inside the stroke, or set the joint limits that
much beyond it. The `[AXIS_*]` limits of the sample configuration are the bounding
box of the stroke box's image, so some world points inside them are still out of
stroke (LinuxCNC then names the joint).

## INI

```ini
[KINS]
KINEMATICS = $name
JOINTS = 3
[TRAJ]
COORDINATES = XYZ
LINEAR_UNITS = mm
```

## Homing

The world frame is the calibration's, so the joints must read d as defined
above: home each joint where its reading is known, with
`[JOINT_n]HOME_OFFSET` = the reading d_i (mm from the nominal offset) at the home
switch, and `HOME` = the reading to go to after homing. The kinematics is only
valid once all three joints are homed (world-mode moves need homed joints).
The sample configuration homes in place (`HOME_SEARCH_VEL = 0`): each joint is set
to `HOME_OFFSET` = $home_mm mm (mid-stroke) where it stands, which is the
world point ($home_world_mm) mm.

## Sample sim configuration

`${name}_sim.ini` and `${name}_sim.hal`: three looped-back joints, the module,
`DISPLAY = linuxcncrsh` (headless; telnet-style server on port 5007: `hello EMC x 1.0`,
`set enable EMCTOO`, `set estop off`, `set machine on`, `set home -1`,
`set mode mdi`, `set mdi G1 X.. Y.. Z..`; it prints positions with 6 decimals, the
`linuxcnc` Python module gives full doubles). linuxcncrsh listens on every network
interface with its default passwords: use it on a simulator or a closed network.
Set `DISPLAY = axis` for a GUI.

## Campaign log

`campaign_log.hal` and `campaign_log.py` record what the controller did while a
`cpm campaign program` runs: with LinuxCNC running, `halcmd -f campaign_log.hal`
(or `HALFILE = campaign_log.hal` after the first HALFILE of the INI), then
`python3 campaign_log.py log.csv` until the program has ended (Ctrl-C). While the
pose index `motion.analog-out-00` is above 0.5 the servo thread samples the time,
the pose index, `joint.0..2.pos-fb` and `motion.in-position`; `log.csv` is the
joint log of `cpm campaign merge --joints log.csv`.
"""
)


def generate_component(
    params: PlaneParams | ReducedParams,
    name: str = COMPONENT_NAME,
    *,
    strokes_mm,
    source: str | None = None,
    machine_record: dict | None = None,
    loaded=None,
) -> dict[str, str]:
    """All files of the component folder, name → text (component_files order).

    loaded: a `LoadedKinematics` of `params` (module docstring: the ``payload-kg`` pin).

    strokes_mm: Δd_i [mm], the joint limits of the sample configuration.
    machine_record: `MachineSpec.record()` of the machine, written into the campaign
    log (`analysis.deployment.linuxcnc_log`) so that `cpm campaign merge` checks it (None: not).
    `source` names the parameter file in the README and the component's description
    (as `analysis.deployment.c_code.source_label` of it: no user character can end the
    description string or add a declaration).
    """
    name = _check_name(name)
    source = source_label(source)
    fam = family_of(params)
    model, frame = fam.name, fam.frame
    strokes = frozen_vector(strokes_mm, 3, "strokes_mm")
    if np.any(strokes <= 0):
        raise InputError(f"strokes_mm: expected strokes > 0 mm, got {strokes}")
    casadi_text, sizes = _casadi_source(params, name, loaded)
    sz_arg, sz_res, sz_iw, sz_w = (max(a, b) for a, b in zip(*sizes.values(), strict=True))
    home = SIM_HOME_FRACTION * strokes
    if loaded is None:
        home_world, margin = model_of(params).forward(home), 0.0
    else:  # at payload-kg = 0; the world limits widened by the largest deflection
        home_world = loaded.forward(home, 0.0)[0]
        margin = loaded.table.max_deflection_mm(loaded.max_payload_kg)
    d0 = ", ".join(f"{v:g}" for v in params.d0_mm)
    if frame == "reduced":
        frame_note = "of the calibration: u12 on X, u22 in the XY plane, the plane offsets removed"
    else:
        frame_note = "the nominal machine frame of the parameter set"
    common = {
        "name": name,
        "model": model,
        "frame": frame,
        "casadi_version": ca.__version__,
        "d0_mm": d0,
    }
    comp = _COMP.substitute(
        common,
        source=source or "a parameter set",
        casadi=casadi_text.strip(),
        tq='"""',
        sz_arg=sz_arg,
        sz_res=sz_res,
        sz_iw=sz_iw,
        sz_w=sz_w,
        **_payload_parts(name, loaded),
    )
    readme = _README.substitute(
        common,
        source_md=f"`{source}`" if source else "a parameter set",
        frame_note=frame_note,
        strokes_mm=", ".join(f"{v:g}" for v in strokes),
        home_mm="(" + ", ".join(f"{v:g}" for v in home) + ")",
        home_world_mm=", ".join(f"{v:.3f}" for v in home_world),
    )
    if loaded is not None:
        readme += _payload_readme(name, loaded)
    ini = _sim_ini(name, params, strokes, home, margin)
    files = (comp, readme, ini, _SIM_HAL.substitute(common), *log_files(machine_record).values())
    return dict(zip(component_files(name), files, strict=True))


def write_linuxcnc_component(
    params: PlaneParams | ReducedParams,
    out_dir,
    name: str = COMPONENT_NAME,
    *,
    strokes_mm,
    force: bool = False,
    source: str | None = None,
    machine_record: dict | None = None,
    loaded=None,
) -> list[Path]:
    """Write the component folder into `out_dir` (created if missing); the written paths.
    loaded: as `generate_component`.

    All or nothing (`cpm_model.core.guarded_files.write_files`): existing files are refused
    unless `force`, before anything is written. machine_record: as `generate_component`.
    """
    texts = generate_component(
        params,
        name=name,
        strokes_mm=strokes_mm,
        source=source,
        machine_record=machine_record,
        loaded=loaded,
    )
    return write_files(out_dir, texts, force=force)
