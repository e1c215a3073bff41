"""Type annotations of the library, measured from the source with `ast`.

The share of public functions and methods fully annotated (every parameter but
self/cls, and the return) in cpm_model, calibration, analysis and the cpm face may only
rise: `ANNOTATED_FLOOR` is a measured floor, raised as annotation proceeds. Every module
pyproject's `[tool.mypy]` declares strict (`disallow_untyped_defs`) is in the checked
files and has every function, private and nested ones included, fully annotated.

Public: a top-level function, or a method of a top-level class, whose name (and the
class's) does not start with `_`, in a module no part of whose dotted name starts with
`_` (package `__init__` files count). Run as a script for the figure and the modules
with most unannotated public functions::

    python tests/test_typing.py
"""

from __future__ import annotations

import ast
import functools
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("cpm_model", "calibration", "analysis", "cpm")
# Measured by `python tests/test_typing.py` (the share, in %, rounded down to 0.1):
# 609 of 706 on 2026-12-20 (331 of 705, 47.0 %, before annotation).
ANNOTATED_FLOOR = 86.2

Function = ast.FunctionDef | ast.AsyncFunctionDef


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_public_module(path: Path) -> bool:
    return not any(part.startswith("_") for part in _module_name(path).split("."))


def _library_files() -> list[Path]:
    return sorted(path for package in PACKAGES for path in (ROOT / package).rglob("*.py"))


@functools.cache
def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(encoding="utf-8"))


def _is_static(function: Function) -> bool:
    return any(isinstance(d, ast.Name) and d.id == "staticmethod" for d in function.decorator_list)


def fully_annotated(function: Function, method: bool) -> bool:
    """Every parameter (but the first of a non-static method) and the return annotated."""
    args = function.args
    params = args.posonlyargs + args.args + args.kwonlyargs
    if method and not _is_static(function) and (args.posonlyargs + args.args):
        params = params[1:]
    params += [a for a in (args.vararg, args.kwarg) if a is not None]
    return function.returns is not None and all(p.annotation is not None for p in params)


def _is_overload(function: Function) -> bool:
    return any(
        (isinstance(d, ast.Name) and d.id == "overload")
        or (isinstance(d, ast.Attribute) and d.attr == "overload")
        for d in function.decorator_list
    )


def public_functions(tree: ast.Module) -> Iterator[tuple[Function, bool]]:
    """(function, is_method) for the public top-level functions and methods of `tree`
    (an overloaded function counts once, by its implementation)."""
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            if not node.name.startswith("_") and not _is_overload(node):
                yield node, False
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            for item in node.body:
                if isinstance(item, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    if not item.name.startswith("_") and not _is_overload(item):
                        yield item, True


def all_functions(tree: ast.AST) -> Iterator[tuple[Function, bool]]:
    """(function, is_method) for every function of `tree`, nested ones included."""
    for node in ast.walk(tree):
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                yield child, isinstance(node, ast.ClassDef)


def annotation_counts() -> dict[str, tuple[int, int]]:
    """Per public module: (fully annotated, all) public functions and methods."""
    out = {}
    for path in _library_files():
        if not _is_public_module(path):
            continue
        found = list(public_functions(_tree(path)))
        if found:
            out[_module_name(path)] = (sum(fully_annotated(f, m) for f, m in found), len(found))
    return out


def annotated_share_percent() -> float:
    """The share of public functions and methods fully annotated [%]."""
    counts = annotation_counts().values()
    return 100.0 * sum(a for a, _ in counts) / sum(n for _, n in counts)


def _mypy_config() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)["tool"]["mypy"]


def strict_modules() -> list[str]:
    """The modules (or `pkg.*` patterns) pyproject declares with `disallow_untyped_defs`."""
    out = []
    for override in _mypy_config().get("overrides", []):
        if override.get("disallow_untyped_defs"):
            modules = override["module"]
            out += [modules] if isinstance(modules, str) else modules
    return out


def _files_of(pattern: str) -> list[Path]:
    modules = {_module_name(p): p for p in _library_files()}
    if pattern.endswith(".*"):
        base = pattern[:-2]
        return [p for m, p in modules.items() if m == base or m.startswith(base + ".")]
    return [modules[pattern]] if pattern in modules else []


# Parsing the library takes about a second (more on a loaded machine): slow tests (CI).
@pytest.mark.slow
def test_annotated_share_does_not_fall() -> None:
    share = annotated_share_percent()
    assert share >= ANNOTATED_FLOOR, (
        f"{share:.1f} % of public functions are fully annotated, below the floor "
        f"{ANNOTATED_FLOOR} % (tests/test_typing.py): annotate the new ones"
    )


def test_mypy_checks_the_whole_library() -> None:
    files = set(_mypy_config()["files"])
    assert set(PACKAGES) <= files, f"pyproject [tool.mypy] files lacks {set(PACKAGES) - files}"


@pytest.mark.slow
def test_strict_modules_are_fully_annotated() -> None:
    strict = strict_modules()
    assert strict, "pyproject [tool.mypy] declares no strict module"
    for pattern in strict:
        files = _files_of(pattern)
        assert files, f"pyproject [tool.mypy] strict module {pattern!r} names no file"
        for path in files:
            loose = [
                f"{f.name} (line {f.lineno})"
                for f, method in all_functions(_tree(path))
                if not fully_annotated(f, method)
            ]
            assert not loose, (
                f"{path.relative_to(ROOT)} is strict but {', '.join(loose)} lack annotations"
            )


def test_strict_modules_are_strict_in_both_ways() -> None:
    for override in _mypy_config().get("overrides", []):
        if override.get("disallow_untyped_defs") or override.get("disallow_incomplete_defs"):
            assert override.get("disallow_untyped_defs") and override.get(
                "disallow_incomplete_defs"
            ), f"mypy override {override['module']} sets one of the two strict flags only"


def test_the_measure_counts_what_it_should() -> None:
    source = (
        "def f(a: int, *args: int, b: str = '', **kw: float) -> None: ...\n"
        "def g(a, b: int) -> int: ...\n"
        "def h(a: int): ...\n"
        "def _private(a): ...\n"
        "@overload\n"
        "def o(a: int) -> int: ...\n"
        "def o(a): ...\n"
        "class C:\n"
        "    def m(self, x: int) -> int: ...\n"
        "    @classmethod\n"
        "    def k(cls) -> C: ...\n"
        "    @staticmethod\n"
        "    def s(x) -> int: ...\n"
        "    def __init__(self, x): ...\n"
        "class _Hidden:\n"
        "    def m(self): ...\n"
    )
    found = {f.name: fully_annotated(f, m) for f, m in public_functions(ast.parse(source))}
    assert found == {
        "f": True,
        "g": False,
        "h": False,
        "o": False,
        "m": True,
        "k": True,
        "s": False,
    }
    every = [f.name for f, _ in all_functions(ast.parse(source))]
    assert sorted(every) == sorted(
        ["f", "g", "h", "_private", "o", "o", "m", "k", "s", "__init__", "m"]
    )


if __name__ == "__main__":
    counts = annotation_counts()
    done, total = sum(a for a, _ in counts.values()), sum(n for _, n in counts.values())
    print(
        f"{done}/{total} public functions and methods fully annotated: {100 * done / total:.1f} %"
    )
    if "-v" in sys.argv[1:]:
        for name, (a, n) in sorted(counts.items(), key=lambda kv: kv[1][0] - kv[1][1]):
            if a < n:
                print(f"{n - a:4d} unannotated of {n:3d}  {name}")
