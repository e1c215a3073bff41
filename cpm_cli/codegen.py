"""CLI command `codegen`: C sources of a parameter set's kinematics."""

from __future__ import annotations

from pathlib import Path

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import check_folder_outputs_writable

from .command import Command
from .machine_option import add_machine_option, checked_params, machine_inputs, machine_of
from .output import add_force_option, print_written
from .plausible import add_allow_implausible

__all__ = ["COMMANDS", "output_names"]


def output_names(name: str) -> tuple[str, ...]:
    """The files `codegen --target NAME` writes into its folder."""
    from analysis.deployment.targets import target

    return target(name).files()


def _cmd_codegen(args) -> int:
    check_folder_outputs_writable(
        args.out, output_names(args.target), args.force, inputs=[args.params, *machine_inputs(args)]
    )
    from analysis.deployment.targets import target

    from .gravity import loaded_of

    chosen = target(args.target)
    if args.gravity and not chosen.gravity:
        raise InputError(f"--gravity: target {chosen.name!r} has no gravity compensation")
    machine = machine_of(args)
    params = checked_params(args.params, machine, args)
    source = Path(args.params).name
    loaded = loaded_of(args, machine, params)
    extra = {} if loaded is None else {"loaded": loaded[0]}
    paths = chosen.write(params, args.out, machine, args.force, source, **extra)
    return print_written(paths)


def _add_codegen(p) -> None:
    p.description = (
        "Write cpm_kinematics.c/.h (cpm_fk, cpm_ik, their parameterised variants, "
        "the ball-bar residual and its Jacobian), example.c and README.md into DIR; "
        "they build with `cc -O2 *.c -lm`. With --target linuxcnc: a LinuxCNC 2.9 "
        "kinematics module cpmkins.comp (halcompile), its README and a sample sim "
        "configuration."
    )
    p.add_argument(
        "--params",
        required=True,
        metavar="FILE",
        help="parameter file (reduced or plane; a calibration result works too)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument(
        "--target",
        default="c",
        metavar="NAME",
        help="a controller target (analysis.deployment.targets): c, CasADi C sources (default); "
        "linuxcnc, a LinuxCNC 2.9 kinematics module; or one a package registers",
    )
    add_force_option(p, "existing files")
    add_machine_option(p)
    add_allow_implausible(p)
    from .gravity import add_compensation_options

    add_compensation_options(p, codegen=True)
    p.set_defaults(func=_cmd_codegen)


COMMANDS = (
    Command(
        "codegen",
        "generate C code (CasADi) of the kinematics and the ball-bar residual",
        _add_codegen,
    ),
)
"""The `codegen` command."""
