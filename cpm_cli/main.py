"""The `cpm` command line.

Exit codes: 0 success, 2 bad input or an unreadable/unwritable file (one line
on stderr), 3 a solver did not converge, 130 interrupted (Ctrl-C), 141 standard
output closed early (e.g. `cpm ... | head -1`: nothing printed, as other Unix
tools killed by SIGPIPE). `--debug` shows the traceback of an error instead of
one line.
Each module of this package listed in `_COMMAND_MODULES` lists its subcommands in
`COMMANDS`; a command's options are added only when it runs (so `cpm --help` loads
no numerical library), and the command functions import the libraries they run.
"""

from __future__ import annotations

import argparse
import importlib
import io
import os
import signal
import sys

from cpm_cli.command import add_actions
from cpm_model.core.exceptions import ConvergenceError, CpmError, InputError

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_BROKEN_PIPE",
    "EXIT_INTERRUPTED",
    "EXIT_NOT_CONVERGED",
    "EXIT_OK",
    "build_parser",
    "main",
]

EXIT_OK = 0
EXIT_BAD_INPUT = 2
EXIT_NOT_CONVERGED = 3
EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
"""128 + SIGPIPE: what a shell reports for a program that wrote to a closed pipe."""

_COMMAND_MODULES = (
    "cpm_cli.model",
    "cpm_cli.codegen",
    "cpm_cli.circle",
    "cpm_cli.export",
    "cpm_cli.reproduce",
    "cpm_cli.calibrate",
    "cpm_cli.plan",
    "cpm_cli.twist",
    "cpm_cli.errors",
    "cpm_cli.machine",
    "cpm_cli.campaign",
)


class _Parser(argparse.ArgumentParser):
    """argparse that reports usage errors as one line and exit code 2."""

    def error(self, message: str):
        if message.endswith("expected one argument"):
            message += " (write --option=VALUE for a value that starts with '-')"
        raise InputError(f"{self.prog}: {message}")


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `cpm` parser: every subcommand listed with the options of all of them; when
    `command` names a subcommand, that one alone with its options (all a run of it
    parses; each subparser costs argparse ~0.4 ms of gettext look-ups); when `command`
    names none (``cpm --help``, a misspelt name), every subcommand without options."""
    parser = _Parser(prog="cpm", description="3-PRRR Cartesian Parallel Manipulator toolkit")
    parser.add_argument("--debug", action="store_true", help="show tracebacks of errors")
    sub = add_actions(parser, "command", "COMMAND", parser_class=_Parser)
    commands = [cmd for name in _COMMAND_MODULES for cmd in importlib.import_module(name).COMMANDS]
    named = [cmd for cmd in commands if cmd.name == command]
    for cmd in named or commands:
        p = sub.add_parser(cmd.name, help=cmd.help)
        if command is None or command == cmd.name:
            cmd.add_arguments(p)
    return parser


def _command_of(argv: list[str]) -> str:
    """The subcommand named in argv: its first word that is not an option (of `cpm`,
    which takes no values), or "" when there is none."""
    return next((arg for arg in argv if not arg.startswith("-")), "")


class _SigintSeen:
    """Records Ctrl-C: IPOPT (through CasADi) turns it into a failed solve, so a
    ConvergenceError after Ctrl-C is reported as an interruption (exit 130)."""

    def __init__(self) -> None:
        self.seen = False
        self._previous = None

    def __enter__(self):
        try:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        except ValueError:  # not the main thread: leave the handler alone
            self._previous = None
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)

    def _handle(self, signum, frame):
        self.seen = True
        raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit code."""
    argv = sys.argv[1:] if argv is None else argv
    try:
        with _SigintSeen() as sigint:
            try:
                return _run(argv, sigint)
            finally:
                sys.stdout.flush()  # a closed pipe is found here, not at exit
    except BrokenPipeError:
        _discard_stdout()
        return EXIT_BROKEN_PIPE


def _discard_stdout() -> None:
    """Point standard output at the null device, so the exit flush cannot fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError, io.UnsupportedOperation):
        pass


def _run(argv: list[str], sigint: _SigintSeen) -> int:
    debug = "--debug" in argv
    try:
        args = build_parser(_command_of(argv)).parse_args(argv)
        return int(args.func(args) or EXIT_OK)
    except ConvergenceError as exc:
        if sigint.seen:
            print("cpm: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        if debug:
            raise
        print(f"cpm: not converged: {exc}", file=sys.stderr)
        return EXIT_NOT_CONVERGED
    except CpmError as exc:
        if debug:
            raise
        print(f"cpm: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except BrokenPipeError:  # stdout closed by the reader: main() exits quietly
        raise
    except OSError as exc:  # reading or writing failed: permission, disk full, ...
        if debug:
            raise
        where = f"{exc.filename}: " if exc.filename else ""
        reason = exc.strerror or exc.__class__.__name__
        print(f"cpm: error: {where}{reason}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("cpm: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception:
        # An interrupt raised inside an extension module's import (numpy turns it into
        # ImportError) still ends as an interrupt; any other error is a bug: re-raised.
        if sigint.seen and not debug:
            print("cpm: interrupted", file=sys.stderr)
            return EXIT_INTERRUPTED
        raise
