"""Checks of what a `cpm` command printed when it refused its input."""

from __future__ import annotations

__all__ = ["one_error_line"]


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
