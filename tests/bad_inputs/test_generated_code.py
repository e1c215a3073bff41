"""No user string can inject into generated C, LinuxCNC comp, HAL or INI text.

A parameter file name is the user string that reaches the generators (`cpm codegen`,
both targets). Ground truth: the files generated from a hostile name equal, once
the (escaped) label is replaced by a placeholder, the files generated from a plain
name with the same replacement: nothing but the label changed, so no pin, no
declaration and no code was added. Where ``halcompile`` is installed the hostile
component must still preprocess.
"""

from __future__ import annotations

import re
import shutil
import subprocess

import pytest

from analysis.deployment.c_code import GENERATED_FILES, generate_sources, source_label
from analysis.deployment.linuxcnc import component_files, generate_component
from cpm_cli.main import main
from cpm_model.machines.param_files import load_params
from tests.helpers import BUILTIN

from .test_cli_corpus import CORPUS

HOSTILE = [
    'x"""; pin out bit injected "pwned"; description """y.json',
    'q""".json',
    "a*/ int evil = 1; /*b.json",
    "`code` $name ${name} \\ \" ' .json",
    "tab\there\rcr.json",
]
_PLAIN = "plain.json"


def _cli(tmp_path, name: str, target: str) -> dict[str, str]:
    """The files `cpm codegen --target target` writes from a parameter file `name`."""
    folder = tmp_path / f"in{len(list(tmp_path.iterdir()))}"
    folder.mkdir()
    params = folder / name
    shutil.copyfile(CORPUS / "params_good.json", params)
    out = folder / "out"
    argv = ["codegen", "--target", target, "--params", str(params), "--out", str(out)]
    assert main(argv) == 0
    names = GENERATED_FILES if target == "c" else component_files()
    return {n: (out / n).read_text(encoding="utf-8") for n in names}


def _library(source: str, target: str) -> dict[str, str]:
    params = load_params(CORPUS / "params_good.json", BUILTIN)
    if target == "c":
        return generate_sources(params, source=source)
    return generate_component(params, source=source, strokes_mm=BUILTIN.strokes_mm)


def _only_the_label_differs(hostile: dict, plain: dict, label: str) -> None:
    assert hostile.keys() == plain.keys()
    for file_name, text in hostile.items():
        assert text.replace(label, "<SOURCE>") == plain[file_name].replace(_PLAIN, "<SOURCE>")


@pytest.mark.parametrize("target", ["c", "linuxcnc"])
@pytest.mark.parametrize("source", HOSTILE, ids=range(len(HOSTILE)))
def test_a_hostile_source_changes_nothing_but_the_label(target, source):
    label = source_label(source)
    assert not set(label) & set("\"'`*$\\\n\r\t;{}")
    _only_the_label_differs(_library(source, target), _library(_PLAIN, target), label)


@pytest.mark.parametrize("target", ["c", "linuxcnc"])
def test_a_hostile_params_file_name_adds_no_pin(tmp_path, capsys, target):
    name = HOSTILE[0]
    hostile, plain = _cli(tmp_path, name, target), _cli(tmp_path, _PLAIN, target)
    capsys.readouterr()
    _only_the_label_differs(hostile, plain, source_label(name))
    if target == "linuxcnc":
        comp = hostile["cpmkins.comp"]
        pins = [line for line in comp.splitlines() if line.startswith("pin ")]
        assert [p.split()[3] for p in pins] == ["forward_errors", "inverse_errors"]
        assert comp.count('"""') == 2


def test_the_label_is_bounded_and_keeps_ordinary_names():
    assert source_label("fit_2024-05-01 (run 3).json") == "fit_2024-05-01 (run 3).json"
    assert source_label(None) is None
    long = source_label("é" * 10_000_000)
    assert len(long) == 120 and long.endswith("...")


@pytest.mark.skipif(shutil.which("halcompile") is None, reason="halcompile not installed")
def test_the_hostile_component_still_preprocesses_with_halcompile(tmp_path):
    comp = _library(HOSTILE[0], "linuxcnc")["cpmkins.comp"]
    path = tmp_path / "cpmkins.comp"
    path.write_text(comp, encoding="utf-8")
    result = subprocess.run(
        ["halcompile", "--preprocess", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert result.returncode == 0, result.stderr
    c_text = (tmp_path / "cpmkins.c").read_text()
    # the hostile name stays text inside the module's description string, nowhere else
    outside = re.sub(r'MODULE_INFO\(linuxcnc, "descr:.*?"\);', "", c_text, flags=re.S)
    assert "injected" in c_text and "injected" not in outside
    assert "pin_injected" not in c_text and "->injected" not in c_text
