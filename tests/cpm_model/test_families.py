"""Parameter families: the registry, the two built-in families, and a third family.

The worked example registers the nominal model (eq. 1, ``NominalParams``) as a third
family from this file alone, with no change to library code, and runs the simulation,
the C code generation, the LinuxCNC sample limits and the gravity-loaded kinematics
through it. Ground truth: p = d + d̄0 exactly (eq. 1), eq. 15 written out in numpy
(``tests.helpers.paper_bar_lengths``) for the ball-bar residual, the analytic sag field
of ``test_deflection_map``; the built-in families' vector expressions against their
numpy models.
"""

from __future__ import annotations

import dataclasses
import shutil
import subprocess

import casadi as ca
import numpy as np
import pytest

from analysis.deployment.c_code import (
    EXAMPLE_D_MM,
    codegen_functions,
    generate_sources,
    param_names,
    param_vector,
    write_sources,
)
from analysis.deployment.linuxcnc import sim_limits_mm
from calibration.campaigns.instrument_setup import simulate_located_campaign
from calibration.campaigns.simulation import ballbar_lengths_mm, positions_mm, simulate_ballbar
from cpm_cli.model import frame_of
from cpm_model.core.exceptions import CpmError, InputError
from cpm_model.kinematics import families
from cpm_model.kinematics.families import (
    PLANE,
    REDUCED,
    ParameterFamily,
    family,
    family_of,
    register_family,
)
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import NominalParams, PlaneParams
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.param_files import model_of, params_to_dict
from cpm_model.machines.plausibility import params_findings
from cpm_model.weight.loaded_kinematics import IK_TOLERANCE_MM, loaded_kinematics
from tests.cpm_model.test_deflection_map import _field, synthetic_map
from tests.helpers import BUILTIN, paper_bar_lengths, random_plane, random_readings, random_reduced

NOMINAL = ParameterFamily(
    name="nominal",
    params_type=NominalParams,
    frame="base",
    model=NominalModel,
    vector_names=("d0_1_mm", "d0_2_mm", "d0_3_mm"),
    vector_doc="d̄0 [mm]: p = d + d̄0 (eq. 1).",
    to_vector=lambda params: np.array(params.d0_mm, dtype=float),
    vector_exprs=lambda vec, d, p: (d + vec, p - vec),
    plane_of_travel=lambda params: PlaneParams(
        normals=np.eye(3), gamma_rad=np.zeros(3), n_mm=np.zeros(3), d0_mm=params.d0_mm
    ),
)
"""The nominal model as a family, defined here only (the library does not know it)."""


@pytest.fixture
def nominal(monkeypatch) -> NominalParams:
    """NOMINAL registered for one test (the registry restored after it); the machine's d̄0."""
    monkeypatch.setattr(families, "_REGISTRY", dict(families._REGISTRY))
    register_family(NOMINAL)
    return NominalParams(d0_mm=BUILTIN.d0_mm)


def _truth(params, d_mm) -> np.ndarray:
    return np.asarray(d_mm, dtype=float) + np.asarray(params.d0_mm)


# ------------------------------------------------------------------ the registry


def test_the_built_in_families_are_registered_by_name_and_class(rng):
    assert [f.name for f in families.families()] == ["reduced", "plane"]
    assert family("reduced") is REDUCED and family("plane") is PLANE
    assert family_of(random_reduced(rng)) is REDUCED
    assert family_of(random_plane(rng)) is PLANE
    assert (REDUCED.frame, PLANE.frame) == ("reduced", "base")


def test_unknown_parameters_and_names_are_one_line_input_errors():
    with pytest.raises(InputError) as exc:
        family_of(NominalParams(d0_mm=BUILTIN.d0_mm))
    message = str(exc.value)
    assert "\n" not in message
    assert "ReducedParams or PlaneParams" in message and "NominalParams" in message
    with pytest.raises(InputError, match="expected one of \\['plane', 'reduced'\\], got 'x'"):
        family("x")


def test_a_name_or_class_is_registered_once(nominal):
    with pytest.raises(InputError, match="family 'nominal'"):
        register_family(NOMINAL)
    with pytest.raises(InputError, match="family 'reduced'"):
        register_family(
            dataclasses.replace(NOMINAL, name="reduced2", params_type=REDUCED.params_type)
        )
    with pytest.raises(InputError, match="frame"):
        dataclasses.replace(NOMINAL, frame="tracker")


def test_a_test_registration_does_not_leak():
    assert "nominal" not in [f.name for f in families.families()]


# ------------------------------------------------------------------ the built-in families


@pytest.mark.parametrize("fam", [REDUCED, PLANE], ids=lambda f: f.name)
def test_vector_expressions_are_the_numpy_model_at_the_vector(rng, fam):
    params = dataclasses.replace(
        random_reduced(rng) if fam is REDUCED else random_plane(rng),
        **({"scale": 1 + rng.uniform(-1e-4, 1e-4, 3)} if fam is REDUCED else {}),
    )
    d, p = ca.SX.sym("d", 3), ca.SX.sym("p", 3)
    vec = ca.SX.sym("v", len(fam.vector_names))
    fk, ik = fam.vector_exprs(vec, d, p)
    fk_fun, ik_fun = ca.Function("fk", [d, vec], [fk]), ca.Function("ik", [p, vec], [ik])
    model = ReducedModel(params) if fam is REDUCED else PlaneModel(params)
    readings = random_readings(rng, 10)
    points = model.forward(readings)
    vector = fam.to_vector(params)
    assert vector.shape == (len(fam.vector_names),)
    got_p = np.array([np.array(fk_fun(r, vector)).ravel() for r in readings])
    got_d = np.array([np.array(ik_fun(q, vector)).ravel() for q in points])
    np.testing.assert_allclose(got_p, points, atol=1e-9)
    np.testing.assert_allclose(got_d, readings, atol=1e-9)


def test_the_reduced_plane_in_slider_travel_is_the_scaled_model(rng):
    params = dataclasses.replace(random_reduced(rng), scale=1 + rng.uniform(-1e-4, 1e-4, 3))
    k = REDUCED.reading_scale(params)
    np.testing.assert_array_equal(k, params.scale)
    d = random_readings(rng, 10)
    plane = PlaneModel(REDUCED.plane_of_travel(params))
    np.testing.assert_allclose(plane.forward(k * d), ReducedModel(params).forward(d), atol=1e-9)
    np.testing.assert_array_equal(PLANE.reading_scale(random_plane(rng)), np.ones(3))


# ------------------------------------------------------------------ a third family


def test_simulation_runs_a_new_family(nominal, rng):
    d = random_readings(rng, 20)
    np.testing.assert_array_equal(positions_mm(nominal, d), _truth(nominal, d))
    centre = np.asarray(BUILTIN.ballbar.pivot_mm)
    expected = np.linalg.norm(_truth(nominal, d) - centre, axis=1)
    np.testing.assert_allclose(ballbar_lengths_mm(nominal, d, centre), expected, atol=1e-12)
    meas = simulate_ballbar(nominal, BUILTIN, n=30, noise_um=0.0)
    expected = np.linalg.norm(_truth(nominal, meas.d_mm) - centre, axis=1)
    np.testing.assert_allclose(meas.length_mm, expected, atol=1e-12)


def test_a_located_pivot_of_a_new_family_sits_where_its_platform_put_it(nominal):
    centre = np.asarray(BUILTIN.ballbar.pivot_mm)
    eps_um = np.array([3.0, -2.0, 1.0])
    meas = simulate_located_campaign(
        nominal,
        BUILTIN,
        center_mm=centre,
        radii_mm=None,
        n=30,
        noise_um=0.0,
        seed=1,
        centring_error_um=eps_um,
    )
    ball = centre + eps_um * 1e-3  # the nominal controller puts the platform at q̄ exactly
    expected = np.linalg.norm(_truth(nominal, meas.d_mm) - ball, axis=1)
    np.testing.assert_allclose(meas.length_mm, expected, atol=1e-9)


def test_codegen_functions_of_a_new_family(nominal, rng):
    assert param_names(nominal) == NOMINAL.vector_names
    np.testing.assert_array_equal(param_vector(nominal), nominal.d0_mm)
    functions = codegen_functions(nominal)
    d = random_readings(rng, 5)
    other = np.asarray(nominal.d0_mm) + rng.uniform(-1.0, 1.0, 3)
    eta = np.concatenate([rng.uniform(-0.01, 0.01, 6), rng.uniform(-2.0, 2.0, 3), [0.3]])
    centre = np.asarray(BUILTIN.ballbar.pivot_mm)
    lengths = paper_bar_lengths(eta, d, centre, nominal.d0_mm)
    for j, row in enumerate(d):
        p = np.array(functions["cpm_fk"](row)).ravel()
        np.testing.assert_allclose(p, _truth(nominal, row), atol=1e-12)
        np.testing.assert_allclose(np.array(functions["cpm_ik"](p)).ravel(), row, atol=1e-9)
        p_other = np.array(functions["cpm_fk_param"](row, other)).ravel()
        np.testing.assert_allclose(p_other, row + other, atol=1e-12)
        residual = float(functions["cpm_ballbar_residual"](eta, row, centre, 100.0))
        np.testing.assert_allclose(residual, lengths[j] - 100.0, atol=1e-9)


def test_generated_sources_of_a_new_family_name_it_and_its_frame(nominal):
    texts = generate_sources(nominal, source="nominal.json")
    readme = texts["README.md"]
    assert "(nominal model)" in readme and "**base** frame" in readme
    assert NOMINAL.vector_doc in readme
    p = np.asarray(EXAMPLE_D_MM) + np.asarray(nominal.d0_mm)
    assert "-> p_mm = " + " ".join(f"{x:.9f}" for x in p) in readme
    for i, name in enumerate(NOMINAL.vector_names):
        assert f"| {i} | `{name}` | {float(nominal.d0_mm[i])!r} |" in readme


@pytest.mark.slow
def test_the_example_of_a_new_family_builds_and_prints_d_plus_d0(nominal, tmp_path):
    compiler = shutil.which("cc")
    if compiler is None:
        pytest.skip("no C compiler: shutil.which('cc') found nothing (install gcc or clang)")
    write_sources(nominal, tmp_path, source="nominal")
    sources = sorted(str(p) for p in tmp_path.glob("*.c"))
    subprocess.run([compiler, "-O2", *sources, "-lm"], cwd=tmp_path, check=True, timeout=120)
    done = subprocess.run(["./a.out"], cwd=tmp_path, capture_output=True, text=True, timeout=30)
    assert done.returncode == 0, done.stderr
    p = np.asarray(EXAMPLE_D_MM) + np.asarray(nominal.d0_mm)
    lines = done.stdout.splitlines()
    fk = [float(x) for x in lines[0].split("->")[1].split("=")[1].split()]
    fk_param = [float(x) for x in lines[2].split("=")[1].split()]
    np.testing.assert_allclose(fk, p, atol=1e-9)
    np.testing.assert_allclose(fk_param, p, atol=1e-9)


def test_deployment_facts_of_a_new_family(nominal):
    strokes = np.asarray(BUILTIN.strokes_mm)
    lower, upper = sim_limits_mm(nominal, strokes)
    np.testing.assert_allclose(lower, nominal.d0_mm, atol=1e-12)
    np.testing.assert_allclose(upper, np.asarray(nominal.d0_mm) + strokes, atol=1e-12)
    assert isinstance(model_of(nominal), NominalModel)
    assert frame_of(nominal) == "base"
    far = NominalParams(d0_mm=(1e6, 0.0, 0.0))  # an implausible d̄0: the common check
    findings = params_findings(far)
    assert findings and all(f.key.startswith("d0_mm") for f in findings)
    assert params_findings(nominal) == []
    with pytest.raises(CpmError, match="the nominal family has no parameter-file format"):
        params_to_dict(nominal)


def test_loaded_kinematics_of_a_new_family(nominal, rng):
    kin = loaded_kinematics(nominal, synthetic_map())
    assert kin.frame == "base" and kin.frame_error_um(1.0) == 0.0
    d = random_readings(rng, 50)
    bodies, per_kg = _field(d, BUILTIN.strokes_mm)
    for mass in (0.0, 2.0):
        p = kin.forward(d, mass)
        np.testing.assert_allclose(p, _truth(nominal, d) + bodies + mass * per_kg, atol=1e-12)
        assert np.abs(kin.inverse(p, mass) - d).max() <= IK_TOLERANCE_MM
