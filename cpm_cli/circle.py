"""CLI command `circle-test`: a simulated ball-bar circular test before/after compensation.

cpm circle-test --truth FILE [--controller FIT.json] [--plane XY] [--radius 150]
                [--center X,Y,Z] [--points 360] [--backlash-um B] [--servo-lag-um L]
                --out DIR [--force]

writes DIR/metrics.json, DIR/trace.csv and DIR/polar.png (DIR is created if
missing; existing files are refused without --force; every file is written
atomically and nothing is written when an input is bad).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cpm_model.errors import InputError
from cpm_model.files import check_not_inputs, check_output_path, write_files
from cpm_model.machine import BALL_CENTER_MM, CIRCLE_RADIUS_MM, nominal_params
from cpm_model.nominal import NominalModel
from cpm_model.param_files import load_params

__all__ = ["OUTPUT_FILES", "register"]

OUTPUT_FILES = ("metrics.json", "trace.csv", "polar.png")
"""Files `circle-test` writes into its output folder."""

_CONVENTIONS = {
    "frame": "commanded circle, centre and angles in the controller frame (base for nominal)",
    "angle": "phi from +a towards +b of the plane (a, b); ccw = phi increasing",
    "radial_error": "|p_act - c_act| - R, pivot c_act = truth.forward(controller.inverse(c))",
    "squareness": "alpha > 0 when the two axes are closed up (< 90 deg); dr = (R alpha/2) sin 2phi",
    "G": "circular_deviation_G_um is the larger of the ccw and cw values",
}


def _one(value: float) -> str:
    """One decimal, no negative zero."""
    return f"{round(value, 1) + 0.0:.1f}"


def _numbers(text: str, option: str, sizes: tuple[int, ...], what: str) -> list[float]:
    parts = [p.strip() for p in str(text).split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = None
    if values is None or len(values) not in sizes or not all(map(math.isfinite, values)):
        raise InputError(f"{option}: expected {what}, got {text!r}")
    return values


def _center(text: str | None) -> np.ndarray:
    if text is None:
        return np.array(BALL_CENTER_MM)
    return np.array(_numbers(text, "--center", (3,), "X,Y,Z in mm (three finite numbers)"))


def _per_axis(text: str | None, option: str, nonnegative: bool) -> list[float] | None:
    if text is None:
        return None
    values = _numbers(text, option, (1, 3), "one value or three comma-separated values in µm")
    if nonnegative and min(values) < 0:
        raise InputError(f"{option}: expected values >= 0 µm, got {text!r}")
    return values


def _sources(args, axes: tuple[int, int]):
    from analysis.error_sources import Backlash, ErrorSources, ServoLag

    backlash = _per_axis(args.backlash_um, "--backlash-um", nonnegative=True)
    lag = _per_axis(args.servo_lag_um, "--servo-lag-um", nonnegative=False)
    if backlash is None and lag is None:
        return None
    if backlash is not None and len(backlash) == 1:
        backlash = backlash * 3
    if lag is not None and len(lag) == 1:
        per_axis = [0.0, 0.0, 0.0]
        per_axis[axes[0]] = lag[0]
        lag = per_axis
    return ErrorSources(
        backlash=None if backlash is None else Backlash(backlash),
        servo_lag=None if lag is None else ServoLag(lag),
    )


def _spec(args):
    from analysis.circle import MAX_POINTS, MIN_POINTS, PLANES, CircleSpec

    plane = str(args.plane).upper()
    if plane not in PLANES:
        raise InputError(f"--plane: expected one of {', '.join(PLANES)}, got {args.plane!r}")
    if not math.isfinite(args.radius) or args.radius <= 0:
        raise InputError(f"--radius: expected a radius > 0 mm, got {args.radius:g}")
    if not MIN_POINTS <= args.points <= MAX_POINTS:
        raise InputError(f"--points: expected {MIN_POINTS} to {MAX_POINTS}, got {args.points}")
    return CircleSpec(
        radius_mm=args.radius, center_mm=_center(args.center), plane=plane, points=args.points
    )


def _out_paths(out: str, force: bool) -> dict[str, Path]:
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"--out {folder}: exists and is not a folder")
    paths = {name: folder / name for name in OUTPUT_FILES}
    if folder.is_dir():
        for path in paths.values():
            check_output_path(path, force)
    return paths


def _cmd_circle_test(args) -> int:
    from analysis.circle import run_circle_test
    from analysis.circle_metrics import circle_metrics
    from analysis.model_commands import model_of
    from analysis.plots import figure_png_bytes, polar_figure, trace_csv_text

    spec = _spec(args)
    sources = _sources(args, spec.axes)
    truth = model_of(load_params(args.truth))
    if args.controller is None:
        controller = NominalModel(nominal_params())
    else:
        controller = model_of(load_params(args.controller))
    paths = _out_paths(args.out, args.force)
    check_not_inputs([Path(args.out), *paths.values()], [args.truth, args.controller])

    test = run_circle_test(truth, controller, spec, sources)
    metrics = circle_metrics(test)
    report = metrics.to_dict()
    report["center_actual_mm"] = test.center_actual_mm.tolist()
    report["inputs"] = {
        "truth": str(args.truth),
        "controller": "nominal" if args.controller is None else str(args.controller),
        "circle": spec.to_dict(),
        "error_sources": {} if sources is None else sources.to_dict(),
    }
    report["conventions"] = _CONVENTIONS
    metrics_text = json.dumps(report, indent=2, allow_nan=False) + "\n"
    trace_text = trace_csv_text(test)
    png = figure_png_bytes(polar_figure(test, metrics))

    texts = {"metrics.json": metrics_text, "trace.csv": trace_text, "polar.png": png}
    write_files(args.out, texts, force=args.force)  # all or nothing
    m = metrics
    print(
        f"{spec.plane} R={spec.radius_mm:g} mm: max |radial error| "
        f"{_one(m.max_abs_radial_error_um)} um, G {_one(m.circular_deviation_G_um)} um, "
        f"G(b) {_one(m.bidirectional_G_um)} um, H {_one(m.hysteresis_H_um)} um, "
        f"squareness {_one(m.squareness_um_per_m)} um/m"
    )
    for path in paths.values():
        print(path)
    return 0


def register(sub) -> None:
    """Add the `circle-test` command to the `cpm` subparsers."""
    p = sub.add_parser(
        "circle-test",
        help="simulate a ball-bar circular test (ISO 230-4 metrics, polar plot)",
        description=(
            "Drive a commanded circle through a controller (nominal, or a calibration "
            "result = error compensation) into a simulated true machine and measure the "
            "radial deviation as a ball-bar would, CCW and CW. Writes DIR/metrics.json, "
            "DIR/trace.csv (angle_deg,direction,radial_error_um,x_mm,y_mm,z_mm with the "
            "commanded point in the controller frame) and DIR/polar.png."
        ),
    )
    p.add_argument(
        "--truth", required=True, metavar="FILE", help="simulated true machine (parameter file)"
    )
    p.add_argument(
        "--controller",
        metavar="FIT.json",
        help="controller kinematics (parameter file or calibration result; default nominal)",
    )
    p.add_argument("--plane", default="XY", help="XY, YZ or ZX (default XY)")
    p.add_argument(
        "--radius", type=float, default=CIRCLE_RADIUS_MM, help="radius [mm] (default 150)"
    )
    p.add_argument(
        "--center",
        metavar="X,Y,Z",
        help="centre [mm, controller frame] (default the fixed ball 430,430,-530; "
        "write --center=X,Y,Z when X is negative)",
    )
    p.add_argument("--points", type=int, default=360, help="points a revolution (default 360)")
    p.add_argument(
        "--backlash-um",
        metavar="B",
        help="reversal backlash [µm]: B for every actuator, or BX,BY,BZ",
    )
    p.add_argument(
        "--servo-lag-um",
        metavar="L",
        help="servo following error at the test feed [µm]: L for the plane's first axis "
        "only (a servo mismatch of L; equal lags on both axes hardly change the radius), "
        "or LX,LY,LZ",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=_cmd_circle_test)
