"""`python -m benchmarks --quick --json FILE` runs (< 120 s) and writes every figure."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
KEYS = (
    "calibration_speedup_vs_scipy",
    "ipopt_calibration_ms",
    "monte_carlo_10k_s",
    "plane_fk_c_per_s",
    "plane_fk_numpy_per_s",
    "closed_loop_fk_us",
    "closed_loop_compiled_speedup",
    "cli_help_s",
    "cli_help_ratio",
    "compliant_equilibrium_ms",
    "compliant_speedup",
)


@pytest.mark.slow  # the whole timed benchmark suite, about 15 s of one core; CI runs it
def test_quick_benchmarks_write_finite_positive_figures(tmp_path):
    out = tmp_path / "bench.json"
    run = subprocess.run(
        [sys.executable, "-m", "benchmarks", "--quick", "--json", str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr
    data = json.loads(out.read_text(encoding="utf-8"))
    for key in KEYS:
        assert key in data, key
        value = data[key]
        assert isinstance(value, (int, float)) and math.isfinite(value) and value > 0, (key, value)
        assert key in run.stdout  # and in the printed table
    assert data["details"]["calibration_speedup_vs_scipy"]["notes"]["same_answer_1e-9"] is True
    assert data["details"]["closed_loop_compiled_speedup"]["notes"]["same_answer_1e-9"] is True
    assert data["details"]["compliant_speedup"]["notes"]["same_answer_1e-9"] is True
    assert data["machine"]["cpu_model"] and "cores" in run.stdout.splitlines()[0]
    assert data["quick"] is True
