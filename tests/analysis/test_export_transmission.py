"""`cpm export` of a scale-model calibration: k_i in the transmission.

Ground truth: `cpm fk` on the same parameter file (the scaled reduced model,
eq. 14 with k), against MuJoCo's simulation of the exported MJCF commanded in
reading units, and against Pinocchio's closed-loop solve of the exported URDF
and MJCF at the slider travel q = k d; the transmission convention of
transmission_interface/SimpleTransmission (joint = actuator / reduction).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from lxml import etree

from cpm_cli.main import main
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.descriptions.generation import MOTOR_JOINTS
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.builtin import D0_MM, STROKES_MM
from cpm_model.machines.param_files import save_params
from cpm_model.verification.mujoco_check import command_readings

K = np.array([1 + 200e-6, 1 - 150e-6, 1 + 80e-6])
READINGS_MM = np.array([[400.0, 400.0, 300.0], [100.0, 250.0, 50.0], [0.0, 0.0, 300.0]])
MUJOCO_TOL_UM = 1.0
"""MuJoCo vs `cpm fk`, gravity off: the servos carry no load, so a P servo has no
steady error; what is left is the weld closures' steady violation (below 1 µm at
solimp 0.9999, `urdf_gen.WELD_SOLIMP`) and the stillness criterion (1e-8 m/s)."""
MIN_K_EFFECT_UM = 50.0  # |fk(k) - fk(k = 1)| at every reading above: 50 x the tolerance


def _params(gamma_deg=(0.01, -0.02, 0.015), theta_deg=(0.02, 0.01, -0.03), scale=K):
    return ReducedParams(np.radians(gamma_deg), np.radians(theta_deg), D0_MM, scale=scale)


def _fk_mm(capsys, path, d) -> np.ndarray:
    assert main(["fk", "--params", str(path), *(str(v) for v in d)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["frame"] == "reduced"
    return np.array(out["p_mm"])


def _export(capsys, params_path, out, fmt) -> None:
    args = ["export", "--params", str(params_path), "--format", fmt, "--out", str(out)]
    assert main(args) == 0, capsys.readouterr().err
    capsys.readouterr()


def test_mujoco_commanded_in_readings_puts_the_platform_where_cpm_fk_does(tmp_path, capsys):
    fit = save_params(_params(), tmp_path / "fit.json", report={"rms_um": 0.2})
    unscaled = save_params(_params(scale=np.ones(3)), tmp_path / "k1.json")
    mjcf = tmp_path / "fit.mjcf.xml"
    _export(capsys, fit, mjcf, "mjcf")
    text = mjcf.read_text()
    for d in READINGS_MM:
        expected = _fk_mm(capsys, fit, d)
        k_effect_um = np.linalg.norm(expected - _fk_mm(capsys, unscaled, d)) * 1000.0
        assert k_effect_um > MIN_K_EFFECT_UM
        run = command_readings(text, d, ramp_s=0.5, gravity=False)
        error_um = np.linalg.norm(run.platform_mm - expected) * 1000.0
        assert error_um < MUJOCO_TOL_UM, (d, error_um, k_effect_um)
        # the gear maps the control (reading) to the slider travel k d
        np.testing.assert_allclose(run.slides_mm, K * d, rtol=0, atol=1e-6)
        assert run.peak_force < run.force_limit  # the ramp stays within the force limits


def test_urdf_transmission_reduction_is_one_over_k_and_the_files_still_load(tmp_path, capsys):
    import yourdfpy  # ~1.5 s to load (trimesh, networkx): only in the test that reads with it

    params = _params()
    fit = save_params(params, tmp_path / "fit.json")
    urdf, mjcf = tmp_path / "fit.urdf", tmp_path / "fit.mjcf.xml"
    _export(capsys, fit, urdf, "urdf")
    _export(capsys, fit, mjcf, "mjcf")
    root = etree.parse(str(urdf)).getroot()
    trans = root.findall("transmission")
    assert [t.find("joint").get("name") for t in trans] == list(MOTOR_JOINTS)
    joints = {j.get("name"): j for j in root.findall("joint")}
    for t, k, stroke_mm in zip(trans, K, STROKES_MM, strict=True):
        assert t.findtext("type") == "transmission_interface/SimpleTransmission"
        reduction = float(t.find("actuator/mechanicalReduction").text)
        # SimpleTransmission: joint = actuator / reduction, so k = 1 / reduction
        assert 1.0 / reduction == pytest.approx(k, rel=1e-15)
        limit = joints[t.find("joint").get("name")].find("limit")
        assert float(limit.get("upper")) == pytest.approx(k * stroke_mm / 1000.0, rel=1e-15)
    mj = etree.parse(str(mjcf)).getroot()
    gears = [float(a.get("gear")) for a in mj.find("actuator")]
    np.testing.assert_allclose(1.0 / np.array(gears), K, rtol=1e-15)
    # yourdfpy still loads and validates the URDF (it skips <transmission>) and reads
    # the prismatic limits in slider travel
    robot = yourdfpy.URDF.load(str(urdf), build_scene_graph=False, load_meshes=False)
    assert robot.validate()
    for joint, k, stroke_mm in zip(MOTOR_JOINTS, K, STROKES_MM, strict=True):
        upper = robot.joint_map[joint].limit.upper
        assert upper == pytest.approx(k * stroke_mm / 1000.0, rel=1e-15)
    # Pinocchio (URDF + YAML, and MJCF) reads the joints: slider travel q = k d
    solvers = (
        ClosedLoopSolver.from_files(urdf, urdf.with_suffix(".yaml")),
        ClosedLoopSolver.from_mjcf(mjcf),
    )
    for d in READINGS_MM:
        expected = _fk_mm(capsys, fit, d)
        for solver in solvers:
            got = solver.solve(K * d).platform_position_mm
            np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)


def test_unit_scale_files_have_unit_transmissions(tmp_path, capsys):
    fit = save_params(dataclasses.replace(_params(), scale=np.ones(3)), tmp_path / "fit.json")
    urdf = tmp_path / "fit.urdf"
    _export(capsys, fit, urdf, "urdf")
    root = etree.parse(str(urdf)).getroot()
    reductions = [
        float(t.findtext("actuator/mechanicalReduction")) for t in root.iter("transmission")
    ]
    assert reductions == [1.0, 1.0, 1.0]
