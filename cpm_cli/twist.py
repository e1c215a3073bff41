"""CLI command `twist-study`: the twist-angle error model study (paper section 6)."""

from __future__ import annotations

from cpm_model.errors import InputError
from cpm_model.files import check_folder_outputs_writable

from .command import Command
from .machine_option import add_machine_option, machine_of
from .values import positive_float

__all__ = ["COMMANDS", "output_names"]


def output_names() -> tuple[str, ...]:
    """The files `twist-study` writes into its folder."""
    from analysis.twist_report import FIGURES

    return ("twist.json", "twist.md", *FIGURES)


def _default_machine_only(args) -> None:
    """The twist study is built on the default machine's geometry, ball-bar set-up and
    compliance model throughout; refuse another machine rather than mix the two."""
    if args.machine is None:
        return
    from cpm_model.machine_file import machine_record

    machine = machine_of(args)
    if machine_record(machine) is not None:
        raise InputError(
            f"{args.machine}: twist-study runs on the built-in machine only (its twist "
            f"geometry, compliance and ball-bar set-up are those of the prototype); "
            f"machine {machine.name!r} (fingerprint {machine.fingerprint()}) differs"
        )


def _cmd_twist_study(args) -> int:
    check_folder_outputs_writable(args.out, output_names(), args.force)
    from analysis.twist_report import write_twist_study
    from analysis.twist_study import run_twist_study

    _default_machine_only(args)
    study = run_twist_study(args.max_twist_deg, args.stiffness, quick=args.quick)
    for path in write_twist_study(study, args.out, force=args.force):
        print(path)
    return 0


def _add_twist_study(p) -> None:
    from cpm_model.twist_compliant import DEFAULT_BENDING_STIFFNESS_NM_PER_RAD

    p.description = (
        "Sweep twists up to T deg (all six equal) over the stroke box: rigid least-squares "
        "closure residual (Pinocchio and CasADi/IPOPT), compliant equilibrium (platform "
        "error, joint torques), ball-bar observability; writes twist.json, twist.md and "
        "PNG figures into DIR."
    )
    p.add_argument(
        "--max-twist-deg",
        type=positive_float("a finite twist > 0 deg"),
        default=0.05,
        metavar="T",
        help="largest twist [deg]",
    )
    p.add_argument(
        "--stiffness",
        type=positive_float("a finite stiffness > 0 N·m/rad"),
        default=DEFAULT_BENDING_STIFFNESS_NM_PER_RAD,
        metavar="K",
        help="bending stiffness per bending DOF [N·m/rad]",
    )
    p.add_argument("--quick", action="store_true", help="coarser workspace grid")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    add_machine_option(p)
    p.set_defaults(func=_cmd_twist_study)


COMMANDS = (
    Command(
        "twist-study",
        "twist angles between revolute axes: rigid binding, compliant error, observability",
        _add_twist_study,
    ),
)
"""The `twist-study` command."""
