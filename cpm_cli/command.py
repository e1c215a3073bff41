"""A `cpm` subcommand as the parser sees it before it runs."""

from __future__ import annotations

import argparse
from collections.abc import Callable
from dataclasses import dataclass

__all__ = ["Command"]


@dataclass(frozen=True)
class Command:
    """A subcommand: its name, its one-line help and the function that adds its options.

    `add_arguments(parser)` adds the options (and may set `parser.description`) and
    sets the default `func(args) -> exit code`; the CLI calls it only for the command
    it runs (or for all when the whole parser is built), so the options' defaults may
    import the libraries the command needs.
    """

    name: str
    help: str
    add_arguments: Callable[[argparse.ArgumentParser], None]
