"""A `cpm` subcommand as the parser sees it before it runs."""

from __future__ import annotations

from collections import namedtuple

__all__ = ["Command", "add_actions"]

Command = namedtuple("Command", ["name", "help", "add_arguments"])
Command.__doc__ = """A subcommand (immutable): its name, its one-line help and the function
that adds its options.

`add_arguments(parser)` adds the options (and may set `parser.description`) and sets
the default `func(args) -> exit code`; the CLI calls it only for the command it runs
(or for all when the whole parser is built), so it may import what the options'
defaults need. A named tuple rather than a dataclass: `dataclasses` imports `inspect`,
which would be the largest module `cpm --help` loads.
"""


def add_actions(parser, dest: str, metavar: str, **options):
    """The required choice of a command's actions (``cpm machine ACTION``, ``cpm calibrate
    CAMPAIGN``): argparse subparsers of `parser` storing the choice in ``args.<dest>``;
    `options` go to ``add_subparsers``."""
    sub = parser.add_subparsers(dest=dest, metavar=metavar, **options)
    sub.required = True
    return sub
