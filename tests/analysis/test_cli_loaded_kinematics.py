"""`cpm fk` / `cpm ik` with --gravity: the analytic field of the synthetic map (fast),
the full equilibrium of the stiff test machine (slow), and the refusals."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cpm_cli.main import main
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.loads import machine_loads
from cpm_model.machines.param_files import model_of, save_params
from cpm_model.weight.deflection import gravity_deflection
from tests.cpm_model.test_deflection_map import STIFF_TOML, _field, stiff_machine, synthetic_map
from tests.refusals import one_error_line


@pytest.fixture
def files(tmp_path):
    (tmp_path / "m.toml").write_text(STIFF_TOML, encoding="utf-8")
    save_params(default_truth(), tmp_path / "truth.json")
    plane = stiff_machine().plane_params()
    save_params(plane, tmp_path / "plane.json")
    return tmp_path


def _run(capsys, *args) -> dict:
    code = main(list(args))
    captured = capsys.readouterr()
    assert code == 0, captured.err
    return json.loads(captured.out)


def test_fk_ik_gravity_apply_the_map(files, capsys, monkeypatch):
    import cpm_model.weight.deflection_cache as maps

    monkeypatch.setattr(maps, "cached_deflection_map", lambda machine, **kw: synthetic_map(machine))
    machine = ["--machine", str(files / "m.toml"), "--gravity"]
    d = np.array([120.0, 250.0, 80.0])
    out = _run(capsys, "fk", "--params", str(files / "truth.json"), *map(str, d), *machine,
               "--payload-kg", "2.5")  # fmt: skip
    bodies, per_kg = _field(d, stiff_machine().strokes_mm)
    expected = model_of(default_truth()).forward(d) + bodies + 2.5 * per_kg
    np.testing.assert_allclose(out["p_mm"], expected, rtol=0, atol=1e-12)
    assert out["frame"] == "reduced" and out["gravity"]["payload_kg"] == 2.5
    assert out["gravity"]["frame_error_bound_um"] > 0
    back = _run(capsys, "ik", "--params", str(files / "truth.json"), *map(str, out["p_mm"]),
                *machine, "--payload-kg", "2.5")  # fmt: skip
    assert np.abs(np.array(back["d_mm"]) - d).max() <= 1e-9
    # without --payload-kg: the machine file's payload (3 kg)
    out3 = _run(capsys, "fk", "--params", str(files / "truth.json"), *map(str, d), *machine)
    assert out3["gravity"]["payload_kg"] == 3.0


def test_gravity_without_stiffness_names_the_machine(files, capsys):
    args = ["fk", "--params", str(files / "truth.json"), "200", "200", "150"]
    assert main([*args, "--gravity"]) == 2
    one_error_line(capsys, "<built-in default>", "declares no [stiffness]")
    assert main(["ik", "--params", str(files / "truth.json"), "430", "430", "-530", "--gravity"])
    one_error_line(capsys, "[stiffness]")


@pytest.mark.parametrize("option", [["--payload-kg", "2"], ["--payload-com-mm", "0,0,10"]])
def test_payload_options_need_gravity(files, capsys, option):
    args = ["fk", "--params", str(files / "truth.json"), "200", "200", "150", *option]
    assert main(args) == 2
    one_error_line(capsys, f"{option[0]}: applies with --gravity")


@pytest.mark.slow
def test_fk_gravity_is_the_plane_model_plus_the_equilibrium(files, capsys):
    """A plane parameter set (base frame: no frame error): cpm fk --gravity against the
    machine's plane model plus the full equilibrium at 4 kg, within the map's 0.1 µm."""
    machine = stiff_machine()
    d = np.array([37.0, 311.0, 203.0])
    out = _run(capsys, "fk", "--params", str(files / "plane.json"), *map(str, d),
               "--machine", str(files / "m.toml"), "--gravity", "--payload-kg", "4")  # fmt: skip
    loads = machine_loads(machine, payload_kg=4.0)
    truth = machine.platform_mm(d) + gravity_deflection(machine, d, loads=loads).position_mm[0]
    assert np.abs(np.array(out["p_mm"]) - truth).max() <= 1e-4
