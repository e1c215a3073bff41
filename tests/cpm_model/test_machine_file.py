"""Machine files: the embedded default as TOML, round trips, fingerprints, bad files."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.machines import builtin as machine
from cpm_model.machines.machine_file import (
    MachineSpec,
    SectionSpec,
    default_machine,
    default_machine_toml,
    example_machine_names,
    example_machine_path,
    load_example_machine,
    load_machine,
    parse_machine,
)

MACHINES = example_machine_path("long_strokes").parent  # the example machines cpm ships
CORPUS = Path(__file__).resolve().parents[1] / "bad_inputs" / "corpus"
EXAMPLES = ("long_strokes", "unequal_links", "flipped_elbow")

_DESIGN_VECTORS = (
    "rail_point_mm",
    "prismatic_axis",
    "revolute_axis",
    "carriage_mm",
    "link_lengths_mm",
    "axial_offsets_mm",
    "attach_mm",
)


def test_default_file_gives_the_built_in_designs():
    spec = parse_machine(default_machine_toml(), "default.toml")
    assert spec.strokes_mm == machine.STROKES_MM and spec.d0_mm == machine.D0_MM
    for parsed, built_in in zip(spec.designs(), machine.default_designs(), strict=True):
        for name in _DESIGN_VECTORS:
            np.testing.assert_allclose(getattr(parsed, name), getattr(built_in, name), atol=1e-12)
        assert abs(parsed.d0_mm - built_in.d0_mm) <= 1e-12
        assert abs(parsed.d0_error_mm - built_in.d0_error_mm) <= 1e-12
        assert parsed.elbow == built_in.elbow


def test_default_file_gives_the_built_in_plane_model():
    spec = parse_machine(default_machine_toml(), "default.toml")
    reference = machine.nominal_geometry().plane_params()
    for prm in (spec.geometry().plane_params(), spec.plane_params()):
        np.testing.assert_allclose(prm.normals, reference.normals, atol=1e-12)
        np.testing.assert_allclose(prm.gamma_rad, reference.gamma_rad, atol=1e-12)
        np.testing.assert_allclose(prm.n_mm, reference.n_mm, atol=1e-12)
        np.testing.assert_allclose(prm.d0_mm, reference.d0_mm, atol=1e-12)
    np.testing.assert_array_equal(spec.nominal_params().d0_mm, machine.nominal_params().d0_mm)
    for ours, built_in in zip(spec.stroke_box_mm(), machine.stroke_box_mm(), strict=True):
        np.testing.assert_array_equal(ours, built_in)


def test_default_file_gives_the_built_in_ballbar_set_up():
    bb = parse_machine(default_machine_toml()).ballbar
    assert bb.pivot_mm == machine.BALL_CENTER_MM and bb.lengths_mm == machine.BALL_RADII_MM
    assert bb.accuracy_um == machine.BALLBAR_ACCURACY_UM and bb.poses == machine.BALLBAR_POSES
    assert bb.range_mm == 1.0


def test_default_file_explains_its_keys():
    text = default_machine_toml()
    for word in ("base frame", "millimetres", "Table 1", "[[limb]]", "[ballbar]", "elbow"):
        assert word in text
    assert parse_machine(text) == default_machine()


@pytest.mark.parametrize("name", EXAMPLES)
def test_example_round_trips_through_its_text(name):
    spec = load_machine(MACHINES / f"{name}.toml")
    again = parse_machine(spec.to_toml(), "again.toml")
    assert again == spec and again.fingerprint() == spec.fingerprint()
    assert again.source == "again.toml" and spec.source.endswith(f"{name}.toml")


@pytest.mark.parametrize("name", EXAMPLES)
def test_plane_model_from_the_design_equals_the_assembled_geometry(name):
    """Two routes to the plane model: n_i from the design offsets, and eq. 3 on the
    link vectors that `geometry.assemble` solves."""
    spec = load_machine(MACHINES / f"{name}.toml")
    ours, assembled = spec.plane_params(), spec.geometry().plane_params()
    np.testing.assert_allclose(ours.normals, assembled.normals, atol=1e-15)
    np.testing.assert_allclose(ours.gamma_rad, assembled.gamma_rad, atol=1e-12)
    np.testing.assert_allclose(ours.n_mm, assembled.n_mm, atol=1e-9)


def test_example_machines_are_package_data_reachable_by_name():
    """The files in cpm_model/machines (listed here with a glob, and named in
    pyproject.toml's package data, so an installed cpm has them) by their names."""
    import fnmatch

    import cpm_model
    from tests.helpers import tomllib

    folder = Path(cpm_model.__file__).parent / "machines"
    on_disk = sorted(f.stem for f in folder.glob("*.toml"))
    assert list(example_machine_names()) == on_disk and set(EXAMPLES) <= set(on_disk)
    repo = Path(__file__).resolve().parents[2]
    config = tomllib.loads((repo / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = config["tool"]["setuptools"]["package-data"]["cpm_model"]
    for name in on_disk:
        path = example_machine_path(name)
        assert path == folder / f"{name}.toml" and path.is_file()
        assert any(fnmatch.fnmatch(f"machines/{path.name}", pat) for pat in patterns)
        spec = load_example_machine(name)
        assert spec == load_machine(path) and spec.source == str(path)
        assert spec.name == tomllib.loads(path.read_text(encoding="utf-8"))["name"]
    with pytest.raises(InputError, match="example machine 'nope': expected one of .*long_strokes"):
        example_machine_path("nope")


def test_example_machines_differ_from_the_default_where_the_tests_need_it():
    default = default_machine()
    specs = [load_machine(MACHINES / f"{name}.toml") for name in EXAMPLES]
    for spec in specs:
        assert spec.strokes_mm != default.strokes_mm and spec.d0_mm != default.d0_mm
        assert all(
            a.link_lengths_mm != b.link_lengths_mm
            for a, b in zip(spec.limbs, default.limbs, strict=True)
        )
        assert all(
            a.attach_mm != b.attach_mm for a, b in zip(spec.limbs, default.limbs, strict=True)
        )
    assert any(limb.elbow == -1 for limb in specs[2].limbs)
    assert any(max(np.degrees(s.plane_params().gamma_rad)) > 0.1 for s in specs)


def test_fingerprint_follows_the_kinematics_only():
    text = default_machine_toml()
    base = parse_machine(text).fingerprint()
    assert len(base) == 16 and int(base, 16) >= 0
    renamed = text.replace('name = "cpm-prototype"', 'name = "other"')
    assert parse_machine(renamed).fingerprint() == base  # name and comments do not count
    assert parse_machine("# note\n" + text.replace("poses = 32", "poses = 40")).fingerprint() == (
        base
    )
    integers = text.replace("strokes_mm = [400.0, 400.0, 300.0]", "strokes_mm = [400, 400, 300]")
    assert parse_machine(integers).fingerprint() == base
    longer = text.replace(
        "link_lengths_mm = [406.0, 406.0]", "link_lengths_mm = [406.0, 406.000001]"
    )
    assert parse_machine(longer).fingerprint() != base


def test_optional_keys_take_their_defaults():
    text = default_machine_toml()
    body = "\n".join(
        line
        for line in text.splitlines()
        if not line.startswith(("elbow", "axial_offsets_mm", "d0_error_mm"))
    )
    body = body.split("\n# The ball-bar instrument")[0]
    spec = parse_machine(body)
    builtin = default_machine()
    assert spec.fingerprint() == builtin.fingerprint()
    assert (spec.material, spec.sections) == (builtin.material, builtin.sections)
    # without [ballbar] the set-up is derived from the strokes: the pivot at the platform
    # point of the mid-stroke reading, the bars 1/3 and 1/2 of the smallest stroke
    assert spec.ballbar.lengths_mm == (100.0, 150.0)
    np.testing.assert_allclose(spec.ballbar.pivot_mm, spec.platform_mm([200.0, 200.0, 150.0]))


def test_section_properties_of_a_solid_round_link():
    sec = SectionSpec(link_outer_diameter_mm=20.0, link_wall_mm=10.0, platform_thickness_mm=20.0)
    assert math.isclose(sec.link_area_mm2, math.pi * 20.0**2 / 4)
    assert math.isclose(sec.link_second_moment_mm4, math.pi * 20.0**4 / 64)


def test_spec_is_frozen_and_validates_programmatic_input():
    spec = default_machine()
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.name = "x"  # type: ignore[misc]
    with pytest.raises(InputError, match=r"^strokes_mm\[2\]: expected a stroke > 0 mm"):
        dataclasses.replace(spec, strokes_mm=(400.0, 400.0, 0.0))
    with pytest.raises(InputError, match="designs: expected three LimbDesign"):
        MachineSpec.from_designs("x", machine.STROKES_MM, machine.default_designs()[:2])


BAD_FILES = [
    ("machine_missing_key.toml", "limb[2].revolute_axis", "missing key"),
    ("machine_missing_strokes.toml", "strokes_mm", "missing key"),
    ("machine_not_unit_axis.toml", "limb[2].prismatic_axis", "norm 1.2"),
    ("machine_negative_stroke.toml", "strokes_mm[1]", "> 0 mm, got -400"),
    ("machine_zero_link.toml", "limb[3].link_lengths_mm[1]", "> 0 mm, got 0"),
    ("machine_link_too_short.toml", "limb[1].link_lengths_mm", "cannot join A and B"),
    ("machine_string_vector.toml", "d0_mm", "got a string"),
    ("machine_string_number.toml", "limb[3].rail_point_mm[1]", "got a string"),
    ("machine_elbow_string.toml", "limb[1].elbow", "expected 1 or -1"),
    ("machine_elbow_zero.toml", "limb[2].elbow", "expected 1 or -1, got 0"),
    ("machine_bool.toml", "ballbar.accuracy_um", "got a boolean"),
    ("machine_unknown_key.toml", "limb[1].link_length_mm", "unknown key"),
    ("machine_unknown_top_key.toml", "stroke_mm", "unknown key"),
    ("machine_unknown_table.toml", "motors", "unknown key"),
    ("machine_syntax.toml", "line 3", "not valid TOML"),
    ("machine_duplicate_key.toml", "line 7", "not valid TOML"),
    ("machine_two_limbs.toml", "limb", "three [[limb]] tables, got 2"),
    ("machine_limb_table.toml", "limb", "three [[limb]] tables, got a table"),
    ("machine_axis_too_tilted.toml", "limb[1].revolute_axis", "within 60 deg"),
    ("machine_parallel_axes.toml", "limb[*].revolute_axis", "coplanar"),
    ("machine_nan.toml", "d0_mm[0]", "finite"),
    ("machine_short_vector.toml", "limb[2].attach_mm", "expected 3 numbers in mm, got 2"),
    ("machine_ballbar_no_pivot.toml", "ballbar.pivot_mm", "missing key"),
    ("machine_poses_fraction.toml", "ballbar.poses", "integer"),
    ("machine_negative_range.toml", "ballbar.range_mm", "> 0 mm"),
    ("machine_wall_too_thick.toml", "sections.link_wall_mm", "solid"),
    ("machine_huge_stroke.toml", "strokes_mm[0]", "expected a number < 100000 mm, got 1e+120"),
    ("machine_poses_too_many.toml", "ballbar.poses", "expected an integer <= 1000000"),
    ("machine_poses_float_huge.toml", "ballbar.poses", "expected an integer"),
    (
        "machine_many_lengths.toml",
        "ballbar.lengths_mm",
        "expected 1 to 64 bar lengths > 0 mm, got 65",
    ),
    ("machine_accuracy_huge.toml", "ballbar.accuracy_um", "expected a number <= 10000 um"),
    ("machine_density_huge.toml", "material.density_kg_m3", "< 100000 kg/m^3"),
    ("machine_nested.toml", "nested too deeply", "more than 32 levels"),
    ("machine_long_name.toml", "name", "expected at most 200 characters, got 201"),
]


@pytest.mark.parametrize("name, key, what", BAD_FILES, ids=[c[0] for c in BAD_FILES])
def test_bad_machine_file_gives_one_line_naming_the_key(name, key, what):
    path = CORPUS / name
    with pytest.raises(InputError) as info:
        load_machine(path)
    message = str(info.value)
    assert "\n" not in message, message
    assert message.startswith(f"{path}: {key}"), message
    assert what in message, message


def test_every_machine_file_in_the_corpus_is_tested():
    tested = {name for name, _, _ in BAD_FILES} | {"machine_corner_unreachable.toml"}
    assert {p.name for p in CORPUS.glob("machine_*.toml")} == tested


def test_missing_machine_file_is_named(tmp_path):
    with pytest.raises(InputError, match="nope.toml: file not found"):
        load_machine(tmp_path / "nope.toml")


def test_ballbar_length_deviation_from_the_nearest_nominal_length():
    bb = default_machine().ballbar  # lengths 100 and 150 mm
    dev = bb.length_deviation_mm([99.2, 100.0, 124.0, 126.0, 151.5])
    np.testing.assert_allclose(dev, [-0.8, 0.0, 24.0, -24.0, 1.5], atol=1e-12)
    assert (np.abs(dev) <= bb.range_mm).tolist() == [True, True, False, False, False]


def test_link_mass_from_section_and_material():
    spec = default_machine()  # aluminium 2700 kg/m^3, tube 30 x 3 mm
    area_m2 = math.pi * (0.015**2 - 0.012**2)
    assert spec.link_mass_kg(373.0) == pytest.approx(2700.0 * area_m2 * 0.373, rel=1e-12)


def test_record_and_check_record():
    spec = default_machine()
    record = spec.record()
    assert record == {"name": "cpm-prototype", "fingerprint": spec.fingerprint()}
    spec.check_record(record, "fit.json")  # the same machine: no error
    other = load_machine(MACHINES / "long_strokes.toml")
    with pytest.raises(InputError) as info:
        other.check_record(record, "fit.json")
    message = str(info.value)
    assert message.startswith("fit.json: machine: recorded for machine 'cpm-prototype'")
    assert other.fingerprint() in message and "\n" not in message
    with pytest.raises(InputError, match="fit.json: machine: expected an object"):
        spec.check_record("cpm-prototype", "fit.json")
