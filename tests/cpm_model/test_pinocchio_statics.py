"""The Pinocchio gravity equilibrium against ground truth: exact scale invariance,
scaling laws, finite differences of the total energy, and the force balance."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from cpm_model.core.exceptions import InputError
from cpm_model.machines.machine_file import default_machine
from cpm_model.verification.pinocchio_statics import PinocchioStatics, pinocchio_deflection_mm

G = 9.80665
K = 5.0e4  # N·m/rad
PAYLOAD_KG = 30.0 / G  # 30 N at P


@pytest.fixture(scope="module")
def machine():
    return default_machine()


@pytest.fixture(scope="module")
def pose(machine):
    """A reading off the box's symmetry planes [mm]."""
    return np.array(machine.strokes_mm) * np.array([0.3, 0.7, 0.4])


@pytest.fixture(scope="module")
def loaded(machine, pose):
    """The loaded chain (links + 30 N at P, −Z) and its equilibrium at `pose`."""
    statics = PinocchioStatics(machine, bearing_Nm_per_rad=K, payload_kg=PAYLOAD_KG)
    return statics, statics.equilibrium(pose)


def _deflection(machine, pose, **kw):
    out = pinocchio_deflection_mm(machine, [pose], **kw)
    return np.concatenate([out.position_mm[0], out.rotation_rad[0]])


def test_zero_gravity_is_the_rigid_assembly(machine, pose):
    out = pinocchio_deflection_mm(
        machine, [pose], bearing_Nm_per_rad=K, payload_kg=PAYLOAD_KG, gravity_m_s2=(0, 0, 0)
    )
    assert np.abs(out.position_mm).max() < 1e-12
    assert np.abs(out.rotation_rad).max() < 1e-15
    assert np.abs(out.moment_Nm).max() < 1e-9
    # and the rigid assembly is the plane model's platform point
    statics = PinocchioStatics(machine, bearing_Nm_per_rad=K, gravity_m_s2=(0, 0, 0))
    eq = statics.equilibrium(pose)
    assert np.abs(eq.platform_mm - machine.platform_mm(pose)).max() < 1e-9


def test_depends_on_load_over_stiffness_only(machine, pose):
    """E/k = ½Σθ² + (g/k)·V₁: doubling gravity and stiffness leaves the minimiser."""
    a = _deflection(machine, pose, bearing_Nm_per_rad=K, payload_kg=PAYLOAD_KG)
    b = _deflection(
        machine, pose, bearing_Nm_per_rad=2 * K, payload_kg=PAYLOAD_KG, gravity_m_s2=(0, 0, -2 * G)
    )
    assert np.abs(a).max() > 1e-2  # a deflection of ~0.1 mm, not nothing
    np.testing.assert_allclose(b, a, rtol=0, atol=1e-9 * np.abs(a).max())


def test_proportional_to_payload_and_to_compliance(machine, pose):
    """D(m) − D(0) ∝ m and D ∝ 1/k to first order; the remainder is second order
    (it grows 4x when the load doubles)."""
    kw = dict(machine=machine, pose=pose)
    base = _deflection(bearing_Nm_per_rad=K, **kw)
    d1, d2, d4 = (
        _deflection(bearing_Nm_per_rad=K, payload_kg=s * PAYLOAD_KG, **kw) - base for s in (1, 2, 4)
    )
    r1, r2 = d2 - 2 * d1, d4 - 2 * d2
    assert np.linalg.norm(r1) < 2e-3 * np.linalg.norm(d1)
    assert np.linalg.norm(r2) == pytest.approx(4 * np.linalg.norm(r1), rel=0.05)
    soft, stiff = (_deflection(bearing_Nm_per_rad=k, **kw) for k in (K, 2 * K))
    assert np.linalg.norm(soft - 2 * stiff) < 2e-3 * np.linalg.norm(soft)


def _retract(statics, q, free):
    """The nearest point of the closure manifold to q (min-norm Gauss-Newton)."""
    q = q.copy()
    for _ in range(10):
        c, jac = statics.closure(q)
        if np.abs(c).max() < 1e-15:
            break
        q[free] -= np.linalg.lstsq(jac[:, free], c, rcond=None)[0]
    return q


def test_energy_is_stationary_along_feasible_directions(loaded):
    statics, eq = loaded
    free = statics.free_indices
    q0 = np.array(eq.q)
    _, jac = statics.closure(q0)
    null = np.linalg.svd(jac[:, free])[2][12:]  # basis of the feasible directions
    rng = np.random.default_rng(0)

    def energies(v, h):
        return [statics.energy_J(_retract(statics, q0 + s * h * v, free)) for s in (1, -1)]

    for _ in range(3):
        v = np.zeros_like(q0)
        v[free] = rng.standard_normal(null.shape[0]) @ null
        # the springs and gravity each do work along v; at equilibrium their sum is zero:
        # the central slope is the truncation c h² only (it drops 100x for h / 10)
        spring = float(statics.stiffness @ (q0 * v))
        assert abs(spring) > 1.0
        (a_plus, a_minus), (b_plus, b_minus) = energies(v, 1e-4), energies(v, 1e-5)
        slope_a, slope_b = (a_plus - a_minus) / 2e-4, (b_plus - b_minus) / 2e-5
        assert abs(slope_b) < 1e-5 * abs(spring)
        assert abs(slope_b) < 0.02 * abs(slope_a)
        curvature = (b_plus - 2 * statics.energy_J(q0) + b_minus) / 1e-10
        assert curvature > 0.1 * K  # a minimum on the manifold (the θ springs)


def test_actuator_forces_are_the_energy_gradient_in_the_readings(loaded, pose):
    """Envelope theorem: ∂E*/∂d_i at the equilibrium energy E* [J per m] = force of
    actuator i on its slider [N]."""
    statics, eq = loaded
    h_mm = 1e-3
    fd = []
    for i in range(3):
        e = np.eye(3)[i] * h_mm
        plus, minus = (statics.equilibrium(pose + s * e, q_init=eq.q).energy_J for s in (1, -1))
        fd.append((plus - minus) / (2 * h_mm * 1e-3))
    np.testing.assert_allclose(eq.actuator_force_N, fd, rtol=0, atol=1e-6)
    assert np.abs(eq.actuator_force_N).max() > 10.0


def test_reactions_balance_the_weight(loaded):
    statics, eq = loaded
    weight_n = statics.total_mass_kg * G
    np.testing.assert_allclose(eq.base_force_N, [0.0, 0.0, weight_n], rtol=0, atol=1e-9)
    # the closure wrenches given to RNEA are the generalized force Jᵀλ: the joints'
    # torques at rest are the springs' −kθ (zero for the passive hinges)
    model, q = statics.model, np.array(eq.q)
    zero = np.zeros(model.nv)
    tau = pin.rnea(
        model, pin.Data(model), q, zero, zero, statics.closure_wrenches(q, eq.multipliers)
    )
    free = statics.free_indices
    np.testing.assert_allclose(tau[free], -statics.stiffness[free] * q[free], rtol=0, atol=1e-9)


def test_payload_is_a_point_mass_in_the_platform_frame(machine, pose):
    """The payload adds m and −m gᵀ(P + R c) [J] (c in the platform frame) to the energy."""
    com_mm = np.array([30.0, -20.0, 50.0])
    gravity = np.array([1.0, -2.0, -9.0])
    light = PinocchioStatics(machine, bearing_Nm_per_rad=K, gravity_m_s2=gravity)
    heavy = PinocchioStatics(
        machine, bearing_Nm_per_rad=K, payload_kg=2.5, payload_com_mm=com_mm, gravity_m_s2=gravity
    )
    assert heavy.total_mass_kg - light.total_mass_kg == pytest.approx(2.5, rel=1e-12)
    q = light.assemble(pose)
    q[light.free_indices] += np.random.default_rng(1).normal(0.0, 0.05, 27)  # any q
    platform = light.platform_placement(q)
    com_m = platform.translation + platform.rotation @ (com_mm * 1e-3)
    expected = -2.5 * float(gravity @ com_m)
    assert heavy.energy_J(q) - light.energy_J(q) == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("kw", "key"),
    [
        (dict(bearing_Nm_per_rad=0.0), "bearing_Nm_per_rad"),
        (dict(bearing_Nm_per_rad=K, payload_kg=-1.0), "payload_kg"),
        (dict(bearing_Nm_per_rad=K, payload_com_mm=(0, 0)), "payload_com_mm"),
        (dict(bearing_Nm_per_rad=K, gravity_m_s2=(0, 0, np.nan)), "gravity_m_s2"),
    ],
)
def test_bad_inputs_name_the_key(machine, kw, key):
    with pytest.raises(InputError, match=key):
        pinocchio_deflection_mm(machine, [[0.0, 0.0, 0.0]], **kw)


def test_bad_rows_and_machine(machine):
    with pytest.raises(InputError, match="d_rows_mm"):
        pinocchio_deflection_mm(machine, [[0.0, 0.0]], bearing_Nm_per_rad=K)
    with pytest.raises(InputError, match="machine"):
        pinocchio_deflection_mm("machine.toml", [[0.0, 0.0, 0.0]], bearing_Nm_per_rad=K)


@pytest.mark.slow
def test_newton_matches_a_general_purpose_solver(loaded, pose):
    """SLSQP (scipy) on the same energy and closure, from the rigid assembly: the same
    platform deflection to 1e-6 µm (about 7 s)."""
    from scipy.optimize import minimize

    statics, eq = loaded
    free = statics.free_indices
    rigid = statics.assemble(pose)
    e_rigid = statics.energy_J(rigid)
    data = pin.Data(statics.model)

    def full(x):
        q = rigid.copy()
        q[free] = x
        return q

    def gradient(x):
        q = full(x)
        g = pin.computeGeneralizedGravity(statics.model, data, q)
        return (g + statics.stiffness * q)[free]

    closure = dict(
        type="eq",
        fun=lambda x: statics.closure(full(x))[0] * 1e3,
        jac=lambda x: statics.closure(full(x))[1][:, free] * 1e3,
    )
    result = minimize(
        lambda x: statics.energy_J(full(x)) - e_rigid,
        rigid[free],
        jac=gradient,
        constraints=[closure],
        method="SLSQP",
        options=dict(ftol=1e-16, maxiter=500),
    )
    p_rigid = statics.platform_placement(rigid).translation * 1e3
    p_slsqp = statics.platform_placement(full(result.x)).translation * 1e3
    deflection = eq.platform_mm - p_rigid
    assert np.linalg.norm(deflection) > 0.1  # mm
    np.testing.assert_allclose(p_slsqp, eq.platform_mm, rtol=0, atol=1e-9)
