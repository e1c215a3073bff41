"""The README's Python script runs as shown, in at most 15 lines, and what it claims
holds against the simulated truth it calibrates."""

from __future__ import annotations

import contextlib
import io
import os
import re
from pathlib import Path

import numpy as np

README = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")


def _blocks() -> tuple[str, str]:
    match = re.search(r"## From Python\n\n```python\n(.*?)```\n\n```text\n(.*?)```", README, re.S)
    assert match, "README: no 'From Python' script followed by its output"
    return match.group(1), match.group(2)


def test_the_readme_script_runs_as_shown_and_calibrates_the_truth(tmp_path):
    code, shown = _blocks()
    assert len(code.strip().splitlines()) <= 15
    namespace: dict = {}
    out = io.StringIO()
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        with contextlib.redirect_stdout(out):
            exec(compile(code, "README.md", "exec"), namespace)
    finally:
        os.chdir(cwd)
    assert out.getvalue() == shown
    truth, cal = namespace["truth"], namespace["calibration"]
    sigma = np.radians(cal.report["sigma"]["theta_deg"])
    assert np.all(np.abs(cal.params.theta_rad - truth.theta_rad) < 4 * np.asarray(sigma))
    assert (
        namespace["after"].max_abs_radial_error_um
        < namespace["before"].max_abs_radial_error_um / 100
    )
    assert (tmp_path / "out" / "calibrated.urdf").is_file()
    assert (tmp_path / "out" / "c" / "cpm_kinematics.c").is_file()
