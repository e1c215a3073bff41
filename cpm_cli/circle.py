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

from cpm_model.files import check_folder_outputs_writable, write_files

from .command import Command
from .plausible import add_allow_implausible, params_flags
from .values import center_mm, int_at_least, per_axis_um, positive_float

__all__ = ["COMMANDS", "OUTPUT_FILES"]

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


def _sources(args, axes: tuple[int, int]):
    from analysis.error_sources import Backlash, ErrorSources, ServoLag

    backlash, lag = args.backlash_um, args.servo_lag_um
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
    import numpy as np

    from analysis.circle import CircleSpec
    from cpm_model.machine import BALL_CENTER_MM

    center = BALL_CENTER_MM if args.center is None else args.center
    return CircleSpec(
        radius_mm=args.radius, center_mm=np.array(center), plane=args.plane, points=args.points
    )


def _cmd_circle_test(args) -> int:
    paths = check_folder_outputs_writable(
        args.out, OUTPUT_FILES, args.force, inputs=[args.truth, args.controller]
    )
    from analysis.circle import run_circle_test
    from analysis.circle_metrics import circle_metrics
    from analysis.plots import figure_png_bytes, polar_figure, trace_csv_text
    from cpm_model.machine import nominal_params
    from cpm_model.nominal import NominalModel
    from cpm_model.param_files import load_params, model_of

    spec = _spec(args)
    sources = _sources(args, spec.axes)
    truth_params = load_params(args.truth)
    flags = params_flags(truth_params, args.truth, args)
    truth = model_of(truth_params)
    if args.controller is None:
        controller = NominalModel(nominal_params())
    else:
        controller_params = load_params(args.controller)
        flags += params_flags(controller_params, args.controller, args)
        controller = model_of(controller_params)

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
    if flags:
        report["flags"] = flags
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


def _add_circle_test(p) -> None:
    from analysis.circle import MAX_POINTS, MIN_POINTS, PLANES
    from cpm_model.machine import CIRCLE_RADIUS_MM

    p.description = (
        "Drive a commanded circle through a controller (nominal, or a calibration "
        "result = error compensation) into a simulated true machine and measure the "
        "radial deviation as a ball-bar would, CCW and CW. Writes DIR/metrics.json, "
        "DIR/trace.csv (angle_deg,direction,radial_error_um,x_mm,y_mm,z_mm with the "
        "commanded point in the controller frame) and DIR/polar.png."
    )
    p.add_argument(
        "--truth", required=True, metavar="FILE", help="simulated true machine (parameter file)"
    )
    p.add_argument(
        "--controller",
        metavar="FIT.json",
        help="controller kinematics (parameter file or calibration result; default nominal)",
    )
    p.add_argument(
        "--plane",
        type=str.upper,
        choices=tuple(PLANES),
        default="XY",
        metavar="PLANE",
        help="XY, YZ or ZX (default XY)",
    )
    p.add_argument(
        "--radius",
        type=positive_float("a radius > 0 mm"),
        default=CIRCLE_RADIUS_MM,
        help="radius [mm] (default 150)",
    )
    p.add_argument(
        "--center",
        type=center_mm,
        metavar="X,Y,Z",
        help="centre [mm, controller frame] (default the fixed ball 430,430,-530; "
        "write --center=X,Y,Z when X is negative)",
    )
    p.add_argument(
        "--points",
        type=int_at_least(MIN_POINTS, MAX_POINTS, "points"),
        default=360,
        help=f"points a revolution, {MIN_POINTS} to {MAX_POINTS} (default 360)",
    )
    p.add_argument(
        "--backlash-um",
        type=per_axis_um(nonnegative=True),
        metavar="B",
        help="reversal backlash [µm]: B for every actuator, or BX,BY,BZ",
    )
    p.add_argument(
        "--servo-lag-um",
        type=per_axis_um(nonnegative=False),
        metavar="L",
        help="servo following error at the test feed [µm]: L for the plane's first axis "
        "only (a servo mismatch of L; equal lags on both axes hardly change the radius), "
        "or LX,LY,LZ",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_circle_test)


COMMANDS = (
    Command(
        "circle-test",
        "simulate a ball-bar circular test (ISO 230-4 metrics, polar plot)",
        _add_circle_test,
    ),
)
"""The `circle-test` command."""
