"""The `cpm` console entry point (`cpm` and `python -m cpm_cli` start here).

Ctrl-C is handled from the import of this module (the console script's first
statement), before the command line's modules are imported: until
:func:`cpm_cli.main.main` installs its own handler, an interrupt ends the process at
once with "cpm: interrupted" and exit code 130 (nothing has been written yet). Only
the interpreter's own start-up (the `site` module) comes before this and cannot be
covered here.
"""

from __future__ import annotations

import _signal  # the C module: no import time in which an interrupt could land
import os  # loaded by the interpreter's start-up already

__all__ = ["run"]

_EXIT_INTERRUPTED = 130


def _interrupted_early(signum, frame) -> None:
    os.write(2, b"cpm: interrupted\n")
    os._exit(_EXIT_INTERRUPTED)


def _install_early_handler() -> None:
    try:
        _signal.signal(_signal.SIGINT, _interrupted_early)
    except ValueError:  # not the main thread
        pass


_install_early_handler()  # at import: the console script imports this module first


def run() -> int:
    """Run the CLI with the early Ctrl-C handler in place; returns the exit code."""
    _install_early_handler()
    from cpm_cli.main import main

    return main()
