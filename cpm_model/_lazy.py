"""Package faces whose public names load their submodule on first use (PEP 562).

Standard library only, so that a package face stays as light as the lightest of
its submodules.
"""

from __future__ import annotations

import importlib
import sys
import types
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_exports"]


class _LazyPackage(types.ModuleType):
    """A package module on which a submodule of the same name as a public name
    (`cpm_model.verification.plane_vs_closed_loop`) does not replace that name when the
    submodule is imported."""

    def __setattr__(self, name: str, value: object) -> None:
        if isinstance(value, types.ModuleType) and name in self.__dict__.get("__all__", ()):
            return
        super().__setattr__(name, value)


def lazy_exports(
    package: str, sources: Mapping[str, str]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module-level `__getattr__` and `__dir__` of the package face `package`.

    `sources` maps each public name to the submodule (relative to `package`) that
    defines it; a name is imported on first access and then cached in the face.
    Also makes the face keep its public names over same-named submodules.
    """
    namespace = sys.modules[package].__dict__

    def __getattr__(name: str) -> Any:
        module = sources.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{module}"), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted({*namespace, *sources})

    sys.modules[package].__class__ = _LazyPackage
    return __getattr__, __dir__
