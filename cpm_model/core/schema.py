"""The input-file schemas' shared parts: strict pydantic models and one error renderer.

Every file format (machine, stiffness table, error model, error budget, parameter
file) declares its keys as a pydantic v2 model beside its reader
(`cpm_model.machines.machine_schema`, `cpm_model.machines.stiffness_schema`,
`cpm_model.joint_errors.model_schema`, `cpm_model.machines.param_schema`,
`analysis.accuracy.error_budget_schema`): types, ranges, units (in the key names) and
caps are declared once, next to each field. The models are strict (a string ``"5e4"`` or
``true`` is not a number; an integer is a number), refuse unknown keys with their
name and refuse non-finite numbers. `validate` checks a parsed TOML/JSON dict with a
model; a refusal is one InputError line::

    FILE: key.path: expected …, got …  (and N more)

naming the first error (arrays indexed from 0, except the keys of `Strict` models'
``one_based`` set, e.g. ``limb[1]`` for the first ``[[limb]]`` table), bounded in length.
Cross-field checks raise `KeyError_` in a model validator: the key it names is joined to
the model's path.

pydantic is imported by this module only: a reader imports its schema when it reads a
file, so importing the library stays light.
"""

from __future__ import annotations

import typing
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import shorten

__all__ = [
    "KeyError_",
    "MAX_MESSAGE_CHARS",
    "Strict",
    "Vector",
    "got",
    "render",
    "validate",
]

MAX_MESSAGE_CHARS = 400
"""Longest rendered message, the file name aside [characters]."""


class Strict(BaseModel):
    """Base of every file model: strict types, unknown keys refused, finite numbers
    only, frozen. `one_based`: the array keys whose items are numbered from 1 in
    messages (ClassVar of a subclass)."""

    model_config = ConfigDict(
        strict=True, extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=False
    )
    one_based: typing.ClassVar[frozenset[str]] = frozenset()


class KeyError_(ValueError):  # noqa: N801 - a ValueError that names a key, not a KeyError
    """A cross-field refusal of a model validator: `key` (dotted, relative to the model)
    and what was expected (the message)."""

    def __init__(self, key: str, message: str) -> None:
        super().__init__(message)
        self.key = key


def Vector(item: Any, size: int, description: str) -> Any:  # noqa: N802 - a type factory
    """An array of exactly `size` items of type `item` (a list in TOML and JSON)."""
    return Annotated[list[item], Field(min_length=size, max_length=size, description=description)]


def validate(
    model: type[Strict], obj: Any, source: str, table: str = "a table", prefix: str = ""
) -> Strict:
    """`obj` (a parsed file) validated by `model`; InputError, one line naming `source`
    and the key (`render`), otherwise. `table`: the format's word for a mapping;
    `prefix`: the key path of `obj` in its file (e.g. ``[stiffness]``)."""
    try:
        return model.model_validate(obj)
    except ValidationError as exc:
        raise InputError(render(exc, source, model, table, prefix)) from None


def render(
    exc: ValidationError,
    source: str,
    model: type[Strict],
    table: str = "a table",
    prefix: str = "",
) -> str:
    """The one-line message of a pydantic refusal: ``source: key.path: expected …, got …``
    of the first error, with "(and N more)" when there are others."""
    errors = exc.errors(include_url=False)
    # an unknown key first: it is often the misspelt name of the missing one
    first = min(errors, key=lambda e: e["type"] != "extra_forbidden")
    loc = tuple(first["loc"])
    text = _what(first, model, loc, table)
    path = _path(model, loc)
    if isinstance(first.get("ctx", {}).get("error"), KeyError_):
        key = first["ctx"]["error"].key
        path = f"{path}.{key}" if path else key
    path = ".".join(p for p in (prefix, path) if p).replace(".[", "[")
    head = f"{path}: " if path else ""
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return f"{source}: " + shorten(head + text, MAX_MESSAGE_CHARS) + more


# ---------------------------------------------------------------- the key path
def _inner_model(annotation):
    """The Strict model inside an annotation (Optional, list, dict, Annotated), or None."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    for arg in typing.get_args(annotation):
        found = _inner_model(arg)
        if found is not None:
            return found
    return None


def _walk(model, loc: tuple) -> tuple[Any, Any]:
    """(the model holding the last key of `loc`, that key's FieldInfo) or (…, None)."""
    current, info = model, None
    for k, part in enumerate(loc):
        if not isinstance(part, str):
            continue
        if not (isinstance(current, type) and issubclass(current, BaseModel)):
            return current, None
        info = current.model_fields.get(part)
        if info is None:
            return current, None
        if k < len(loc) - 1:
            current = _inner_model(info.annotation)
    return current, info


def _path(model, loc: tuple) -> str:
    out, current, one = "", model, False
    for part in loc:
        if isinstance(part, int):
            out += f"[{part + 1 if one else part}]"
            one = False
            continue
        if not isinstance(part, str):
            continue
        if part.isidentifier() and len(part) <= 60:
            out += f".{part}" if out else part
        else:  # a pattern, or a long name from the file: quoted and cut
            out += f"[{shorten(repr(part[:61]), 60)}]"
        one = part in getattr(current, "one_based", ())
        if isinstance(current, type) and issubclass(current, BaseModel):
            info = current.model_fields.get(part)
            current = _inner_model(info.annotation) if info is not None else None
    return out


# ---------------------------------------------------------------- what and got
_UNITS = (
    ("_mm", "mm"),
    ("_um", "um"),
    ("_kg_m3", "kg/m^3"),
    ("_gpa", "GPa"),
    ("_ppm_per_k", "ppm/K"),
    ("_nm_per_rad", "N·m/rad"),
    ("_n_per_um", "N/µm"),
    ("_m_s2", "m/s^2"),
    ("_kg", "kg"),
    ("_deg", "deg"),
    ("_k", "K"),
)


def _unit(loc: tuple) -> str:
    keys = [p for p in loc if isinstance(p, str)]
    if not keys:
        return ""
    name = keys[-1].lower()
    for suffix, unit in _UNITS:
        if name.endswith(suffix):
            return unit
    return ""


def got(value: object) -> str:
    """A value of a parsed file as a message shows it: its kind and a short repr."""
    if isinstance(value, bool):
        return f"a boolean {str(value).lower()}"
    if isinstance(value, str):
        if len(value) > 60:
            return f"a string {shorten(repr(value[:30]), 40)}... ({len(value)} characters)"
        return f"a string {shorten(repr(value), 60)}"
    if isinstance(value, int):
        if value.bit_length() > 10_000:  # str() refuses more than 4300 digits
            return f"an integer of {value.bit_length()} bits"
        return shorten(str(value), 40)
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list | tuple):
        return f"an array {shorten(list(value), 60)}"
    if isinstance(value, dict):
        return "a table"
    return shorten(repr(value), 60)


_KINDS = {float: "a number", int: "an integer", str: "a string", bool: "true or false"}


def _described(info, within: str) -> str | None:
    """What a field holds: its description (also one inside Optional[Annotated[...]]),
    else its kind for a plain number, integer, string or boolean field."""
    if info is None:
        return None
    if info.description:
        return info.description
    stack = [info.annotation]
    while stack:
        annotation = stack.pop()
        for meta in getattr(annotation, "__metadata__", ()):
            if getattr(meta, "description", None):
                return meta.description
        stack.extend(typing.get_args(annotation))
    kind = _KINDS.get(info.annotation)
    return kind + within if kind == "a number" else kind


def _bound(value) -> str:
    """A range bound as written in a message: 100000, 0.5, 1e+10."""
    if float(value).is_integer() and abs(value) < 1e7:
        return str(int(value))
    return f"{value:g}"


def _what(error: Any, model, loc: tuple, table: str) -> str:
    kind, ctx, value = error["type"], error.get("ctx", {}), error.get("input")
    holder, info = _walk(model, loc)
    unit = _unit(loc)
    within = f" in {unit}" if unit else ""
    described = _described(info, within) if not (loc and isinstance(loc[-1], int)) else None
    unit = f" {unit}" if unit else ""
    bounds = {
        "greater_than": (">", "gt"),
        "greater_than_equal": (">=", "ge"),
        "less_than": ("<", "lt"),
        "less_than_equal": ("<=", "le"),
    }
    if kind == "missing":
        return f"missing key (expected {described or 'a value'})"
    if kind == "extra_forbidden":
        known = ", ".join(getattr(holder, "model_fields", {})) or "no other key"
        return f"unknown key (expected one of {known})"
    if kind in bounds:
        sign, name = bounds[kind]
        what = "an integer" if info is not None and info.annotation is int else "a number"
        return f"expected {what} {sign} {_bound(ctx[name])}{unit}, got {got(value)}"
    if kind == "finite_number":
        return f"expected a finite number{within}, got {got(value)}"
    if kind == "float_type":
        if isinstance(value, int) and not isinstance(value, bool):
            return f"expected a finite number{within}, got {got(value)} (too large for a float)"
        return f"expected a number{within}, got {got(value)}"
    if kind in ("int_type", "int_from_float"):
        return f"expected {described or 'an integer'}, got {got(value)}"
    if kind == "string_type":
        return f"expected {described or 'a string'}, got {got(value)}"
    if kind == "bool_type":
        return f"expected true or false, got {got(value)}"
    if kind == "string_too_long":
        return f"expected at most {ctx['max_length']} characters, got {len(value or '')}"
    if kind == "string_too_short":
        return f"expected a non-empty string ({described or 'text'}), got {got(value)}"
    if kind == "literal_error":
        return f"expected {ctx['expected']}, got {got(value)}"
    if kind in ("too_short", "too_long"):
        size = ctx.get("actual_length")
        return f"expected {described or 'another number of items'}, got {size}"
    if kind in ("list_type", "tuple_type"):
        return f"expected {described or 'an array'}, got {got(value)}"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        what = f"{table} ({described})" if described else table
        return f"expected {what}, got {got(value)}"
    if kind == "value_error":
        return str(ctx.get("error", error["msg"]))
    return f"{error['msg']}, got {got(value)}"  # pragma: no cover - a type not used above
