"""Start-up: light entry points do not load the heavy libraries (checked in a fresh process)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("casadi", "lxml", "matplotlib", "numpy", "pinocchio")


def _loaded_after(code: str) -> list[str]:
    """The HEAVY top-level modules in sys.modules after running `code` in a new interpreter."""
    probe = (
        f"{code}\nimport json, sys\n"
        f"print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & {set(HEAVY)!r})))"
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    run = subprocess.run(
        [sys.executable, "-c", probe], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    "code, loaded",
    [
        ("import cpm_model.core.exceptions", []),
        (
            "import cpm_model.core.guarded_files, cpm_model.machines.builtin, "
            "calibration.campaigns.measurements",
            ["numpy"],
        ),
        ("from cpm_model import InputError, params_to_dict", ["numpy"]),
    ],
)
def test_light_modules_load_no_heavy_library(code, loaded):
    assert _loaded_after(code) == loaded


def test_the_file_schemas_load_pydantic_only_when_a_file_is_read():
    """pydantic (the schemas of cpm_model.core.schema) is imported by the readers when they
    read a file, not with the library nor by the built-in machine."""
    code = (
        "import sys\n"
        "import cpm_model.machines.machine_file as mf, cpm_model.joint_errors.model as em\n"
        "import cpm_model.machines.stiffness, cpm_model.machines.param_files\n"
        "mf.default_machine()\n"
        "assert 'pydantic' not in sys.modules, 'loaded by an import or the built-in machine'\n"
        'em.parse_error_model(\'[[errors]]\\njoints = "*"\\nparams = ["axis"]\\n\')\n'
        "assert 'pydantic' in sys.modules\n"
    )
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    run = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr


def test_help_loads_no_heavy_library():
    code = (
        "import contextlib, io\n"
        "from cpm_cli.main import main\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        "    try:\n"
        "        main(['--help'])\n"
        "    except SystemExit as exc:\n"
        "        assert exc.code == 0, exc.code\n"
        "assert 'twist-study' in out.getvalue()\n"
    )
    assert _loaded_after(code) == []


def test_fk_loads_only_casadi(tmp_path):
    params = tmp_path / "p.json"
    code = (
        "from cpm_model.machines.builtin import default_truth\n"
        "from cpm_model.machines.param_files import save_params\n"
        f"save_params(default_truth(), {str(params)!r})\n"
        "from cpm_cli.main import main\n"
        f"assert main(['fk', '--params', {str(params)!r}, '10', '20', '30']) == 0\n"
    )
    assert _loaded_after(code) == ["casadi", "numpy"]  # the plane model's expressions


def test_package_face_keeps_the_function_verify():
    code = (
        "import sys\n"
        "import cpm_model.verification.plane_vs_closed_loop\n"
        "from cpm_model import verify\n"
        "module = sys.modules['cpm_model.verification.plane_vs_closed_loop']\n"
        "assert verify is module.verify, verify\n"
    )
    assert "pinocchio" in _loaded_after(code)  # the assertion above ran in that process


def _help_text(parse, argv, capsys) -> str:
    with pytest.raises(SystemExit) as exc:
        parse(argv)
    assert exc.value.code == 0
    return capsys.readouterr().out


def test_a_command_has_the_same_options_alone_as_in_the_full_parser(capsys):
    import importlib

    from cpm_cli.main import _COMMAND_MODULES, build_parser, main

    names = [c.name for m in _COMMAND_MODULES for c in importlib.import_module(m).COMMANDS]
    assert len(names) == 15  # 13 commands, the machine and campaign groups
    full = build_parser()
    for name in names:
        alone = _help_text(main, [name, "--help"], capsys)
        assert alone == _help_text(full.parse_args, [name, "--help"], capsys)
        assert "usage: cpm " + name in alone
