"""The batch path (compiled Gauss–Newton) against the IPOPT reference ``fit_ballbar``."""

from __future__ import annotations

import numpy as np
import pytest

from calibration.ballbar_fits import batch
from calibration.ballbar_fits._gauss_newton import bounded_lsq, gauss_newton
from calibration.ballbar_fits.batch import (
    batch_engine,
    compile_function,
    fit_ballbar_batch,
    monte_carlo_batch,
)
from calibration.ballbar_fits.fit import fit_ballbar, solve_ipopt
from calibration.ballbar_fits.problem import X_SCALE, build_ballbar_problem
from calibration.campaigns.simulation import simulate_ballbar
from cpm_model.core import compiled_c as compiled
from cpm_model.core.compiled_c import cache_dir
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, default_truth
from tests.helpers import BUILTIN, tilted_truth

REL_TOL = 1e-9
"""Agreement required of the batch path with IPOPT (+ its polish), per variable,
relative to max(|x_i|, X_SCALE_i) (X_SCALE: the typical size of each variable, so a
γ_i at its bound, x_i = 0, is compared in units of s = 1e-5, i.e. γ = 0.26°)."""


def _rel(x, ref) -> float:
    ref = np.asarray(ref)
    return float(np.max(np.abs(np.asarray(x) - ref) / np.maximum(np.abs(ref), X_SCALE[: ref.size])))


def _campaigns():
    rng = np.random.default_rng(11)
    yield (
        "default truth (γ at the bound)",
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN),
        False,
    )
    yield "γ ≈ 0.2–0.5°", simulate_ballbar(tilted_truth(rng), seed=1, machine=BUILTIN), False
    yield (
        "γ ≈ 0.4–0.6°, with δl",
        simulate_ballbar(tilted_truth(rng, (0.4, 0.6)), seed=2, machine=BUILTIN),
        True,
    )
    mixed = ReducedParams(np.radians([0.0, 0.4, -0.3]), np.radians([0.05, -0.1, 0.1]), D0_MM)
    yield "γ1 = 0, γ2, γ3 ≠ 0", simulate_ballbar(mixed, seed=3, machine=BUILTIN), False
    yield "48 poses", simulate_ballbar(tilted_truth(rng), n=48, seed=4, machine=BUILTIN), False


@pytest.mark.parametrize("label, meas, with_dl", list(_campaigns()), ids=lambda v: str(v)[:20])
def test_same_answer_as_ipopt(label, meas, with_dl):
    ref = fit_ballbar(meas, fit_length_offset=with_dl, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    out = fit_ballbar_batch(
        meas.d_mm, meas.length_mm, fit_length_offset=with_dl, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    assert out.converged.all() and out.x.shape == (1, ref.x.size), label
    assert _rel(out.x[0], ref.x) < REL_TOL, (label, _rel(out.x[0], ref.x))
    np.testing.assert_array_equal(out.gamma_at_zero[0], ref.gamma_at_zero)
    np.testing.assert_allclose(out.rms_um[0], ref.rms_um, rtol=1e-9)
    assert out.names == ref.names
    np.testing.assert_allclose(out.params(0).gamma_rad, ref.params.gamma_rad, atol=1e-12)


def test_the_default_campaign_has_gamma_at_the_bound_and_the_tilted_one_not():
    at_bound = fit_ballbar_batch(
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN).d_mm,
        simulate_ballbar(default_truth(), seed=0, machine=BUILTIN).length_mm,
        center_mm=BALL_CENTER_MM,
        d0_mm=D0_MM,
    )
    assert at_bound.gamma_at_zero[0, 0] and at_bound.x[0, 0] == 0.0
    meas = simulate_ballbar(
        tilted_truth(np.random.default_rng(3), (0.4, 0.6)), seed=2, machine=BUILTIN
    )
    tilted = fit_ballbar_batch(meas.d_mm, meas.length_mm, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    assert not tilted.gamma_at_zero.any() and np.all(tilted.gamma_rad > np.radians(0.2))


def test_many_datasets_at_once_equal_one_at_a_time():
    rng = np.random.default_rng(5)
    campaigns = [simulate_ballbar(tilted_truth(rng), seed=k, machine=BUILTIN) for k in range(4)]
    campaigns.append(
        simulate_ballbar(default_truth(), seed=9, machine=BUILTIN)
    )  # γ at the bound among them
    d = np.stack([c.d_mm for c in campaigns])
    lengths = np.stack([c.length_mm for c in campaigns])
    together = fit_ballbar_batch(d, lengths, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    for k, meas in enumerate(campaigns):
        alone = fit_ballbar_batch(meas.d_mm, meas.length_mm, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
        np.testing.assert_array_equal(together.x[k], alone.x[0])
        assert together.iterations[k] == alone.iterations[0]
        assert (
            _rel(together.x[k], fit_ballbar(meas, center_mm=BALL_CENTER_MM, d0_mm=D0_MM).x)
            < REL_TOL
        )


def test_shared_readings_broadcast():
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    lengths = meas.length_mm + np.array([[0.0], [1e-4], [-2e-4]])
    shared = fit_ballbar_batch(meas.d_mm, lengths, center_mm=BALL_CENTER_MM, d0_mm=D0_MM)
    stacked = fit_ballbar_batch(
        np.stack([meas.d_mm] * 3), lengths, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    np.testing.assert_array_equal(shared.x, stacked.x)


def test_unbounded_matches_ipopt_with_free_s():
    meas = simulate_ballbar(
        default_truth(), seed=0, machine=BUILTIN
    )  # γ1 at zero: the free estimator has s1 < 0
    out = fit_ballbar_batch(
        meas.d_mm, meas.length_mm, bounded=False, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    problem = build_ballbar_problem(meas.n_poses)
    z, *_ = solve_ipopt(problem, meas, BALL_CENTER_MM, D0_MM, np.zeros(9), free_s=True)
    assert out.x[0, 0] < 0 and not out.gamma_at_zero.any()
    # IPOPT alone (tol 1e-6 on the scaled gradient, no polish) is ~1e-8 from the optimum
    assert _rel(out.x[0], z * problem.scale) < 1e-6


def test_functions_are_built_once_per_shape():
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    engine = batch_engine(meas.n_poses)
    batch._symbolic_solve(meas.n_poses, False)
    built = batch._symbolic_solve.cache_info().misses
    for k in (1, 3, 70, 3):
        fit_ballbar_batch(
            meas.d_mm, np.tile(meas.length_mm, (k, 1)), center_mm=BALL_CENTER_MM, d0_mm=D0_MM
        )
        fit_ballbar_batch(
            meas.d_mm,
            np.tile(meas.length_mm, (k, 1)),
            bounded=False,
            center_mm=BALL_CENTER_MM,
            d0_mm=D0_MM,
        )
    assert batch_engine(meas.n_poses) is engine
    assert batch._symbolic_solve.cache_info().misses == built
    assert engine.mapped(3) is engine.mapped(3)


def test_compiled_and_virtual_machine_paths_agree():
    engine = batch_engine(32)
    if not engine.compiled:
        pytest.skip("no C compiler: only the virtual-machine path exists here")
    rng = np.random.default_rng(8)
    campaigns = [simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)] + [
        simulate_ballbar(tilted_truth(rng), seed=k, machine=BUILTIN) for k in range(3)
    ]
    d = np.stack([c.d_mm for c in campaigns])
    lengths = np.stack([c.length_mm for c in campaigns])
    for bounded in (True, False):
        fast = fit_ballbar_batch(
            d, lengths, bounded=bounded, compiled=True, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
        )
        slow = fit_ballbar_batch(
            d, lengths, bounded=bounded, compiled=False, center_mm=BALL_CENTER_MM, d0_mm=D0_MM
        )
        assert fast.compiled and not slow.compiled
        assert max(_rel(a, b) for a, b in zip(fast.x, slow.x, strict=True)) < 1e-12
        np.testing.assert_array_equal(fast.iterations, slow.iterations)


def test_compiled_library_is_cached_by_source_hash(monkeypatch):
    engine = batch_engine(32)
    if not engine.compiled:
        pytest.skip("no C compiler: the compiled library and its cache do not exist here")
    solve = batch._symbolic_solve(32, False)
    first = compile_function([solve], f"cpm_{solve.name()}")
    libraries = sorted(cache_dir().glob(f"cpm_{solve.name()}-*.so"))
    assert first is not None and len(libraries) >= 1
    monkeypatch.setattr(compiled.subprocess, "run", _no_compiler_call)
    again = compile_function([solve], f"cpm_{solve.name()}")  # reuses the library
    assert again is not None


def _no_compiler_call(*args, **kwargs):
    raise AssertionError("the cached library should have been reused")


def test_no_compiler_falls_back(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert compile_function([batch._symbolic_solve(32, False)], "cpm_test") is None


def test_monte_carlo_batch_run_zero_is_simulate_ballbar():
    truth = tilted_truth(np.random.default_rng(3), (0.4, 0.6))
    mc = monte_carlo_batch(truth, n_runs=200, seed=4, machine=BUILTIN)
    assert mc.fits.converged.all() and mc.fits.n_fits == 200
    ref = fit_ballbar(
        simulate_ballbar(truth, seed=4, machine=BUILTIN), center_mm=BALL_CENTER_MM, d0_mm=D0_MM
    )
    assert _rel(mc.fits.x[0], ref.x) < REL_TOL
    # unbiased to within a few standard errors of the mean
    assert np.all(np.abs(mc.mean - mc.x_true) < 5 * mc.std / np.sqrt(200))


def test_gauss_newton_driver_uses_the_same_step():
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    problem = build_ballbar_problem(meas.n_poses)
    norms = np.ones(9)
    x, active, steps = gauss_newton(
        problem.jacobian,
        np.zeros((1, 9)),
        meas.d_mm,
        meas.length_mm[:, None],
        np.array(BALL_CENTER_MM),
        np.array(D0_MM),
        norms,
        bounded=True,
    )
    assert (
        _rel(
            x[0],
            fit_ballbar_batch(meas.d_mm, meas.length_mm, center_mm=BALL_CENTER_MM, d0_mm=D0_MM).x[
                0
            ],
        )
        < REL_TOL
    )
    rng = np.random.default_rng(0)
    A, b = rng.normal(size=(20, 12, 9)), rng.normal(size=(20, 12))
    y, mask = bounded_lsq(A, b, bounded=True)
    assert np.all(y[:, [0, 1, 3]] >= 0) and np.all(y[mask] == 0)
    free, _ = bounded_lsq(A, b, bounded=False)
    ref = np.stack([np.linalg.lstsq(a, r, rcond=None)[0] for a, r in zip(A, b, strict=True)])
    np.testing.assert_allclose(free, ref, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"d_mm": np.zeros((32, 2))}, "d_mm"),
        ({"length_mm": np.ones(31)}, "length_mm"),
        ({"length_mm": -np.ones(32)}, "positive"),
        ({"d_mm": np.zeros((2, 32, 3)), "length_mm": np.ones((3, 32))}, "datasets"),
        ({"x0": np.zeros(8)}, "x0"),
        ({"compiled": "yes"}, "compiled"),
        ({"max_iter": 0}, "max_iter"),
        ({"center_mm": [1, 2]}, "center_mm"),
    ],
)
def test_bad_inputs_raise_input_error(kwargs, message):
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    args = {
        "d_mm": meas.d_mm,
        "length_mm": meas.length_mm,
        "center_mm": BALL_CENTER_MM,
        "d0_mm": D0_MM,
        **kwargs,
    }
    with pytest.raises(InputError, match=message):
        fit_ballbar_batch(**args)


def test_too_few_poses():
    meas = simulate_ballbar(default_truth(), seed=0, machine=BUILTIN)
    with pytest.raises(InputError, match="at least 10"):
        fit_ballbar_batch(meas.d_mm[:9], meas.length_mm[:9], center_mm=BALL_CENTER_MM, d0_mm=D0_MM)


@pytest.mark.parametrize("max_iter", [30, 3])
def test_one_dataset_path_equals_the_batched_path(max_iter):
    # Shared readings [n x 3] with one dataset take the one-dataset path; the same
    # readings as [1 x n x 3] take the batched one: every field the same, also when
    # max_iter stops the fit before it converged.
    meas = simulate_ballbar(default_truth(), seed=4, machine=BUILTIN)
    common = {"center_mm": BALL_CENTER_MM, "d0_mm": D0_MM, "max_iter": max_iter}
    one = fit_ballbar_batch(meas.d_mm, meas.length_mm, **common)
    batched = fit_ballbar_batch(meas.d_mm[None], meas.length_mm[None], **common)
    assert bool(one.converged[0]) is (max_iter == 30)
    for field in ("x", "converged", "iterations", "gamma_at_zero", "rms_um"):
        np.testing.assert_array_equal(getattr(one, field), getattr(batched, field))
        assert getattr(one, field).shape == getattr(batched, field).shape
