"""CLI command `circle-test`: a simulated ball-bar circular test before/after compensation.

cpm circle-test --truth FILE [--controller FIT.json] [--plane XY] [--radius 150]
                [--center X,Y,Z] [--points 360] [--backlash-um B] [--servo-lag-um L]
                --out DIR [--force]

writes DIR/metrics.json, DIR/trace.csv and DIR/polar.png (DIR is created if
missing; existing files are refused without --force; every file is written
atomically and nothing is written when an input is bad).
"""

from __future__ import annotations

from cpm_model.core.guarded_files import check_folder_outputs_writable, json_text, write_files

from .command import Command
from .machine_option import add_machine_option, machine_inputs, machine_of, or_machine
from .output import add_force_option, print_written
from .plausible import add_allow_implausible, params_flags
from .values import center_mm, int_at_least, per_axis_um, positive_float

__all__ = [
    "COMMANDS",
    "OUTPUT_FILES",
    "add_pivot_options",
    "checked_pivot_options",
    "per_axis_offset_um",
]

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
    from analysis.circle_tests.error_sources import Backlash, ErrorSources, ServoLag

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


def _spec(args, machine):
    import numpy as np

    from analysis.circle_tests.simulation import CircleSpec

    center = or_machine(args.center, machine.ballbar.pivot_mm)
    return CircleSpec(
        radius_mm=args.radius, center_mm=np.array(center), plane=args.plane, points=args.points
    )


def _cmd_circle_test(args) -> int:
    paths = check_folder_outputs_writable(
        args.out,
        OUTPUT_FILES,
        args.force,
        inputs=[args.truth, args.controller, *machine_inputs(args)],
    )
    from analysis.circle_tests.metrics import circle_metrics
    from analysis.circle_tests.plots import figure_png_bytes, polar_figure, trace_csv_text
    from analysis.circle_tests.simulation import run_circle_test
    from cpm_model.kinematics.nominal_model import NominalModel
    from cpm_model.machines.machine_file import machine_record
    from cpm_model.machines.param_files import load_params, model_of

    machine = machine_of(args)
    spec = _spec(args, machine)
    sources = _sources(args, spec.axes)
    truth_params = load_params(args.truth, machine)
    flags = params_flags(truth_params, args.truth, args)
    truth = model_of(truth_params)
    if args.controller is None:
        controller = NominalModel(machine.nominal_params())
    else:
        controller_params = load_params(args.controller, machine)
        flags += params_flags(controller_params, args.controller, args)
        controller = model_of(controller_params)

    test = run_circle_test(truth, controller, spec, sources, machine=machine)
    centring = _centring(args, truth, controller, spec, test, machine)
    test = centring.test  # the test as the bar reads it at its pivot
    metrics = circle_metrics(test)
    report = metrics.to_dict()
    report["center_actual_mm"] = test.center_actual_mm.tolist()
    report["centring"] = _centring_dict(args, centring)
    report["frames"] = _frames(args)
    report["inputs"] = {
        "truth": str(args.truth),
        "controller": "nominal" if args.controller is None else str(args.controller),
        "circle": spec.to_dict(),
        "error_sources": {} if sources is None else sources.to_dict(),
    }
    record = machine_record(machine)
    if record is not None:
        report["inputs"]["machine"] = record
    report["conventions"] = _CONVENTIONS
    if flags:
        report["flags"] = flags
    metrics_text = json_text(report, "metrics.json")
    trace_text = trace_csv_text(test, frame=_frames(args)["commanded"])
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
    print(_centring_line(centring))
    return print_written(paths.values())


# --- pivot placement and the centring contribution (ISO 230-4 centre offset) --------------
def _centring(args, truth, controller, spec, test, machine):
    """The test read at the pivot placed as --pivot/--pivot-offset-um/--pivot-at-mm say."""
    from analysis.circle_tests.centring import PivotPlacement, centring_analysis
    from cpm_model.core.exceptions import InputError
    from cpm_model.kinematics.nominal_model import NominalModel

    offset = checked_pivot_options(args)
    if args.pivot == "calibrated" and args.controller is None:
        raise InputError("--pivot calibrated: give the calibrated controller with --controller")
    nominal = NominalModel(machine.nominal_params())
    where = PivotPlacement(args.pivot, nominal, controller, args.pivot_at_mm, offset)
    return centring_analysis(truth, controller, spec, placement=where, test=test)


def _centring_dict(args, centring) -> dict:
    out = centring.to_dict()
    out["placement"] = args.pivot
    out["pivot_mm"] = centring.test.center_actual_mm.tolist()
    out["pivot_frame"] = "truth"
    out["explanation"] = (
        "pivot_offset_mm: the pivot minus the machine's own position for the commanded centre "
        "(truth frame); centring contribution: the change of the radial trace it causes (first "
        "order -e.u, peak-to-valley 2|e_ab|); iso_centre_pivot_offset_um: the offset ISO 230-4's "
        "least-squares centre reports (plane axes); the metrics above are read at the pivot, "
        "max_abs_radial_error_centred_um with the pivot at the machine's own centre"
    )
    return out


def _frames(args) -> dict:
    from cpm_model.machines.param_files import load_params

    from .model import frame_of

    machine = machine_of(args)
    truth_frame = frame_of(load_params(args.truth, machine))
    ctrl_frame = (
        "base" if args.controller is None else frame_of(load_params(args.controller, machine))
    )
    return {
        "commanded": ctrl_frame,
        "center_actual_mm": truth_frame,
        "pivot_mm": truth_frame,
        "note": "commanded: the controller's frame (trace.csv x_mm,y_mm,z_mm, the circle's "
        "centre); center_actual_mm and the pivot: the true machine's frame",
    }


def _centring_line(centring) -> str:
    d = centring.to_dict()
    a, b = d["in_plane_offset_um"]
    ia, ib = d["iso_centre_pivot_offset_um"]
    return (
        f"centring: pivot offset ({_one(a)}, {_one(b)}) um in plane, "
        f"{_one(d['out_of_plane_offset_um'])} um out of plane; contribution max "
        f"{_one(d['centring_contribution_max_abs_um'])} um (p-v "
        f"{_one(d['centring_contribution_ptp_um'])} um); ISO 230-4 centre offset "
        f"({_one(ia)}, {_one(ib)}) um; centred max |radial error| "
        f"{_one(d['max_abs_radial_error_centred_um'])} um"
    )


def _add_circle_test(p) -> None:
    from analysis.circle_tests.simulation import MAX_POINTS, MIN_POINTS, PLANES
    from cpm_model.machines.builtin import CIRCLE_RADIUS_MM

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
        help="radius [mm] (default %(default)g)",
    )
    p.add_argument(
        "--center",
        type=center_mm,
        metavar="X,Y,Z",
        help="centre [mm, controller frame] (default the machine's ball-bar pivot, "
        "430,430,-530 built in; write --center=X,Y,Z when X is negative)",
    )
    p.add_argument(
        "--points",
        type=int_at_least(MIN_POINTS, MAX_POINTS, "points"),
        default=360,
        help=f"points a revolution, {MIN_POINTS} to {MAX_POINTS} (default %(default)s)",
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
    add_force_option(p, "existing files")
    add_pivot_options(p)
    add_machine_option(p)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_circle_test)


def add_pivot_options(p) -> None:
    """--pivot, --pivot-offset-um, --pivot-at-mm (circle-test and reproduce)."""
    p.add_argument(
        "--pivot",
        choices=("controller", "nominal", "calibrated", "fixed"),
        default="controller",
        help="where the bar's pivot is: centred with the controller under test (default), "
        "with the nominal or the calibrated controller at the centre, or fixed at --pivot-at-mm",
    )
    p.add_argument(
        "--pivot-offset-um",
        type=per_axis_offset_um,
        metavar="EX,EY,EZ",
        help="operator's offset of the pivot [µm, truth frame] (write --pivot-offset-um=-5,0,0 "
        "when EX is negative)",
    )
    p.add_argument(
        "--pivot-at-mm",
        type=center_mm,
        metavar="X,Y,Z",
        help="true pivot position for --pivot fixed [mm, truth frame]",
    )


def checked_pivot_options(args) -> list[float]:
    """The operator's offset of --pivot-offset-um [µm] (zeros without it), after refusing
    a --pivot-at-mm that --pivot fixed misses or another --pivot ignores (InputError)."""
    from cpm_model.core.exceptions import InputError

    if args.pivot == "fixed" and args.pivot_at_mm is None:
        raise InputError("--pivot fixed: give the ball's true position with --pivot-at-mm X,Y,Z")
    if args.pivot != "fixed" and args.pivot_at_mm is not None:
        raise InputError("--pivot-at-mm: applies to --pivot fixed only")
    return [0.0, 0.0, 0.0] if args.pivot_offset_um is None else list(args.pivot_offset_um)


def per_axis_offset_um(text: str) -> list[float]:
    """Three comma-separated offsets [µm]."""
    from .values import float_list

    return float_list(text, "three comma-separated offsets EX,EY,EZ in µm", (3,))


COMMANDS = (
    Command(
        "circle-test",
        "simulate a ball-bar circular test (ISO 230-4 metrics, polar plot)",
        _add_circle_test,
    ),
)
"""The `circle-test` command."""
