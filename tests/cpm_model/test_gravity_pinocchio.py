"""The compliant equilibrium under gravity (CasADi, `cpm_model.weight.deflection`) against the
independent Pinocchio implementation (`cpm_model.verification.pinocchio_statics`: the generated
URDF's
bending DOF, its inertials, Newton on the KKT conditions), to 1e-6 of the deflection
(they agree to about 1e-11: the same physics, two codes)."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

from cpm_model.machines.loads import machine_loads
from cpm_model.machines.machine_file import default_machine, load_example_machine
from cpm_model.verification.pinocchio_statics import pinocchio_deflection_mm
from cpm_model.weight.deflection import gravity_deflection

BEARING = 5.0e4
PAYLOAD_KG = 30.0 / 9.80665
COM_MM = (20.0, -10.0, -60.0)


def _compare(machine, d_rows):
    table = {"bearing_Nm_per_rad": BEARING, "bearing_source": "test bearing"}
    spec = dataclasses.replace(machine, stiffness_table=json.dumps(table))
    loads = machine_loads(spec, payload_kg=PAYLOAD_KG, payload_com_mm=COM_MM)
    ours = gravity_deflection(spec, d_rows, loads=loads)
    theirs = pinocchio_deflection_mm(
        spec,
        d_rows,
        bearing_Nm_per_rad=BEARING,
        payload_kg=PAYLOAD_KG,
        payload_com_mm=COM_MM,
        gravity_m_s2=spec.gravity_m_s2,
    )
    assert theirs.total_mass_kg == pytest.approx(ours.total_mass_kg, rel=1e-9)  # same bodies
    size = np.linalg.norm(theirs.position_mm, axis=1)
    assert size.min() > 0.1  # hundreds of µm: a comparison that means something
    gap = np.linalg.norm(np.asarray(ours.position_mm) - theirs.position_mm, axis=1)
    assert np.all(gap < 1e-6 * size), gap / size  # measured 1e-11: the same physics
    turn = np.linalg.norm(theirs.rotation_rad, axis=1)
    gap_r = np.linalg.norm(np.asarray(ours.rotation_rad) - theirs.rotation_rad, axis=1)
    assert np.all(gap_r < 1e-6 * turn), gap_r / turn


def test_centre_of_the_built_in_machine():
    machine = default_machine()
    _compare(machine, [np.array(machine.strokes_mm) / 2.0])


@pytest.mark.slow
@pytest.mark.parametrize("name", ["built-in", "long_strokes"])
def test_over_the_stroke_box(name):
    machine = default_machine() if name == "built-in" else load_example_machine(name)
    strokes = np.array(machine.strokes_mm)
    corners = [np.array(c) * strokes for c in itertools.product((0.0, 1.0), repeat=3)]
    _compare(machine, np.array([strokes / 2.0, *corners]))
