"""Description shapes: sizes from the machine, inertias against textbook formulas."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cpm_model.machines.machine_file import default_machine, example_machine_path, load_machine
from cpm_model.machines.shapes import (
    BODY_NAMES,
    Shape,
    body_inertia,
    body_origins_m,
    machine_shapes,
    shape_inertia,
)
from tests.helpers import BUILTIN

MACHINES = example_machine_path("long_strokes").parent  # the example machines cpm ships
NAMES = ("default", "long_strokes", "unequal_links", "flipped_elbow")


def _spec(name):
    return default_machine() if name == "default" else load_machine(MACHINES / f"{name}.toml")


def _shapes(spec):
    return machine_shapes(spec.geometry(), spec.strokes_mm, spec.sections, spec.ballbar.pivot_mm)


def _local_m(shape, body_origin_m, point_m):
    """A base-frame point [m] at home in the shape's frame."""
    return shape.rotation.T @ (np.asarray(point_m) - body_origin_m - shape.center_m)


def test_tube_inertia_is_the_textbook_formula():
    r_out, r_in, length, rho = 0.015, 0.012, 0.4, 2700.0
    tube = Shape("b", "t", "link", "cylinder", np.zeros(3), np.eye(3), (r_out, length), r_in)
    inertia = body_inertia([tube], "b", material=BUILTIN.material)
    mass = rho * np.pi * (r_out**2 - r_in**2) * length
    assert inertia.mass == pytest.approx(mass, rel=1e-12)
    axial = mass * (r_out**2 + r_in**2) / 2.0
    transverse = mass * (3.0 * (r_out**2 + r_in**2) + length**2) / 12.0
    np.testing.assert_allclose(
        inertia.inertia, np.diag([transverse, transverse, axial]), rtol=1e-12, atol=0
    )


@pytest.mark.parametrize("name", NAMES)
def test_rails_cover_the_stroke_and_links_join_the_joints(name):
    spec = _spec(name)
    geometry = spec.geometry()
    shapes = {s.name: s for s in _shapes(spec)}
    origins = body_origins_m(geometry)
    dia_m = spec.sections.link_outer_diameter_mm / 1000.0
    for i, limb in enumerate(geometry.limbs, start=1):
        rail = shapes[f"limb{i}_rail"]
        carriage_half = shapes[f"limb{i}_carriage"].size_m[2] / 2.0
        for d in (0.0, spec.strokes_mm[i - 1]):
            local = _local_m(rail, origins["base_link"], limb.slider_mm(d) / 1000.0)
            assert np.hypot(local[0], local[1]) < 1e-12  # on the rail's axis
            assert abs(local[2]) + carriage_half <= rail.size_m[2] / 2.0 + 1e-12
        ends = (("link1", "link2"), ("link2", "link3"))
        for j, (start, stop) in enumerate(ends, start=1):
            tube = shapes[f"limb{i}_link{j}_tube"]
            body = origins[f"limb{i}_{start}"]
            a = _local_m(tube, body, origins[f"limb{i}_{start}"])
            b = _local_m(tube, body, origins[f"limb{i}_{stop}"])
            np.testing.assert_allclose(a[:2], 0.0, atol=1e-12)
            np.testing.assert_allclose(b[:2], 0.0, atol=1e-12)
            assert abs(b[2] - a[2]) == pytest.approx(tube.size_m[1], abs=1e-12)
            assert tube.size_m[0] == pytest.approx(dia_m / 2.0, rel=1e-12)
    plate = shapes["platform_plate"]
    for limb in geometry.limbs:  # every attachment point B_i on or inside the plate
        b_m = (geometry.home_platform_mm + limb.attach_mm) / 1000.0
        local = _local_m(plate, origins["platform"], b_m)
        assert np.hypot(local[0], local[1]) <= plate.size_m[0] + 1e-12
    assert plate.size_m[1] == pytest.approx(spec.sections.platform_thickness_mm / 1000.0)
    pivot = shapes["ballbar_pivot"]
    np.testing.assert_allclose(pivot.center_m * 1000.0, spec.ballbar.pivot_mm, atol=1e-9)
    assert not pivot.collide


def test_every_body_has_mass_and_solid_links_weigh_more():
    spec = default_machine()
    shapes = _shapes(spec)
    for body in BODY_NAMES:
        assert body_inertia(shapes, body, material=BUILTIN.material).mass > 0.05, body
    solid = machine_shapes(
        spec.geometry(),
        spec.strokes_mm,
        dataclasses.replace(spec.sections, link_wall_mm=15.0),
        spec.ballbar.pivot_mm,
    )
    tube_mass = body_inertia(shapes, "limb1_link2", material=BUILTIN.material).mass
    assert body_inertia(solid, "limb1_link2", material=BUILTIN.material).mass > tube_mass


@pytest.mark.parametrize("name", ["default", "unequal_links"])
def test_link_tube_masses_equal_the_machine_file_link_mass(name):
    spec = _spec(name)
    density = spec.material.density_kg_m3
    tubes = [s for s in _shapes(spec) if s.role == "link"]
    assert len(tubes) == 6
    for tube in tubes:
        length_mm = tube.size_m[1] * 1000.0
        mass = shape_inertia(tube, density).mass
        assert mass == pytest.approx(spec.link_mass_kg(length_mm), rel=1e-12)
