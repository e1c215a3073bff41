"""Compliant-equilibrium figures: the compiled equilibrium per pose along a path of
readings, and its speed-up over the reference solver measured side by side.

Case: the built-in machine with the `twist` example error model (its bearings and
aluminium links), every twist and tilt at 0.1°, stress-free at the box centre, a
25-pose straight path across the stroke box (10 % to 90 % of every stroke). Both
solvers run `CompliantErrorChain.equilibria` on the same path with the welds computed
once beforehand (they are per path and error vector, not per pose; the rigid start
from home of the first pose is included), the compiled one after its library is
built (warm), alternately (one call of each per repeat): the speed-up is the median
of the per-repeat ratios. The notes also give both per-pose times with the welds
included.
"""

from __future__ import annotations

import time

import numpy as np

from ._result import Result, median_seconds

__all__ = ["compliance_results"]

_N_POSES = 25
_TWIST_DEG = 0.1


def _case():
    from cpm_model.joint_errors.chain import ErrorChain
    from cpm_model.joint_errors.compliance import CompliantErrorChain
    from cpm_model.joint_errors.model import example_error_model_path, load_error_model
    from cpm_model.machines.machine_file import default_machine
    from cpm_model.machines.stiffness import load_stiffness

    machine = default_machine()
    path = example_error_model_path("twist")
    model = load_error_model(path)
    chain = ErrorChain(machine.geometry(), model)
    compliant = CompliantErrorChain(chain, load_stiffness(path, machine))
    strokes = np.asarray(machine.strokes_mm, dtype=float)
    d_path = np.linspace(0.1, 0.9, _N_POSES)[:, None] * strokes
    e = np.full(len(model), np.radians(_TWIST_DEG))
    return compliant, d_path, e, strokes / 2.0


def compliance_results(quick: bool) -> list[Result]:
    """`compliant_equilibrium_ms` and `compliant_speedup` (module docstring)."""
    compliant, d_path, e, centre = _case()
    compiled = compliant.equilibrium_function(True) is not None
    repeats = 3 if quick else 9

    welds = compliant.weld_offsets(e, centre)

    def new(w=welds):
        return compliant.equilibria(d_path, e, centre, compiled=None, welds=w)

    def old(w=welds):
        return compliant.equilibria(d_path, e, centre, compiled=False, welds=w)

    new(), old()  # warm-up
    pairs = []  # interleaved, so that a change of the machine's load hits both alike
    for _ in range(repeats):
        start = time.perf_counter()
        new()
        middle = time.perf_counter()
        old()
        pairs.append((middle - start, time.perf_counter() - middle))
    t_new = float(np.median([a for a, _ in pairs]))
    t_old = float(np.median([b for _, b in pairs]))
    speedup = float(np.median([b / a for a, b in pairs]))
    t_new_w = median_seconds(lambda: new(None), repeats)
    t_old_w = median_seconds(lambda: old(None), max(3, repeats // 3))
    a, b = old(), new()
    diff = max(
        float(np.max(np.abs(x.platform_position_mm - y.platform_position_mm)))
        for x, y in zip(a, b, strict=True)
    )
    notes = {
        "case": f"built-in machine, twist model at {_TWIST_DEG} deg, stress-free at the centre",
        "path_poses": _N_POSES,
        "compiled": compiled,
        "reference_ms_per_pose": 1e3 * t_old / _N_POSES,
        "with_welds_compiled_ms_per_pose": 1e3 * t_new_w / _N_POSES,
        "with_welds_reference_ms_per_pose": 1e3 * t_old_w / _N_POSES,
        "with_welds_speedup": t_old_w / t_new_w,
        "max_position_difference_mm": diff,
        "same_answer_1e-9": bool(diff <= 1e-9),
    }
    per_pose_ms = 1e3 * t_new / _N_POSES
    return [
        Result("compliant_equilibrium_ms", per_pose_ms, "ms", 1.0, False, repeats, notes),
        Result("compliant_speedup", speedup, "x", 30.0, True, repeats, notes),
    ]
