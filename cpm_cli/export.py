"""CLI command `export`: a calibrated model as a full-chain URDF (+ loop YAML) or MJCF."""

from __future__ import annotations

from pathlib import Path

from cpm_model.core.exceptions import GeometryError, InputError
from cpm_model.core.guarded_files import check_outputs_writable

from .command import Command
from .machine_option import add_machine_option, checked_params, machine_inputs, machine_of
from .output import add_force_option, print_written
from .plausible import add_allow_implausible

__all__ = ["COMMANDS"]


def _check_outputs(args) -> None:
    from analysis.deployment.robot_export import export_paths

    paths = export_paths(args.out, args.format)
    check_outputs_writable(
        paths.values(), args.force, inputs=[args.params, *machine_inputs(args)], make_dirs=True
    )


def _cmd_export(args) -> int:
    _check_outputs(args)
    from analysis.deployment.robot_export import export_robot

    params_path = Path(args.params)
    machine = machine_of(args)
    params = checked_params(params_path, machine, args)
    try:
        written = export_robot(
            params,
            args.out,
            args.format,
            force=args.force,
            machine=machine,
        )
    except GeometryError as exc:
        raise InputError(f"{params_path}: cannot build a full chain: {exc}") from None
    return print_written(written)


def _add_export(p) -> None:
    from analysis.deployment.robot_export import EXPORT_FORMATS

    p.description = (
        "Write a robot description whose exact plane model is the parameter file's "
        "(a plane file: base frame; a reduced file: its reduced frame). "
        "--format urdf writes PATH (.urdf) and its loop YAML next to it (same stem, "
        ".yaml); --format mjcf writes PATH (.xml, e.g. .mjcf.xml). A per-axis "
        "reading scale k_i (the scale model) goes to the transmission: joint position = "
        "k_i x reading (URDF SimpleTransmission mechanicalReduction 1/k_i, MJCF actuator "
        "gear 1/k_i); a missing folder of PATH is created. Unidentifiable "
        "parts (link lengths, tilt of the rails about the revolute axes, which "
        "offset carries n_i) follow the conventions of analysis.deployment.robot_export."
    )
    p.add_argument(
        "--params",
        required=True,
        metavar="FILE",
        help="parameter file (reduced or plane; a calibration result works too)",
    )
    p.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="description format")
    p.add_argument("--out", required=True, metavar="PATH", help="output file (.urdf or .xml)")
    add_force_option(p, "existing files")
    add_machine_option(p)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_export)


COMMANDS = (
    Command(
        "export", "write a full-chain URDF (+ loop YAML) or MJCF of a calibrated model", _add_export
    ),
)
"""The `export` command."""
