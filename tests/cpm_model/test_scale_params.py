"""The per-axis reading scale k of the reduced model: kinematics, files, exported chain.

Ground truth: for k_i ≤ 1 and γ_i = 0 the scale is the incident angle γ'_i = acos k_i
of the unscaled model (rows u_i2ᵀ p = (d_i + d̄0_i) cos γ'_i), an independent path;
for any k the paper's equations written out in numpy (``tests.helpers``).
"""

from __future__ import annotations

import dataclasses
import json

import casadi as ca
import numpy as np
import pytest

from analysis.deployment.c_code import codegen_functions, param_names, param_vector
from analysis.deployment.robot_export import calibrated_geometry
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, SCALE_LAYOUT
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM
from cpm_model.machines.param_files import (
    load_params,
    params_from_dict,
    params_to_dict,
    save_params,
)
from tests.helpers import BUILTIN, eta_of, paper_bar_lengths, random_readings, random_reduced

SHORT = 1 - np.array([40e-6, 25e-6, 60e-6])
MIXED = 1 + np.array([50e-6, -20e-6, 10e-6])


def test_a_short_scale_is_an_incident_angle(rng):
    base = dataclasses.replace(random_reduced(rng), gamma_rad=np.zeros(3))
    scaled = dataclasses.replace(base, scale=SHORT)
    angled = dataclasses.replace(base, gamma_rad=np.arccos(SHORT))
    d = random_readings(rng, 20)
    np.testing.assert_allclose(
        ReducedModel(scaled).forward(d), ReducedModel(angled).forward(d), rtol=0, atol=1e-9
    )
    p = ReducedModel(angled).forward(d)
    np.testing.assert_allclose(ReducedModel(scaled).inverse(p), d, rtol=0, atol=1e-9)


def test_scaled_model_matches_the_written_out_equations(rng):
    params = dataclasses.replace(random_reduced(rng), scale=MIXED)
    d = random_readings(rng, 20)
    model = ReducedModel(params)
    ref = paper_bar_lengths(
        eta_of(params, with_dl=True), d * MIXED, BALL_CENTER_MM, params.d0_mm * MIXED
    )
    np.testing.assert_allclose(model.bar_length(d, BALL_CENTER_MM), ref, rtol=0, atol=1e-9)
    fk, ik, bar = model.forward_fun(), model.inverse_fun(), model.bar_length_fun(BALL_CENTER_MM)
    for row in d[:5]:
        p = model.forward(row)
        np.testing.assert_allclose(np.array(fk(row)).ravel(), p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.array(ik(p)).ravel(), row, rtol=0, atol=1e-9)
        assert float(bar(row)) == pytest.approx(model.bar_length(row, BALL_CENTER_MM), abs=1e-9)


def test_generated_functions_take_the_scale(rng):
    params = dataclasses.replace(random_reduced(rng), scale=MIXED)
    funcs = codegen_functions(params)
    assert param_names(params)[-3:] == ("scale1", "scale2", "scale3")
    vec = param_vector(params)
    model = ReducedModel(params)
    eta = ca.DM(model.eta)
    for row in random_readings(rng, 5):
        p = model.forward(row)
        np.testing.assert_allclose(np.array(funcs["cpm_fk"](row)).ravel(), p, atol=1e-9)
        np.testing.assert_allclose(np.array(funcs["cpm_fk_param"](row, vec)).ravel(), p, atol=1e-9)
        np.testing.assert_allclose(np.array(funcs["cpm_ik_param"](p, vec)).ravel(), row, atol=1e-9)
        length = float(model.bar_length(row, BALL_CENTER_MM))
        residual = funcs["cpm_ballbar_residual"](eta, row, BALL_CENTER_MM, length)
        assert abs(float(residual)) < 1e-9


def test_parameter_files_round_trip_the_scale(tmp_path, rng):
    params = dataclasses.replace(random_reduced(rng), scale=MIXED)
    path = save_params(params, tmp_path / "p.json")
    obj = json.loads(path.read_text())
    assert obj["scale"] == MIXED.tolist()
    back = load_params(path, machine=BUILTIN)
    np.testing.assert_array_equal(back.scale, MIXED)
    assert params_to_dict(back) == obj


def test_files_without_scale_load_with_unit_scale():
    obj = {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0]}
    np.testing.assert_array_equal(params_from_dict(obj, machine=BUILTIN).scale, 1.0)


@pytest.mark.parametrize(
    "value, fragment",
    [
        ([1.0, 1.0], "f.json: scale: expected 3 reading scales k_i, got 2"),
        ([1.0, 0.0, 1.0], "0.5 < k < 2"),
    ],
)
def test_bad_scale_is_refused(value, fragment):
    obj = {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0], "scale": value}
    with pytest.raises(InputError, match=fragment):
        params_from_dict(obj, BUILTIN, "f.json")


def test_a_scale_has_no_plane_geometry_and_exports_a_chain_in_slider_travel(rng):
    """The exported chain's plane model, read at the slider travel q = k d, is the
    scaled reduced model at the readings d (the paper's equations written out)."""
    params = ReducedParams(np.zeros(3), np.zeros(3), D0_MM, scale=MIXED)
    with pytest.raises(InputError, match="axis drive"):
        params.to_plane()
    unit = dataclasses.replace(params, scale=np.ones(3))
    assert unit.to_plane().gamma_rad.tolist() == [0.0, 0.0, 0.0]
    params = dataclasses.replace(random_reduced(rng), scale=MIXED)
    chain = calibrated_geometry(params, BUILTIN.designs(), BUILTIN.strokes_mm).plane_params()
    np.testing.assert_array_equal(chain.d0_mm, MIXED * params.d0_mm)
    np.testing.assert_allclose(chain.n_mm, 0.0, rtol=0, atol=1e-12)
    for d in random_readings(rng, 10):
        rows = (MIXED * d + chain.d0_mm) * np.cos(chain.gamma_rad)  # eq. 5 at q = k d
        p_chain = np.linalg.solve(chain.normals, rows)
        np.testing.assert_allclose(p_chain, ReducedModel(params).forward(d), rtol=0, atol=1e-9)
        paper = np.linalg.solve(
            params.normals, MIXED * (d + params.d0_mm) * np.cos(params.gamma_rad)
        )  # eq. 14 with the scale
        np.testing.assert_allclose(p_chain, paper, rtol=0, atol=1e-9)


def test_fit_layouts_read_the_product_back(rng):
    params = dataclasses.replace(random_reduced(rng), scale=MIXED)
    x = SCALE_LAYOUT.from_params(params)
    product = MIXED * np.cos(params.gamma_rad)
    np.testing.assert_allclose(1.0 - x[[0, 1, 3]], product, rtol=0, atol=1e-15)
    back = SCALE_LAYOUT.to_params(x, params.d0_mm)
    np.testing.assert_array_equal(back.gamma_rad, 0.0)
    np.testing.assert_allclose(back.factors, product, rtol=0, atol=1e-15)
    # the paper's layout holds the same product in s (negative where k cos γ > 1)
    np.testing.assert_allclose(FIT_LAYOUT.from_params(params), x, rtol=0, atol=0)
    gamma = SCALE_LAYOUT.gamma_rad(x)
    for gi, ki in zip(gamma, product, strict=True):
        assert np.isnan(gi) if ki > 1 else gi == pytest.approx(np.arccos(ki), abs=1e-9)
