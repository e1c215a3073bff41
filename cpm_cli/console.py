"""The `cpm` console entry point (`cpm` and `python -m cpm_cli` start here).

Ctrl-C is handled from the first statement of :func:`run`, before the command
line's modules are imported: until :func:`cpm_cli.main.main` installs its own
handler, an interrupt ends the process at once with "cpm: interrupted" and exit
code 130 (nothing has been written yet). Only the interpreter's own start-up
(the `site` module) comes before this and cannot be covered here.
"""

from __future__ import annotations

import os
import signal

__all__ = ["run"]

_EXIT_INTERRUPTED = 130


def _interrupted_early(signum, frame) -> None:
    os.write(2, b"cpm: interrupted\n")
    os._exit(_EXIT_INTERRUPTED)


def run() -> int:
    """Install the early Ctrl-C handler, then run the CLI; returns the exit code."""
    try:
        signal.signal(signal.SIGINT, _interrupted_early)
    except ValueError:  # not the main thread
        pass
    from cpm_cli.main import main

    return main()
