"""CLI command group `machine`: write, check, show and draw a machine file.

    cpm machine init --out machine.toml [--force]
    cpm machine check FILE [--json]
    cpm machine show FILE
    cpm machine draw FILE --out machine.png [--reading D1,D2,D3] [--force]

`check` exits 2 with the failing limb and reading on stderr when the chain cannot
assemble somewhere in the stroke box (the report still goes to stdout).
"""

from __future__ import annotations

import sys

from cpm_model.core.exceptions import InputError

from .command import Command, add_actions
from .output import add_force_option, print_json
from .values import float_list

__all__ = ["COMMANDS"]


def _reading_mm(text: str) -> list[float]:
    """Actuator readings D1,D2,D3 [mm]."""
    return float_list(text, "three comma-separated readings D1,D2,D3 in mm", (3,))


def _cmd_init(args) -> int:
    from cpm_model.core.guarded_files import atomic_write_text, check_output_path
    from cpm_model.machines.machine_file import default_machine_toml

    check_output_path(args.out, args.force)
    path = atomic_write_text(args.out, default_machine_toml(), force=args.force)
    print(f"wrote {path}: the built-in machine; edit it, then run `cpm machine check {path}`")
    return 0


def _cmd_check(args) -> int:
    from cpm_model.machines.machine_check import check_machine
    from cpm_model.machines.machine_file import load_machine

    result = check_machine(load_machine(args.file))
    if args.json:
        print_json(result.to_json())
    else:
        print(result.text())
    if not result.assembles:
        print(f"cpm: error: {result.failure}", file=sys.stderr)
        return 2
    return 0


def _cmd_show(args) -> int:
    from cpm_model.machines.machine_check import machine_summary
    from cpm_model.machines.machine_file import load_machine

    print(machine_summary(load_machine(args.file)))
    return 0


def _cmd_draw(args) -> int:
    from analysis.drawings.machine_drawing import draw_machine
    from cpm_model.core.guarded_files import check_not_inputs, check_output_path
    from cpm_model.machines.machine_file import load_machine

    check_output_path(args.out, args.force)
    check_not_inputs([args.out], [args.file])
    spec = load_machine(args.file)
    try:
        path = draw_machine(spec, args.reading, args.out, force=args.force)
    except InputError as exc:
        if str(exc).startswith("reading:"):  # the reading does not suit this machine
            raise InputError(f"{args.file}: --{exc}") from None
        raise
    print(path)
    return 0


def _add_machine(p) -> None:
    p.description = (
        "A machine file (TOML, base frame, mm) states the strokes, d0, the three limbs "
        "and the ball-bar set-up of a 3-PRRR CPM; every machine-dependent command "
        "takes it with --machine FILE."
    )
    sub = add_actions(p, "action", "ACTION")

    q = sub.add_parser("init", help="write the built-in machine as a commented TOML file")
    q.add_argument("--out", required=True, metavar="FILE", help="output machine file (.toml)")
    add_force_option(q)
    q.set_defaults(func=_cmd_init)

    q = sub.add_parser("check", help="validate a machine file; does the chain assemble?")
    q.add_argument("file", metavar="FILE", help="machine file (TOML)")
    q.add_argument("--json", action="store_true", help="print the result as one JSON object")
    q.set_defaults(func=_cmd_check)

    q = sub.add_parser("show", help="print a summary of a machine file")
    q.add_argument("file", metavar="FILE", help="machine file (TOML)")
    q.set_defaults(func=_cmd_show)

    q = sub.add_parser("draw", help="render the machine at a reading to a PNG")
    q.add_argument("file", metavar="FILE", help="machine file (TOML)")
    q.add_argument("--out", required=True, metavar="PNG", help="output image (.png)")
    q.add_argument(
        "--reading",
        type=_reading_mm,
        metavar="D1,D2,D3",
        help="actuator readings [mm] (default: the centre of the stroke box)",
    )
    add_force_option(q)
    q.set_defaults(func=_cmd_draw)


COMMANDS = (Command("machine", "machine files: init, check, show, draw", _add_machine),)
"""The `machine` command group."""
