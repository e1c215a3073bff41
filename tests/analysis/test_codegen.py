"""`cpm codegen`: the generated C, compiled with the system compiler, against the
numpy models (1e-12 mm over 100 poses of the stroke box), the ball-bar Jacobian
against central finite differences, the example program, and the CLI contract."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

import cpm_model.core.guarded_files as files
from analysis.deployment.c_code import (
    EXAMPLE_D_MM,
    FUNCTION_NAMES,
    GENERATED_FILES,
    SOURCE_STEM,
    codegen_functions,
    eta_names,
    param_names,
    param_vector,
    write_sources,
)
from cpm_cli.main import main
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, default_truth
from cpm_model.machines.param_files import params_to_dict, save_params
from tests.analysis.test_cli_models import BAD_PARAMETER_FILES
from tests.helpers import random_plane, random_readings, random_reduced
from tests.refusals import one_error_line

TOL_MM = 1e-12
POSES = 100

_DRIVER_C = r"""
/* Test driver: argv[1] names a generated function; stdin holds records of all its
 * inputs (dense, concatenated); each record's outputs are printed on one line. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "cpm_kinematics.h"

typedef struct {
  const char* name;
  int (*eval)(const casadi_real**, casadi_real**, casadi_int*, casadi_real*, int);
  int (*work)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);
  casadi_int (*n_in)(void);
  casadi_int (*n_out)(void);
  const casadi_int* (*sp_in)(casadi_int);
  const casadi_int* (*sp_out)(casadi_int);
} entry;

#define ENTRY(f) {#f, f, f##_work, f##_n_in, f##_n_out, f##_sparsity_in, f##_sparsity_out}
static const entry table[] = {
  ENTRY(cpm_fk), ENTRY(cpm_ik), ENTRY(cpm_fk_param), ENTRY(cpm_ik_param),
  ENTRY(cpm_ballbar_residual), ENTRY(cpm_ballbar_jacobian),
};

static casadi_int numel(const casadi_int* sp) { return sp[0] * sp[1]; }
static int dense(const casadi_int* sp) {
  return sp[2] == 1 || sp[2 + sp[1]] == numel(sp);
}

int main(int argc, char** argv) {
  const entry* e = 0;
  casadi_int sz_arg, sz_res, sz_iw, sz_w, i, k, n_in, n_out, total_in = 0;
  const casadi_real** arg;
  casadi_real **res, *w, *in, *out[16];
  casadi_int* iw;
  size_t j;
  for (j = 0; j < sizeof(table) / sizeof(table[0]); ++j)
    if (argc > 1 && strcmp(argv[1], table[j].name) == 0) e = &table[j];
  if (!e) return 2;
  n_in = e->n_in();
  n_out = e->n_out();
  e->work(&sz_arg, &sz_res, &sz_iw, &sz_w);
  arg = malloc(sizeof(*arg) * (size_t)(sz_arg + 1));
  res = malloc(sizeof(*res) * (size_t)(sz_res + 1));
  iw = malloc(sizeof(*iw) * (size_t)(sz_iw + 1));
  w = malloc(sizeof(*w) * (size_t)(sz_w + 1));
  for (i = 0; i < n_in; ++i) {
    if (!dense(e->sp_in(i))) return 3;
    total_in += numel(e->sp_in(i));
  }
  in = malloc(sizeof(*in) * (size_t)total_in);
  for (i = 0, k = 0; i < n_in; k += numel(e->sp_in(i)), ++i) arg[i] = in + k;
  for (i = 0; i < n_out; ++i) {
    if (!dense(e->sp_out(i))) return 3;
    out[i] = malloc(sizeof(casadi_real) * (size_t)numel(e->sp_out(i)));
    res[i] = out[i];
  }
  for (;;) {
    for (k = 0; k < total_in; ++k)
      if (scanf("%lf", &in[k]) != 1) return k == 0 ? 0 : 4;
    if (e->eval(arg, res, iw, w, 0)) return 5;
    for (i = 0; i < n_out; ++i)
      for (k = 0; k < numel(e->sp_out(i)); ++k)
        printf(k + i == 0 ? "%.17g" : " %.17g", out[i][k]);
    printf("\n");
  }
}
"""


@pytest.fixture(scope="module")
def cc() -> str:
    compiler = shutil.which("cc")
    if compiler is None:
        pytest.skip("no C compiler: shutil.which('cc') found nothing (install gcc or clang)")
    return compiler


def _params(kind: str, seed: int) -> PlaneParams | ReducedParams:
    rng = np.random.default_rng(seed)
    return random_reduced(rng) if kind == "reduced" else random_plane(rng)


def _model(params):
    return ReducedModel(params) if isinstance(params, ReducedParams) else PlaneModel(params)


class _Build:
    """A generated folder and the test driver compiled against it."""

    def __init__(self, params, out_dir: Path, driver: Path):
        self.params, self.out_dir, self.driver = params, out_dir, driver

    def run(self, name: str, *inputs) -> np.ndarray:
        """[n x outputs] of `name` over n records; inputs are [n x k] arrays, joined."""
        rows = np.hstack([np.atleast_2d(np.asarray(v, dtype=float)) for v in inputs])
        text = "\n".join(" ".join(repr(float(v)) for v in row) for row in rows) + "\n"
        done = subprocess.run(
            [str(self.driver), name], input=text, capture_output=True, text=True, timeout=30
        )
        assert done.returncode == 0, (name, done.returncode, done.stderr)
        return np.array([[float(x) for x in line.split()] for line in done.stdout.splitlines()])


@pytest.fixture(scope="module", params=["reduced", "plane"])
def build(request, cc, tmp_path_factory) -> _Build:
    params = _params(request.param, seed=20261212)
    root = tmp_path_factory.mktemp(f"codegen_{request.param}")
    out_dir = root / "generated"
    write_sources(params, out_dir, source=f"random {request.param}")
    (root / "driver.c").write_text(_DRIVER_C)
    driver = root / "driver"
    subprocess.run(
        [cc, "-O2", "-I", str(out_dir), str(out_dir / f"{SOURCE_STEM}.c"), "driver.c", "-lm"]
        + ["-o", str(driver)],
        cwd=root,
        check=True,
        capture_output=True,
        timeout=120,
    )
    return _Build(params, out_dir, driver)


def _readings(seed: int, n: int = POSES) -> np.ndarray:
    return random_readings(np.random.default_rng(seed), n)


def test_fk_and_ik_match_the_numpy_model(build):
    model = _model(build.params)
    d = _readings(1)
    p = build.run("cpm_fk", d)
    assert p.shape == (POSES, 3)
    assert np.max(np.abs(p - model.forward(d))) <= TOL_MM
    p_true = model.forward(d)
    assert np.max(np.abs(build.run("cpm_ik", p_true) - model.inverse(p_true))) <= TOL_MM
    assert np.max(np.abs(build.run("cpm_ik", p_true) - d)) <= TOL_MM


def test_param_variants_match_the_numpy_model_at_other_parameters(build):
    kind = "reduced" if isinstance(build.params, ReducedParams) else "plane"
    other = _params(kind, seed=7)
    vec = param_vector(other)
    assert not np.allclose(vec, param_vector(build.params))
    d = _readings(2)
    model = _model(other)
    vecs = np.tile(vec, (POSES, 1))
    p = build.run("cpm_fk_param", d, vecs)
    assert np.max(np.abs(p - model.forward(d))) <= TOL_MM
    p_true = model.forward(d)
    assert np.max(np.abs(build.run("cpm_ik_param", p_true, vecs) - model.inverse(p_true))) <= TOL_MM
    own = np.tile(param_vector(build.params), (POSES, 1))
    assert np.max(np.abs(build.run("cpm_fk_param", d, own) - build.run("cpm_fk", d))) <= TOL_MM


@pytest.mark.parametrize("build", ["plane"], indirect=True)
def test_plane_param_normals_count_by_direction_only(build):
    assert isinstance(build.params, PlaneParams)
    vec = param_vector(build.params).copy()
    scaled = vec.copy()
    scaled[0:9] *= np.repeat([2.5, 0.3, 7.0], 3)
    d = _readings(3, 20)
    a = build.run("cpm_fk_param", d, np.tile(vec, (20, 1)))
    b = build.run("cpm_fk_param", d, np.tile(scaled, (20, 1)))
    assert np.max(np.abs(a - b)) <= TOL_MM


def _eta(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    angles = rng.uniform(-1, 1, 6) * np.radians(0.5)
    return np.concatenate([angles, rng.uniform(-2, 2, 3), [rng.uniform(-0.1, 0.1)]])


def _numpy_residual(eta, d0_mm, d_mm, ball_mm, length_mm) -> np.ndarray:
    prm = ReducedParams.from_beta(eta[:6], d0_mm=d0_mm, dq_mm=eta[6:9], dl_mm=eta[9])
    return ReducedModel(prm).bar_length(d_mm, ball_mm) - length_mm


def _bar_inputs(seed: int, n: int):
    rng = np.random.default_rng(seed)
    d = _readings(seed, n)
    ball = np.asarray(BALL_CENTER_MM) + rng.uniform(-5, 5, (n, 3))
    length = rng.uniform(100, 150, n)
    return d, ball, length


def test_ballbar_residual_matches_the_numpy_model(build):
    eta = _eta(11)
    d, ball, length = _bar_inputs(4, POSES)
    h = build.run("cpm_ballbar_residual", np.tile(eta, (POSES, 1)), d, ball, length[:, None])
    expected = _numpy_residual(eta, build.params.d0_mm, d, ball, length)
    assert h.shape == (POSES, 1)
    assert np.max(np.abs(h[:, 0] - expected)) <= TOL_MM


def test_ballbar_jacobian_matches_central_differences(build):
    n, step = 20, 1e-6
    eta = _eta(12)
    d, ball, length = _bar_inputs(5, n)
    jac = build.run("cpm_ballbar_jacobian", np.tile(eta, (n, 1)), d, ball, length[:, None])
    assert jac.shape == (n, 10)
    fd = np.empty((n, 10))
    for k in range(10):
        e = np.zeros(10)
        e[k] = step
        plus = _numpy_residual(eta + e, build.params.d0_mm, d, ball, length)
        minus = _numpy_residual(eta - e, build.params.d0_mm, d, ball, length)
        fd[:, k] = (plus - minus) / (2 * step)
    np.testing.assert_allclose(jac, fd, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(jac[:, 9], -1.0)


def test_generated_functions_have_the_documented_layout(build):
    functions = codegen_functions(build.params)
    assert tuple(functions) == FUNCTION_NAMES
    n_params = 12 if isinstance(build.params, ReducedParams) else 18
    assert len(param_names(build.params)) == n_params == param_vector(build.params).size
    assert functions["cpm_fk_param"].size1_in(1) == n_params
    assert functions["cpm_ballbar_jacobian"].size_out(0) == (1, 10)
    assert len(eta_names()) == 10
    readme = (build.out_dir / "README.md").read_text()
    for name in (*FUNCTION_NAMES, *param_names(build.params), *eta_names()):
        assert f"`{name}" in readme
    frame = "reduced" if isinstance(build.params, ReducedParams) else "base"
    assert f"**{frame}** frame" in readme


def test_sources_are_self_contained(build):
    assert sorted(p.name for p in build.out_dir.iterdir()) == sorted(GENERATED_FILES)
    for name in GENERATED_FILES:
        text = (build.out_dir / name).read_text()
        assert "casadi/" not in " ".join(re.findall(r"#include\s*[<\"][^>\"]*", text)), name
    header = (build.out_dir / f"{SOURCE_STEM}.h").read_text()
    for name in FUNCTION_NAMES:
        assert f"int {name}(const casadi_real** arg, casadi_real** res" in header
        assert f"int {name}_work(" in header


def test_example_builds_with_plain_cc_and_runs(build, cc):
    files = sorted(p.name for p in build.out_dir.glob("*.c"))
    assert files == sorted(["example.c", f"{SOURCE_STEM}.c"])
    work = build.out_dir.parent / "example_build"
    shutil.copytree(build.out_dir, work)
    subprocess.run(
        [cc, "-O2", *files, "-lm"], cwd=work, check=True, capture_output=True, timeout=120
    )
    done = subprocess.run(
        [str(work / "a.out")], capture_output=True, text=True, check=True, timeout=30
    )
    lines = done.stdout.strip().splitlines()
    assert len(lines) == 3
    numbers = [[float(x) for x in re.findall(r"-?\d+\.\d+", line)] for line in lines]
    model = _model(build.params)
    p = model.forward(np.array(EXAMPLE_D_MM))
    np.testing.assert_allclose(numbers[0][:3], EXAMPLE_D_MM, atol=1e-9)
    np.testing.assert_allclose(numbers[0][3:], p, atol=1e-8)
    np.testing.assert_allclose(numbers[1], EXAMPLE_D_MM, atol=1e-8)
    np.testing.assert_allclose(numbers[2], p, atol=1e-8)
    assert done.stdout.strip() in (build.out_dir / "README.md").read_text()


# --- the CLI, in-process ---------------------------------------------------------


@pytest.fixture
def truth_file(tmp_path) -> str:
    return str(save_params(default_truth(), tmp_path / "truth.json"))


def test_cli_writes_every_file(tmp_path, truth_file, capsys):
    out = tmp_path / "deep" / "gen"
    assert main(["codegen", "--params", truth_file, "--out", str(out)]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(out / name) for name in GENERATED_FILES]
    assert sorted(p.name for p in out.iterdir()) == sorted(GENERATED_FILES)
    assert "truth.json" in (out / "README.md").read_text()


def test_cli_accepts_a_calibration_result(tmp_path, capsys):
    result = params_to_dict(random_plane(np.random.default_rng(3)), report={"rms_um": 0.2})
    path = tmp_path / "result.json"
    path.write_text(json.dumps(result))
    assert main(["codegen", "--params", str(path), "--out", str(tmp_path / "gen")]) == 0
    assert "plane model" in (tmp_path / "gen" / "README.md").read_text()


@pytest.mark.parametrize("content, fragment", BAD_PARAMETER_FILES)
def test_cli_bad_params_exit_2_and_write_nothing(tmp_path, capsys, content, fragment):
    path = tmp_path / "bad.json"
    path.write_text(content)
    out = tmp_path / "gen"
    assert main(["codegen", "--params", str(path), "--out", str(out)]) == 2
    one_error_line(capsys, fragment, str(path))
    assert not out.exists()


def test_cli_missing_params_file_exits_2(tmp_path, capsys):
    out = tmp_path / "gen"
    assert main(["codegen", "--params", str(tmp_path / "nope.json"), "--out", str(out)]) == 2
    assert "file not found" in capsys.readouterr().err
    assert not out.exists()


def test_cli_refuses_existing_files_without_force(tmp_path, truth_file, capsys):
    out = tmp_path / "gen"
    assert main(["codegen", "--params", truth_file, "--out", str(out)]) == 0
    (out / "README.md").write_text("sentinel")
    capsys.readouterr()
    assert main(["codegen", "--params", truth_file, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "exists" in lines[0] and "--force" in lines[0]
    assert (out / "README.md").read_text() == "sentinel"
    assert sorted(p.name for p in out.iterdir()) == sorted(GENERATED_FILES)
    assert main(["codegen", "--params", truth_file, "--out", str(out), "--force"]) == 0
    assert (out / "README.md").read_text() != "sentinel"


def test_cli_out_is_a_file_exits_2(tmp_path, truth_file, capsys):
    out = tmp_path / "a_file"
    out.write_text("x")
    assert main(["codegen", "--params", truth_file, "--out", str(out)]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert out.read_text() == "x"


def test_failure_while_writing_leaves_nothing(tmp_path, truth_file, monkeypatch, capsys):
    real_stage, calls = files._stage, []

    def failing_stage(path, text, mode):
        calls.append(path.name)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        return real_stage(path, text, mode)

    monkeypatch.setattr(files, "_stage", failing_stage)
    out = tmp_path / "new" / "gen"
    assert main(["codegen", "--params", truth_file, "--out", str(out)]) == 2
    assert "No space left" in capsys.readouterr().err
    assert not (tmp_path / "new").exists()

    out.mkdir(parents=True)
    calls.clear()
    assert main(["codegen", "--params", truth_file, "--out", str(out)]) == 2
    assert list(out.iterdir()) == []
