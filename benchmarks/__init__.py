"""Benchmarks of cpm: ``python -m benchmarks [--quick] [--only GROUP ...] [--json FILE]``.

Every figure is the median over repeats, measured side by side in one run, printed
as a table (name, median, unit, target, ratio, pass) and optionally written as JSON:
one top-level key per figure (its median) plus ``"details"`` (unit, target, ratio,
pass, repeats, notes) and ``"machine"`` (CPU model, cores, versions; the printed
table starts with the same line). Groups (``--only``): calibration, kinematics,
compliance, cli. Benchmarks are not tests: a missed target is reported, never raised.
"""

from __future__ import annotations

from ._result import Result
from .runner import run_benchmarks

__all__ = ["Result", "run_benchmarks"]
