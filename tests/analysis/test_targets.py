"""Controller targets: the registry behind `cpm codegen --target`, with a worked
example of a new target (the one docs/design.md shows)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.deployment.targets import (
    TARGETS,
    ControllerTarget,
    available_targets,
    register_target,
    target,
)
from cpm_cli.main import main
from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import write_files
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.param_files import load_params, model_of, save_params
from tests.helpers import BUILTIN


def _table_files() -> tuple[str, ...]:
    return ("fk_table.json",)


def _table_write(params, out_dir, machine, force=False, source=None):
    """A toy controller that interpolates: p at the corners of the stroke box."""
    corners = [[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)]
    d = np.array(corners, dtype=float) * machine.strokes_mm
    table = {"d_mm": d.tolist(), "p_mm": model_of(params).forward(d).tolist(), "source": source}
    return write_files(out_dir, {"fk_table.json": json.dumps(table)}, force=force)


TABLE = ControllerTarget(
    "fktable", "forward kinematics at the stroke-box corners", _table_files, _table_write
)


def test_the_builtin_targets_are_registered():
    targets = available_targets()
    assert {"c", "linuxcnc"} <= set(targets)
    assert "cpm_kinematics.c" in targets["c"].files()
    assert any(name.endswith(".comp") for name in targets["linuxcnc"].files())


def test_a_new_target_is_one_registration_and_the_cli_runs_it(tmp_path, capsys):
    params = tmp_path / "truth.json"
    save_params(default_truth(), params)
    with TARGETS.isolated():
        register_target(TABLE)
        assert target("fktable") is TABLE
        code = main(
            [
                "codegen",
                "--target",
                "fktable",
                "--params",
                str(params),
                "--out",
                str(tmp_path / "o"),
            ]
        )
    assert code == 0
    assert "fktable" not in available_targets()  # the registration ends with the block
    table = json.loads((tmp_path / "o" / "fk_table.json").read_text())
    d = np.array(table["d_mm"])
    np.testing.assert_allclose(d.max(axis=0), BUILTIN.strokes_mm)  # the machine's box
    truth = load_params(params, BUILTIN)
    np.testing.assert_allclose(table["p_mm"], model_of(truth).forward(d), atol=1e-12)
    assert table["source"] == "truth.json"


def test_names_are_checked_and_not_taken_twice():
    with pytest.raises(InputError, match="lower-case identifier"):
        ControllerTarget("Bad Name", "", _table_files, _table_write)
    with pytest.raises(InputError, match="already registered"):
        register_target(ControllerTarget("c", "another c", _table_files, _table_write))
    with pytest.raises(InputError, match="unknown target 'nope'.*c, linuxcnc"):
        target("nope")
