"""Command-line figures: start-up (wall time of `python -m cpm_cli --help` beside
`python -c pass`), and the studies' wall times beside `cpm reproduce` on the same
machine (`cpm twist-study`, full grid; `cpm errors study --errors
error_models/twist.toml --misspec`), each run as its own process into a fresh folder."""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ._result import Result

__all__ = ["cli_results", "study_results"]

_ROOT = Path(__file__).resolve().parents[1]
_HELP = [sys.executable, "-m", "cpm_cli", "--help"]
_PASS = [sys.executable, "-c", "pass"]
_CPM = [sys.executable, "-m", "cpm_cli"]
_STUDIES = {
    "reproduce": ["reproduce"],
    "twist_study": ["twist-study"],
    "misspec": ["errors", "study", "--errors", "error_models/twist.toml", "--misspec"],
}


def _wall_s(argv: list[str]) -> float:
    start = time.perf_counter()
    subprocess.run(argv, cwd=_ROOT, check=True, capture_output=True)
    return time.perf_counter() - start


def cli_results(quick: bool) -> list[Result]:
    """cli_help_s, python_startup_s and their ratio cli_help_ratio (medians, interleaved runs)."""
    repeats = 3 if quick else 11
    _wall_s(_HELP)  # warm-up: bytecode caches, file system caches
    help_s, pass_s = [], []
    for _ in range(repeats):  # interleaved, so machine load affects both alike
        pass_s.append(_wall_s(_PASS))
        help_s.append(_wall_s(_HELP))
    help_median, pass_median = float(np.median(help_s)), float(np.median(pass_s))
    command = " ".join(["python", *_HELP[1:]])
    return [
        Result("cli_help_s", help_median, "s", None, False, repeats, notes={"command": command}),
        Result(
            "python_startup_s",
            pass_median,
            "s",
            None,
            False,
            repeats,
            notes={"command": "python -c pass"},
        ),
        Result(
            "cli_help_ratio",
            help_median / pass_median,
            "x",
            None,
            False,
            repeats,
            notes={"definition": "median cli_help_s / median python_startup_s"},
        ),
    ]


def _load() -> float | None:
    try:
        return os.getloadavg()[0]
    except OSError:
        return None


def study_results(quick: bool) -> list[Result]:
    """twist_study_vs_reproduce and misspec_vs_reproduce: the medians over repeats of
    each study's wall time over that of `cpm reproduce` run just before it (target
    <= 3), with the wall times, commands, CPU model, cores and load in the notes."""
    from .runner import cpu_model

    repeats = 1 if quick else 3
    walls: dict[str, list[float]] = {name: [] for name in _STUDIES}
    loads = [_load()]
    with tempfile.TemporaryDirectory() as work:
        for k in range(repeats):
            for name, argv in _STUDIES.items():
                out = str(Path(work) / f"{name}_{k}")
                walls[name].append(_wall_s([*_CPM, *argv, "--out", out]))
            loads.append(_load())
    machine = {"cpu_model": cpu_model(), "cpus": os.cpu_count(), "load_1min": loads}
    out = []
    figures = (("twist_study", "twist_study_vs_reproduce"), ("misspec", "misspec_vs_reproduce"))
    for name, figure in figures:
        ratios = [a / b for a, b in zip(walls[name], walls["reproduce"], strict=True)]
        notes = {
            **machine,
            "command": "python -m cpm_cli " + " ".join(_STUDIES[name]) + " --out DIR",
            "reference": "python -m cpm_cli reproduce --out DIR",
            "wall_s": walls[name],
            "reproduce_wall_s": walls["reproduce"],
        }
        out.append(Result(figure, float(np.median(ratios)), "x", 3.0, False, repeats, notes))
    return out
