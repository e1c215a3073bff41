"""Lines of input-validation code per file format, at a git revision (issue 21).

Counted: the source lines (``end_lineno - lineno + 1``, docstrings and comments inside
included) of the named top-level functions, assignments and classes, and of the named
methods (``Class.method``), found with `ast` in the file as it is at the revision.
Two groups per format: ``reader`` (the code that checks a parsed file's keys, types,
ranges and caps, and the schema modules that replace it, counted whole: docstrings and
imports included) and ``guards`` (the frozen dataclasses' ``__post_init__`` checks of
programmatic input and their helpers, kept unchanged). Not counted: the caps themselves
(constants, now in `cpm_model.core.file_limits`) and the key tuples the writers still use.

Run: ``python -m benchmarks.validator_lines REV`` (e.g. ``fbb1bde`` and ``HEAD``).
"""

from __future__ import annotations

import ast
import subprocess
import sys

__all__ = ["FORMATS", "count", "main"]

_GUARDS = "guards"
_READER = "reader"

FORMATS = {
    "machine file": {
        "cpm_model/machines/machine_file.py": {
            _READER: (
                "_TOP_KEYS _GRAVITY_KEYS _table _require _WHAT _as_dict _build machine_from_dict"
            ),
            _GUARDS: (
                "_LIMITS _type_name _is_number _float _positive _numbers _alpha _source "
                "_unit _short _gravity PayloadSpec.__post_init__ LimbSpec.__post_init__ "
                "BallbarSpec.__post_init__ MaterialSpec.__post_init__ "
                "ThermalSpec.__post_init__ SectionSpec.__post_init__ "
                "MachineSpec.__post_init__"
            ),
        },
        "cpm_model/machines/machine_schema.py": {_READER: "*"},
    },
    "stiffness table": {
        "cpm_model/machines/stiffness.py": {
            _READER: (
                "_material _section _STIFFNESS_KEYS _GUIDE_KEYS _MACHINE_POISSON _LINK_KEYS "
                "_RANGES _FACTOR_RANGE _MIN_WALL_MM _STRESS_FREE_MM _STRINGS _BOOLEANS "
                "_is_number _check_number _check_values _from_machine _factors _check_table "
                "parse_stiffness _parse_stiffness _links"
            ),
            _GUARDS: (
                "_positive Material.__post_init__ LinkSection.__post_init__ "
                "ChainStiffness.__post_init__"
            ),
        },
        "cpm_model/machines/stiffness_schema.py": {_READER: "*"},
    },
    "error-model file": {
        "cpm_model/joint_errors/model.py": {
            _READER: "_strings parse_error_model",
            _GUARDS: "ErrorModel.__post_init__",
        },
        "cpm_model/joint_errors/model_schema.py": {_READER: "*"},
    },
    "error budget": {
        "analysis/accuracy/error_budget.py": {
            _READER: "_BUDGET_RANGES _budget_number read_error_budget",
            _GUARDS: "_nonneg_vector ErrorBudget.__post_init__",
        },
        "analysis/accuracy/error_budget_schema.py": {_READER: "*"},
    },
    "parameter file": {
        "cpm_model/machines/param_files.py": {
            _READER: (
                "_REDUCED_KEYS _PLANE_KEYS _LIMB_KEYS _numbers _finite _short _bounded "
                "_number _check_keys params_from_dict"
            ),
        },
        "cpm_model/machines/param_schema.py": {_READER: "*"},
    },
    "shared": {"cpm_model/core/schema.py": {_READER: "*"}},
}
"""format → {file: {group: names separated by spaces, or "*": the whole file}}."""


_FORMER_PATHS = {
    "cpm_model/machines/machine_file.py": "cpm_model/machine_file.py",
    "cpm_model/machines/stiffness.py": "cpm_model/stiffness.py",
    "cpm_model/joint_errors/model.py": "cpm_model/error_model.py",
    "analysis/accuracy/error_budget.py": "analysis/error_budget.py",
    "cpm_model/machines/param_files.py": "cpm_model/param_files.py",
}
"""Where the readers were before the library moved into subpackages."""


def _source(rev: str, path: str) -> str | None:
    for candidate in (path, _FORMER_PATHS.get(path)):
        if candidate is None:
            continue
        run = subprocess.run(["git", "show", f"{rev}:{candidate}"], capture_output=True, text=True)
        if run.returncode == 0:
            return run.stdout
    return None


def _code_lines(text: str, tree: ast.Module) -> set[int]:
    """Line numbers (1-based) holding code: not blank, not a comment, not a docstring."""
    doc: set[int] = set()
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if isinstance(body, list):
            for item in body:
                if isinstance(item, ast.Expr) and isinstance(item.value, ast.Constant):
                    if isinstance(item.value.value, str):
                        doc.update(range(item.lineno, item.end_lineno + 1))
    return {
        k
        for k, line in enumerate(text.splitlines(), start=1)
        if line.strip() and not line.strip().startswith("#") and k not in doc
    }


def _spans(tree: ast.Module) -> dict[str, range]:
    out: dict[str, range] = {}
    for node in tree.body:
        lines = range(node.lineno, node.end_lineno + 1)
        if isinstance(node, ast.FunctionDef | ast.ClassDef):
            out[node.name] = lines
            if isinstance(node, ast.ClassDef):
                for item in node.body:
                    if isinstance(item, ast.FunctionDef):
                        out[f"{node.name}.{item.name}"] = range(item.lineno, item.end_lineno + 1)
        elif isinstance(node, ast.Assign | ast.AnnAssign):
            targets = node.targets if isinstance(node, ast.Assign) else [node.target]
            for target in targets:
                if isinstance(target, ast.Name):
                    out[target.id] = lines
    return out


def count(rev: str) -> dict[str, dict[str, tuple[int, int]]]:
    """{format: {group: (lines, code lines)}} at `rev` (a missing file or name counts 0);
    code lines: without blank, comment and docstring lines."""
    out: dict[str, dict[str, tuple[int, int]]] = {}
    for fmt, files in FORMATS.items():
        totals = {_READER: [0, 0], _GUARDS: [0, 0]}
        for path, groups in files.items():
            text = _source(rev, path)
            if text is None:
                continue
            tree = ast.parse(text)
            spans, code = _spans(tree), _code_lines(text, tree)
            for group, names in groups.items():
                if names == "*":
                    lines = set(range(1, len(text.splitlines()) + 1))
                else:
                    lines = set().union(*(spans.get(name, ()) for name in names.split()))
                totals[group][0] += len(lines)
                totals[group][1] += len(lines & code)
        out[fmt] = {group: tuple(pair) for group, pair in totals.items()}
    return out


def main(argv: list[str]) -> int:
    """Print the table of each revision in `argv`."""
    for rev in argv or ["HEAD"]:
        print(f"revision {rev}")
        print(f"  {'format':18s} reader lines (code)   guards lines (code)")
        for fmt, groups in count(rev).items():
            (r_all, r_code), (g_all, g_code) = groups[_READER], groups[_GUARDS]
            print(f"  {fmt:18s} {r_all:12d} ({r_code:4d})   {g_all:12d} ({g_code:4d})")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
