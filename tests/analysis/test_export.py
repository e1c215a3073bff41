"""`cpm export`: exported full chains reproduce the identified plane model.

Ground truth: the exported files reloaded by Pinocchio (URDF + YAML, and MJCF),
closed-loop solved at random readings over the stroke box, against
PlaneModel / ReducedModel forward kinematics, to 1e-9 mm.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.deployment.robot_export import (
    EXPORT_FORMATS,
    calibrated_geometry,
    export_paths,
    export_robot,
)
from cpm_cli.main import main
from cpm_model.core.exceptions import GeometryError, InputError
from cpm_model.descriptions.closed_loop import ClosedLoopSolver
from cpm_model.kinematics.params import PlaneParams
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import D0_MM, STROKES_MM, default_designs, default_truth
from cpm_model.machines.param_files import save_params
from tests.helpers import BUILTIN, random_plane, random_readings, random_reduced
from tests.refusals import one_error_line

TOL_MM = 1e-9
READINGS = 20


def _model(params):
    return PlaneModel(params) if isinstance(params, PlaneParams) else ReducedModel(params)


def _max_error_mm(solver: ClosedLoopSolver, params, readings) -> float:
    model = _model(params)
    return max(
        float(np.max(np.abs(solver.solve(d).platform_position_mm - model.forward(d))))
        for d in readings
    )


def _param_sets(seed: int):
    rng = np.random.default_rng(seed)
    sets = [random_plane(rng), random_reduced(rng)]
    sets.append(random_plane(rng, angle_deg=3.0, n_mm=20.0))  # far from nominal
    sets.append(random_reduced(rng, angle_deg=3.0))
    sets.append(default_truth())
    return rng, sets


@pytest.mark.parametrize("index", range(5))
def test_exported_files_reproduce_the_plane_model(tmp_path, index):
    rng, sets = _param_sets(20261212 + index)
    params = sets[index]
    readings = random_readings(rng, READINGS)
    export_robot(params, tmp_path / "fit.urdf", "urdf", machine=BUILTIN)
    export_robot(params, tmp_path / "fit.mjcf.xml", "mjcf", machine=BUILTIN)
    urdf = ClosedLoopSolver.from_files(tmp_path / "fit.urdf", tmp_path / "fit.yaml")
    mjcf = ClosedLoopSolver.from_mjcf(tmp_path / "fit.mjcf.xml")
    assert _max_error_mm(urdf, params, readings) < TOL_MM
    assert _max_error_mm(mjcf, params, readings) < TOL_MM


def test_geometry_plane_params_equal_the_identified_ones(rng):
    for params in (random_plane(rng, n_mm=10.0), random_reduced(rng)):
        plane = params if isinstance(params, PlaneParams) else params.to_plane()
        got = calibrated_geometry(
            params, designs=BUILTIN.designs(), strokes_mm=STROKES_MM
        ).plane_params()
        np.testing.assert_allclose(got.normals, plane.normals, rtol=0, atol=1e-15)
        np.testing.assert_allclose(got.gamma_rad, np.abs(plane.gamma_rad), rtol=0, atol=1e-12)
        np.testing.assert_allclose(got.n_mm, plane.n_mm, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(got.d0_mm, plane.d0_mm)


def test_prismatic_axis_convention(rng):
    params = random_plane(rng, angle_deg=1.0)
    geometry = calibrated_geometry(params, designs=BUILTIN.designs(), strokes_mm=STROKES_MM)
    for limb, design in zip(geometry.limbs, default_designs(), strict=True):
        u1, u2, a = limb.prismatic_axis, limb.revolute_axis, design.prismatic_axis
        assert abs(np.linalg.det(np.vstack([u1, u2, a]))) < 1e-15  # coplanar
        assert (u1 - (u1 @ u2) * u2) @ a > 0  # tilted towards the nominal rail
    # unchanged parts of the default design
    for limb, design in zip(geometry.limbs, default_designs(), strict=True):
        np.testing.assert_array_equal(limb.carriage_mm, design.carriage_mm)
        np.testing.assert_array_equal(limb.attach_mm, design.attach_mm)
        lengths = np.linalg.norm(limb.link1_mm), np.linalg.norm(limb.link2_mm)
        np.testing.assert_allclose(lengths, design.link_lengths_mm, rtol=1e-13)


def test_reduced_limb1_parallel_to_nominal_uses_the_fallback_tilt(rng):
    params = random_reduced(rng)  # u12 = [1, 0, 0] exactly
    limb = calibrated_geometry(params, designs=BUILTIN.designs(), strokes_mm=STROKES_MM).limbs[0]
    assert limb.prismatic_axis[2] == pytest.approx(0.0, abs=1e-18)  # tilted towards Y
    assert limb.prismatic_axis @ limb.revolute_axis == pytest.approx(
        np.cos(params.gamma_rad[0]), abs=1e-15
    )


def test_library_input_errors(tmp_path, rng):
    params = random_plane(rng)
    with pytest.raises(InputError, match="format") as info:
        export_paths(tmp_path / "x.urdf", "sdf")
    assert all(repr(fmt) in str(info.value) for fmt in EXPORT_FORMATS)  # names the choices
    with pytest.raises(InputError, match=r"\.urdf"):
        export_paths(tmp_path / "x.xml", "urdf")
    (tmp_path / "file").write_text("")
    with pytest.raises(InputError, match="is a file"):
        export_robot(params, tmp_path / "file" / "x.urdf", "urdf", machine=BUILTIN)
    steep = PlaneParams(np.eye(3), np.radians([0.0, 70.0, 0.0]), np.zeros(3), D0_MM)
    with pytest.raises(GeometryError, match=r"limbs\[1\]"):
        calibrated_geometry(steep, designs=BUILTIN.designs(), strokes_mm=STROKES_MM)
    assert [p.name for p in tmp_path.iterdir()] == ["file"]


# ---------------------------------------------------------------- CLI
@pytest.fixture
def fit_file(tmp_path, rng):
    report = {"rms_um": 0.2}
    return save_params(random_plane(rng), tmp_path / "fit.json", report=report)


def test_cli_urdf_and_mjcf(tmp_path, fit_file, capsys, rng):
    from cpm_model.machines.param_files import load_params

    params = load_params(fit_file, machine=BUILTIN)
    urdf = tmp_path / "out" / "fit.urdf"
    urdf.parent.mkdir()
    assert main(["export", "--params", str(fit_file), "--format", "urdf", "--out", str(urdf)]) == 0
    assert capsys.readouterr().out.split() == [str(urdf), str(urdf.with_suffix(".yaml"))]
    mjcf = tmp_path / "out" / "fit.mjcf.xml"
    assert main(["export", "--params", str(fit_file), "--format", "mjcf", "--out", str(mjcf)]) == 0
    assert capsys.readouterr().out.split() == [str(mjcf)]
    readings = random_readings(rng, 5)
    solver = ClosedLoopSolver.from_files(urdf, urdf.with_suffix(".yaml"))
    assert _max_error_mm(solver, params, readings) < TOL_MM
    assert _max_error_mm(ClosedLoopSolver.from_mjcf(mjcf), params, readings) < TOL_MM
    assert sorted(p.name for p in urdf.parent.iterdir()) == ["fit.mjcf.xml", "fit.urdf", "fit.yaml"]


def test_cli_existing_output_needs_force(tmp_path, fit_file, capsys):
    urdf, yaml = tmp_path / "robot.urdf", tmp_path / "robot.yaml"
    yaml.write_text("keep\n")
    args = ["export", "--params", str(fit_file), "--format", "urdf", "--out", str(urdf)]
    assert main(args) == 2
    one_error_line(capsys, "--force")
    assert yaml.read_text() == "keep\n" and not urdf.exists()
    assert main([*args, "--force"]) == 0
    assert "closed_loop" in yaml.read_text() and urdf.exists()


@pytest.mark.parametrize(
    "content, fragment",
    [
        ("not json", "not valid JSON"),
        ('{"model": "plane", "limbs": []}', "limbs: expected a list of 3"),
        ('{"model": "reduced", "gamma_deg": [0, 0, 0]}', "theta_deg: missing key"),
        (json.dumps({"model": "reduced", "gamma_deg": [0, 70, 0], "theta_deg": [0] * 3}), "gamma"),
    ],
)
def test_cli_bad_params_file(tmp_path, capsys, content, fragment):
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    out = tmp_path / "fit.urdf"
    assert main(["export", "--params", str(bad), "--format", "urdf", "--out", str(out)]) == 2
    one_error_line(capsys, fragment)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.json"]


def test_cli_unknown_format_and_bad_paths(tmp_path, fit_file, capsys):
    base = ["export", "--params", str(fit_file)]
    assert main([*base, "--format", "sdf", "--out", str(tmp_path / "x.sdf")]) == 2
    one_error_line(capsys, "--format")
    assert main([*base, "--format", "urdf", "--out", str(tmp_path / "x.mjcf.xml")]) == 2
    one_error_line(capsys, ".urdf")
    assert main([*base, "--format", "mjcf", "--out", str(fit_file), "--force"]) == 2
    one_error_line(capsys, ".xml")
    assert main([*base, "--format", "mjcf", "--out", f"{fit_file}/x.xml"]) == 2
    one_error_line(capsys, "is a file")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fit.json"]


def test_cli_creates_a_missing_folder_as_circle_test_and_plan_do(tmp_path, fit_file, capsys):
    base = ["export", "--params", str(fit_file)]
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    new = tmp_path / "new" / "robot"
    assert main(["export", "--params", str(bad), "--format", "urdf", "--out", f"{new}/x.urdf"]) == 2
    one_error_line(capsys, "bad.json")
    assert not (tmp_path / "new").exists()  # nothing created for a bad input
    assert main([*base, "--format", "urdf", "--out", str(new / "cpm.urdf")]) == 0
    printed = capsys.readouterr().out.split()
    assert printed == [str(new / "cpm.urdf"), str(new / "cpm.yaml")]
    assert sorted(p.name for p in new.iterdir()) == ["cpm.urdf", "cpm.yaml"]
    assert main([*base, "--format", "mjcf", "--out", str(tmp_path / "m" / "cpm.mjcf.xml")]) == 0
    assert (tmp_path / "m" / "cpm.mjcf.xml").read_text().lstrip().startswith("<")


def test_a_chain_that_cannot_reach_the_stroke_corners_is_refused():
    """A 150 mm offset n_2 moves the platform so far that the chain cannot close at a corner."""
    import numpy as np

    from analysis.deployment.robot_export import calibrated_geometry
    from cpm_model.core.exceptions import GeometryError
    from cpm_model.kinematics.params import PlaneParams
    from cpm_model.machines.builtin import D0_MM

    far = PlaneParams(normals=np.eye(3), gamma_rad=np.zeros(3), n_mm=[0, 150, 0], d0_mm=D0_MM)
    with pytest.raises(GeometryError, match="stroke corner"):
        calibrated_geometry(far, designs=BUILTIN.designs(), strokes_mm=STROKES_MM)
