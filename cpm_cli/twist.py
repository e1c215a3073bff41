"""CLI command `twist-study`: the twist-angle error model study (paper section 6)."""

from __future__ import annotations

from pathlib import Path

from calibration.cli_values import finite_float
from cpm_model.errors import InputError
from cpm_model.files import check_output_path
from cpm_model.twist_compliant import DEFAULT_BENDING_STIFFNESS_NM_PER_RAD

__all__ = ["register"]


def _check_outputs(out: str, force: bool) -> None:
    """Refuse, before the (long) study, an output folder that is a file or holds outputs."""
    from analysis.twist_report import FIGURES

    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InputError(f"{folder}: exists and is not a folder (expected an output folder)")
    if folder.is_dir():
        for name in ("twist.json", "twist.md", *FIGURES):
            check_output_path(folder / name, force)


def _cmd_twist_study(args) -> int:
    from analysis.twist_report import write_twist_study
    from analysis.twist_study import run_twist_study

    if args.max_twist_deg <= 0:
        raise InputError(f"--max-twist-deg: expected > 0 deg, got {args.max_twist_deg}")
    if args.stiffness <= 0:
        raise InputError(f"--stiffness: expected > 0 N·m/rad, got {args.stiffness}")
    _check_outputs(args.out, args.force)
    study = run_twist_study(args.max_twist_deg, args.stiffness, quick=args.quick)
    for path in write_twist_study(study, args.out, force=args.force):
        print(path)
    return 0


def register(sub) -> None:
    """Add the `twist-study` command to the `cpm` subparsers."""
    p = sub.add_parser(
        "twist-study",
        help="twist angles between revolute axes: rigid binding, compliant error, observability",
        description=(
            "Sweep twists up to T deg (all six equal) over the stroke box: rigid least-squares "
            "closure residual (Pinocchio and CasADi/IPOPT), compliant equilibrium (platform "
            "error, joint torques), ball-bar observability; writes twist.json, twist.md and "
            "PNG figures into DIR."
        ),
    )
    p.add_argument(
        "--max-twist-deg", type=finite_float, default=0.05, metavar="T", help="largest twist [deg]"
    )
    p.add_argument(
        "--stiffness",
        type=finite_float,
        default=DEFAULT_BENDING_STIFFNESS_NM_PER_RAD,
        metavar="K",
        help="bending stiffness per bending DOF [N·m/rad]",
    )
    p.add_argument("--quick", action="store_true", help="coarser workspace grid")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=_cmd_twist_study)
