"""What the `cpm` commands print on stdout, and the `--force` option of those that write files."""

from __future__ import annotations

from cpm_model.core.guarded_files import json_text

__all__ = ["add_force_option", "print_json", "print_written"]


def print_json(obj) -> None:
    """Print a JSON object on stdout (numpy values converted;
    `cpm_model.core.guarded_files.json_text`)."""
    print(json_text(obj, "stdout", indent=None))


def print_written(paths) -> int:
    """Print the paths a command wrote, one a line on stdout; returns exit status 0."""
    for path in paths:
        print(path)
    return 0


def add_force_option(p, outputs: str = "an existing file") -> None:
    """Add `--force` to the parser `p`: overwrite `outputs` (the help's words)."""
    p.add_argument("--force", action="store_true", help=f"overwrite {outputs}")
