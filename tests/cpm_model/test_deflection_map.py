"""The gravity deflection map and the loaded kinematics.

Ground truth: an analytic field (a tensor-product cubic, which the cubic B-spline
reproduces exactly), the inverse as the root of the forward (ik ∘ fk = identity), and,
in the slow tests, the full compliant equilibrium (`gravity_deflection`) of a test
machine with [stiffness] at off-grid readings.
"""

from __future__ import annotations

import numpy as np
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import read_only
from cpm_model.machines.loads import machine_loads
from cpm_model.machines.machine_file import default_machine_toml, parse_machine
from cpm_model.machines.param_files import model_of
from cpm_model.weight.deflection import gravity_deflection
from cpm_model.weight.deflection_map import (
    DEFAULT_SPACING_MM,
    DeflectionMap,
    _grid,
    deflection_map,
    interpolation_error_um,
    superposition_error_um,
)
from cpm_model.weight.loaded_kinematics import IK_TOLERANCE_MM, loaded_kinematics
from tests.helpers import BUILTIN, random_plane, random_reduced

PAYLOAD_KG = 3.0

STIFF_TOML = (
    default_machine_toml()
    + f"""
[payload]
mass_kg = {PAYLOAD_KG}
com_mm = [0.0, 0.0, 0.0]
source = "test payload at P"

[stiffness]
bearing_Nm_per_rad = 5.0e4
bearing_source = "assumed for the test: 1e4-1e5 N*m/rad class"
"""
)
"""The built-in machine with a payload and bearing stiffness (links rigid)."""


def stiff_machine():
    return parse_machine(STIFF_TOML, "stiff.toml")


def _field(d_mm, strokes_mm):
    """(bodies, per_kg) [.. x 3] mm, mm/kg: a tensor-product cubic field of the size of
    a real sag (hundreds of µm, gradients up to ~1e-3)."""
    u = np.asarray(d_mm) / np.asarray(strokes_mm)
    u1, u2, u3 = u[..., 0], u[..., 1], u[..., 2]
    bodies = np.stack(
        [
            0.01 - 0.3 * u1 + 0.02 * u2**3 - 0.05 * u1 * u3**2,
            0.015 * u2 - 0.04 * u1**2 * u2 + 0.01 * u3,
            -0.16 - 0.05 * u3**2 + 0.02 * u1**3 - 0.03 * u2**2 * u3,
        ],
        axis=-1,
    )
    per_kg = np.stack(
        [
            -0.01 * u1 + 0.003 * u2 * u3,
            0.004 * u2**2 - 0.002 * u1,
            -0.05 - 0.02 * u3**3 + 0.01 * u1 * u2,
        ],
        axis=-1,
    )
    return bodies, per_kg


def synthetic_map(machine=BUILTIN, spacing_mm: float = 100.0) -> DeflectionMap:
    """A DeflectionMap of `_field` on the grid `deflection_map` would use."""
    grids = _grid(machine, spacing_mm)
    points = np.stack(np.meshgrid(*grids, indexing="ij"), axis=-1)
    bodies, per_kg = _field(points, machine.strokes_mm)
    return DeflectionMap(
        tuple(read_only(g) for g in grids),
        read_only(bodies),
        read_only(per_kg),
        PAYLOAD_KG,
        (0.0, 0.0, 0.0),
        "synthetic cubic field",
    )


def _inside(seed: int, n: int, machine=BUILTIN) -> np.ndarray:
    return np.random.default_rng(seed).uniform(0.0, 1.0, (n, 3)) * machine.strokes_mm


# ------------------------------------------------------------------ fast: analytic


def test_map_reproduces_a_cubic_field_and_is_linear_in_the_payload():
    table = synthetic_map()
    d = _inside(1, 200)
    bodies, per_kg = _field(d, BUILTIN.strokes_mm)
    for mass in (0.0, PAYLOAD_KG, 7.5):
        err = np.abs(table.deflection_mm(d, mass) - (bodies + mass * per_kg)).max()
        assert err <= 1e-12, (mass, err)


def test_map_holds_its_edge_values_outside_the_stroke_box():
    table = synthetic_map()
    d = np.array([[-5.0, 100.0, 100.0], [450.0, 410.0, -1.0], [200.0, 200.0, 999.0]])
    clamped = np.clip(d, 0.0, BUILTIN.strokes_mm)
    np.testing.assert_allclose(
        table.deflection_mm(d, 2.0), table.deflection_mm(clamped, 2.0), rtol=0, atol=1e-15
    )


@pytest.mark.parametrize("kind", ["reduced", "plane"])
def test_loaded_inverse_inverts_the_loaded_forward(kind):
    rng = np.random.default_rng(5)
    params = random_reduced(rng) if kind == "reduced" else random_plane(rng)
    kin = loaded_kinematics(params, synthetic_map())
    assert 2 <= kin.ik_steps <= 6 and kin.contraction < 2e-3
    d = _inside(2, 300)
    for mass in (0.0, PAYLOAD_KG, kin.max_payload_kg):
        p = kin.forward(d, mass)
        bodies, per_kg = _field(d, BUILTIN.strokes_mm)
        np.testing.assert_allclose(
            p, model_of(params).forward(d) + bodies + mass * per_kg, rtol=0, atol=1e-12
        )
        err = np.abs(kin.inverse(p, mass) - d).max()
        assert err <= IK_TOLERANCE_MM, (mass, err)


def test_fixed_point_steps_contract_as_stated():
    """Each step of d ← ik(p − δ(d)) shrinks the error by at most the stated
    contraction; the chosen count is the first to reach 1e-9 mm, plus one."""
    params = random_reduced(np.random.default_rng(8))
    table = synthetic_map()
    kin = loaded_kinematics(params, table)
    model = model_of(params)
    d_true = _inside(3, 200)
    mass = kin.max_payload_kg
    p = kin.forward(d_true, mass)
    d = model.inverse(p)
    errors = [np.abs(d - d_true).max()]
    for _ in range(kin.ik_steps):
        d = model.inverse(p - table.deflection_mm(d, mass))
        errors.append(np.abs(d - d_true).max())
    ratios = [b / a for a, b in zip(errors, errors[1:], strict=False) if b > 1e-12]
    assert max(ratios) <= kin.contraction * 1.05, (ratios, kin.contraction)
    assert errors[kin.ik_steps - 1] <= IK_TOLERANCE_MM  # one step of margin
    assert errors[kin.ik_steps - 2] > IK_TOLERANCE_MM  # and no more than needed


def test_frame_error_bound_is_theta_times_the_deflection():
    params = random_reduced(np.random.default_rng(9))
    table = synthetic_map()
    kin = loaded_kinematics(params, table)
    sag = np.linalg.norm(table.bodies_mm + PAYLOAD_KG * table.per_kg_mm, axis=3).max()
    expected = np.linalg.norm(params.theta_rad) * sag * 1e3
    assert kin.frame_error_um(PAYLOAD_KG) == pytest.approx(expected, rel=1e-12)
    assert loaded_kinematics(random_plane(np.random.default_rng(9)), table).frame_error_um(3) == 0


@pytest.mark.parametrize("mass", [-1.0, float("nan"), float("inf"), "heavy"])
def test_bad_payload_is_refused(mass):
    kin = loaded_kinematics(random_plane(np.random.default_rng(1)), synthetic_map())
    with pytest.raises(InputError, match="payload_kg"):
        kin.forward(np.zeros((1, 3)), mass)


def test_a_machine_without_stiffness_is_refused_naming_it():
    with pytest.raises(InputError, match=r"declares no \[stiffness\]"):
        deflection_map(BUILTIN)


# ------------------------------------------------------ slow: the full equilibrium


@pytest.fixture(scope="module")
def stiff_map():
    machine = stiff_machine()
    return machine, deflection_map(machine)


@pytest.mark.slow
def test_map_matches_the_full_equilibrium_off_grid(stiff_map):
    """Default spacing: within 0.1 µm of `gravity_deflection` at off-grid readings,
    with no payload, the machine's payload and twice it (the superposition error
    included)."""
    machine, table = stiff_map
    assert np.all(table.spacing_mm <= 1.5 * DEFAULT_SPACING_MM)
    d = _inside(11, 60, machine)
    errors = {m: interpolation_error_um(machine, table, d, m) for m in (0.0, 3.0, 6.0)}
    print(f"map vs full equilibrium, max over 60 readings [um]: {errors}")
    assert max(errors.values()) <= 0.1, errors


@pytest.mark.slow
def test_payload_superposition_error(stiff_map):
    """On the grid: exact at the reference payload, first-order error at twice it."""
    machine, table = stiff_map
    at_ref = superposition_error_um(machine, table, PAYLOAD_KG)
    at_twice = superposition_error_um(machine, table, 2 * PAYLOAD_KG)
    print(f"superposition error [um]: {at_ref:.2e} at 3 kg, {at_twice:.3f} at 6 kg")
    assert at_ref <= 1e-6 and at_twice <= 0.1


@pytest.mark.slow
def test_loaded_kinematics_put_the_platform_where_the_equilibrium_does(stiff_map):
    """fk_loaded(d) against the plane model plus the full equilibrium's deflection
    (a plane parameter set: no frame error), and ik_loaded(fk_loaded(d)) = d."""
    machine, table = stiff_map
    params = machine.plane_params()
    kin = loaded_kinematics(params, table)
    d = _inside(12, 30, machine)
    loads = machine_loads(machine, payload_kg=4.0)
    truth = machine.platform_mm(d) + gravity_deflection(machine, d, loads=loads).position_mm
    assert np.abs(kin.forward(d, 4.0) - truth).max() <= 1e-4
    assert np.abs(kin.inverse(kin.forward(d, 4.0), 4.0) - d).max() <= IK_TOLERANCE_MM


def test_cache_returns_the_stored_map_and_rebuilds_a_broken_file(monkeypatch, tmp_path):
    import cpm_model.weight.deflection_cache as cache
    import cpm_model.weight.deflection_map as maps

    builds = []

    def build(machine, **options):
        builds.append(options)
        return synthetic_map(machine)

    monkeypatch.setattr(cache, "cache_dir", lambda: tmp_path)
    monkeypatch.setattr(maps, "deflection_map", build)
    machine = stiff_machine()
    first = cache.cached_deflection_map(machine)
    second = cache.cached_deflection_map(machine)
    assert len(builds) == 1
    arrays = [(*t.grid_mm, t.bodies_mm, t.per_kg_mm) for t in (first, second)]
    for x, y in zip(*arrays, strict=True):
        np.testing.assert_array_equal(x, y)
    for key in ("assumptions", "reference_kg", "payload_com_mm"):
        assert getattr(second, key) == getattr(first, key)
    cache.cached_deflection_map(machine, payload_com_mm=(0.0, 0.0, 50.0))  # another key
    assert len(builds) == 2
    path = cache.map_cache_path(
        machine, spacing_mm=maps.DEFAULT_SPACING_MM, payload_com_mm=None, reference_kg=None
    )
    path.write_bytes(b"not a map")
    cache.cached_deflection_map(machine)
    assert len(builds) == 3
