"""Property-based tests: model round trips and parameter-file round trips."""

from __future__ import annotations

import json

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.builtin import D0_MM, STROKES_MM
from cpm_model.machines.param_files import params_from_dict, params_to_dict
from tests.helpers import BUILTIN

small_deg = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False)
offset_mm = st.floats(min_value=-5.0, max_value=5.0, allow_nan=False)
reading = st.tuples(*(st.floats(0.0, s, allow_nan=False) for s in STROKES_MM))


@st.composite
def reduced_params(draw):
    return ReducedParams(
        gamma_rad=np.radians([draw(small_deg) for _ in range(3)]),
        theta_rad=np.radians([draw(small_deg) for _ in range(3)]),
        d0_mm=D0_MM,
        dq_mm=[draw(offset_mm) for _ in range(3)],
        dl_mm=draw(offset_mm),
    )


@st.composite
def plane_params(draw):
    tilt = np.array([[draw(small_deg) for _ in range(3)] for _ in range(3)])
    normals = np.eye(3) + np.radians(tilt)
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    return PlaneParams(
        normals=normals,
        gamma_rad=np.radians([draw(small_deg) for _ in range(3)]),
        n_mm=[draw(offset_mm) for _ in range(3)],
        d0_mm=D0_MM,
    )


@settings(max_examples=200, deadline=None)
@given(prm=reduced_params(), d=reading)
def test_reduced_forward_then_inverse_returns_the_reading(prm, d):
    model = ReducedModel(prm)
    np.testing.assert_allclose(model.inverse(model.forward(d)), d, atol=1e-9)


@settings(max_examples=200, deadline=None)
@given(prm=plane_params(), d=reading)
def test_plane_forward_then_inverse_returns_the_reading(prm, d):
    model = PlaneModel(prm)
    np.testing.assert_allclose(model.inverse(model.forward(d)), d, atol=1e-9)


@settings(max_examples=100, deadline=None)
@given(prm=st.one_of(reduced_params(), plane_params()))
def test_parameter_files_load_and_save_unchanged(prm):
    obj = json.loads(json.dumps(params_to_dict(prm)))
    again = params_to_dict(params_from_dict(obj, machine=BUILTIN))
    assert again == obj
