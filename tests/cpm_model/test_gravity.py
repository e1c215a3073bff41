"""Gravity through the compliant chain against physics: Clapeyron's theorem, Maxwell–Betti
reciprocity, the scaling laws (∝ load, ∝ 1/stiffness), stationarity of the total energy
by finite differences, the first-order response against the full equilibrium, and the
machine file's [payload], [gravity] and [stiffness] tables."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.machines.loads import machine_loads
from cpm_model.machines.machine_file import (
    STANDARD_GRAVITY_M_S2,
    PayloadSpec,
    default_machine,
    parse_machine,
)
from cpm_model.weight.deflection import compliant_machine, gravity_deflection, stiffness_of

BEARING = 5.0e4
PAYLOAD_KG = 30.0 / 9.80665  # 30 N
CENTRE_MM = (200.0, 200.0, 150.0)
CORNER_MM = (400.0, 0.0, 300.0)


def _with_stiffness(machine, bearing=BEARING, **extra):
    table = {"bearing_Nm_per_rad": bearing, "bearing_source": "test bearing", **extra}
    return dataclasses.replace(machine, stiffness_table=json.dumps(table, sort_keys=True))


@pytest.fixture(scope="module")
def machine():
    return _with_stiffness(default_machine())


@pytest.fixture(scope="module")
def payload(machine):
    return machine_loads(machine, payload_kg=PAYLOAD_KG, bodies=False)


def _sag(machine, loads, d=(CENTRE_MM, CORNER_MM)):
    return np.asarray(gravity_deflection(machine, np.array(d), loads=loads).position_mm)


def test_elastic_energy_is_half_the_work_of_the_load(machine, payload):
    """Clapeyron: a linear elastic structure under a dead load F stores U = ½ F·δ
    (δ the load point's displacement); the chain is linear to ~|ω| ~ 1e-3."""
    chain = compliant_machine(machine, payload)
    for d in (CENTRE_MM, CORNER_MM):
        sol = chain.solve(d)
        force = PAYLOAD_KG * np.array(machine.gravity_m_s2)  # [N]
        work = 0.5 * force @ sol.displacement_mm * 1e-3  # [J]
        assert sol.energy_J == pytest.approx(work, rel=2e-3)


@pytest.mark.slow
def test_deflection_scales_with_load_and_compliance(machine, payload):
    base = _sag(machine, payload)
    double_load = _sag(machine, payload.scaled(2.0))
    stiffer = _with_stiffness(default_machine(), bearing=2 * BEARING)
    half = _sag(stiffer, payload)
    size = np.abs(base).max()
    assert 0.1 < size < 1.0  # a 30 N load on 5e4 N·m/rad bearings: sub-millimetre sag
    # second-order terms: |δ| · |ω| ≲ 1e-3 relative
    assert np.abs(double_load - 2 * base).max() < 2e-3 * size
    assert np.abs(half - 0.5 * base).max() < 1e-3 * size


@pytest.mark.slow
def test_no_gravity_no_deflection(machine):
    weightless = dataclasses.replace(machine, gravity_m_s2=(0.0, 0.0, 0.0))
    loads = machine_loads(weightless, payload_kg=PAYLOAD_KG)
    assert np.abs(_sag(weightless, loads)).max() < 1e-12


@pytest.mark.slow
def test_reversed_gravity_reverses_the_deflection_to_first_order(machine, payload):
    up = dataclasses.replace(machine, gravity_m_s2=(0.0, 0.0, 9.80665))
    up_loads = machine_loads(up, payload_kg=PAYLOAD_KG, bodies=False)
    down, upward = _sag(machine, payload), _sag(up, up_loads)
    assert np.abs(down + upward).max() < 2e-3 * np.abs(down).max()


def test_platform_compliance_is_reciprocal_and_explains_the_weight(machine, payload):
    """Maxwell–Betti: C is symmetric in consistent units (rad/N = m/(N·m)); the payload's
    first-order deflection through the potential equals C_pF · m g."""
    chain = compliant_machine(machine, payload)
    (comp,) = chain.platform_compliance([CENTRE_MM])
    pf, pm, wf = comp[:3, :3], comp[:3, 3:], comp[3:, :3]
    assert np.abs(pf - pf.T).max() < 1e-12 * np.abs(pf).max()
    assert np.abs(wf - 1e-3 * pm.T).max() < 1e-9 * np.abs(wf).max()
    assert np.all(np.linalg.eigvalsh(0.5 * (pf + pf.T)) > 0.0)
    (weight,) = chain.weight_responses([CENTRE_MM])
    assert np.allclose(weight[0], pf @ (PAYLOAD_KG * np.array(machine.gravity_m_s2)), atol=1e-12)


@pytest.mark.slow
def test_first_order_response_matches_the_equilibrium(machine):
    loads = machine_loads(machine, payload_kg=PAYLOAD_KG)
    full = _sag(machine, loads)
    linear = np.asarray(
        gravity_deflection(
            machine, [CENTRE_MM, CORNER_MM], loads=loads, first_order=True
        ).position_mm
    )
    assert np.abs(linear - full).max() < 1e-3 * np.abs(full).max()


def test_equilibrium_is_stationary_by_finite_differences(machine, payload):
    """∇(½yᵀKy + V) by central differences of the numbers (not CasADi's derivative)
    vanishes on the closure's tangent space at the solution."""
    chain = compliant_machine(machine, payload)
    sol = chain.solve(CENTRE_MM)
    d, e = np.array(CENTRE_MM), np.zeros(chain.chain.n_errors)
    x = np.concatenate([sol.q, sol.bending_rad.ravel()])
    k = chain._k_matrix

    def total(v):
        return 0.5 * v[9:] @ k @ v[9:] + float(chain._potential(v, d, e))

    h = 1e-7
    grad = np.array(
        [
            (total(x + h * np.eye(x.size)[i]) - total(x - h * np.eye(x.size)[i])) / (2 * h)
            for i in range(x.size)
        ]
    )
    a = np.asarray(chain._lin(x, d, e, np.zeros(12))[0])
    tangent = np.linalg.svd(a)[2][np.linalg.matrix_rank(a) :].T
    scale = np.abs(grad).max()
    assert scale > 0.1  # the load does work
    assert np.abs(tangent.T @ grad).max() < 1e-6 * scale


def test_machine_file_tables_round_trip_and_refuse_bad_values():
    base = default_machine()
    text = base.to_toml() + (
        '\n[payload]\nmass_kg = 2.5\ncom_mm = [0.0, 10.0, -40.0]\nsource = "probe"\n'
        "\n[gravity]\nvector_m_s2 = [0.0, -9.81, 0.0]\n"
        '\n[stiffness]\nbearing_Nm_per_rad = 5.0e4\nbearing_source = "catalogue"\n'
        "[stiffness.links]\nfrom_machine = true\n"
    )
    spec = parse_machine(text, "m.toml")
    assert spec.payload == PayloadSpec(2.5, (0.0, 10.0, -40.0), "probe")
    assert spec.gravity_m_s2 == (0.0, -9.81, 0.0)
    assert spec.stiffness().material is not None
    assert parse_machine(spec.to_toml(), "again.toml") == spec
    assert spec.fingerprint() == base.fingerprint()  # loads are not kinematics
    assert base.gravity_m_s2 == STANDARD_GRAVITY_M_S2 and base.payload is None
    for bad, key in (
        ("[payload]\nmass_kg = -1\n", "payload.mass_kg"),
        ("[payload]\ncom_mm = [0, 0, 0]\n", "payload.mass_kg"),
        ("[gravity]\nvector_m_s2 = [0, 0, -1e4]\n", "gravity.vector_m_s2"),
        ("[stiffness]\nbearing_Nm_per_rad = 5e4\n", "[stiffness]"),
        ("[payload]\nmass_kg = 1\nweight = 2\n", "payload.weight"),
    ):
        with pytest.raises(InputError, match=f"^m.toml: .*{key}".replace("[", r"\[")):
            parse_machine(base.to_toml() + "\n" + bad, "m.toml")


def test_a_rigid_machine_does_not_deflect():
    with pytest.raises(InputError, match="declares no \\[stiffness\\]"):
        stiffness_of(default_machine())
