"""Parameter files: round trips, defaults and one-line errors naming the key."""

from __future__ import annotations

import json
from functools import partial

import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.builtin import D0_MM, default_truth
from cpm_model.machines.param_files import (
    load_params,
    params_from_dict,
    params_to_dict,
    save_params,
)
from tests.helpers import BUILTIN, random_plane, random_reduced
from tests.refusals import file_refusal


def test_reduced_round_trip(tmp_path, rng):
    prm = random_reduced(rng)
    path = save_params(prm, tmp_path / "r.json")
    back = load_params(path, machine=BUILTIN)
    assert isinstance(back, ReducedParams)
    for name in ("gamma_rad", "theta_rad", "dq_mm", "d0_mm"):
        np.testing.assert_allclose(getattr(back, name), getattr(prm, name), rtol=1e-15)
    assert back.dl_mm == prm.dl_mm


def test_plane_round_trip(tmp_path, rng):
    prm = random_plane(rng)
    back = load_params(save_params(prm, tmp_path / "p.json"), machine=BUILTIN)
    assert isinstance(back, PlaneParams)
    np.testing.assert_allclose(back.normals, prm.normals, rtol=1e-15)
    np.testing.assert_allclose(back.gamma_rad, prm.gamma_rad, rtol=1e-14)
    np.testing.assert_allclose(back.n_mm, prm.n_mm, rtol=1e-15)


def test_file_uses_degrees_and_mm():
    obj = params_to_dict(default_truth())
    assert obj["theta_deg"] == pytest.approx([-0.061, 0.133, 0.113])
    assert obj["gamma_deg"] == pytest.approx([0.0, -0.001, -0.006])
    assert obj["dq_mm"] == pytest.approx([-0.018, 0.017, 1.030])


def test_optional_keys_default():
    prm = params_from_dict(
        {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0]}, machine=BUILTIN
    )
    np.testing.assert_array_equal(prm.d0_mm, D0_MM)
    np.testing.assert_array_equal(prm.dq_mm, [0, 0, 0])
    assert prm.dl_mm == 0.0


def test_report_is_accepted_and_kept(tmp_path):
    path = save_params(default_truth(), tmp_path / "fit.json", report={"rms_um": 0.3})
    assert json.loads(path.read_text())["report"] == {"rms_um": 0.3}
    assert isinstance(load_params(path, machine=BUILTIN), ReducedParams)


def test_save_refuses_to_overwrite(tmp_path):
    path = save_params(default_truth(), tmp_path / "r.json")
    before = path.read_text()
    with pytest.raises(InputError, match="--force"):
        save_params(random_reduced(np.random.default_rng(1)), path)
    assert path.read_text() == before
    save_params(default_truth(), path, force=True)


GOOD_LIMB = {"u": [1, 0, 0], "gamma_deg": 0.0, "n_mm": 0.0}


@pytest.mark.parametrize(
    "obj, fragment",
    [
        ([], "JSON object"),
        ({}, "f.json: model"),
        ({"model": "serial"}, "f.json: model"),
        ({"model": "reduced", "theta_deg": [0, 0, 0]}, "f.json: gamma_deg"),
        ({"model": "reduced", "gamma_deg": [0, 0], "theta_deg": [0, 0, 0]}, "f.json: gamma_deg"),
        ({"model": "reduced", "gamma_deg": "0,0,0", "theta_deg": [0, 0, 0]}, "f.json: gamma_deg"),
        (
            {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, True, 0]},
            "f.json: theta_deg",
        ),
        (
            {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0], "dl_mm": "x"},
            "f.json: dl_mm",
        ),
        (
            {"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0], "gama": 1},
            "f.json: gama",
        ),
        ({"model": "plane", "limbs": [GOOD_LIMB] * 2}, "f.json: limbs"),
        ({"model": "plane", "limbs": [GOOD_LIMB, GOOD_LIMB, {"u": [0, 0, 1]}]}, "limbs[2]"),
        ({"model": "plane", "limbs": [GOOD_LIMB, GOOD_LIMB, 3]}, "limbs[2]"),
        ({"model": "plane", "limbs": [GOOD_LIMB] * 3}, "coplanar"),
    ],
)
def test_bad_objects_name_the_key(obj, fragment):
    with pytest.raises(InputError) as info:
        params_from_dict(obj, source="f.json", machine=BUILTIN)
    message = str(info.value)
    assert message.startswith("f.json")
    assert fragment in message
    assert "\n" not in message


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("{not json", "line 1"),
        ('{"model": "reduced", "gamma_deg": [NaN, 0, 0], "theta_deg": [0, 0, 0]}', "NaN"),
        ("", "not valid JSON"),
    ],
)
def test_bad_files(tmp_path, text, fragment):
    path = tmp_path / "bad.json"
    message = file_refusal(partial(load_params, machine=BUILTIN), path, text)
    assert str(path) in message and fragment in message


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(InputError, match="not found"):
        load_params(tmp_path / "none.json", machine=BUILTIN)
    with pytest.raises(InputError, match="directory"):
        load_params(tmp_path, machine=BUILTIN)


def test_bom_is_accepted(tmp_path):
    path = tmp_path / "bom.json"
    text = json.dumps({"model": "reduced", "gamma_deg": [0, 0, 0], "theta_deg": [0, 0, 0]})
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert isinstance(load_params(path, machine=BUILTIN), ReducedParams)
