"""Chains bound from the functions shared by one error model (the geometry and the
stiffness as inputs) against expressions written with each chain's own numbers
(`ErrorChain.limb_ends_expr` on the geometry's frames), and against chains whose
shared functions were built for them; the kept FunctionBuffer against CasADi's call;
the normal-equation Levenberg–Marquardt of `ErrorChain.solve` against the stacked
least-squares step."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import cpm_model.joint_errors.chain as error_chain
import cpm_model.joint_errors.compliance as error_compliance
from analysis.error_studies.rigid_study import perturbed_geometry
from cpm_model.core.compiled_c import BufferedFunction
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.compliance import CompliantErrorChain
from cpm_model.joint_errors.model import error_model, example_error_model_path, load_error_model
from cpm_model.machines.stiffness import ChainStiffness, load_stiffness
from tests.helpers import BUILTIN

TOL_MM = 1e-9


def _geometries():
    return [BUILTIN.geometry(), perturbed_geometry(BUILTIN, seed=3)]


def _direct_residual(chain, q, d, e):
    """The closure residual [12] of `chain` ("platform" points) from its numeric
    frames, written out as an expression of the numbers themselves."""
    ends = chain.limb_ends_expr(ca.DM(q), ca.DM(d), ca.DM(e))
    (r1, p1), rows = ends[0], []
    for rk, pk in ends[1:]:
        rel = ca.mtimes(r1.T, rk)
        skew = 0.5 * ca.vertcat(rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1])
        rows += [pk - p1, chain.rotation_scale_mm * skew]
    return np.asarray(ca.evalf(ca.vertcat(*rows))).ravel(), np.asarray(ca.evalf(p1)).ravel()


@pytest.mark.slow  # ~3 s: expressions written out per pose
def test_bound_functions_equal_the_chains_own_numbers(rng):
    model = error_model("all")
    for geometry in _geometries():  # the second chain reuses the first one's functions
        chain = ErrorChain(geometry, model)
        for _ in range(5):
            q = rng.normal(0.0, 0.3, 9)
            d = rng.uniform(0.0, 1.0, 3) * np.asarray(BUILTIN.strokes_mm)
            e = rng.normal(0.0, 1e-3, len(model))
            residual, platform = _direct_residual(chain, q, d, e)
            np.testing.assert_allclose(chain.residual(q, d, e), residual, rtol=0, atol=1e-10)
            np.testing.assert_allclose(chain.platform_mm(q, d, e), platform, rtol=0, atol=1e-10)


@pytest.mark.slow  # ~4 s: builds the shared functions twice
def test_compliant_chain_on_shared_functions_equals_one_built_for_it(rng, monkeypatch):
    path = example_error_model_path("twist")
    model = load_error_model(path)
    stiffness = load_stiffness(path, BUILTIN)
    first, second = _geometries()
    CompliantErrorChain(ErrorChain(first, model), stiffness)  # builds the shared functions
    shared = CompliantErrorChain(ErrorChain(second, model), stiffness)
    monkeypatch.setattr(error_chain, "_PARAMETRIC", {})
    monkeypatch.setattr(error_compliance, "_PARAMETRIC", {})
    own = CompliantErrorChain(ErrorChain(second, model), stiffness)
    d_rows = rng.uniform(0.1, 0.9, (4, 3)) * np.asarray(BUILTIN.strokes_mm)
    e = rng.normal(0.0, 1e-3, len(model))
    for a, b in zip(
        own.equilibria(d_rows, e, compiled=False),
        shared.equilibria(d_rows, e, compiled=False),
        strict=True,
    ):
        assert np.abs(a.platform_position_mm - b.platform_position_mm).max() < TOL_MM
        np.testing.assert_allclose(b.bending_rad, a.bending_rad, atol=1e-12)
    for a, b in zip(own.responses(d_rows), shared.responses(d_rows), strict=True):
        np.testing.assert_allclose(b.position_mm, a.position_mm, rtol=1e-9, atol=1e-9)


def test_stiffness_is_an_input_of_the_shared_functions(rng):
    """Two bearing values on one geometry share the functions and differ as a direct
    energy minimum does: bending scales as 1/K at a fixed closure (twist only)."""
    model = load_error_model(example_error_model_path("twist"))
    chain = ErrorChain(BUILTIN.geometry(), model)
    soft = CompliantErrorChain(chain, ChainStiffness(1e4, "test"))
    stiff = CompliantErrorChain(chain, ChainStiffness(4e4, "test"))
    assert soft._shared is stiff._shared
    d = np.asarray(BUILTIN.strokes_mm) / 2.0
    e = np.full(len(model), 1e-4)
    a, b = soft.solve(d, e), stiff.solve(d, e)
    # the equilibrium with equal stiffness everywhere does not depend on its value
    np.testing.assert_allclose(a.bending_rad, b.bending_rad, rtol=1e-7, atol=1e-15)
    np.testing.assert_allclose(b.joint_moment_Nm, 4.0 * a.joint_moment_Nm, rtol=1e-7, atol=1e-12)


def test_buffered_function_equals_casadi_call(rng):
    x = ca.SX.sym("x", 3)
    y = ca.SX.sym("y", 2, 2)
    fun = ca.Function("f", [x, y], [ca.jacobian(ca.vertcat(x[0] * x[1], ca.sin(x[2])), x), y @ y])
    run = BufferedFunction(fun)  # the Jacobian is sparse: structural zeros filled in
    for _ in range(3):
        xv, yv = rng.normal(size=3), rng.normal(size=(2, 2))
        expected = [np.asarray(v) for v in fun(xv, yv)]
        got = run(xv, yv.ravel(order="F"))
        np.testing.assert_array_equal(got[0].reshape(2, 3, order="F"), expected[0])
        np.testing.assert_array_equal(got[1].reshape(2, 2, order="F"), expected[1])


def _stacked_lm(chain, d, e, q):
    """`ErrorChain.solve`'s iteration with the step of the stacked least-squares
    problem [J; μI] step = [r; 0] (the former implementation)."""
    for _ in range(100):
        r, jq = (np.asarray(v) for v in chain._residual(q, d, e))
        r = r.ravel()
        norm = float(np.linalg.norm(r))
        if norm <= 1e-12:
            break
        mu = np.sqrt(1e-12 + 1e-6 * norm**2)
        stacked = np.vstack([jq, mu * np.eye(9)])
        step = np.linalg.lstsq(stacked, np.concatenate([r, np.zeros(9)]), rcond=None)[0]
        step *= min(1.0, 0.2 / float(np.max(np.abs(step))))
        q = q - step
        if float(np.max(np.abs(step))) < 1e-15:
            break
    return q


@pytest.mark.parametrize("size", [0.0, 1e-3])
def test_normal_equation_steps_reach_the_stacked_least_squares_assembly(size, rng):
    model = error_model("all")
    chain = ErrorChain(perturbed_geometry(BUILTIN, seed=3), model)
    e = rng.normal(0.0, size, len(model)) if size else np.zeros(len(model))
    for d in rng.uniform(0.0, 1.0, (3, 3)) * np.asarray(BUILTIN.strokes_mm):
        start = chain.assemble(0.9 * d, e).q
        ours = chain.solve(d, e, start)
        theirs = _stacked_lm(chain, d, e, start)
        np.testing.assert_allclose(ours.q, theirs, rtol=0, atol=1e-10)
        assert ours.residual_mm == pytest.approx(
            float(np.linalg.norm(chain.residual(theirs, d, e))), rel=1e-9, abs=1e-12
        )
