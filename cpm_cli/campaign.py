"""CLI command group `campaign`: run a measurement campaign with the controller.

    cpm campaign program --poses POSES.csv --target linuxcnc --out campaign.ngc
        [--params FIT.json] [--dwell-s S] [--approach-mm MM] [--approach-dir=-z]
        [--feed-mm-min F] [--machine FILE] [--force]
    cpm campaign merge --joints LOG.csv --readings READINGS.csv --out MEAS.csv
        [--settle-um UM] [--min-samples N] [--machine FILE] [--force]
    cpm campaign import EXPORT --out READINGS.csv (--layout NAME | --columns SPEC)
        [--units um|mm|inch] [--decimal-comma] [--delimiter C] [--skip-lines N]

The file layouts are in `calibration.campaigns.program`, `calibration.campaigns.log_merge`
and `calibration.campaigns.instrument_import`; the walk-through is docs/campaign.md.
"""

from __future__ import annotations

from .command import Command, add_actions
from .machine_option import add_machine_option, checked_params, machine_inputs, machine_of
from .output import add_force_option
from .plausible import add_allow_implausible
from .values import int_at_least, nonnegative_float, positive_float

__all__ = ["COMMANDS"]


def _cmd_program(args) -> int:
    from calibration.campaigns.program import (
        INDEX_PIN,
        ProgramSpec,
        approach_direction,
        campaign_program,
        read_poses,
    )
    from cpm_model.core.guarded_files import atomic_write_text, check_outputs_writable

    inputs = [args.poses, *([args.params] if args.params else []), *machine_inputs(args)]
    check_outputs_writable([args.out], args.force, inputs=inputs)
    machine = machine_of(args)
    spec = ProgramSpec(
        dwell_s=args.dwell_s,
        approach_mm=args.approach_mm,
        approach_dir=approach_direction(args.approach_dir),
        feed_mm_min=args.feed_mm_min,
    )
    params = None if args.params is None else checked_params(args.params, machine, args)
    poses = read_poses(args.poses, machine)
    program = campaign_program(
        poses, machine, spec, params, source=str(args.poses), params_source=args.params
    )
    path = atomic_write_text(args.out, program.text, force=args.force)
    print(
        f"wrote {path}: {program.n_poses} poses, {program.kinematics} kinematics, world frame "
        f"{program.frame}; pose index on {INDEX_PIN} (M68 E0 Q<pose>, 0 between poses)"
    )
    return 0


def _add_program(q) -> None:
    q.description = (
        "Write a LinuxCNC G-code program that visits the poses of a plan (cpm plan's "
        "POSES.csv) in order, in the controller's world coordinates (nominal p = d + d0, "
        "or the calibrated model of --params), with a unidirectional approach, a dwell and "
        "the pose index on motion.analog-out-00 (M68 E0 Q<pose>). Refuses a pose or an "
        "approach point outside the strokes."
    )
    q.add_argument("--poses", required=True, metavar="CSV", help="the plan's POSES.csv")
    q.add_argument("--out", required=True, metavar="NGC", help="output program (.ngc)")
    q.add_argument("--target", choices=("linuxcnc",), default="linuxcnc", help="controller dialect")
    q.add_argument(
        "--params",
        metavar="FILE",
        help="the parameter file the controller runs (default: nominal kinematics)",
    )
    q.add_argument(
        "--dwell-s",
        type=positive_float("a dwell > 0 s"),
        default=2.0,
        help="dwell at each pose [s] (2)",
    )
    q.add_argument(
        "--approach-mm",
        type=nonnegative_float("an approach length >= 0 mm"),
        default=0.5,
        help="length of the final approach [mm] (0.5: inside the 1 mm stroke margin of cpm plan)",
    )
    q.add_argument(
        "--approach-dir",
        default="-z",
        metavar="DIR",
        help="direction of the final approach, world frame: x, -y, +z or UX,UY,UZ "
        "(default -z; write --approach-dir=-x for a value that starts with '-')",
    )
    q.add_argument(
        "--feed-mm-min",
        type=positive_float("a feed > 0 mm/min"),
        default=1000.0,
        help="feed of every move [mm/min] (1000)",
    )
    add_force_option(q)
    add_machine_option(q)
    add_allow_implausible(q)
    q.set_defaults(func=_cmd_program)


def _cmd_merge(args) -> int:
    from calibration.campaigns.log_merge import (
        SettleSpec,
        merge_campaign,
        read_joint_log,
        read_pose_readings,
    )
    from calibration.campaigns.measurements import write_ballbar_csv
    from cpm_model.core.guarded_files import check_outputs_writable

    inputs = [args.joints, args.readings, *machine_inputs(args)]
    check_outputs_writable([args.out], args.force, inputs=inputs)
    machine = machine_of(args)
    settle = SettleSpec(settle_um=args.settle_um, min_samples=args.min_samples)
    log = read_joint_log(args.joints, machine)
    readings = read_pose_readings(args.readings, machine)
    merged = merge_campaign(log, readings, machine, settle)
    path = write_ballbar_csv(merged.measurements, args.out, force=args.force, machine=machine)
    print(
        f"wrote {path}: {merged.n_poses} poses; settled samples a pose "
        f"{int(merged.samples.min())}-{int(merged.samples.max())}, their spread at most "
        f"{float(merged.spread_um.max()):.3g} um"
    )
    return 0


def _add_merge(q) -> None:
    q.description = (
        "Merge the controller's joint log (t_s,pose_index,j0_mm,j1_mm,j2_mm[,settled]) with the "
        "instrument's readings (pose_index,length_mm) into a ball-bar campaign CSV: the "
        "joints are the mean of each pose's settled samples (the reached joints, not the "
        "commanded ones)."
    )
    q.add_argument("--joints", required=True, metavar="LOG", help="joint log CSV")
    q.add_argument("--readings", required=True, metavar="CSV", help="readings per pose CSV")
    q.add_argument("--out", required=True, metavar="CSV", help="output ball-bar campaign CSV")
    q.add_argument(
        "--settle-um",
        type=positive_float("a spread > 0 um"),
        default=1.0,
        help="largest spread of a pose's settled samples, each joint [um] (1)",
    )
    q.add_argument(
        "--min-samples",
        type=int_at_least(1),
        default=5,
        help="fewest settled samples a pose needs (5)",
    )
    add_force_option(q)
    add_machine_option(q)
    q.set_defaults(func=_cmd_merge)


_DELIMITERS = {",": ",", ";": ";", "tab": "\t", "space": " "}


def _cmd_import(args) -> int:
    from calibration.campaigns.instrument_import import (
        ImportSpec,
        import_export,
        imported_csv_text,
        layout_spec,
        parse_columns,
    )
    from cpm_model.core.exceptions import InputError
    from cpm_model.core.guarded_files import atomic_write_text, check_outputs_writable

    if (args.layout is None) == (args.columns is None):
        raise InputError("cpm campaign import: expected one of --layout NAME or --columns SPEC")
    check_outputs_writable([args.out], args.force, inputs=[args.export])
    options = {
        "units": args.units,
        "decimal_comma": args.decimal_comma,
        "delimiter": None if args.delimiter is None else _DELIMITERS[args.delimiter],
        "header_lines": args.header_lines,
        "nominal_mm": args.nominal_mm,
    }
    if args.layout is not None:
        spec = layout_spec(args.layout, **options)
    else:
        spec = ImportSpec(
            columns=parse_columns(args.columns),
            **{k: v for k, v in options.items() if v is not None},
        )
    table = import_export(args.export, spec)
    path = atomic_write_text(args.out, imported_csv_text(table), force=args.force)
    what = "readings (pose_index,length_mm)" if table.kind == "readings" else "points"
    print(f"wrote {path}: {table.pose_index.size} {what} from {args.export}, units {spec.units}")
    return 0


def _add_import(q) -> None:
    q.description = (
        "Read an instrument export (ball-bar readings or tracker points) with a declared "
        "column mapping, units and number format, and write cpm's readings file "
        "(pose_index,length_mm, for `cpm campaign merge`) or points file "
        "(pose_index,x_mm,y_mm,z_mm[,t_s], the instrument's frame)."
    )
    q.add_argument("export", metavar="EXPORT", help="the instrument's export (text)")
    q.add_argument("--out", required=True, metavar="CSV", help="output CSV")
    q.add_argument(
        "--layout",
        metavar="NAME",
        help="a named layout: tracker-points, tracker-points-eu, ballbar-readings",
    )
    q.add_argument(
        "--columns",
        metavar="SPEC",
        help="FIELD=COLUMN pairs, COLUMN a 1-based number or a header name: "
        "pose=1,length=3 or name=Name,x=X,y=Y,z=Z,time=Time",
    )
    q.add_argument("--units", metavar="UNIT", help="um, mm or inch: lengths/coordinates (mm)")
    q.add_argument("--decimal-comma", action="store_true", default=None, help="numbers written 1,5")
    q.add_argument("--delimiter", choices=tuple(_DELIMITERS), help="cell separator (,)")
    q.add_argument(
        "--header-lines",
        type=int_at_least(0),
        help="lines before the data; names are looked up in the last (1)",
    )
    q.add_argument(
        "--nominal-mm",
        type=nonnegative_float("a nominal bar length >= 0 mm"),
        help="add this length [mm] to each reading (an export of deviations from nominal)",
    )
    add_force_option(q)
    q.set_defaults(func=_cmd_import)


def _add_campaign(p) -> None:
    p.description = (
        "Run a measurement campaign with the controller: the program that visits the "
        "planned poses, the merge of the controller's joint log with the instrument's "
        "readings, and the import of instrument exports."
    )
    sub = add_actions(p, "action", "ACTION")
    _add_program(sub.add_parser("program", help="G-code that visits the planned poses"))
    _add_merge(sub.add_parser("merge", help="joint log + readings -> ball-bar campaign CSV"))
    _add_import(sub.add_parser("import", help="instrument export -> readings or points CSV"))


COMMANDS = (
    Command("campaign", "campaigns with the controller: program, merge, import", _add_campaign),
)
"""The `campaign` command group."""
