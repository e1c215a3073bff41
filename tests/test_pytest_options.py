"""The project's pytest options leave the verbosity to the command line: `-v` lists
the tests by name (a `-q` in pyproject's addopts would cancel it)."""

from __future__ import annotations

import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import tomllib

REPO = Path(__file__).resolve().parents[1]


def test_addopts_set_no_verbosity():
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    addopts = shlex.split(config["tool"]["pytest"]["ini_options"]["addopts"])
    assert not {"-q", "--quiet", "-v", "--verbose"} & set(addopts), addopts


@pytest.mark.slow  # a pytest subprocess (5 s); CI runs it with -m slow
def test_dash_v_lists_the_tests_by_name(tmp_path):
    probe = tmp_path / "test_probe.py"
    probe.write_text("def test_probe():\n    pass\n")
    config = REPO / "pyproject.toml"
    run = subprocess.run(
        [sys.executable, "-m", "pytest", "-c", str(config), "--rootdir", str(tmp_path)]
        + ["-v", "-n", "0", "-p", "no:cacheprovider", str(probe)],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    assert "test_probe.py::test_probe PASSED" in run.stdout, run.stdout  # not a dot
