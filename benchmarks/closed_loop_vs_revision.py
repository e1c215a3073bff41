"""Pinocchio's closed loop per pose: an earlier revision's warm-started loop against this
tree's `solve_path`, in alternation (`closed_loop_fk_us` as a ratio to earlier code).

Run: ``python -m benchmarks.closed_loop_vs_revision REV [PAIRS]`` (e.g. ``fbb1bde 10``).
REV is checked out into a temporary git worktree (removed afterwards); each pair runs
REV's loop (``solve`` per pose, warm-started from the previous pose) and this tree's
``solve_path`` in two fresh processes, one after the other, on the benchmark's circle
(400 poses, r = 150 mm in d1-d2, ±50 mm in d3, about mid-stroke), 9 repeats each
(median). Printed: per pair µs per pose and their ratio; the medians; the machine.
On a machine whose speed changes between runs, the ratio of a pair is the figure to
compare across machines (the benchmarks' rule), not the absolute times.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from .runner import machine_line

__all__ = ["main"]

# Runs in a child process with PYTHONPATH at the tree it times; argv: "warm" | "path".
_TIMER = r"""
import sys, time
import numpy as np
try:
    from cpm_model.descriptions.closed_loop import ClosedLoopSolver
    from cpm_model.machines.builtin import STROKES_MM, nominal_geometry
except ImportError:  # the layout before the subpackages
    from cpm_model.closed_loop import ClosedLoopSolver
    from cpm_model.machine import STROKES_MM, nominal_geometry
solver = ClosedLoopSolver.from_geometry(nominal_geometry(), STROKES_MM)
n = 400
angle = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
centre = np.array(STROKES_MM) / 2
path = centre + np.column_stack([150 * np.cos(angle), 150 * np.sin(angle), 50 * np.sin(angle)])
start = solver.solve(path[0]).q

def warm():
    q = start
    for d in path:
        q = solver.solve(d, q_init=q).q

def along():
    solver.solve_path(path, q_init=start)

run = warm if sys.argv[1] == "warm" else along
run()
times = []
for _ in range(9):
    t = time.perf_counter()
    run()
    times.append(time.perf_counter() - t)
print(1e6 * float(np.median(times)) / n)
"""


def _time(tree: Path, mode: str) -> float:
    out = subprocess.run(
        [sys.executable, "-c", _TIMER, mode],
        env={**os.environ, "PYTHONPATH": str(tree)},
        capture_output=True,
        text=True,
        check=True,
    )
    return float(out.stdout.split()[-1])


def main(argv: list[str]) -> int:
    """Print the pairs, their medians and the machine (module docstring)."""
    if len(argv) not in (1, 2):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    rev, pairs = argv[0], int(argv[1]) if len(argv) == 2 else 10
    here = Path(__file__).resolve().parents[1]
    print(machine_line())
    with tempfile.TemporaryDirectory(prefix="cpm_bench_rev_") as tmp:
        old = Path(tmp) / "tree"
        subprocess.run(
            ["git", "-C", str(here), "worktree", "add", "--detach", "-q", str(old), rev],
            check=True,
        )
        try:
            rows = []
            for k in range(pairs):
                before, after = _time(old, "warm"), _time(here, "path")
                rows.append((before, after))
                print(
                    f"pair {k + 1}: {rev} warm {before:.1f} us, solve_path {after:.1f} us, "
                    f"ratio {before / after:.2f}"
                )
        finally:
            subprocess.run(
                ["git", "-C", str(here), "worktree", "remove", "--force", str(old)], check=True
            )
    ratios = [b / a for b, a in rows]
    print(
        f"median: {rev} warm {statistics.median(b for b, _ in rows):.1f} us/pose, "
        f"solve_path {statistics.median(a for _, a in rows):.1f} us/pose, ratio "
        f"{statistics.median(ratios):.2f} (min {min(ratios):.2f}, max {max(ratios):.2f})"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
