"""What the `cpm` commands print on stdout."""

from __future__ import annotations

from cpm_model.core.guarded_files import json_text

__all__ = ["print_json"]


def print_json(obj) -> None:
    """Print a JSON object on stdout (numpy values converted;
    `cpm_model.core.guarded_files.json_text`)."""
    print(json_text(obj, "stdout", indent=None))
