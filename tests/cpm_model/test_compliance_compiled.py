"""The compiled compliant equilibrium against the reference solver
(`CompliantErrorChain.solve`, Newton with the exact KKT Hessian in CasADi's virtual
machine) on the same cases: positions to 1e-9 mm, the same convergence."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.error_studies.compliance_study import compliance_poses, size_vector
from cpm_model.core.exceptions import ConvergenceError
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.joint_errors.model import error_model, example_error_model_path, load_error_model
from cpm_model.machines.machine_file import example_machine_path, load_machine
from cpm_model.machines.stiffness import load_stiffness
from tests.helpers import BUILTIN

POSITION_TOL_MM = 1e-9


def _twist(machine):
    path = example_error_model_path("twist")
    model = load_error_model(path)
    chain = ErrorChain(machine.geometry(), model)
    return CompliantErrorChain(chain, load_stiffness(path, machine)), model


def _poses(machine, rng):
    """The compliance study's grid (big jumps between poses) and a 25-pose path."""
    strokes = np.asarray(machine.strokes_mm, dtype=float)
    path = np.linspace(0.05, 0.95, 25)[:, None] * strokes + rng.uniform(-5, 5, (25, 3))
    return np.vstack([compliance_poses(strokes, 3), np.clip(path, 0.0, strokes)])


def _no_reference(d_mm, *args, **kwargs):
    raise AssertionError(f"the compiled path fell back to the reference solver at {d_mm}")


def _compare(model, d_rows, e, stress_free_mm, monkeypatch):
    ref = model.equilibria(d_rows, e, stress_free_mm, compiled=False)
    monkeypatch.setattr(model, "solve", _no_reference)  # every pose settles compiled
    new = model.equilibria(d_rows, e, stress_free_mm, compiled=True)
    monkeypatch.undo()
    assert len(new) == len(ref)
    for a, b in zip(ref, new, strict=True):
        assert np.abs(a.platform_position_mm - b.platform_position_mm).max() < POSITION_TOL_MM
        assert np.abs(a.displacement_mm - b.displacement_mm).max() < POSITION_TOL_MM
        np.testing.assert_allclose(b.platform_rotation_rad, a.platform_rotation_rad, atol=1e-12)
        np.testing.assert_allclose(b.bending_rad, a.bending_rad, atol=1e-12)
        np.testing.assert_allclose(
            b.joint_moment_Nm, a.joint_moment_Nm, atol=1e-8 * max(1.0, a.max_joint_moment_Nm)
        )
        np.testing.assert_allclose(b.actuator_force_N, a.actuator_force_N, atol=1e-6)
        np.testing.assert_allclose(b.q, a.q, atol=1e-12)
        assert a.closure_mm <= 1e-9 and b.closure_mm <= 1e-9
        assert b.energy_J == pytest.approx(a.energy_J, rel=1e-8, abs=1e-18)


def _skip_without_compiler(model):
    if model.equilibrium_function(True) is None:
        pytest.skip("no C compiler: the compiled equilibrium does not exist here")


@pytest.mark.slow
@pytest.mark.parametrize("scale", [10.0, 100.0])
def test_compiled_equals_reference_on_the_builtin_machine(scale, rng, monkeypatch):
    model, errors = _twist(BUILTIN)
    _skip_without_compiler(model)
    centre = np.asarray(BUILTIN.strokes_mm) / 2.0
    _compare(model, _poses(BUILTIN, rng), scale * size_vector(errors), centre, monkeypatch)


@pytest.mark.slow
def test_compiled_equals_reference_on_long_strokes(rng, monkeypatch):
    machine = load_machine(example_machine_path("long_strokes"))
    model, errors = _twist(machine)
    _skip_without_compiler(model)
    for scale, sf in ((10.0, None), (100.0, np.asarray(machine.strokes_mm) / 2.0)):
        _compare(model, _poses(machine, rng), scale * size_vector(errors), sf, monkeypatch)


@pytest.mark.slow
def test_compiled_equals_reference_with_guides_and_every_error(rng, monkeypatch):
    from cpm_model.machines.stiffness import parse_stiffness

    stiffness = parse_stiffness(
        {
            "bearing_Nm_per_rad": 5e4,
            "bearing_source": "test",
            "stress_free_mm": [200.0, 200.0, 150.0],
            "links": {"material": "steel", "shape": "round", "diameter_mm": 30.0},
            "guides": {"actuator_N_per_um": 200.0, "guide_Nm_per_rad": 1e5, "source": "test"},
        },
        "<test>",
        BUILTIN,
    )
    chain = ErrorChain(BUILTIN.geometry(), error_model("all"))
    model = CompliantErrorChain(chain, stiffness)
    _skip_without_compiler(model)
    e = rng.normal(0.0, 1e-4, chain.n_errors)
    _compare(model, _poses(BUILTIN, rng), e, None, monkeypatch)


def test_unsettled_compiled_pose_is_solved_by_the_reference(monkeypatch):
    """A pose the compiled steps leave unsettled goes to `solve`, which raises
    ConvergenceError as it does alone."""
    import cpm_model.joint_errors.compliance as ec

    model, errors = _twist(BUILTIN)
    _skip_without_compiler(model)
    monkeypatch.setattr(ec, "_SETTLED_STEP", -1.0)  # nothing counts as settled
    calls = []

    def failing(d, *args, **kwargs):
        calls.append(d)
        raise ConvergenceError("reference did not converge")

    monkeypatch.setattr(model, "solve", failing)
    with pytest.raises(ConvergenceError):
        model.equilibria([[100.0, 100.0, 100.0]], size_vector(errors))
    assert len(calls) == 1


def test_virtual_machine_steps_equal_reference_without_a_library(rng, monkeypatch):
    """Without a C library (none cached, too few poses to build one) `equilibria` runs
    the same steps in CasADi's virtual machine: the same equilibria."""
    import cpm_model.core.compiled_c as compiled
    import cpm_model.joint_errors.compliance as ec

    monkeypatch.setattr(ec, "_PARAMETRIC", {})  # no library found yet in this process
    model, errors = _twist(BUILTIN)
    monkeypatch.setattr(compiled, "compile_function", lambda *args, **kwargs: None)
    d_rows = compliance_poses(BUILTIN.strokes_mm, 3)
    e = 10.0 * size_vector(errors)
    ref = model.equilibria(d_rows, e, compiled=False)
    monkeypatch.setattr(model, "solve", _no_reference)
    new = model.equilibria(d_rows, e)
    assert model.equilibrium_function(True, build=False) is None
    for a, b in zip(ref, new, strict=True):
        assert np.abs(a.platform_position_mm - b.platform_position_mm).max() < POSITION_TOL_MM
        assert b.closure_mm <= 1e-9
