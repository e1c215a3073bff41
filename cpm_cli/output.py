"""What the `cpm` commands print on stdout."""

from __future__ import annotations

from cpm_model.files import json_text

__all__ = ["print_json"]


def print_json(obj) -> None:
    """Print a JSON object on stdout (numpy values converted; `cpm_model.files.json_text`)."""
    print(json_text(obj, "stdout", indent=None))
