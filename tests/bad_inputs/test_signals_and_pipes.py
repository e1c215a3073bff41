"""Ctrl-C from the first moments of a run and a reader that closes the pipe early.

Fresh `cpm` processes started as the console script starts them
(`cpm_cli.console.run`): an interrupt at any moment never shows a traceback of
the package's code; once the package's first module runs it is "cpm:
interrupted", exit 130, nothing written. Writing to a closed pipe exits 141
quietly.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .test_cli_corpus import CORPUS

ROOT = Path(__file__).resolve().parents[2]
_CONSOLE = "import sys; from cpm_cli.console import run; sys.exit(run())"


def _env() -> dict[str, str]:
    return {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }


def _default_sigint() -> None:
    # A shell's background job inherits SIGINT ignored; a terminal's foreground
    # process, which these tests stand for, has the default disposition.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(argv: list[str], cwd: Path) -> subprocess.Popen:
    """`cpm ARGV` through the console entry point, stdout and stderr piped."""
    return subprocess.Popen(
        [sys.executable, "-c", _CONSOLE, *argv],
        cwd=cwd,
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
    )


def _interrupt(argv: list[str], cwd: Path, wait) -> tuple[int, str]:
    """Start `cpm ARGV`, Ctrl-C it once `wait(proc)` returns; (exit code, stderr)."""
    proc = _start(argv, cwd)
    try:
        wait(proc)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:  # never left running behind a failed test
            proc.kill()
            proc.communicate()
    return proc.returncode, err


def _interrupt_after(delay_s: float, argv: list[str], cwd: Path) -> tuple[int, str]:
    return _interrupt(argv, cwd, lambda proc: time.sleep(delay_s))


_PACKAGES = ("cpm_cli", "cpm_model", "calibration", "analysis")
"""The package's source folders below ROOT."""


@pytest.mark.parametrize("delay_s", [0.0, 0.02, 0.05, 0.1, 0.15, 0.2, 0.3, 0.5])
def test_ctrl_c_in_the_first_moments_prints_no_traceback(tmp_path, delay_s):
    code, err = _interrupt_after(delay_s, ["twist-study", "--quick", "--out", "t"], tmp_path)
    assert not (tmp_path / "t").exists()
    if code == -signal.SIGINT and err == "":
        return  # killed before the interpreter installed any handler
    if err == "cpm: interrupted\n":
        assert code == 130
        return
    # Only the interpreter's own start-up may remain (site and the installer's import
    # hook, before any module of the package runs): no frame in the package's sources.
    frames = re.findall(r'File "([^"]+)"', err)
    ours = [f for f in frames if any(f.startswith(str(ROOT / p)) for p in _PACKAGES)]
    assert not ours, err


def _interrupt_once_loaded(library: str, argv: list[str], cwd: Path) -> tuple[int, str]:
    """Ctrl-C as soon as the process has mapped `library` (so the package runs, however
    loaded the machine is: a fixed delay could land in the interpreter's own start-up)."""

    def loaded(proc: subprocess.Popen) -> None:
        maps, end = Path(f"/proc/{proc.pid}/maps"), time.monotonic() + 60
        while library not in maps.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < end, "never loaded " + library
            time.sleep(0.01)

    return _interrupt(argv, cwd, loaded)


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs /proc (Linux)")
def test_ctrl_c_once_the_package_runs_is_exit_130_with_one_line(tmp_path):
    code, err = _interrupt_once_loaded("casadi", ["twist-study", "--quick", "--out", "t"], tmp_path)
    assert (code, err) == (130, "cpm: interrupted\n")
    assert not (tmp_path / "t").exists()


def _closed_pipe_run(argv: list[str], cwd: Path) -> tuple[int, str]:
    proc = _start(argv, cwd)
    proc.stdout.close()  # the reader is gone before the command prints
    err = proc.stderr.read()
    return proc.wait(timeout=60), err


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["fk", "--params", "p.json", "10", "20", "30"],
        ["simulate", "ballbar", "--out", "o.csv"],
    ],
    ids=["help", "fk", "simulate"],
)
def test_a_closed_pipe_exits_141_quietly(tmp_path, argv):
    shutil.copyfile(CORPUS / "params_good.json", tmp_path / "p.json")
    code, err = _closed_pipe_run(argv, tmp_path)
    assert err == ""
    # argparse itself ignores write errors of --help (then exit 0); the commands exit 141
    assert code == (0 if argv == ["--help"] else 141)


def test_an_interrupt_that_an_extension_turns_into_import_error_is_still_an_interrupt(
    monkeypatch, capsys
):
    """numpy re-raises a Ctrl-C landing inside its C import as ImportError."""
    import argparse

    import cpm_cli.main as cli_main

    def import_like_numpy(args):
        try:
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1.0)  # the handler raises here
        except KeyboardInterrupt as exc:
            raise ImportError('PyCapsule_Import could not import module "datetime"') from exc

    class _Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=import_like_numpy)

    monkeypatch.setattr(cli_main, "build_parser", lambda command: _Parser())
    assert cli_main.main(["model"]) == 130
    assert capsys.readouterr().err == "cpm: interrupted\n"


def test_an_import_error_without_an_interrupt_is_not_hidden(monkeypatch):
    import argparse

    import cpm_cli.main as cli_main

    def broken(args):
        raise ImportError("no module named x")

    class _Parser:
        def parse_args(self, argv):
            return argparse.Namespace(func=broken)

    monkeypatch.setattr(cli_main, "build_parser", lambda command: _Parser())
    with pytest.raises(ImportError):
        cli_main.main(["model"])
