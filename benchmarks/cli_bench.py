"""Command-line start-up: wall time of `python -m cpm_cli --help` beside `python -c pass`."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from ._result import Result

__all__ = ["cli_results"]

_ROOT = Path(__file__).resolve().parents[1]
_HELP = [sys.executable, "-m", "cpm_cli", "--help"]
_PASS = [sys.executable, "-c", "pass"]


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
