"""CLI command `twist-study`: the twist-angle error model study (paper section 6)."""

from __future__ import annotations

from cpm_model.files import check_folder_outputs_writable

from .command import Command
from .values import positive_float

__all__ = ["COMMANDS", "output_names"]


def output_names() -> tuple[str, ...]:
    """The files `twist-study` writes into its folder."""
    from analysis.twist_report import FIGURES

    return ("twist.json", "twist.md", *FIGURES)


def _cmd_twist_study(args) -> int:
    check_folder_outputs_writable(args.out, output_names(), args.force)
    from analysis.twist_report import write_twist_study
    from analysis.twist_study import run_twist_study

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
    p.set_defaults(func=_cmd_twist_study)


COMMANDS = (
    Command(
        "twist-study",
        "twist angles between revolute axes: rigid binding, compliant error, observability",
        _add_twist_study,
    ),
)
"""The `twist-study` command."""
