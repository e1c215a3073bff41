"""The tutorials run on their own (``python docs/tutorials/X.py``) with nothing but an
importable cpm: no path into the source tree, and every figure saved as a PNG file in
``cpm_tutorial_figures/<script>/`` of the current directory.

Ground truth: the figures each script draws, counted from its source (pyplot figures
it creates, and the Figure objects cpm's figure functions return that it binds), and
the PNG signature of the files. The documentation build runs them under sphinx-gallery
(CI), which shows the figures instead of saving them.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
TUTORIALS = sorted((REPO / "docs" / "tutorials").glob("plot_*.py"))
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
# every run is a subprocess of 2–20 s on an idle machine: CI runs them with -m slow
SLOW = {"plot_1_validate_model", "plot_2_calibrate_machine", "plot_3_error_model", "plot_4_deploy"}


def _expected_figures(source: str) -> int:
    """Figures a tutorial draws: pyplot's (plt.figure / plt.subplots calls) and the
    globals bound to cpm's figure functions (fig_... = *_figure(...)), outside the
    hidden block that saves them."""
    source = re.sub(
        r"# sphinx_gallery_start_ignore.*?# sphinx_gallery_end_ignore", "", source, flags=re.DOTALL
    )
    pyplot = len(re.findall(r"\bplt\.(?:figure|subplots)\(", source))
    own = len(set(re.findall(r"^\s*(fig_\w+) = \w+_figure\(", source, re.MULTILINE)))
    return pyplot + own


def test_the_tutorials_use_no_path_into_the_source_tree():
    assert len(TUTORIALS) == 4
    for path in TUTORIALS:
        text = path.read_text(encoding="utf-8")
        for pattern in (r"\.parents\[", r"__file__", r"\"tests\"", r"tests/machines"):
            assert not re.search(pattern, text), f"{path.name}: {pattern}"


@pytest.mark.parametrize(
    "script",
    [
        pytest.param(p, id=p.stem, marks=[pytest.mark.slow] if p.stem in SLOW else [])
        for p in TUTORIALS
    ],
)
def test_a_tutorial_run_on_its_own_saves_its_figures(tmp_path, script):
    env = {**os.environ, "PYTHONPATH": str(REPO), "MPLBACKEND": "Agg"}
    run = subprocess.run(
        [sys.executable, "-P", str(script)],  # -P: not even the script's folder on the path
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    folder = tmp_path / "cpm_tutorial_figures" / script.stem
    pngs = sorted(folder.glob("*.png"))
    expected = _expected_figures(script.read_text(encoding="utf-8"))
    assert expected >= 1 and len(pngs) == expected, (expected, [p.name for p in pngs])
    assert all(p.read_bytes()[:8] == PNG_MAGIC and p.stat().st_size > 10_000 for p in pngs)
    assert f"saved {expected} figure(s) as PNG files in {folder.resolve()}" in run.stdout
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cpm_tutorial_figures"]
