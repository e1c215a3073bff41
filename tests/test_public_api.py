"""The public API of every package of the repository, as properties rather than a copy.

For each package and each public module in it: `__all__` exists, is sorted, has no
duplicates and every name in it resolves; every public name a module defines at top
level (def, class, assignment) is listed; every listed class and function it defines
has a docstring. A package face re-exports names from its own modules only, and its
constants carry an attribute docstring in the module that defines them.
"""

from __future__ import annotations

import ast
import functools
import importlib
import pkgutil
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = tuple(
    sorted(p.parent.name for p in REPO.glob("*/__init__.py") if p.parent.name != "tests")
)


def _modules() -> list[str]:
    out = []
    for name in PACKAGES:
        package = importlib.import_module(name)
        out.append(name)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{name}."):
            if not any(part.startswith("_") for part in info.name.split(".")):
                out.append(info.name)
    return sorted(out)


MODULES = _modules()
FACES = [m for m in MODULES if m in PACKAGES]


def _definitions(module) -> dict[str, tuple[str, bool]]:
    """Top-level names the module's source binds → (kind, documented): kind "def"
    (function or class, documented by its own docstring) or "value" (an assignment,
    documented by a string statement right after it)."""
    return _source_definitions(module.__file__)


@functools.cache
def _source_definitions(path: str) -> dict[str, tuple[str, bool]]:
    tree = ast.parse(Path(path).read_text(encoding="utf-8"))
    out: dict[str, tuple[str, bool]] = {}
    body = tree.body
    for k, node in enumerate(body):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            out[node.name] = ("def", bool(ast.get_docstring(node)))
            continue
        if isinstance(node, ast.Assign):
            targets = [t.id for t in node.targets if isinstance(t, ast.Name)]
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            targets = [node.target.id]
        else:
            continue
        nxt = body[k + 1] if k + 1 < len(body) else None
        documented = (
            isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant)
            and isinstance(nxt.value.value, str)
        )
        for target in targets:
            out[target] = ("value", documented)
    return out


def _public_all(module_name: str):
    module = importlib.import_module(module_name)
    names = getattr(module, "__all__", None)
    if names is None:
        pytest.fail(f"{module_name} has no __all__")
    return module, list(names)


def test_every_package_is_found():
    assert {"analysis", "calibration", "cpm_model"} <= set(PACKAGES)
    assert len(MODULES) > 3 * len(PACKAGES)


@pytest.mark.parametrize("module_name", MODULES)
def test_all_is_sorted_unique_and_resolves(module_name):
    module, names = _public_all(module_name)
    assert names == sorted(set(names)), f"{module_name}.__all__ is not sorted or has duplicates"
    missing = [name for name in names if not hasattr(module, name)]
    assert not missing, f"{module_name}.__all__ names missing {missing}"


@pytest.mark.parametrize("module_name", MODULES)
def test_every_public_definition_is_listed(module_name):
    module, names = _public_all(module_name)
    defined = _definitions(module)
    public = {n for n in defined if not n.startswith("_")}
    assert not public - set(names), f"{module_name}: public but not in __all__"


@pytest.mark.parametrize("module_name", MODULES)
def test_listed_classes_and_functions_are_documented(module_name):
    module, names = _public_all(module_name)
    defined = _definitions(module)
    undocumented = [n for n in names if defined.get(n) == ("def", False)]
    assert not undocumented, f"{module_name}: no docstring on {undocumented}"


@pytest.mark.parametrize("package_name", FACES)
def test_package_face_re_exports_its_modules_and_documents_constants(package_name):
    package, names = _public_all(package_name)
    modules = [
        importlib.import_module(info.name)
        for info in pkgutil.walk_packages(package.__path__, prefix=f"{package_name}.")
        if not info.name.endswith(".__main__")  # running it would run the command line
        and "mujoco" not in info.name  # the optional MuJoCo check loads on demand
    ]
    for name in names:
        obj = getattr(package, name)
        homes = [m for m in modules if name in _definitions(m) and getattr(m, name) is obj]
        assert homes, f"{package_name}.{name} is defined in none of its modules"
        assert all(_definitions(m)[name][1] for m in homes), (
            f"{package_name}.{name}: no docstring where it is defined"
        )
