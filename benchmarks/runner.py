"""Run every benchmark, print the table, write the JSON."""

from __future__ import annotations

import json
import math
import os
import platform
from pathlib import Path

import casadi as ca
import numpy as np

from ._result import Result
from .calibration_bench import calibration_results
from .cli_bench import cli_results, study_results
from .compliance_bench import compliance_results
from .kinematics_bench import kinematics_results

__all__ = [
    "GROUPS",
    "OPT_IN",
    "cpu_model",
    "format_table",
    "load_average",
    "machine_line",
    "run_benchmarks",
    "to_json",
    "write_json",
]

GROUPS = {
    "calibration": calibration_results,
    "kinematics": kinematics_results,
    "compliance": compliance_results,
    "cli": cli_results,
    "studies": study_results,
}
"""Benchmark groups in table order (``--only`` selects some)."""

OPT_IN = ("studies",)
"""Groups run only when asked for by ``--only`` (the studies take minutes)."""


def run_benchmarks(quick: bool = False, only: tuple[str, ...] | None = None) -> list[Result]:
    """Every figure (or those of the groups `only`), measured in this process, in table
    order."""
    names = tuple(g for g in GROUPS if g not in OPT_IN) if only is None else only
    return [r for name in GROUPS if name in names for r in GROUPS[name](quick)]


def cpu_model() -> str:
    """The CPU model name (``/proc/cpuinfo``, else `platform.processor`), or "unknown"."""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8").splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def load_average() -> list[float] | None:
    """The 1, 5 and 15 min load averages (None where the system has none): on a shared
    machine, figures taken under a load near the core count are slower."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except (AttributeError, OSError):
        return None


def machine_line() -> str:
    """One line naming the machine: CPU model, cores, Python, CasADi, load averages."""
    load = load_average()
    return (
        f"machine: {cpu_model()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
        f"casadi {ca.__version__}, load {'-' if load is None else ' '.join(map(str, load))}"
    )


def format_table(results: list[Result]) -> str:
    """Plain-text table: name, median, unit, target, ratio (>= 1: met), pass."""
    rows = [("name", "median", "unit", "target", "ratio", "pass")]
    for r in results:
        target = "-" if r.target is None else f"{'>=' if r.higher_is_better else '<='} {r.target:g}"
        ratio = "-" if r.ratio is None else f"{r.ratio:.2f}"
        passed = "-" if r.target is None else ("PASS" if r.passed else "FAIL")
        rows.append((r.name, f"{r.median:.4g}", r.unit, target, ratio, passed))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _clean(value):
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def to_json(results: list[Result], quick: bool) -> dict:
    """{figure name: median, ..., "details": {...}, "machine": {...}, "quick": bool}."""
    out: dict = {r.name: r.median for r in results}
    out["details"] = {
        r.name: {
            "median": r.median,
            "unit": r.unit,
            "target": r.target,
            "higher_is_better": r.higher_is_better,
            "ratio": r.ratio,
            "pass": r.passed,
            "repeats": r.repeats,
            "notes": r.notes,
        }
        for r in results
    }
    out["machine"] = {
        "cpu_model": cpu_model(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "casadi": ca.__version__,
        "numpy": np.__version__,
        "OPENBLAS_CORETYPE": os.environ.get("OPENBLAS_CORETYPE"),
        "load_average": load_average(),
    }
    out["quick"] = bool(quick)
    return _clean(out)


def write_json(results: list[Result], quick: bool, path) -> None:
    """Write :func:`to_json` to path."""
    Path(path).write_text(json.dumps(to_json(results, quick), indent=2) + "\n", encoding="utf-8")
