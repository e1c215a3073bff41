"""The LinuxCNC module with gravity compensation (`cpm codegen --target linuxcnc --gravity`).

Ground truth: cpm's loaded kinematics (`cpm_model.weight.loaded_kinematics`) of the same
parameter set and deflection map. The built module is called directly (the harness of
`test_linuxcnc`: outside LinuxCNC the pin is absent and reads as 0 kg), and run in
LinuxCNC with ``halcmd setp NAME.payload-kg 3.0``: the joints LinuxCNC commands for MDI
moves are cpm's ik_loaded at 3 kg, its world position cpm's fk_loaded of its joints.
Marked `linuxcnc` (LinuxCNC 2.9, root, the user of `test_linuxcnc`); the harness and
the run reuse that module's helpers. The CLI contract at the end needs neither.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from analysis.deployment.linuxcnc import (
    SIM_HOME_FRACTION,
    component_files,
    write_linuxcnc_component,
)
from cpm_cli.main import main
from cpm_model.machines.builtin import STROKES_MM, default_truth
from cpm_model.machines.param_files import model_of, save_params
from cpm_model.weight.deflection_map import deflection_map
from cpm_model.weight.loaded_kinematics import loaded_kinematics
from tests.analysis.test_linuxcnc import (
    HARNESS_TOL_MM,
    TOL_MM,
    USER,
    _chown_tree,
    _compile_harness,
    _evaluate,
    _records,
    _run,
    _workdir,
    clean_up_run,
    copy_script,
    include_dir,  # noqa: F401  (the fixture)
    one_linuxcnc_module_at_a_time,  # noqa: F401  (autouse: one LinuxCNC module at a time)
    run_driver,
    start_linuxcnc,
)
from tests.cpm_model.test_deflection_map import STIFF_TOML, stiff_machine, synthetic_map

PAYLOAD_KG = 3.0


@pytest.mark.linuxcnc
def test_loaded_module_matches_cpm_at_zero_payload(include_dir, tmp_path):  # noqa: F811
    kin = loaded_kinematics(default_truth(), synthetic_map())
    write_linuxcnc_component(kin.params, tmp_path, strokes_mm=STROKES_MM, loaded=kin)
    _run(["halcompile", "--compile", "cpmkins.comp"], tmp_path)
    harness = _compile_harness(include_dir, tmp_path)
    rng = np.random.default_rng(41)
    d = rng.uniform(0.0, 1.0, (100, 3)) * STROKES_MM
    p = kin.forward(rng.uniform(0.0, 1.0, (100, 3)) * STROKES_MM, 0.0)
    got = _evaluate(
        harness, tmp_path / "cpmkins.so", [("f", row) for row in d] + [("i", row) for row in p]
    )
    assert np.all(got[:, 0] == 0)
    np.testing.assert_allclose(got[:100, 1:], kin.forward(d, 0.0), rtol=0, atol=HARNESS_TOL_MM)
    np.testing.assert_allclose(got[100:, 1:], kin.inverse(p, 0.0), rtol=0, atol=HARNESS_TOL_MM)
    sag = np.linalg.norm(got[:100, 1:] - model_of(kin.params).forward(d), axis=1)
    assert sag.min() > 0.1  # the bodies' weight is compensated at 0 kg of payload


@pytest.fixture(scope="module")
def loaded_run(include_dir):  # noqa: F811
    """The module of the built-in truth with the stiff test machine's map, in LinuxCNC,
    payload-kg set to 3 kg with halcmd, driven over a grid of MDI moves."""
    machine = stiff_machine()
    kin = loaded_kinematics(default_truth(), deflection_map(machine))
    name = f"cpmkg{os.getpid() % 100000}"
    work = _workdir()
    installed = proc = log = None
    try:
        write_linuxcnc_component(kin.params, work, name=name, strokes_mm=STROKES_MM, loaded=kin)
        out = _run(["halcompile", "--install", f"{name}.comp"], work)
        match = re.search(rf"cp {name}\.so (\S+)", out)
        assert match, f"halcompile --install: no install folder in its output:\n{out}"
        installed = Path(match.group(1)) / f"{name}.so"
        strokes = np.array(STROKES_MM)
        grid = np.array([[a, b, c] for a in (0.1, 0.9) for b in (0.1, 0.9) for c in (0.1, 0.9)])
        targets = kin.forward(grid * strokes, PAYLOAD_KG)
        spec = {
            "world_points": targets.tolist(),
            "arc_points": targets[:1].tolist(),
            "arc_center": targets[0, :2].tolist(),
            "arc_cw": True,
            "joint_targets": [[100.0, 300.0, 200.0]],
            "limit_points": [],
            "feed_mm_min": 30000.0,
        }
        (work / "spec.json").write_text(json.dumps(spec), encoding="utf-8")
        copy_script("linuxcnc_driver.py", work)
        _chown_tree(work)
        log = open(work / "linuxcnc.log", "w", encoding="utf-8")
        proc = start_linuxcnc(work, work / component_files(name)[2], log)
        pin = f"{name}.payload-kg"
        _run(["su", USER, "-c", f"halcmd setp {pin} {PAYLOAD_KG!r}"], work, timeout=30)
        run_driver(work)
        pins = {
            key: float(_run(["su", USER, "-c", f"halcmd getp {name}.{key}"], work, 30).strip())
            for key in ("payload-kg", "forward-errors", "inverse-errors")
        }
        result = json.loads((work / "result.json").read_text(encoding="utf-8"))
        yield {"kin": kin, "result": result, "pins": pins, "targets": targets}
    finally:
        clean_up_run(proc, work, log, installed)


@pytest.mark.linuxcnc
def test_linuxcnc_joints_are_cpm_loaded_inverse_at_the_pin_payload(loaded_run):
    run, kin = loaded_run, loaded_run["kin"]
    assert run["pins"] == {"payload-kg": PAYLOAD_KG, "forward-errors": 0, "inverse-errors": 0}
    rec = _records(run, "grid")
    np.testing.assert_allclose(rec["position"], rec["target"], rtol=0, atol=TOL_MM)
    expected = kin.inverse(rec["target"], PAYLOAD_KG)
    err = np.abs(rec["joint_position"] - expected).max()
    rigid = np.abs(rec["joint_position"] - model_of(kin.params).inverse(rec["target"])).max()
    print(
        f"grid: max |LinuxCNC joints - cpm ik_loaded(3 kg)| = {err:.2e} mm "
        f"(rigid ik differs by {rigid:.3f} mm)"
    )
    assert err <= TOL_MM
    assert rigid > 0.1  # the compensation is applied


@pytest.mark.linuxcnc
@pytest.mark.parametrize("tag", ["grid", "joint"])
def test_linuxcnc_world_is_cpm_loaded_forward_of_its_joints(loaded_run, tag):
    run, kin = loaded_run, loaded_run["kin"]
    rec = _records(run, tag)
    expected = kin.forward(rec["joint_actual_position"], PAYLOAD_KG)
    err = np.abs(rec["actual_position"] - expected).max()
    print(f"{tag}: max |LinuxCNC world - cpm fk_loaded(joints, 3 kg)| = {err:.2e} mm")
    assert err <= TOL_MM


@pytest.mark.linuxcnc
def test_linuxcnc_homes_to_the_loaded_forward(loaded_run):
    run, kin = loaded_run, loaded_run["kin"]
    home = SIM_HOME_FRACTION * np.array(STROKES_MM)
    got = run["result"]["home"]
    np.testing.assert_allclose(got["joint_position"], home, rtol=0, atol=TOL_MM)
    np.testing.assert_allclose(
        got["actual_position"], kin.forward(home, PAYLOAD_KG)[0], rtol=0, atol=TOL_MM
    )


# --- the CLI contract (no LinuxCNC needed) -----------------------------------------


def test_cli_gravity_comp_has_the_payload_pin(tmp_path, capsys, monkeypatch):
    """`cpm codegen --target linuxcnc --gravity` with the stiff machine (its map built
    on a coarse grid here: the map's accuracy is tested in test_deflection_map)."""
    import cpm_model.weight.deflection_cache as maps

    def coarse(machine, **options):
        return synthetic_map(machine)

    monkeypatch.setattr(maps, "cached_deflection_map", coarse)
    (tmp_path / "m.toml").write_text(STIFF_TOML, encoding="utf-8")
    save_params(default_truth(), tmp_path / "p.json")
    out = tmp_path / "kins"
    args = ["codegen", "--target", "linuxcnc", "--params", str(tmp_path / "p.json")]
    code = main([*args, "--out", str(out), "--gravity", "--machine", str(tmp_path / "m.toml")])
    assert code == 0, capsys.readouterr().err
    comp = (out / "cpmkins.comp").read_text(encoding="utf-8")
    assert re.search(r'^pin in float payload_kg "', comp, re.M)
    assert "cpm_ik_loaded" in comp and "arg[1] = &payload;" in comp
    readme = (out / "README.md").read_text(encoding="utf-8")
    assert "`cpmkins.payload-kg`" in readme and "halcmd setp cpmkins.payload-kg" in readme
    plain = tmp_path / "plain"
    assert main([*args, "--out", str(plain)]) == 0
    assert "payload" not in (plain / "cpmkins.comp").read_text(encoding="utf-8")
