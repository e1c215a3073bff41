"""The API reference covers the library: every public module of cpm_model, calibration
and analysis has a page under docs/api, and every page documents a module that exists.

Modules that pyproject.toml exempts from the docstring rules (ruff per-file-ignores
with "D") are not yet required to have a page. The site itself is built, with warnings
as errors, by `python -m sphinx -W --keep-going -b html docs docs/_build/html` (CI).
"""

from __future__ import annotations

import fnmatch
import re
import sys
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:
    import tomli as tomllib

REPO = Path(__file__).resolve().parents[1]
LIBRARY = ("analysis", "calibration", "cpm_model")
_AUTOMODULE = re.compile(r"^\.\. automodule:: ([\w.]+)\s*$", re.MULTILINE)


def _module_paths() -> dict[str, str]:
    """Public module name → its path relative to the repository."""
    out = {}
    for package in LIBRARY:
        out[package] = f"{package}/__init__.py"
        for path in sorted((REPO / package).glob("*.py")):
            if not path.name.startswith("_"):
                out[f"{package}.{path.stem}"] = f"{package}/{path.name}"
    return out


def _exempt(paths: dict[str, str]) -> set[str]:
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    ignores = config["tool"]["ruff"]["lint"].get("per-file-ignores", {})
    patterns = [pattern for pattern, rules in ignores.items() if "D" in rules]
    return {
        name
        for name, path in paths.items()
        if any(fnmatch.fnmatchcase(path, pattern) for pattern in patterns)
    }


def _documented() -> dict[str, Path]:
    out = {}
    for page in sorted((REPO / "docs" / "api").glob("*.md")):
        for name in _AUTOMODULE.findall(page.read_text(encoding="utf-8")):
            out[name] = page
    return out


def test_every_public_module_has_a_page():
    paths = _module_paths()
    missing = set(paths) - _exempt(paths) - set(_documented())
    assert not missing, f"public modules without a page under docs/api: {sorted(missing)}"


def test_every_page_documents_an_existing_module():
    paths = _module_paths()
    stale = {name: str(page.relative_to(REPO)) for name, page in _documented().items()}
    stale = {name: page for name, page in stale.items() if name not in paths}
    assert not stale, f"pages under docs/api for modules that do not exist: {stale}"


def test_every_api_page_is_in_a_toctree():
    index_pages = [REPO / "docs" / "api" / f"{p}.md" for p in ("index", *LIBRARY)]
    listed = set()
    for page in index_pages:
        text = page.read_text(encoding="utf-8")
        for block in re.findall(r"```\{toctree\}(.*?)```", text, re.DOTALL):
            listed |= {line.strip() for line in block.splitlines() if re.match(r"^[\w.]+$", line)}
    pages = {p.stem for p in (REPO / "docs" / "api").glob("*.md")} - {"index"}
    assert pages <= listed, f"API pages outside every toctree: {sorted(pages - listed)}"
