"""`cpm codegen --gravity`: cpm_fk_loaded / cpm_ik_loaded compiled with the system
compiler against the Python loaded kinematics (the same CasADi expressions evaluated
in Python: 1e-9 mm, the task asks 1e-6), the C inverse against the C forward, and
the command line's refusals."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from analysis.deployment.c_code import LOADED_FUNCTION_NAMES, SOURCE_STEM, write_sources
from analysis.deployment.targets import TARGETS, ControllerTarget, register_target
from cpm_cli.main import main
from cpm_model.machines.param_files import save_params
from cpm_model.weight.loaded_kinematics import loaded_kinematics
from tests.analysis.test_codegen import _DRIVER_C, _Build
from tests.cpm_model.test_deflection_map import STIFF_TOML, _inside, synthetic_map
from tests.helpers import BUILTIN, random_plane, random_reduced
from tests.refusals import one_error_line

TOL_MM = 1e-9

_LOADED_DRIVER_C = _DRIVER_C.replace(
    "ENTRY(cpm_ballbar_residual), ENTRY(cpm_ballbar_jacobian),",
    "ENTRY(cpm_ballbar_residual), ENTRY(cpm_ballbar_jacobian),\n"
    "  ENTRY(cpm_fk_loaded), ENTRY(cpm_ik_loaded),",
)


@pytest.fixture(
    scope="module",
    params=["reduced", pytest.param("plane", marks=pytest.mark.slow)],
)
def loaded_build(request, tmp_path_factory):
    """The generated folder of a random parameter set with the synthetic map, and the
    test driver built against it (-O0 to keep the fast suite fast: ~1 s)."""
    compiler = shutil.which("cc")
    if compiler is None:
        pytest.skip("no C compiler: shutil.which('cc') found nothing (install gcc or clang)")
    rng = np.random.default_rng(23)
    params = random_reduced(rng) if request.param == "reduced" else random_plane(rng)
    kin = loaded_kinematics(params, synthetic_map())
    root = tmp_path_factory.mktemp(f"codegen_loaded_{request.param}")
    out_dir = root / "generated"
    write_sources(params, out_dir, source="random", loaded=kin)
    (root / "driver.c").write_text(_LOADED_DRIVER_C)
    driver = root / "driver"
    subprocess.run(
        [compiler, "-O0", "-I", str(out_dir), str(out_dir / f"{SOURCE_STEM}.c"), "driver.c"]
        + ["-lm", "-o", str(driver)],
        cwd=root,
        check=True,
        capture_output=True,
        timeout=120,
    )
    return _Build(params, out_dir, driver), kin


def test_loaded_c_matches_python(loaded_build):
    build, kin = loaded_build
    d = _inside(31, 100)
    mass = np.random.default_rng(32).uniform(0.0, kin.max_payload_kg, (100, 1))
    p_c = build.run("cpm_fk_loaded", d, mass)
    p_py = np.array([kin.forward(row, m)[0] for row, m in zip(d, mass[:, 0], strict=True)])
    err_fk = np.abs(p_c - p_py).max()
    d_c = build.run("cpm_ik_loaded", p_c, mass)
    d_py = np.array([kin.inverse(row, m)[0] for row, m in zip(p_c, mass[:, 0], strict=True)])
    err_ik = np.abs(d_c - d_py).max()
    print(f"C vs Python: fk_loaded {err_fk:.1e} mm, ik_loaded {err_ik:.1e} mm")
    assert err_fk <= TOL_MM and err_ik <= TOL_MM
    assert np.abs(d_c - d).max() <= TOL_MM  # C inverse of the C forward
    # the deflection is there: the loaded forward differs from the rigid one
    assert np.abs(p_c - build.run("cpm_fk", d)).min(axis=0).max() > 0.1


def test_readme_documents_the_loaded_functions(loaded_build):
    build, kin = loaded_build
    readme = (build.out_dir / "README.md").read_text(encoding="utf-8")
    for name in LOADED_FUNCTION_NAMES:
        assert f"`{name}`" in readme
    assert "payload_kg" in readme and f"{kin.ik_steps}\n  fixed-point steps" in readme
    header = (build.out_dir / f"{SOURCE_STEM}.h").read_text(encoding="utf-8")
    assert all(f"int {name}(" in header for name in LOADED_FUNCTION_NAMES)


def test_cli_gravity_needs_the_machine_stiffness(tmp_path, capsys):
    save_params(random_plane(np.random.default_rng(1)), tmp_path / "p.json")
    code = main(["codegen", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "o")])
    assert code == 0
    capsys.readouterr()
    args = ["codegen", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "g")]
    assert main([*args, "--gravity"]) == 2
    one_error_line(capsys, "<built-in default>", "[stiffness]")
    assert main([*args, "--max-payload-kg", "4"]) == 2
    one_error_line(capsys, "--max-payload-kg: applies with --gravity")
    assert not (tmp_path / "g").exists()


def test_cli_gravity_refused_for_a_target_without_it(tmp_path, capsys):
    def write(params, out_dir, machine, force=False, source=None):
        raise AssertionError("not reached")

    (tmp_path / "m.toml").write_text(STIFF_TOML, encoding="utf-8")
    save_params(random_plane(np.random.default_rng(1)), tmp_path / "p.json")
    args = ["codegen", "--params", str(tmp_path / "p.json"), "--out", str(tmp_path / "o")]
    with TARGETS.isolated():
        register_target(ControllerTarget("nogravity", "a test target", lambda: ("x.txt",), write))
        code = main(
            [*args, "--target", "nogravity", "--gravity", "--machine", str(tmp_path / "m.toml")]
        )
    assert code == 2
    one_error_line(capsys, "--gravity", "'nogravity'")
    assert BUILTIN.stiffness_table is None
