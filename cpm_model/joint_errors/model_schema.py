"""The error-model file's schema (`cpm_model.joint_errors.model` module docstring): strict
pydantic models of its keys. Which joints and parameters the patterns select (a
pattern that matches no joint, a parameter no selected joint has) is checked by
`cpm_model.joint_errors.model` against the chain's joint names; the ``[stiffness]`` table by
`cpm_model.machines.stiffness.parse_stiffness`.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BeforeValidator, Field

from cpm_model.core.file_limits import MAX_NAME_CHARS
from cpm_model.core.schema import Strict

__all__ = ["ErrorModelFile", "ErrorsTable", "Strings"]


def _listed(value):
    """A string is the list of that one string."""
    return [value] if isinstance(value, str) else value


def _one_line(text: str) -> str:
    if "\n" in text:
        raise ValueError(f"expected a one-line string, got {text[:60]!r}")
    return text


Strings = Annotated[
    list[str],
    BeforeValidator(_listed),
    Field(min_length=1, description="a string or a non-empty list of strings"),
]


class ErrorsTable(Strict):
    """One ``[[errors]]`` table: fnmatch patterns on joint names, groups or names."""

    joints: Strings
    params: Strings


class ErrorModelFile(Strict):
    """An error-model file."""

    name: Annotated[str, Field(max_length=MAX_NAME_CHARS), AfterValidator(_one_line)] | None = None
    axis_reference: Literal["home", "previous"] = "home"
    errors: Annotated[
        list[ErrorsTable],
        Field(min_length=1, description="at least one [[errors]] table (joints, params)"),
    ]
    stiffness: dict[str, Any] | None = Field(
        default=None, description="the [stiffness] table (cpm_model.machines.stiffness)"
    )
