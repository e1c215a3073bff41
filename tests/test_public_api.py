"""Each package's public API: a sorted `__all__` whose names all exist."""

from __future__ import annotations

import importlib
import pkgutil

import pytest

PACKAGES = ("cpm_model", "calibration", "analysis", "cpm_cli")


def _modules():
    for name in PACKAGES:
        package = importlib.import_module(name)
        yield name
        for info in pkgutil.iter_modules(package.__path__):
            if not info.name.startswith("_"):
                yield f"{name}.{info.name}"


@pytest.mark.parametrize("module_name", sorted(_modules()))
def test_all_is_sorted_and_resolves(module_name):
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None)
    if names is None:
        pytest.fail(f"{module_name} has no __all__")
    assert list(names) == sorted(names), f"{module_name}.__all__ is not sorted"
    for name in names:
        assert hasattr(module, name), f"{module_name}.__all__ names missing {name}"
