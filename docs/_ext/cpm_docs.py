"""Files the documentation includes, rendered by the code that reads them.

At the start of every build this writes ``docs/_generated/``: the embedded default
machine file (``cpm machine init``), the default error budget (``cpm simulate
budget``), the parameter file of the default truth and the head of its simulated
ball-bar campaign, so the file-format pages show what the code writes today.
At the end of an HTML build it checks that the site works offline: no page loads a
script or a stylesheet from another site, and every one a page loads is in the site
(a warning per page otherwise, so an error under ``-W``).
"""

from __future__ import annotations

import re
from pathlib import Path


def _write(directory: Path, name: str, text: str) -> None:
    path = directory / name
    if not path.exists() or path.read_text(encoding="utf-8") != text:
        path.write_text(text, encoding="utf-8")


def generate(app) -> None:
    """Write the generated files of ``docs/_generated`` (unchanged ones are kept)."""
    import json

    from analysis.accuracy.error_budget import default_error_budget, error_budget_toml
    from calibration.campaigns.measurements import ballbar_csv_text
    from calibration.campaigns.simulation import simulate_ballbar
    from calibration.campaigns.thermal import TemperatureRamp
    from cpm_model.machines.builtin import default_truth
    from cpm_model.machines.machine_file import default_machine, default_machine_toml
    from cpm_model.machines.param_files import params_to_dict

    out = Path(app.srcdir) / "_generated"
    out.mkdir(exist_ok=True)
    _write(out, "machine.toml", default_machine_toml())
    _write(out, "budget.toml", error_budget_toml(default_error_budget()))
    truth = default_truth()
    _write(out, "truth.json", json.dumps(params_to_dict(truth), indent=2) + "\n")
    csv = ballbar_csv_text(simulate_ballbar(truth, default_machine(), n=32, seed=0)).splitlines()
    _write(out, "ballbar_head.csv", "\n".join(csv[:6]) + "\n")
    ramp = TemperatureRamp(20.5, 22.0, (11.5, 11.5, 11.5), 11.5, seconds_per_row=60.0)
    warm = simulate_ballbar(truth, default_machine(), n=32, seed=0, thermal=ramp)
    _write(
        out, "ballbar_thermal_head.csv", "\n".join(ballbar_csv_text(warm).splitlines()[:4]) + "\n"
    )


_BAR = re.compile(r"(?<!\\)\|")


def escape_bars(app, what, name, obj, options, lines: list[str]) -> None:
    """Let docstrings write |x| for an absolute value: a bar is a literal bar, not
    the start of a reStructuredText substitution (the docstrings have no grid
    tables or line blocks)."""
    for k, line in enumerate(lines):
        lines[k] = _BAR.sub(r"\\|", line)


_SHOWN: dict[str, list] = {}


def figure_scraper(block, block_vars, gallery_conf):
    """Show the matplotlib Figures a tutorial block leaves in its globals.

    cpm's figure functions (``analysis.circle_tests.plots.new_figure``) return a Figure on its own
    Agg canvas, outside pyplot, so sphinx-gallery's pyplot scraper does not see them;
    this one saves every such Figure bound to a global name that no earlier block of
    the same tutorial showed. It runs before the pyplot scraper, while the pyplot
    figures of the block are still open, and leaves those to it.
    """
    from matplotlib.figure import Figure
    from sphinx_gallery.scrapers import figure_rst

    shown = _SHOWN.setdefault(block_vars["src_file"], [])
    paths = []
    for value in list(block_vars["example_globals"].values()):
        if isinstance(value, Figure) and not any(value is f for f in shown):
            shown.append(value)
            if value.canvas.manager is not None:  # a pyplot figure: the pyplot scraper's
                continue
            path = next(block_vars["image_path_iterator"])
            value.savefig(path, dpi=90)
            paths.append(path)
    return figure_rst(paths, gallery_conf["src_dir"])


_TAG = re.compile(r"<(script|link)\b([^>]*)>", re.IGNORECASE)
_ATTR = re.compile(r"\b(src|href|rel)\s*=\s*[\"']([^\"']*)[\"']", re.IGNORECASE)
_REMOTE = re.compile(r"^(?:[a-z][a-z0-9+.-]*:|//)", re.IGNORECASE)


def _loaded(text: str) -> list[str]:
    """What a page loads: the src of its scripts and the href of its stylesheets."""
    out = []
    for tag, attrs in _TAG.findall(text):
        values = {k.lower(): v for k, v in _ATTR.findall(attrs)}
        if tag.lower() == "script" and values.get("src"):
            out.append(values["src"])
        elif tag.lower() == "link" and "stylesheet" in values.get("rel", "").lower():
            out.append(values.get("href", ""))
    return [src for src in out if src]


def offline_problems(html_dir: Path) -> list[str]:
    """Scripts and stylesheets the pages under `html_dir` load from elsewhere (a URL
    with a scheme or starting with //) or that are missing from the site."""
    problems = []
    for page in sorted(html_dir.rglob("*.html")):
        for src in _loaded(page.read_text(encoding="utf-8", errors="replace")):
            where = f"{page.relative_to(html_dir)}: {src}"
            if _REMOTE.match(src):
                problems.append(f"{where} (from another site)")
            elif not (page.parent / src.split("?")[0].split("#")[0]).is_file():
                problems.append(f"{where} (missing from the site)")
    return problems


def check_offline(app, exc) -> None:
    """After a successful HTML build, warn (an error under -W) for every page that needs
    the network for a script or a stylesheet."""
    if exc is not None or app.builder.format != "html":
        return
    from sphinx.util import logging

    logger = logging.getLogger(__name__)
    for problem in offline_problems(Path(app.outdir)):
        logger.warning("the site needs the network: %s", problem, type="cpm", subtype="offline")


def setup(app):
    """Register the generator, the docstring filter and the offline check; safe for
    parallel reads."""
    app.connect("builder-inited", generate)
    app.connect("autodoc-process-docstring", escape_bars, priority=100)
    app.connect("build-finished", check_offline, priority=900)  # after the MathJax copy
    return {"parallel_read_safe": True, "parallel_write_safe": True}
