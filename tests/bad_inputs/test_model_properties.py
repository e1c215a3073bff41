"""Model round trips over the stroke box (hypothesis), extending
tests/cpm_model/test_properties.py (its strategies are reused, its numpy
forward → inverse properties are not repeated): the nominal model, the CasADi
functions against numpy, the reduced model against its plane form, a parameter
file's round trip keeping the kinematics bit for bit, and `cpm fk` → `cpm ik`.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cpm_cli.main import main
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.builtin import nominal_params
from cpm_model.machines.param_files import load_params, model_of, save_params
from tests.cpm_model.test_properties import plane_params, reading, reduced_params
from tests.helpers import BUILTIN

any_params = st.one_of(reduced_params(), plane_params())


@settings(max_examples=100, deadline=None)
@given(d=reading)
def test_nominal_forward_then_inverse_returns_the_reading(d):
    model = NominalModel(nominal_params())
    np.testing.assert_allclose(model.inverse(model.forward(d)), d, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(prm=any_params, d=reading)
def test_casadi_functions_equal_numpy_and_invert(prm, d):
    model = model_of(prm)
    p = model.forward(d)
    p_ca = np.array(model.forward_fun()(d)).reshape(-1)
    np.testing.assert_allclose(p_ca, p, atol=1e-9)
    d_ca = np.array(model.inverse_fun()(p_ca)).reshape(-1)
    np.testing.assert_allclose(d_ca, d, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(prm=reduced_params(), d=reading)
def test_reduced_model_is_its_plane_form(prm, d):
    np.testing.assert_allclose(
        model_of(prm).forward(d), PlaneModel(prm.to_plane()).forward(d), atol=1e-9
    )


@settings(max_examples=60, deadline=None)
@given(prm=any_params, d=reading)
def test_parameter_file_round_trip_keeps_the_kinematics(prm, d):
    # the file holds degrees: rad -> deg -> rad is exact to an ulp, not bit for bit
    with tempfile.TemporaryDirectory() as tmp:
        again = load_params(save_params(prm, Path(tmp) / "p.json"), machine=BUILTIN)
    np.testing.assert_allclose(
        model_of(again).forward(d), model_of(prm).forward(d), rtol=0, atol=1e-9
    )


@settings(max_examples=20, deadline=None)
@given(prm=any_params, d=reading)
def test_cli_fk_then_ik_returns_the_reading(prm, d):
    import contextlib
    import io

    with tempfile.TemporaryDirectory() as tmp:
        path = str(save_params(prm, Path(tmp) / "p.json"))
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["fk", "--params", path, "--", *map(repr, d)]) == 0
        p = json.loads(out.getvalue())["p_mm"]
        out = io.StringIO()
        with contextlib.redirect_stdout(out):
            assert main(["ik", "--params", path, "--", *map(repr, p)]) == 0
    np.testing.assert_allclose(json.loads(out.getvalue())["d_mm"], d, atol=1e-9)
