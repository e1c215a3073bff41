"""C code generation of a parameter set's kinematics (`cpm codegen`).

CasADi's code generator (3.8.2, options ``with_header=True, with_mem=False``) turns
the project's CasADi models into one self-contained C file plus its header:

- ``cpm_fk`` d_mm[3] → p_mm[3] and ``cpm_ik`` p_mm[3] → d_mm[3], the parameters
  baked in as constants;
- ``cpm_fk_param`` / ``cpm_ik_param``, the same with the parameter vector as a
  second input (layout: :func:`param_names`);
- ``cpm_ballbar_residual`` (η[10], d_mm[3], q_nominal_mm[3], length_mm) → h_mm, with
  h = model bar length (eq. 15) − measured length, and ``cpm_ballbar_jacobian``
  → dh/dη [1 x 10]; d̄0 of the parameter set is baked in;
- with a `cpm_model.weight.loaded_kinematics.LoadedKinematics` (``cpm codegen --gravity``):
  ``cpm_fk_loaded`` (d_mm[3], payload_kg) → p_mm[3] and ``cpm_ik_loaded`` (p_mm[3],
  payload_kg) → d_mm[3], the kinematics with the tabulated gravity deflection applied
  (its B-spline tables baked in).

``with_mem`` is off on purpose: with it CasADi emits ``#include <casadi/mem.h>``,
and the sources must build with a plain ``cc -O2 *.c -lm``. The folder also gets an
example program and a README on the calling convention. Lengths are mm, angles
rad; positions are in the ``reduced`` frame for a reduced parameter set and in the
``base`` frame for a plane one.
"""

from __future__ import annotations

import os
import re
import string
import tempfile
from pathlib import Path
from types import MappingProxyType

import casadi as ca
import numpy as np

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import read_input_text, write_files
from cpm_model.kinematics.eta_slots import ETA_NAMES, ETA_UNITS
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.reduced_model import bar_length_expr

__all__ = [
    "CODEGEN_OPTIONS",
    "EXAMPLE_D_MM",
    "FUNCTION_NAMES",
    "GENERATED_FILES",
    "LOADED_FUNCTION_NAMES",
    "SOURCE_STEM",
    "codegen_functions",
    "eta_names",
    "generate_sources",
    "loaded_readme_section",
    "param_names",
    "param_vector",
    "source_label",
    "write_sources",
]

SOURCE_STEM = "cpm_kinematics"
"""Stem of the generated C file and header."""

GENERATED_FILES = ("README.md", f"{SOURCE_STEM}.c", f"{SOURCE_STEM}.h", "example.c")
"""Every file `cpm codegen` writes, in the order written."""

FUNCTION_NAMES = (
    "cpm_fk",
    "cpm_ik",
    "cpm_fk_param",
    "cpm_ik_param",
    "cpm_ballbar_residual",
    "cpm_ballbar_jacobian",
)
"""C entry points of the generated file (CasADi's calling convention)."""

LOADED_FUNCTION_NAMES = ("cpm_fk_loaded", "cpm_ik_loaded")
"""C entry points added with the gravity deflection (`generate_sources` ``loaded``)."""

CODEGEN_OPTIONS = MappingProxyType({"with_header": True, "with_mem": False})
"""casadi.CodeGenerator options (casadi 3.8.2): a header, no casadi/mem.h include."""

EXAMPLE_D_MM = (200.0, 200.0, 150.0)
"""Actuator readings of the example program: the middle of the stroke box [mm]."""


def param_names(params: PlaneParams | ReducedParams) -> tuple[str, ...]:
    """Names (with units) of the `params` input of cpm_fk_param / cpm_ik_param.

    reduced, 12: β′ = [γ1, γ2, θz, γ3, θx, θy] (eq. 14 order) [rad], d̄0 [mm],
    the per-axis reading scales k1..3 [1].
    plane, 18: rows u_12, u_22, u_32 (x, y, z each; normalised inside, so only
    their directions count: with γ and n the 12 plane parameters), γ1..3 [rad],
    n1..3 [mm], d̄0 [mm].
    Another family: its `ParameterFamily.vector_names`.
    """
    return family_of(params).vector_names


def param_vector(params: PlaneParams | ReducedParams) -> np.ndarray:
    """The `params` input of the ``*_param`` functions equal to `params` (see param_names)."""
    return family_of(params).to_vector(params)


def eta_names() -> tuple[str, ...]:
    """Names (with units) of η, the first input of the ball-bar functions."""
    return tuple(f"{name}_{unit}" for name, unit in zip(ETA_NAMES, ETA_UNITS, strict=True))


def codegen_functions(params: PlaneParams | ReducedParams) -> dict[str, ca.Function]:
    """The casadi.Functions that are generated, keyed by FUNCTION_NAMES (in that order)."""
    fam = family_of(params)
    model = fam.model(params)
    d = ca.SX.sym("d_mm", 3)
    p = ca.SX.sym("p_mm", 3)
    vec = ca.SX.sym("params", len(fam.vector_names))
    fk_param, ik_param = fam.vector_exprs(vec, d, p)

    eta = ca.SX.sym("eta", len(ETA_NAMES))
    ball = ca.SX.sym("q_nominal_mm", 3)
    length = ca.SX.sym("length_mm")
    k = fam.reading_scale(params)
    scale = ca.DM(k) if np.any(k != 1.0) else None
    residual = bar_length_expr(eta, ca.DM(params.d0_mm), ball, d, scale) - length
    jacobian = ca.densify(ca.jacobian(residual, eta))
    bar_in = [eta, d, ball, length]
    bar_names = ["eta", "d_mm", "q_nominal_mm", "length_mm"]
    return {
        "cpm_fk": ca.Function("cpm_fk", [d], [model.forward_fun()(d)], ["d_mm"], ["p_mm"]),
        "cpm_ik": ca.Function("cpm_ik", [p], [model.inverse_fun()(p)], ["p_mm"], ["d_mm"]),
        "cpm_fk_param": ca.Function(
            "cpm_fk_param", [d, vec], [fk_param], ["d_mm", "params"], ["p_mm"]
        ),
        "cpm_ik_param": ca.Function(
            "cpm_ik_param", [p, vec], [ik_param], ["p_mm", "params"], ["d_mm"]
        ),
        "cpm_ballbar_residual": ca.Function(
            "cpm_ballbar_residual", bar_in, [residual], bar_names, ["h_mm"]
        ),
        "cpm_ballbar_jacobian": ca.Function(
            "cpm_ballbar_jacobian", bar_in, [jacobian], bar_names, ["dh_deta"]
        ),
    }


def _casadi_sources(functions: dict[str, ca.Function]) -> dict[str, str]:
    """{SOURCE_STEM.c, SOURCE_STEM.h} → text, from casadi.CodeGenerator."""
    generator = ca.CodeGenerator(f"{SOURCE_STEM}.c", dict(CODEGEN_OPTIONS))
    for function in functions.values():
        generator.add(function)
    with tempfile.TemporaryDirectory(prefix="cpm_codegen_") as tmp:
        generator.generate(tmp + os.sep)
        return {
            name: read_input_text(Path(tmp) / name, "generated C text")
            for name in (f"{SOURCE_STEM}.c", f"{SOURCE_STEM}.h")
        }


def _c_array(values) -> str:
    """Shortest round-trip decimal form of each value (exact as a C double literal)."""
    return ", ".join(repr(float(v)) for v in values)


_FRAME_NOTES = MappingProxyType(
    {
        "reduced": "of eq. 14: u12 on X′, u22 in the X′Y′ plane, the plane offsets removed",
        "base": "the nominal machine frame",
    }
)
"""The README's note on each frame of `cpm_model.kinematics.families.FRAMES`."""


_EXAMPLE_C = string.Template(
    r"""/* Example: forward and inverse kinematics with the generated cpm functions.
 * Generated by `cpm codegen` from $source ($model model; positions in the
 * $frame frame; mm). Build and run in this folder: cc -O2 *.c -lm && ./a.out
 */
#include <stdio.h>
#include <stdlib.h>

#include "$stem.h"

typedef int (*cpm_eval_t)(const casadi_real** arg, casadi_real** res, casadi_int* iw,
                          casadi_real* w, int mem);
typedef int (*cpm_work_t)(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw,
                          casadi_int* sz_w);

/* Evaluate a generated function: inputs in[0..n_in), outputs out[0..n_out).
 * The work vectors are sized by the function's _work(); arg and res must hold
 * sz_arg and sz_res pointers (at least n_in and n_out). Returns 0 on success. */
static int eval(cpm_eval_t f, cpm_work_t work, const casadi_real** in, int n_in,
                casadi_real** out, int n_out) {
  casadi_int sz_arg, sz_res, sz_iw, sz_w;
  const casadi_real** arg;
  casadi_real** res;
  casadi_int* iw;
  casadi_real* w;
  int i, flag;
  if (work(&sz_arg, &sz_res, &sz_iw, &sz_w)) return 1;
  arg = malloc(sizeof(*arg) * (size_t)(sz_arg > n_in ? sz_arg : n_in));
  res = malloc(sizeof(*res) * (size_t)(sz_res > n_out ? sz_res : n_out));
  iw = malloc(sizeof(*iw) * (size_t)(sz_iw > 0 ? sz_iw : 1));
  w = malloc(sizeof(*w) * (size_t)(sz_w > 0 ? sz_w : 1));
  flag = !arg || !res || !iw || !w;
  if (!flag) {
    for (i = 0; i < n_in; ++i) arg[i] = in[i];
    for (i = 0; i < n_out; ++i) res[i] = out[i];
    flag = f(arg, res, iw, w, 0);
  }
  free(arg);
  free(res);
  free(iw);
  free(w);
  return flag;
}

int main(void) {
  /* This parameter set as the `params` input of cpm_fk_param (see README.md). */
  static const casadi_real params[$n_params] = {$params};
  const casadi_real d_mm[3] = {$d_mm};
  casadi_real p_mm[3], d_back_mm[3], p_param_mm[3];
  const casadi_real* fk_in[1];
  const casadi_real* ik_in[1];
  const casadi_real* fk_param_in[2];
  casadi_real* fk_out[1];
  casadi_real* ik_out[1];
  casadi_real* fk_param_out[1];
  fk_in[0] = d_mm;
  fk_out[0] = p_mm;
  ik_in[0] = p_mm;
  ik_out[0] = d_back_mm;
  fk_param_in[0] = d_mm;
  fk_param_in[1] = params;
  fk_param_out[0] = p_param_mm;
  if (eval(cpm_fk, cpm_fk_work, fk_in, 1, fk_out, 1)) return 1;
  if (eval(cpm_ik, cpm_ik_work, ik_in, 1, ik_out, 1)) return 1;
  if (eval(cpm_fk_param, cpm_fk_param_work, fk_param_in, 2, fk_param_out, 1)) return 1;
  printf("cpm_fk       d_mm = %.9f %.9f %.9f -> p_mm = %.9f %.9f %.9f\n",
         d_mm[0], d_mm[1], d_mm[2], p_mm[0], p_mm[1], p_mm[2]);
  printf("cpm_ik       p_mm -> d_mm = %.9f %.9f %.9f\n", d_back_mm[0], d_back_mm[1],
         d_back_mm[2]);
  printf("cpm_fk_param d_mm -> p_mm = %.9f %.9f %.9f\n", p_param_mm[0], p_param_mm[1],
         p_param_mm[2]);
  return 0;
}
"""
)

_README = string.Template(
    r"""# Generated kinematics of the 3-PRRR CPM ($model model)

C code generated by `cpm codegen` (CasADi $casadi_version code generator) from
$source_md: forward and inverse kinematics with the parameters baked in, the same with
the parameters as an input, and the ball-bar residual with its Jacobian.
Self-contained: no CasADi headers or libraries are needed.

```sh
cc -O2 *.c -lm && ./a.out
```

builds `$stem.c` with the example program `example.c` and prints

```text
$example_output
```

To use the functions elsewhere, compile `$stem.c` with your code and include
`$stem.h`. Remove `example.c` (or leave it out of the build) if your program has
its own `main`.

## Units and frames

Lengths are millimetres, angles radians. `d_mm` are the actuator readings measured
from the nominal offsets d̄0 (d_i in [0, stroke_i]); `p_mm` is the platform point in
the **$frame** frame ($frame_note).

## Functions

| function | inputs | output |
|---|---|---|
$function_rows

- `cpm_fk`, `cpm_ik`: this parameter set baked in as constants.
- `cpm_fk_param`, `cpm_ik_param`: `params[$n_params]` as the second input (layout below).
- `cpm_ballbar_residual`: h_mm = ‖p(d; β′) − (q̄ + δq)‖ − δl − length_mm (eq. 15), the
  model bar length minus the measured one, for one pose; q̄ = `q_nominal_mm` is the
  nominal fixed-ball centre in the reduced frame; d̄0 = ($d0_mm) mm is baked in.
  η is the reduced-model vector of the ball-bar identification, whatever the model
  of this parameter set.
- `cpm_ballbar_jacobian`: dh/dη, a dense 1 x 10 row (mm/rad for the six angles,
  mm/mm for δq and δl), same inputs.

### `params` of cpm_fk_param / cpm_ik_param ($n_params numbers)

$param_note

| index | name | this parameter set |
|---|---|---|
$param_rows

The same vector as a C initializer (used by `example.c`):

```c
static const casadi_real params[$n_params] = {$params};
```

### `eta` of the ball-bar functions (10 numbers)

| index | name |
|---|---|
$eta_rows

## Calling convention (CasADi's)

Every function `name` has the signature

```c
int name(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
```

`casadi_real` is `double` and `casadi_int` is `long long int` unless you define them
before including the header. `arg[i]` points to input i and `res[i]` to output i,
each a dense array of the size listed above (a NULL output is skipped; a NULL input
reads as zeros). Work arrays: `name_work(&sz_arg, &sz_res, &sz_iw, &sz_w)` returns the
number of `arg` and `res` pointers and of `iw` and `w` entries to allocate (the
header also defines them as `name_SZ_ARG`, `name_SZ_RES`, `name_SZ_IW`, `name_SZ_W`
for static allocation); `arg` and `res` must hold at least `sz_arg` and `sz_res`
pointers. `mem` is 0 (or the value of `name_checkout()`, returned with
`name_release(mem)`): these functions keep no state between calls, so they are
reentrant as long as each thread has its own work arrays. The return value is 0 on
success. `name_n_in`, `name_n_out`, `name_name_in`, `name_name_out`,
`name_sparsity_in` and `name_sparsity_out` describe the inputs and outputs at run time.
"""
)


def _function_rows(functions: dict[str, ca.Function]) -> str:
    def sizes(f: ca.Function, io: str, i: int) -> str:
        name = getattr(f, f"name_{io}")(i)
        rows, cols = getattr(f, f"size1_{io}")(i), getattr(f, f"size2_{io}")(i)
        if cols == 1:
            return f"`{name}[{rows}]`" if rows > 1 else f"`{name}`"
        return f"`{name}[{rows} x {cols}]`"

    lines = []
    for name, f in functions.items():
        ins = ", ".join(sizes(f, "in", i) for i in range(f.n_in()))
        outs = ", ".join(sizes(f, "out", i) for i in range(f.n_out()))
        lines.append(f"| `{name}` | {ins} | {outs} |")
    return "\n".join(lines)


def _example_output(functions: dict[str, ca.Function], params) -> str:
    """What example.c prints, computed with the same CasADi functions in Python."""
    d = np.array(EXAMPLE_D_MM)
    p = np.array(functions["cpm_fk"](d)).ravel()
    d_back = np.array(functions["cpm_ik"](p)).ravel()
    p_param = np.array(functions["cpm_fk_param"](d, param_vector(params))).ravel()

    def fmt(v) -> str:
        return " ".join(f"{x:.9f}" for x in v)

    return "\n".join(
        [
            f"cpm_fk       d_mm = {fmt(d)} -> p_mm = {fmt(p)}",
            f"cpm_ik       p_mm -> d_mm = {fmt(d_back)}",
            f"cpm_fk_param d_mm -> p_mm = {fmt(p_param)}",
        ]
    )


_LABEL_UNSAFE = re.compile(r"[^A-Za-z0-9 ._,+=@%:/()\[\]-]")
_LABEL_CHARS = 120


def source_label(source: str | None) -> str | None:
    """`source` (a user string: a file name) made safe for every generated text.

    Characters outside letters, digits, space and ``._,+=@%:/()[]-`` become ``_``, so
    the label can end no C comment (``*/``), C string, comp description (``\"\"\"``),
    Markdown code span or line; cut to 120 characters. None stays None.
    """
    if source is None:
        return None
    text = _LABEL_UNSAFE.sub("_", str(source)[: 4 * _LABEL_CHARS])
    return text if len(text) <= _LABEL_CHARS else text[: _LABEL_CHARS - 3] + "..."


def generate_sources(
    params: PlaneParams | ReducedParams, source: str | None = None, loaded=None
) -> dict[str, str]:
    """All generated files, name → text (GENERATED_FILES order).

    loaded: a `LoadedKinematics` of `params`: adds LOADED_FUNCTION_NAMES and their
    README section.

    `source` names the input (a parameter file name) in the README and example.c;
    it is written as `source_label` of it (no user character can end a comment or
    a code span).
    """
    source = source_label(source)
    functions = codegen_functions(params)
    if loaded is not None:
        if loaded.params is not params:
            raise InputError("loaded: expected the LoadedKinematics of these parameters")
        functions["cpm_fk_loaded"] = loaded.forward_fun
        functions["cpm_ik_loaded"] = loaded.inverse_fun
    fam = family_of(params)
    model, frame = fam.name, fam.frame
    vector = fam.to_vector(params)
    names = fam.vector_names
    sources = _casadi_sources(functions)
    common = {
        "model": model,
        "frame": frame,
        "source": source or "a parameter set",
        "stem": SOURCE_STEM,
        "n_params": str(len(names)),
        "params": _c_array(vector),
    }
    readme = _README.substitute(
        common,
        casadi_version=ca.__version__,
        source_md=f"`{source}`" if source else "a parameter set",
        example_output=_example_output(functions, params),
        frame_note=_FRAME_NOTES[frame],
        function_rows=_function_rows(functions),
        d0_mm=_c_array(params.d0_mm),
        param_note=fam.vector_doc,
        param_rows="\n".join(
            f"| {i} | `{name}` | {float(value)!r} |"
            for i, (name, value) in enumerate(zip(names, vector, strict=True))
        ),
        eta_rows="\n".join(f"| {i} | `{name}` |" for i, name in enumerate(eta_names())),
    )
    if loaded is not None:
        readme += loaded_readme_section(loaded)
    example = _EXAMPLE_C.substitute(common, d_mm=_c_array(EXAMPLE_D_MM))
    return {
        "README.md": readme,
        f"{SOURCE_STEM}.c": sources[f"{SOURCE_STEM}.c"],
        f"{SOURCE_STEM}.h": sources[f"{SOURCE_STEM}.h"],
        "example.c": example,
    }


def loaded_readme_section(loaded) -> str:
    """The README section on the gravity-compensated functions of `loaded`."""
    table = loaded.table
    mass = loaded.max_payload_kg
    if loaded.frame == "reduced":
        frame = (
            f"δ is a base-frame deflection added unrotated in the reduced frame (a rotation "
            f"of the base frame by about θ): an error <= |θ| · |δ| = "
            f"{loaded.frame_error_um(table.reference_kg):.2f} µm at {table.reference_kg:g} kg"
        )
    else:
        frame = "δ is a base-frame deflection, the frame of this plane parameter set"
    return f"""
## Gravity compensation (`cpm codegen --gravity`)

| function | inputs | output |
|---|---|---|
| `cpm_fk_loaded` | `d_mm[3]`, `payload_kg` | `p_mm[3]` |
| `cpm_ik_loaded` | `p_mm[3]`, `payload_kg` | `d_mm[3]` |

- `cpm_fk_loaded`: p = fk(d) + δ(d, m), δ the platform's deflection under the weight of
  the moving bodies (always) and of `payload_kg` = m kg of payload at
  ({", ".join(f"{v:g}" for v in table.payload_com_mm)}) mm in the platform frame:
  δ(d, m) = bodies(d) + m · per_kg(d), tables of the machine's full compliant
  equilibrium on {"x".join(str(n) for n in table.shape)} readings over the stroke box
  (cubic B-spline; readings outside the stroke box use its edge values).
- `cpm_ik_loaded`: the readings d with `cpm_fk_loaded(d, m)` = p: {loaded.ik_steps}
  fixed-point steps d ← ik(p − δ(d, m)) from d = ik(p); contraction
  {loaded.contraction:.2g} a step, chosen for 1e-9 mm up to m = {mass:g} kg.
- {frame}.
- Assumptions: {_LABEL_UNSAFE.sub("_", table.assumptions)}.
"""


def write_sources(
    params: PlaneParams | ReducedParams,
    out_dir,
    force: bool = False,
    source: str | None = None,
    loaded=None,
) -> list[Path]:
    """Generate into `out_dir` (created if missing); returns the written paths.

    All or nothing (`cpm_model.core.guarded_files.write_files`): existing files are refused
    unless `force`, before anything is written. loaded: as `generate_sources`.
    """
    texts = generate_sources(params, source=source, loaded=loaded)
    return write_files(out_dir, texts, force=force)
