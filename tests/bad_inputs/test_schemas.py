"""The file schemas against hostile input: wrong types, out-of-range values and unknown
keys are each refused with one line ``FILE: key.path: expected …, got …``; valid files
give the dataclasses the constructors give; JSON outputs never hold a non-finite number.

Ground truth: the schema as declared (the key, the expected type or bound named in the
message) and, for valid files, a second construction of the same dataclasses straight
from the parsed TOML through their constructors (no schema involved).
"""

from __future__ import annotations

import copy
import json
import math

import numpy as np
import pytest

from analysis.accuracy.error_budget import read_error_budget
from cpm_model.core import file_limits
from cpm_model.core.exceptions import CpmError, InputError
from cpm_model.core.guarded_files import json_text, parse_toml, read_input_toml
from cpm_model.joint_errors.model import load_error_model
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.machine_file import (
    ASSUMED_MATERIAL,
    ASSUMED_SECTIONS,
    BallbarSpec,
    LimbSpec,
    MachineSpec,
    MaterialSpec,
    SectionSpec,
    default_machine,
    default_machine_toml,
    example_machine_names,
    example_machine_path,
    load_machine,
    machine_from_dict,
)
from cpm_model.machines.param_files import load_params, save_params
from cpm_model.machines.stiffness import load_stiffness
from tests.helpers import BUILTIN

MACHINE = parse_toml(default_machine_toml(), "built-in")
STIFFNESS = {
    "bearing_Nm_per_rad": 5.0e4,
    "bearing_source": "catalogue",
    "stress_free_mm": [0.0, 0.0, 0.0],
    "links": {"material": "steel", "shape": "round", "diameter_mm": 30.0, "wall_mm": 3.0},
    "guides": {"guide_Nm_per_rad": 1.0e5, "source": "rail catalogue"},
}
BUDGET = {"backlash_um": [2.0, 2.0, 2.0], "noise_um": 0.5, "thermal_delta_K": 0.5}
ERRORS = {"name": "twist", "errors": [{"joints": "limb*_[AMB]", "params": ["axis"]}]}
REDUCED = {"model": "reduced", "gamma_deg": [0.0, 0.0, 0.0], "theta_deg": [0.0, 0.0, 0.0]}
PLANE = {
    "model": "plane",
    "limbs": [
        {"u": [1.0, 0.0, 0.0], "gamma_deg": 0.0, "n_mm": 0.0},
        {"u": [0.0, 1.0, 0.0], "gamma_deg": 0.0, "n_mm": 0.0},
        {"u": [0.0, 0.0, 1.0], "gamma_deg": 0.0, "n_mm": 0.0},
    ],
}


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return (
            "{ " + ", ".join(f"{json.dumps(k)} = {_toml_value(v)}" for k, v in value.items()) + " }"
        )
    return repr(value)


def _toml(obj: dict) -> str:
    """TOML text of `obj` (tables as inline tables, arrays of tables as arrays)."""
    return "".join(f"{json.dumps(key)} = {_toml_value(value)}\n" for key, value in obj.items())


def _set(obj: dict, path: tuple, value) -> dict:
    """A deep copy of `obj` with the item at `path` (keys and indices) set to `value`."""
    out = copy.deepcopy(obj)
    node = out
    for part in path[:-1]:
        node = node[part]
    node[path[-1]] = value
    return out


def _refusal(read, tmp_path, obj: dict, name: str = "hostile.toml", text=None) -> str:
    path = tmp_path / name
    path.write_text(_toml(obj) if text is None else text)
    with pytest.raises(InputError) as info:
        read(path)
    message = str(info.value)
    assert "\n" not in message and len(message) < 600 + len(str(path)), message
    assert message.startswith(f"{path}: "), message
    return message[len(f"{path}: ") :]


def _machine_file(path):
    return load_machine(path)


def _stiffness_file(path):
    return load_stiffness(path, BUILTIN)


def _params_file(path):
    return load_params(path, BUILTIN)


# ------------------------------------------------------------ wrong types
# (reader, valid object, key path to change, hostile value, rendered key, expected words)
WRONG_TYPES = [
    (_machine_file, MACHINE, ("strokes_mm",), "400", "strokes_mm", "expected 3 strokes > 0 mm"),
    (_machine_file, MACHINE, ("strokes_mm", 1), True, "strokes_mm[1]", "expected a number in mm"),
    (_machine_file, MACHINE, ("d0_mm", 0), "5e4", "d0_mm[0]", "expected a number in mm"),
    (_machine_file, MACHINE, ("name",), ["steel"], "name", "expected a one-line non-empty str"),
    (_machine_file, MACHINE, ("limb", 1, "elbow"), True, "limb[2].elbow", "expected 1 or -1"),
    (_machine_file, MACHINE, ("limb", 2, "elbow"), 1.0, "limb[3].elbow", "expected 1 or -1"),
    (_machine_file, MACHINE, ("limb",), {"a": 1}, "limb", "expected three [[limb]] tables"),
    (_machine_file, MACHINE, ("limb", 0), 3, "limb[1]", "expected a table"),
    (_machine_file, MACHINE, ("ballbar", "poses"), 32.0, "ballbar.poses", "an integer"),
    (_machine_file, MACHINE, ("ballbar", "poses"), True, "ballbar.poses", "an integer"),
    (_machine_file, MACHINE, ("ballbar",), [1], "ballbar", "expected a table"),
    (
        _machine_file,
        MACHINE,
        ("sections", "link_wall_mm"),
        "thin",
        "sections.link_wall_mm",
        "a number in mm",
    ),
    (
        _machine_file,
        MACHINE,
        ("material", "density_kg_m3"),
        "5e4",
        "material.density_kg_m3",
        "a number in kg/m^3",
    ),
    (_machine_file, MACHINE, ("stiffness",), 5.0e4, "stiffness", "expected a table"),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "bearing_Nm_per_rad"),
        "5e4",
        "[stiffness].bearing_Nm_per_rad",
        "expected a number in N·m/rad, got a string '5e4'",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "bearing_Nm_per_rad"),
        True,
        "[stiffness].bearing_Nm_per_rad",
        "got a boolean true",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "links", "poisson"),
        "abc",
        "[stiffness].links.poisson",
        "expected a number, got a string 'abc'",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "links", "wall_mm"),
        "thin",
        "[stiffness].links.wall_mm",
        "expected a number in mm",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "links", "material"),
        ["steel"],
        "[stiffness].links.material",
        "expected a string, got an array",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "links", "from_machine"),
        1,
        "[stiffness].links.from_machine",
        "expected true or false",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "bearing_factors"),
        4.0,
        "[stiffness].bearing_factors",
        "expected a table",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "stress_free_mm", 2),
        "0",
        "[stiffness].stress_free_mm[2]",
        "a number in mm",
    ),
    (
        read_error_budget,
        BUDGET,
        ("backlash_um",),
        [True, True, True],
        "backlash_um[0]",
        "expected a number in um, got a boolean true",
    ),
    (read_error_budget, BUDGET, ("noise_um",), "5e4", "noise_um", "expected a number in um"),
    (
        read_error_budget,
        BUDGET,
        ("approach",),
        1,
        "approach",
        "expected 'direct' or 'unidirectional'",
    ),
    (load_error_model, ERRORS, ("errors",), [1, 2], "errors[0]", "expected a table, got 1"),
    (
        load_error_model,
        ERRORS,
        ("errors", 0, "joints"),
        3,
        "errors[0].joints",
        "a string or a non-empty list of strings",
    ),
    (
        load_error_model,
        ERRORS,
        ("errors", 0, "params"),
        [True],
        "errors[0].params[0]",
        "expected a string",
    ),
    (
        load_error_model,
        ERRORS,
        ("axis_reference",),
        "sideways",
        "axis_reference",
        "expected 'home' or 'previous'",
    ),
    (load_error_model, ERRORS, ("name",), 3, "name", "expected a string, got 3"),
]


@pytest.mark.parametrize(
    "read, valid, where, value, key, words",
    WRONG_TYPES,
    ids=[f"{c[4]}={c[3]!r}" for c in WRONG_TYPES],
)
def test_a_wrong_type_is_refused_naming_the_file_and_the_key(
    tmp_path, read, valid, where, value, key, words
):
    message = _refusal(read, tmp_path, _set(valid, where, value))
    assert message.startswith(f"{key}: "), message
    assert words in message, message


@pytest.mark.parametrize(
    "valid, where, value, key, words",
    [
        (
            REDUCED,
            ("gamma_deg", 0),
            True,
            "gamma_deg[0]",
            "expected a number in deg, got a boolean",
        ),
        (REDUCED, ("dl_mm",), "5e4", "dl_mm", "expected a number in mm, got a string '5e4'"),
        (REDUCED, ("scale",), [1, 1], "scale", "expected 3 reading scales k_i, got 2"),
        (REDUCED, ("report",), [1], "report", "expected an object (a calibration report)"),
        (PLANE, ("limbs", 0, "u"), "x", "limbs[0].u", "expected a unit vector (3 numbers)"),
        (PLANE, ("limbs", 2), 3, "limbs[2]", "expected an object, got 3"),
    ],
)
def test_a_wrong_type_in_a_parameter_file_is_refused(tmp_path, valid, where, value, key, words):
    obj = _set(valid, where, value)
    message = _refusal(_params_file, tmp_path, obj, "p.json", text=json.dumps(obj))
    assert message.startswith(f"{key}: ") and words in message, message


# ------------------------------------------------------------ ranges and caps
OUT_OF_RANGE = [
    (_machine_file, MACHINE, ("strokes_mm", 0), 0.0, "strokes_mm[0]", "> 0 mm"),
    (_machine_file, MACHINE, ("d0_mm", 2), -1.0e5, "d0_mm[2]", "> -100000 mm"),
    (
        _machine_file,
        MACHINE,
        ("ballbar", "poses"),
        file_limits.MAX_POSES + 1,
        "ballbar.poses",
        "<= 1000000",
    ),
    (
        _machine_file,
        MACHINE,
        ("ballbar", "accuracy_um"),
        1.0e4 + 1,
        "ballbar.accuracy_um",
        "<= 10000 um",
    ),
    (
        _machine_file,
        MACHINE,
        ("limb", 0, "link_lengths_mm", 1),
        -1.0,
        "limb[1].link_lengths_mm[1]",
        "> 0 mm",
    ),
    (
        _machine_file,
        MACHINE,
        ("material", "youngs_modulus_gpa"),
        1.0e4,
        "material.youngs_modulus_gpa",
        "< 10000 GPa",
    ),
    (_machine_file, MACHINE, ("d0_mm", 1), math.inf, "d0_mm[1]", "expected a finite number in mm"),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "bearing_Nm_per_rad"),
        1.0e10,
        "[stiffness].bearing_Nm_per_rad",
        "< 1e+10 N·m/rad",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "links", "poisson"),
        0.5,
        "[stiffness].links.poisson",
        "< 0.5",
    ),
    (
        _stiffness_file,
        {"stiffness": STIFFNESS},
        ("stiffness", "guides", "guide_Nm_per_rad"),
        0.0,
        "[stiffness].guides.guide_Nm_per_rad",
        ">= 0.001 N·m/rad",
    ),
    (read_error_budget, BUDGET, ("noise_um",), 1.0e4 + 1, "noise_um", "<= 10000 um"),
    (read_error_budget, BUDGET, ("backlash_um", 2), -1.0, "backlash_um[2]", ">= 0 um"),
    (
        read_error_budget,
        BUDGET,
        ("periodic_pitch_mm",),
        [10.0, 0.0, 10.0],
        "periodic_pitch_mm[1]",
        "> 0 mm",
    ),
]


@pytest.mark.parametrize(
    "read, valid, where, value, key, bound", OUT_OF_RANGE, ids=[c[4] for c in OUT_OF_RANGE]
)
def test_a_value_out_of_range_is_refused_with_the_bound(
    tmp_path, read, valid, where, value, key, bound
):
    message = _refusal(read, tmp_path, _set(valid, where, value))
    assert message.startswith(f"{key}: expected "), message
    assert bound in message, message


def test_the_bounds_are_the_declared_ones_just_inside_them_the_file_is_read(tmp_path):
    inside = _set(MACHINE, ("ballbar", "poses"), file_limits.MAX_POSES)
    inside = _set(inside, ("ballbar", "accuracy_um"), 1.0e4)
    path = tmp_path / "m.toml"
    path.write_text(_toml(inside))
    spec = load_machine(path)
    assert (spec.ballbar.poses, spec.ballbar.accuracy_um) == (file_limits.MAX_POSES, 1.0e4)


def test_a_parameter_angle_beyond_its_bound_is_refused(tmp_path):
    obj = _set(REDUCED, ("theta_deg", 1), 45.0)
    message = _refusal(_params_file, tmp_path, obj, "p.json", text=json.dumps(obj))
    assert message == "theta_deg[1]: expected a number < 45 deg, got 45", message


# ------------------------------------------------------------ unknown and missing keys
@pytest.mark.parametrize(
    "read, valid, where, key",
    [
        (_machine_file, MACHINE, ("limb", 1, "link_length_mm"), "limb[2].link_length_mm"),
        (_machine_file, MACHINE, ("motors",), "motors"),
        (_machine_file, MACHINE, ("ballbar", "pose"), "ballbar.pose"),
        (
            _stiffness_file,
            {"stiffness": STIFFNESS},
            ("stiffness", "guides", "rail"),
            "[stiffness].guides.rail",
        ),
        (read_error_budget, BUDGET, ("backlash",), "backlash"),
        (load_error_model, ERRORS, ("errors", 0, "joint"), "errors[0].joint"),
    ],
)
def test_an_unknown_key_is_refused_with_its_name_and_the_known_ones(
    tmp_path, read, valid, where, key
):
    message = _refusal(read, tmp_path, _set(valid, where, 1))
    assert message.startswith(f"{key}: unknown key (expected one of "), message


def test_an_unknown_key_of_100000_characters_is_one_short_line(tmp_path):
    text = '"' + "k" * 100_000 + '" = 1\n'
    message = _refusal(read_error_budget, tmp_path, {}, text=text)
    assert "unknown key" in message and len(message) < 600, message


def test_an_integer_of_5000_digits_is_one_line_not_a_traceback(tmp_path):
    message = _refusal(read_error_budget, tmp_path, {}, text="noise_um = " + "9" * 5000 + "\n")
    assert message.startswith("not a usable TOML number"), message


def test_several_errors_give_the_first_and_their_count(tmp_path):
    obj = _set(_set(MACHINE, ("strokes_mm", 0), "a"), ("d0_mm", 1), "b")
    message = _refusal(_machine_file, tmp_path, obj)
    assert message.startswith("strokes_mm[0]: expected a number in mm") and message.endswith(
        "(and 1 more)"
    ), message


def test_a_missing_key_is_named_with_what_it_holds(tmp_path):
    obj = copy.deepcopy(MACHINE)
    del obj["limb"][2]["attach_mm"]
    message = _refusal(_machine_file, tmp_path, obj)
    assert message == "limb[3].attach_mm: missing key (expected 3 numbers in mm)", message


# ------------------------------------------------------------ valid files
def _constructed(obj: dict, source: str) -> MachineSpec:
    """The machine of a parsed machine file built by the dataclasses' constructors."""
    bb = obj.get("ballbar")
    ballbar = None
    if bb is not None:
        ballbar = BallbarSpec(**{"range_mm": 1.0, "accuracy_um": 0.5, "poses": 32, **bb})
    defaults = {f: getattr(ASSUMED_MATERIAL, f) for f in ("density_kg_m3", "youngs_modulus_gpa")}
    sections = {
        f: getattr(ASSUMED_SECTIONS, f)
        for f in ("link_outer_diameter_mm", "link_wall_mm", "platform_thickness_mm")
    }
    return MachineSpec(
        name=obj["name"],
        strokes_mm=obj["strokes_mm"],
        d0_mm=obj["d0_mm"],
        limbs=tuple(LimbSpec(**limb) for limb in obj["limb"]),
        ballbar=ballbar,
        material=MaterialSpec(**{**defaults, **obj.get("material", {})}),
        sections=SectionSpec(**{**sections, **obj.get("sections", {})}),
        source=source,
    )


@pytest.mark.parametrize("name", example_machine_names())
def test_an_example_machine_is_the_machine_its_constructors_build(name):
    path = example_machine_path(name)
    obj = read_input_toml(path, "a machine file")
    assert not {"payload", "gravity", "stiffness", "thermal"} & set(obj)  # all keys compared
    assert load_machine(path) == _constructed(obj, str(path))


def test_the_builtin_machine_file_is_the_builtin_machine():
    spec = machine_from_dict(copy.deepcopy(MACHINE), "built-in")
    assert spec == default_machine() == _constructed(MACHINE, "built-in")
    assert spec.fingerprint() == default_machine().fingerprint()


def test_the_shipped_error_models_read_their_selections(tmp_path):
    from cpm_model.joint_errors.model import example_error_model_names, example_error_model_path

    for name in example_error_model_names():
        model = load_error_model(example_error_model_path(name))
        assert len(model) > 0 and model.name


# ------------------------------------------------------------ JSON outputs
@pytest.mark.parametrize(
    "obj, key",
    [
        ({"report": {"rms_um": math.nan}}, "report.rms_um"),
        ({"d_mm": [[0.0, 1.0], [2.0, math.inf]]}, "d_mm[1][1]"),
        ({"u": np.array([1.0, -np.inf])}, "u[1]"),
        ([np.float64("nan")], "[0]"),
    ],
)
def test_a_json_output_refuses_a_non_finite_number_naming_its_key(obj, key):
    with pytest.raises(CpmError) as info:
        json_text(obj, "out.json")
    message = str(info.value)
    assert message.startswith(f"out.json: {key}: expected a finite number"), message
    assert "\n" not in message


def test_a_json_output_is_standard_json_with_numpy_values_as_numbers():
    text = json_text({"a": np.array([1.5, 2.0]), "b": np.float64(0.25), "c": None}, "x")
    assert text.endswith("\n") and "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": [1.5, 2.0], "b": 0.25, "c": None}


def test_a_parameter_file_with_a_non_finite_report_value_is_not_written(tmp_path):
    path = tmp_path / "fit.json"
    with pytest.raises(CpmError, match=r"fit\.json: report\.rms_um: expected a finite number"):
        save_params(default_truth(), path, report={"rms_um": math.inf})
    assert not path.exists()


@pytest.mark.parametrize("kind", [[], {}, 3, None, True])
def test_a_model_that_is_not_a_string_is_refused_in_one_line(tmp_path, kind):
    path = tmp_path / "p.json"
    path.write_text(json.dumps({"model": kind}))
    with pytest.raises(InputError, match=r'p\.json: model: expected "reduced" or "plane", got'):
        load_params(path, BUILTIN)
