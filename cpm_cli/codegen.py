"""CLI command `codegen`: C sources of a parameter set's kinematics."""

from __future__ import annotations

from pathlib import Path

from cpm_model.files import check_not_inputs

from .command import Command

__all__ = ["COMMANDS"]


def _cmd_codegen(args) -> int:
    from analysis.codegen import GENERATED_FILES, write_sources
    from cpm_model.param_files import load_params

    out = Path(args.out)
    check_not_inputs([out, *(out / name for name in GENERATED_FILES)], [args.params])
    params = load_params(args.params)
    paths = write_sources(params, args.out, force=args.force, source=Path(args.params).name)
    for path in paths:
        print(path)
    return 0


def _add_codegen(p) -> None:
    p.description = (
        "Write cpm_kinematics.c/.h (cpm_fk, cpm_ik, their parameterised variants, "
        "the ball-bar residual and its Jacobian), example.c and README.md into DIR; "
        "they build with `cc -O2 *.c -lm`."
    )
    p.add_argument(
        "--params",
        required=True,
        metavar="FILE",
        help="parameter file (reduced or plane; a calibration result works too)",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    p.set_defaults(func=_cmd_codegen)


COMMANDS = (
    Command(
        "codegen",
        "generate C code (CasADi) of the kinematics and the ball-bar residual",
        _add_codegen,
    ),
)
"""The `codegen` command."""
