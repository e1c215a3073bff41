"""The API reference covers the library: every public module of cpm_model, calibration
and analysis has a page under docs/api, and every page documents a module that exists.

Modules that pyproject.toml exempts from the docstring rules (ruff per-file-ignores
with "D") are not yet required to have a page. The site itself is built, with warnings
as errors, by `python -m sphinx -W --keep-going -b html docs docs/_build/html` (CI);
the build fails when a page loads a script from another site (docs/_ext/cpm_docs.py),
and where a built site exists its pages are read again here for the same property.
"""

from __future__ import annotations

import fnmatch
import re
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from tests.helpers import tomllib

REPO = Path(__file__).resolve().parents[1]
LIBRARY = ("analysis", "calibration", "cpm", "cpm_model")
_AUTOMODULE = re.compile(r"^\.\. automodule:: ([\w.]+)\s*$", re.MULTILINE)


def _module_paths() -> dict[str, str]:
    """Public module name → its path relative to the repository."""
    out = {}
    for package in LIBRARY:
        for path in sorted((REPO / package).rglob("*.py")):
            relative = path.relative_to(REPO)
            parts = relative.with_suffix("").parts
            if parts[-1] == "__init__":
                parts = parts[:-1]
            elif any(part.startswith("_") for part in parts):
                continue
            out[".".join(parts)] = relative.as_posix()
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
    packages = [name for name, path in _module_paths().items() if path.endswith("__init__.py")]
    index_pages = [REPO / "docs" / "api" / f"{p}.md" for p in ("index", *packages)]
    listed = set()
    for page in index_pages:
        text = page.read_text(encoding="utf-8")
        for block in re.findall(r"```\{toctree\}(.*?)```", text, re.DOTALL):
            listed |= {line.strip() for line in block.splitlines() if re.match(r"^[\w.]+$", line)}
    pages = {p.stem for p in (REPO / "docs" / "api").glob("*.md")} - {"index"}
    assert pages <= listed, f"API pages outside every toctree: {sorted(pages - listed)}"


SITE = REPO / "docs" / "_build" / "html"


class _Loads(HTMLParser):
    """The src of every <script> and the href of every stylesheet <link> of a page (a
    second reading of the pages beside the build's own check, cpm_docs.offline_problems,
    which uses regular expressions)."""

    def __init__(self) -> None:
        super().__init__()
        self.sources: list[str] = []

    def handle_starttag(self, tag, attrs):
        values = dict(attrs)
        if tag == "script" and values.get("src"):
            self.sources.append(values["src"])
        if tag == "link" and "stylesheet" in (values.get("rel") or "") and values.get("href"):
            self.sources.append(values["href"])


@pytest.mark.skipif(not SITE.is_dir(), reason="docs not built (python -m sphinx ... docs/_build)")
def test_the_built_site_loads_no_script_or_stylesheet_from_another_site():
    pages = sorted(SITE.rglob("*.html"))
    assert pages
    remote, missing, mathjax = [], [], 0
    for page in pages:
        parser = _Loads()
        parser.feed(page.read_text(encoding="utf-8", errors="replace"))
        for src in parser.sources:
            parts = urlsplit(src)
            if parts.scheme or parts.netloc:
                remote.append(f"{page.relative_to(SITE)}: {src}")
            elif not (page.parent / parts.path).is_file():
                missing.append(f"{page.relative_to(SITE)}: {src}")
            mathjax += "mathjax" in parts.path.lower()
    assert not remote, remote[:5]
    assert not missing, missing[:5]
    assert mathjax > 0  # the equations' MathJax is one of the site's own scripts
    models = (SITE / "concepts" / "models.html").read_text(encoding="utf-8")
    assert "cpm.css" in models and (SITE / "_static" / "cpm.css").is_file()


def test_the_build_check_names_every_page_that_needs_the_network(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "docs" / "_ext"))
    from cpm_docs import offline_problems

    (tmp_path / "_static").mkdir()
    (tmp_path / "_static" / "here.js").write_text("")
    (tmp_path / "sub").mkdir()
    (tmp_path / "ok.html").write_text(
        '<script src="_static/here.js?v=1"></script><script>inline()</script>'
        '<link rel="stylesheet" href="_static/here.js"><link rel="icon" href="//x.org/i.png">'
    )
    (tmp_path / "sub" / "bad.html").write_text(
        "<SCRIPT async SRC='https://cdn.example.org/mathjax.js'></SCRIPT>"
        '<script src="//cdn.example.org/a.js"></script><script src="../_static/gone.js"></script>'
        '<link href="http://cdn.example.org/s.css" rel="stylesheet">'
    )
    assert offline_problems(tmp_path) == [
        "sub/bad.html: https://cdn.example.org/mathjax.js (from another site)",
        "sub/bad.html: //cdn.example.org/a.js (from another site)",
        "sub/bad.html: ../_static/gone.js (missing from the site)",
        "sub/bad.html: http://cdn.example.org/s.css (from another site)",
    ]
