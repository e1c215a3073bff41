"""CLI command `twist-study`: the twist-angle error model study (paper section 6), run
on the error-model framework with the error-model file error_models/twist.toml, on the
`--machine` file's machine (default: the built-in prototype)."""

from __future__ import annotations

from pathlib import Path

from cpm_model.core.guarded_files import check_folder_outputs_writable

from .command import Command
from .machine_option import add_machine_option, machine_inputs, machine_of
from .output import add_force_option, print_written
from .values import positive_float

__all__ = ["COMMANDS", "output_names"]

# cpm_model.joint_errors.model.example_error_model_path("twist"), without importing it for --help
_DEFAULT_ERRORS = Path(__file__).resolve().parents[1] / "cpm_model" / "error_models" / "twist.toml"


def output_names() -> tuple[str, ...]:
    """The files `twist-study` writes into its folder."""
    from analysis.error_studies.parallelism_report import FIGURES

    return ("twist.json", "twist.md", *FIGURES)


def _cmd_twist_study(args) -> int:
    errors = Path(args.errors) if args.errors is not None else _DEFAULT_ERRORS
    check_folder_outputs_writable(
        args.out, output_names(), args.force, inputs=[errors, *machine_inputs(args)]
    )
    from analysis.error_studies.parallelism_report import write_twist_study
    from analysis.error_studies.parallelism_study import run_parallelism_study

    study = run_parallelism_study(
        machine_of(args), args.max_twist_deg, args.stiffness, quick=args.quick, model_path=errors
    )
    return print_written(write_twist_study(study, args.out, force=args.force))


def _add_twist_study(p) -> None:
    p.description = (
        "Sweep twists, and in-plane tilts, up to T deg (all six equal) over the stroke box on "
        "the error-model framework: rigid least-squares closure residual (CasADi error chain "
        "and Pinocchio), compliant equilibrium (platform error, joint moments; link stiffness "
        "and stress-free pose varied), ball-bar observability in the fit's own parameters, "
        "calibration with twist, all on the machine (its geometry, strokes, ball-bar set-up and "
        "accuracy; truth: the paper's beta', dq on its d0); writes twist.json, twist.md and "
        "PNG figures into DIR."
    )
    p.add_argument(
        "--max-twist-deg",
        type=positive_float("a finite twist > 0 deg"),
        default=0.05,
        metavar="T",
        help="largest twist (and tilt) [deg]",
    )
    p.add_argument(
        "--stiffness",
        type=positive_float("a finite stiffness > 0 N·m/rad"),
        default=None,
        metavar="K",
        help="bending stiffness of every joint bearing [N·m/rad] (default: the error-model "
        "file's bearing_Nm_per_rad, 5e4 in error_models/twist.toml)",
    )
    p.add_argument(
        "--errors",
        default=None,
        metavar="FILE",
        help="error-model file with twist and/or tilt parameters and a [stiffness] table "
        "(default: the twist.toml cpm ships, error_models/twist.toml in a clone)",
    )
    p.add_argument("--quick", action="store_true", help="coarser workspace grid")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_force_option(p, "existing files")
    add_machine_option(p)
    p.set_defaults(func=_cmd_twist_study)


COMMANDS = (
    Command(
        "twist-study",
        "twist and tilt of the revolute axes: rigid binding, compliant error, observability",
        _add_twist_study,
    ),
)
"""The `twist-study` command."""
