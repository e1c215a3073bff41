"""CLI command group `errors`: per-joint error models of the full closed chain."""

from __future__ import annotations

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import check_folder_outputs_writable

from .command import Command, add_actions
from .machine_option import add_machine_option, machine_inputs, machine_of
from .output import add_force_option, print_written

__all__ = ["COMMANDS", "MAX_COMPLIANCE_GRID", "MAX_GRID", "OUTPUT_FILES", "study_poses"]

OUTPUT_FILES = ("errors.json", "report.md")
"""Files `errors study` writes into its output folder."""

MAX_GRID = 14
"""errors study --grid: readings per axis at most (14^3 = 2744 poses). Measured with
``--errors all+placement`` (129 parameters, the largest model): 121 s of CPU and 0.38 GB
at 14, 60 s and 0.22 GB at 10; 20 (8000 poses) would take about 6 min."""

MAX_COMPLIANCE_GRID = 10
"""errors study --grid with a [stiffness] table: readings per axis at most (10^3 = 1000
poses). The compliant equilibria take ~0.13 s of CPU per pose: measured with the
parallelism_compliant example, 7 s at 3, 31 s at 6, 130 s and 0.16 GB at 10; 14 would
take about 6 min."""


def study_poses(grid: int, stiffness, source: str) -> int:
    """The poses of an `errors study` run (grid^3); InputError naming --grid beyond the
    cap of the run's kind (`MAX_GRID` rigid, `MAX_COMPLIANCE_GRID` with a stiffness)."""
    cap = MAX_GRID if stiffness is None else MAX_COMPLIANCE_GRID
    if grid > cap:
        why = f" with the [stiffness] table of {source}" if stiffness is not None else ""
        raise InputError(
            f"--grid: {grid} readings per axis ({grid**3} poses){why}: at most {cap} "
            f"({cap**3} poses)"
        )
    return grid**3


def _cmd_study(args) -> int:
    from cpm_model.joint_errors.model import PRESETS

    errors_file = None if args.errors in PRESETS else args.errors  # a preset is no file
    check_folder_outputs_writable(
        args.out, OUTPUT_FILES, args.force, inputs=[*machine_inputs(args), errors_file]
    )
    from analysis.error_studies.rigid_study import run_error_study, write_error_study
    from cpm_model.joint_errors.model import error_model
    from cpm_model.machines.stiffness import study_stiffness

    machine = machine_of(args)
    model = error_model(args.errors)
    stiffness, source = study_stiffness(errors_file, machine)
    study_poses(args.grid, stiffness, source)  # refused before any work
    try:
        study = run_error_study(
            machine,
            model,
            args.measure,
            seed=args.seed,
            grid=args.grid,
            stiffness=stiffness,
            stress_free_mm=args.stress_free_mm,
            misspec=args.misspec,
        )
    except InputError as exc:
        if str(exc).startswith("[stiffness]"):  # a value of the error-model file
            raise InputError(f"{args.errors}: {exc}") from None
        raise
    paths = write_error_study(study, args.out, force=args.force)
    if args.json:
        from .output import print_json

        print_json(study.record())
    else:
        head = study.headline
        print(f"compatible_platform_rank {head.compatible_platform_rank}")
        print(f"identifiable_rank {head.identifiable_rank}")
        return print_written(paths)


def _add_errors(p) -> None:
    from .values import center_mm, int_at_least

    p.description = "Per-joint error models of the full closed chain."
    sub = add_actions(p, "errors_command", "SUBCOMMAND")
    s = sub.add_parser(
        "study",
        help="rigid compatibility and identifiability of an error model",
        description=(
            "Linearise the closed chain with the error parameters of MODEL (a preset: all, "
            "all+placement; or an error-model TOML file) over a grid spanning the stroke box, "
            "at the machine's design and at a perturbed design (off the gamma = 0 saddle): "
            "compatible errors, those that move the platform, modes outside the plane model, "
            "and the rank identifiable from ball-bar lengths or positions. When the file (or, "
            "without one there, the machine file) has a [stiffness] table, also the compliant "
            "equilibrium (platform displacement, tilt, "
            "joint moments) and its sensitivity to the stress-free pose and the joint/link "
            "stiffness ratio; --misspec adds ball-bar calibration with the extended model and "
            "mis-specified ones. Writes errors.json and report.md into DIR."
        ),
    )
    s.add_argument("--errors", required=True, metavar="MODEL", help="preset or error-model file")
    add_machine_option(s)
    s.add_argument("--measure", choices=("ballbar", "position"), default="ballbar")
    s.add_argument("--seed", type=int, default=0, help="seed of the perturbed design")
    s.add_argument(
        "--grid",
        type=int_at_least(2, MAX_GRID, "readings per axis"),
        default=3,
        metavar="N",
        help="N per axis of the reading grid (N^3 poses, corners included)",
    )
    s.add_argument(
        "--stress-free-mm",
        type=center_mm,
        metavar="D1,D2,D3",
        help="readings of the stress-free assembly (default: the [stiffness] table's, or 0,0,0)",
    )
    s.add_argument(
        "--misspec",
        action="store_true",
        help="add calibration with the extended model and mis-specified ones (1-3 min)",
    )
    s.add_argument("--json", action="store_true", help="print the JSON record")
    s.add_argument("--out", required=True, metavar="DIR", help="output folder")
    add_force_option(s, "existing files")
    s.set_defaults(func=_cmd_study)


COMMANDS = (
    Command("errors", "per-joint error models: compatibility, identifiability", _add_errors),
)
"""The `errors` command group."""
