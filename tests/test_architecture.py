"""The house: imports run down the layers (CLI and face → analysis → calibration →
cpm_model), no module imports itself back through others, and no library default is
a number of the built-in machine (the machine is data: a `MachineSpec` argument)."""

from __future__ import annotations

import ast
import dataclasses
import functools
import importlib
import inspect
import pkgutil
from pathlib import Path

import numpy as np
import pytest

from cpm_model.machines import builtin

ROOT = Path(__file__).resolve().parents[1]
LAYER = {"cpm_model": 0, "calibration": 1, "analysis": 2, "cpm_cli": 3, "cpm": 3}
LIBRARY = ("cpm_model", "calibration", "analysis")


def _modules() -> dict[str, Path]:
    out = {}
    for package in LAYER:
        for path in (ROOT / package).rglob("*.py"):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _imported(module: str, node) -> list[str]:
    """The cpm modules an import statement of `module` names (function bodies included)."""
    if isinstance(node, ast.Import):
        names = [alias.name for alias in node.names]
    else:
        package = module.split(".")
        if MODULES[module].name != "__init__.py":
            package = package[:-1]
        if node.level:
            package = package[: len(package) - node.level + 1]
            base = ".".join(package + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        names = [f"{base}.{alias.name}" for alias in node.names] + [base]
    out = []
    for name in names:
        while name and name not in MODULES:
            name = name.rpartition(".")[0]
        if name and name != module:
            out.append(name)
    return out


def _import_statements(body: list) -> list:
    """The import statements of a statement list and of every block nested in it
    (function and class bodies, branches, handlers, cases). An import is a statement, so
    expressions are not searched: the same nodes as ast.walk in a fifth of the time."""
    found = []
    for node in body:
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            found.append(node)
            continue
        for field in node._fields:
            value = getattr(node, field, None)
            if isinstance(value, list):
                blocks = [v for v in value if isinstance(v, ast.stmt)]
                found += _import_statements(blocks)
                for v in value:
                    if isinstance(v, (ast.excepthandler, ast.match_case)):
                        found += _import_statements(v.body)
    return found


@functools.cache
def _graph() -> dict[str, set[str]]:
    graph = {}
    for module, path in MODULES.items():
        tree = ast.parse(path.read_text(encoding="utf-8"))
        graph[module] = {
            target for node in _import_statements(tree.body) for target in _imported(module, node)
        }
    return graph


def test_the_layout_is_found():
    assert {
        "cpm_model.machines.machine_file",
        "calibration.ballbar_fits.fit",
        "analysis.reproduction.pipeline",
    } <= set(MODULES)
    assert "calibration.ballbar_fits.batch" in _graph()["analysis.accuracy.error_budget"]


def test_no_import_runs_up_a_layer():
    upward = [
        f"{module} -> {target}"
        for module, targets in _graph().items()
        for target in targets
        if LAYER[target.split(".")[0]] > LAYER[module.split(".")[0]]
    ]
    assert upward == []


def test_no_module_imports_itself_back():
    graph = _graph()
    cycles = []
    for start in graph:  # a depth-first search from every module back to itself
        stack, seen = [(start, (start,))], set()
        while stack:
            node, path = stack.pop()
            for nxt in graph[node]:
                if nxt == start:
                    cycles.append(" -> ".join((*path, start)))
                elif nxt not in seen:
                    seen.add(nxt)
                    stack.append((nxt, (*path, nxt)))
    assert cycles == []


def test_every_library_module_lives_in_a_concept_subpackage():
    loose = [
        str(path.relative_to(ROOT))
        for package in LIBRARY
        for path in (ROOT / package).glob("*.py")
        if path.name not in ("__init__.py", "_lazy.py")
    ]
    assert loose == []
    for package in LIBRARY:
        for init in (ROOT / package).glob("*/__init__.py"):
            doc = ast.get_docstring(ast.parse(init.read_text(encoding="utf-8")))
            name = f"{package}.{init.parent.name}"
            assert doc and doc.startswith(f"{name}: "), f"{name}: says what lives there"


def _subpackage(module: str) -> str | None:
    parts = module.split(".")
    return ".".join(parts[:2]) if parts[0] in LIBRARY and len(parts) > 2 else None


# The one import between subpackages that closes a circle, by design: a simulated
# campaign in the drift-balanced order needs the fit's Jacobian at its poses.
_KNOWN_SUBPACKAGE_EDGES = {("calibration.campaigns.simulation", "calibration.plans.pose_order")}


def test_subpackages_import_one_another_without_a_circle():
    edges: dict[str, set[str]] = {}
    for module, targets in _graph().items():
        for target in targets:
            a, b = _subpackage(module), _subpackage(target)
            if a and b and a != b and (module, target) not in _KNOWN_SUBPACKAGE_EDGES:
                edges.setdefault(a, set()).add(b)
    order: list[str] = []  # a topological order exists exactly when there is no circle
    remaining = {a for a in edges} | {b for bs in edges.values() for b in bs}
    while remaining:
        ready = sorted(a for a in remaining if not (edges.get(a, set()) & remaining))
        assert ready, f"subpackages in a circle: {sorted(remaining)}"
        order += ready
        remaining -= set(ready)
    assert order.index("cpm_model.core") < order.index("cpm_model.kinematics")
    for module, target in _KNOWN_SUBPACKAGE_EDGES:
        assert target in _graph()[module]  # the exception is still needed


# ------------------------------------------------------------------ no built-in defaults
_BUILTIN_VECTORS = {
    "strokes": builtin.STROKES_MM,
    "d0": builtin.D0_MM,
    "pivot": builtin.BALL_CENTER_MM,
    "bar lengths": builtin.BALL_RADII_MM,
}


def _builtin_name(value) -> str | None:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return None
    for name, ref in _BUILTIN_VECTORS.items():
        if arr.shape == np.shape(ref) and np.allclose(arr, ref, rtol=0, atol=1e-9):
            return name
    return None


def _library_objects():
    for package in LIBRARY:
        root = importlib.import_module(package)
        names = [package] + [m.name for m in pkgutil.walk_packages(root.__path__, f"{package}.")]
        for name in names:
            module = importlib.import_module(name)
            for attr, obj in vars(module).items():
                if getattr(obj, "__module__", None) == name and (
                    inspect.isfunction(obj) or inspect.isclass(obj)
                ):
                    yield f"{name}.{attr}", obj


def _defaults(label: str, obj):
    functions = [(label, obj)] if inspect.isfunction(obj) else []
    if inspect.isclass(obj):
        for attr, member in vars(obj).items():
            member = getattr(member, "__func__", member)
            if inspect.isfunction(member):
                functions.append((f"{label}.{attr}", member))
        if dataclasses.is_dataclass(obj):
            for fld in dataclasses.fields(obj):
                if fld.default is not dataclasses.MISSING:
                    yield f"{label}.{fld.name}", fld.default
                elif fld.default_factory is not dataclasses.MISSING:
                    yield f"{label}.{fld.name}", fld.default_factory()
    for name, fun in functions:
        for param in inspect.signature(fun).parameters.values():
            if param.default is not inspect.Parameter.empty:
                yield f"{name}({param.name})", param.default


def test_the_scan_sees_a_planted_default():
    def planted(center_mm=builtin.BALL_CENTER_MM):
        return center_mm

    found = [(k, _builtin_name(v)) for k, v in _defaults("planted", planted)]
    assert found == [("planted(center_mm)", "pivot")]


@pytest.mark.parametrize("package", LIBRARY)
def test_no_library_default_is_a_number_of_the_builtin_machine(package):
    hits = [
        f"{where} = the built-in {kind}"
        for label, obj in _library_objects()
        if label.startswith(f"{package}.")
        for where, value in _defaults(label, obj)
        if (kind := _builtin_name(value)) is not None
    ]
    assert hits == []
