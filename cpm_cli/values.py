"""Command-line value types shared by the `cpm` commands (argparse `type=` callables).

Each raises `argparse.ArgumentTypeError` with "expected …, got '…'", which the CLI
turns into one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

from cpm_model.core.exceptions import InputError
from cpm_model.core.file_limits import MAX_BAR_LENGTHS, MAX_POSES

__all__ = [
    "MAX_BAR_LENGTHS",
    "MAX_CANDIDATES_PER_SPHERE",
    "MAX_CANDIDATE_POSES",
    "MAX_COMPARE_RUNS",
    "MAX_MONTE_CARLO_POSES",
    "MAX_MONTE_CARLO_POSE_RUNS",
    "MAX_MONTE_CARLO_RUNS",
    "MAX_PLAN_POSES",
    "MAX_POINT_MM",
    "MAX_POSES",
    "MAX_SAMPLES",
    "MAX_STARTS",
    "MIN_RADIUS_MM",
    "center_mm",
    "compare_runs",
    "float_list",
    "int_at_least",
    "monte_carlo_runs",
    "monte_carlo_size",
    "noise_um",
    "nonnegative_float",
    "per_axis_um",
    "positive_float",
    "positive_int",
    "radii_mm",
    "samples",
    "seed",
]

MAX_POINT_MM = 1.0e5
"""Largest |coordinate| of a point option (--center, --pivot-at-mm), as machine files [mm]."""

MIN_RADIUS_MM = 10.0
"""Smallest accepted ball-bar radius: shorter values suggest metres [mm]."""

# Caps of the work-size options: the largest run of each fits in about 1 GB of memory.
# simulate --n (MAX_POSES) and --radii (MAX_BAR_LENGTHS) share the machine file's caps
# of [ballbar] poses and lengths_mm (cpm_model.core.file_limits).
MAX_CANDIDATES_PER_SPHERE = 100_000
"""plan --candidates: lattice directions per sphere."""

MAX_CANDIDATE_POSES = 400_000
"""plan: candidates per sphere × radii (× 2 for the full sphere) at most; ~1 kB each."""

MAX_PLAN_POSES = 10_000
"""plan --n: poses of the plan."""

MAX_STARTS = 1_000
"""plan --starts: exchange starts (each a full exchange on the candidates: time, not memory)."""

MAX_COMPARE_RUNS = 20_000
"""plan --compare-monte-carlo: simulated calibrations per design (~1 kB each kept). At the
cap (default plan): 176 s of CPU, 0.07 GB peak; 10^5 took over 5 min."""

MAX_MONTE_CARLO_RUNS = 1_000_000
"""calibrate ballbar --monte-carlo: refits (2 estimates of ≤ 10 parameters kept, 160 B each)."""

MAX_MONTE_CARLO_POSE_RUNS = 4_000_000
"""calibrate ballbar --monte-carlo: runs × poses of the campaign at most (the work and the
memory grow with both). At the cap, 4·10^4 runs on 100 poses with --error-budget: 118 s of
CPU, 0.78 GB peak; 10^6 runs on 100 poses would take ~25 min."""

MAX_MONTE_CARLO_POSES = 100
"""calibrate ballbar --monte-carlo: largest campaign whose refits are run (the Monte Carlo
refits build a symbolic problem of the size of the campaign)."""

MAX_SAMPLES = 50_000
"""verify --samples, reproduce --verify-samples: full-chain poses checked (~0.1 kB each).
At the cap: 160 s of CPU, 0.12 GB peak (verify); 10^6 took over 10 min."""


def _fail(what: str, text: str):
    from cpm_model.core.guarded_files import shorten  # only when a value is refused

    return argparse.ArgumentTypeError(f"expected {what}, got {shorten(repr(text))}")


def float_list(text: str, what: str, sizes: tuple[int, ...] | None = None) -> list[float]:
    """Comma-separated finite numbers (as many as one of `sizes`, any number if None)."""
    try:
        values = [float(t.strip()) for t in text.split(",")]
    except ValueError:
        raise _fail(what, text) from None
    if (sizes is not None and len(values) not in sizes) or not all(map(math.isfinite, values)):
        raise _fail(what, text)
    return values


def center_mm(text: str) -> list[float]:
    """A point X,Y,Z [mm], each coordinate below MAX_POINT_MM in size."""
    values = float_list(text, "three comma-separated numbers X,Y,Z in mm", (3,))
    if any(abs(v) >= MAX_POINT_MM for v in values):
        raise _fail(f"a point X,Y,Z in mm with |coordinates| < {MAX_POINT_MM:g} (100 m)", text)
    return values


def radii_mm(text: str) -> list[float]:
    """Comma-separated ball-bar radii ≥ MIN_RADIUS_MM [mm], at most MAX_BAR_LENGTHS."""
    values = float_list(text, "comma-separated radii in mm, e.g. 100,150")
    if len(values) > MAX_BAR_LENGTHS:
        raise _fail(f"at most {MAX_BAR_LENGTHS} radii", f"{len(values)} radii")
    if any(v <= 0 for v in values):
        raise _fail("positive radii in mm", text)
    if any(v < MIN_RADIUS_MM for v in values):
        raise _fail(
            f"finite hemisphere radii >= {MIN_RADIUS_MM:g} mm (millimetres, not metres)", text
        )
    return values


def per_axis_um(nonnegative: bool) -> Callable[[str], list[float]]:
    """A type for one value or three comma-separated values [µm] (≥ 0 if `nonnegative`)."""

    def parse(text: str) -> list[float]:
        values = float_list(text, "one value or three comma-separated values in µm", (1, 3))
        if nonnegative and min(values) < 0:
            raise _fail("values >= 0 µm", text)
        return values

    return parse


def _number(text: str, what: str, ok: Callable[[float], bool]) -> float:
    try:
        value = float(text)
    except ValueError:
        raise _fail(what, text) from None
    if not math.isfinite(value) or not ok(value):
        raise _fail(what, text)
    return value


def nonnegative_float(what: str) -> Callable[[str], float]:
    """A type for finite numbers ≥ 0, e.g. nonnegative_float("a noise level >= 0 µm")."""
    return lambda text: _number(text, what, lambda v: v >= 0)


def positive_float(what: str) -> Callable[[str], float]:
    """A type for finite numbers > 0, e.g. positive_float("a tolerance > 0 mm")."""
    return lambda text: _number(text, what, lambda v: v > 0)


def int_at_least(low: int, high: int | None = None, what: str | None = None):
    """A type for integers in [low, high] (no upper bound if high is None).

    `what` names a value above `high`, e.g. "poses" gives "expected at most 10 poses".
    """
    below = "a positive integer (>= 1)" if low == 1 else f"an integer >= {low}"

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise _fail(below, text) from None
        if value < low:
            raise _fail(below, text)
        if high is not None and value > high:
            raise _fail(f"at most {high} {what or ''}".rstrip(), text)
        return value

    return parse


positive_int = int_at_least(1)
"""An integer ≥ 1."""

seed = int_at_least(0)
"""A random seed, an integer ≥ 0."""

monte_carlo_runs = int_at_least(2, MAX_MONTE_CARLO_RUNS, "runs")
"""A number of Monte Carlo runs, 2 to MAX_MONTE_CARLO_RUNS."""


def monte_carlo_size(runs: int, poses: int, source) -> int:
    """The size (runs × poses) of a `calibrate ballbar --monte-carlo` run on the campaign
    `source` of `poses` poses; InputError naming --monte-carlo beyond
    `MAX_MONTE_CARLO_POSE_RUNS`, before any work."""
    size = int(runs) * int(poses)
    if size > MAX_MONTE_CARLO_POSE_RUNS:
        raise InputError(
            f"--monte-carlo: {runs} runs on the {poses} poses of {source} are {size} "
            f"pose-runs, at most {MAX_MONTE_CARLO_POSE_RUNS} (at most "
            f"{MAX_MONTE_CARLO_POSE_RUNS // poses} runs on this campaign)"
        )
    return size


compare_runs = int_at_least(2, MAX_COMPARE_RUNS, "runs")
"""A number of Monte Carlo runs of `plan --compare-monte-carlo`, 2 to MAX_COMPARE_RUNS."""

samples = int_at_least(1, MAX_SAMPLES, "samples")
"""A number of verification samples, 1 to MAX_SAMPLES."""


def noise_um(text: str) -> float:
    """A noise level [µm], 0 to `cpm_model.machines.plausibility.MAX_NOISE_UM`."""
    value = _number(text, "a finite noise level >= 0 µm", lambda v: v >= 0)
    from cpm_model.machines.plausibility import (
        MAX_NOISE_UM,  # numpy: only when a value is given
    )

    if value > MAX_NOISE_UM:
        raise _fail(f"a noise level of at most {MAX_NOISE_UM:g} µm", text)
    return value
