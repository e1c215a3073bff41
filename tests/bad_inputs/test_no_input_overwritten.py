"""No command can overwrite one of its inputs, with or without --force.

A property over every command that reads a file and every output it writes:
the outputs are enumerated from the commands' own listings (plan's
`output_paths`, circle-test's `OUTPUT_FILES`, codegen's `output_names`,
export's `export_paths`, urdf's `robot_file_names`, reproduce's and twist-study's
`output_names`), and for each output and each input the output path is
made the input itself, a hard link to it or a symbolic link to it. Every run
must exit 2 with one line, write nothing and leave the input byte for byte.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

from cpm_cli.circle import OUTPUT_FILES as CIRCLE_FILES
from cpm_cli.codegen import output_names as codegen_names
from cpm_cli.errors import OUTPUT_FILES as ERRORS_FILES
from cpm_cli.model import robot_file_names
from cpm_cli.plan import output_paths as plan_paths
from cpm_cli.reproduce import output_names as reproduce_names
from cpm_cli.twist import output_names as twist_names
from cpm_model.joint_errors.model import example_error_model_path
from cpm_model.machines.machine_file import example_machine_path

from .test_cli_corpus import CORPUS, _snapshot, run_cli

_GOOD = {
    "params": CORPUS / "params_good.json",
    "bb": CORPUS / "bb_good.csv",
    "pos": CORPUS / "pos_good.csv",
    "machine": example_machine_path("long_strokes"),
    "errors": example_error_model_path("twist"),
}


def _export_paths(out: str, fmt: str) -> list[Path]:
    from analysis.deployment.robot_export import export_paths

    return list(export_paths(out, fmt).values())


def _commands():
    """(id, argv template with {out}/{<role>}, outputs (paths relative to {out} folder),
    {role: corpus kind}) for every command that reads and writes files."""
    folder_out = "{w}/o"
    cases = [
        ("simulate-ballbar", ["simulate", "ballbar", "--truth", "{truth}", "--out", "{w}/o.csv"],
         ["o.csv"], {"truth": "params"}),
        ("simulate-position", ["simulate", "position", "--truth", "{truth}", "--out", "{w}/o.csv"],
         ["o.csv"], {"truth": "params"}),
        ("simulate-truth",
         ["simulate", "truth", "--seed", "1", "--machine", "{machine}", "--out", "{w}/o.json"],
         ["o.json"], {"machine": "machine"}),
        ("calibrate-ballbar", ["calibrate", "ballbar", "{meas}", "--out", "{w}/o.json"],
         ["o.json"], {"meas": "bb"}),
        ("calibrate-position", ["calibrate", "position", "{meas}", "--out", "{w}/o.json"],
         ["o.json"], {"meas": "pos"}),
        ("plan-ballbar",
         ["plan", "ballbar", "--truth", "{truth}", "--figures", "--out", "{w}/p.csv"],
         [p.name for p in plan_paths("p.csv", figures=True).values()], {"truth": "params"}),
        ("circle-test",
         ["circle-test", "--truth", "{truth}", "--controller", "{controller}", "--out", folder_out],
         [f"o/{name}" for name in CIRCLE_FILES], {"truth": "params", "controller": "params"}),
        ("codegen-c", ["codegen", "--params", "{params}", "--out", folder_out],
         [f"o/{name}" for name in codegen_names("c")], {"params": "params"}),
        ("codegen-linuxcnc",
         ["codegen", "--params", "{params}", "--target", "linuxcnc", "--out", folder_out],
         [f"o/{name}" for name in codegen_names("linuxcnc")], {"params": "params"}),
        ("export-urdf",
         ["export", "--params", "{params}", "--format", "urdf", "--out", "{w}/r.urdf"],
         [p.name for p in _export_paths("r.urdf", "urdf")], {"params": "params"}),
        ("export-mjcf",
         ["export", "--params", "{params}", "--format", "mjcf", "--out", "{w}/r.xml"],
         [p.name for p in _export_paths("r.xml", "mjcf")], {"params": "params"}),
        ("errors-study",
         ["errors", "study", "--errors", "{errors}", "--machine", "{machine}", "--out", folder_out],
         [f"o/{name}" for name in ERRORS_FILES], {"errors": "errors", "machine": "machine"}),
        ("urdf", ["urdf", "--machine", "{machine}", "--out", folder_out],
         [f"o/{name}" for name in robot_file_names("cpm")], {"machine": "machine"}),
        ("reproduce", ["reproduce", "--machine", "{machine}", "--out", folder_out],
         [f"o/{name}" for name in reproduce_names()], {"machine": "machine"}),
        ("twist-study",
         ["twist-study", "--quick", "--errors", "{errors}", "--machine", "{machine}",
          "--out", folder_out],
         [f"o/{name}" for name in twist_names()], {"errors": "errors", "machine": "machine"}),
    ]  # fmt: skip
    return cases


def _cases():
    for cid, argv, outputs, roles in _commands():
        for output in outputs:
            for role in roles:
                for link in ("same", "hardlink", "symlink"):
                    for force in (False, True):
                        yield pytest.param(
                            argv,
                            output,
                            role,
                            roles,
                            link,
                            force,
                            id=f"{cid}-{output}-{role}-{link}-{'force' if force else 'noforce'}",
                        )


def test_the_property_covers_every_writing_command_with_inputs():
    ids = {c[0] for c in _commands()}
    assert len(ids) == 15
    assert len(list(_cases())) >= 150


@pytest.mark.parametrize("argv, output, role, roles, link, force", list(_cases()))
def test_no_output_is_an_input(tmp_path, capsys, argv, output, role, roles, link, force):
    w = tmp_path
    target = w / output
    target.parent.mkdir(parents=True, exist_ok=True)
    inputs = {}
    for r, kind in roles.items():
        inputs[r] = w / f"in_{r}{_GOOD[kind].suffix}"
        shutil.copyfile(_GOOD[kind], inputs[r])
    if link == "same":
        inputs[role].rename(target)
        inputs[role] = target
    elif link == "hardlink":
        os.link(inputs[role], target)
    else:
        target.symlink_to(inputs[role])
    filled = [a.format(w=w, **inputs) for a in argv] + (["--force"] if force else [])
    before = _snapshot(w)
    code, line = run_cli(filled, capsys)
    assert code == 2, line
    assert "Traceback" not in line
    if force:
        assert "is the input file" in line, line
    else:
        assert "is the input file" in line or "pass --force" in line, line
    assert _snapshot(w) == before
    assert inputs[role].read_bytes() == _GOOD[roles[role]].read_bytes()
