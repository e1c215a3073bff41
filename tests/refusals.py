"""Checks of how the library and the `cpm` command refuse bad input."""

from __future__ import annotations

import errno

import pytest

import cpm_model.core.guarded_files as files
from cpm_model.core.exceptions import InputError

__all__ = ["disk_full_for", "file_refusal", "one_error_line"]


def file_refusal(read, path, content: str) -> str:
    """The InputError message `read(path)` raises once `content` is written to `path`."""
    path.write_text(content)
    with pytest.raises(InputError) as info:
        read(path)
    return str(info.value)


def one_error_line(capsys, *fragments: str) -> str:
    """The one line the command wrote on stderr, checked to hold every fragment, with
    nothing written on stdout; consumes the captured output."""
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert captured.out == "", captured.out
    assert len(lines) == 1, captured.err
    for fragment in fragments:
        assert fragment in lines[0], lines[0]
    return lines[0]


def disk_full_for(monkeypatch, step: str, name: str) -> None:
    """Make the guarded writers' ``step`` fail with ENOSPC ("No space left on device")
    for the output file called ``name``: ``"_stage"`` (writing its temporary) or
    ``"_publish"`` (giving the temporary its name); every other file goes through."""
    real = getattr(files, step)
    at = {"_stage": 0, "_publish": 1}[step]  # the argument that is the output's path

    def full(*args):
        if args[at].name == name:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(*args)

    monkeypatch.setattr(files, step, full)
