"""Every work-size cap at its maximum finishes: within 5 minutes of CPU and 2 GiB.

Each case runs the real `cpm` command at the largest accepted value of its option
(one step beyond is refused: tests/bad_inputs/test_limits.py). Slow: 2-3 minutes of
CPU each (measured 120-180 s); the time asserted is the run's CPU time (user +
system), which on a shared machine is what its wall-clock time would be alone.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import cpm_cli.values as values
from cpm_cli.errors import MAX_COMPLIANCE_GRID, MAX_GRID
from cpm_cli.main import main
from cpm_model.joint_errors.model import example_error_model_path

_LIMIT_S = 300.0
_LIMIT_KB = 2 * 2**20  # ru_maxrss is in kB on Linux

CASES = {
    "verify --samples": ["verify", "--samples", str(values.MAX_SAMPLES)],
    "plan --compare-monte-carlo": [
        "plan",
        "ballbar",
        "--compare-monte-carlo",
        str(values.MAX_COMPARE_RUNS),
        "--out",
        "{out}/plan.csv",
    ],
    "calibrate ballbar --monte-carlo --error-budget": [
        "calibrate",
        "ballbar",
        "{out}/bb100.csv",
        "--monte-carlo",
        str(values.MAX_MONTE_CARLO_POSE_RUNS // values.MAX_MONTE_CARLO_POSES),
        "--error-budget",
        "{out}/budget.toml",
        "--out",
        "{out}/fit.json",
    ],
    "errors study --grid": [
        "errors",
        "study",
        "--errors",
        "all+placement",
        "--grid",
        str(MAX_GRID),
        "--out",
        "{out}/errors",
    ],
    "errors study --grid with a stiffness": [
        "errors",
        "study",
        "--errors",
        str(example_error_model_path("parallelism_compliant")),
        "--grid",
        str(MAX_COMPLIANCE_GRID),
        "--out",
        "{out}/compliance",
    ],
}


def _peak_child_kb(argv, env) -> tuple[int, float, int]:
    """(exit code, CPU seconds, peak resident kB) of `python -m cpm_cli argv` in a fresh
    grandchild, so the figures are this run's alone."""
    script = (
        "import resource, subprocess, sys\n"
        "code = subprocess.run(sys.argv[1:], stdout=subprocess.DEVNULL).returncode\n"
        "use = resource.getrusage(resource.RUSAGE_CHILDREN)\n"
        "print(code, use.ru_utime + use.ru_stime, use.ru_maxrss)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script, sys.executable, "-m", "cpm_cli", *argv],
        env=env,
        capture_output=True,
        text=True,
        timeout=4 * _LIMIT_S,  # wall clock: a loaded machine may give a quarter of a core
    )
    code, seconds, peak = out.stdout.strip().splitlines()[-1].split()
    return int(code), float(seconds), int(peak)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(CASES))
def test_a_work_cap_at_its_maximum_finishes_in_5_cpu_minutes_and_2_GiB(tmp_path, name):
    argv = [a.replace("{out}", str(tmp_path)) for a in CASES[name]]
    if argv[0] == "calibrate":  # the largest campaign the Monte Carlo takes, and a budget
        n = str(values.MAX_MONTE_CARLO_POSES)
        assert main(["simulate", "ballbar", "--n", n, "--out", str(tmp_path / "bb100.csv")]) == 0
        assert main(["simulate", "budget", "--out", str(tmp_path / "budget.toml")]) == 0
    env = {**os.environ, "PYTHONPATH": str(Path(values.__file__).parents[1])}
    code, seconds, peak_kb = _peak_child_kb(argv, env)
    assert code == 0, (name, code)
    assert seconds < _LIMIT_S, f"{name}: {seconds:.0f} s of CPU"
    assert peak_kb < _LIMIT_KB, f"{name}: {peak_kb / 2**20:.2f} GiB"
