"""Proof of a ball-bar plan by simulation: Monte Carlo refits on the plan and the reference.

Proof by simulation: :func:`compare_monte_carlo` simulates N QC10 campaigns on
the plan and on the reference (true lengths + uniform noise), refits each with
the batched Gauss–Newton of :mod:`calibration.uncertainty.montecarlo` (free and s ≥ 0
bounded), and optionally scores each bounded refit by a post-compensation circle
error (a callable; the CLI passes the XY circular test of ``analysis.circle_tests.simulation``,
which this package cannot import: analysis → calibration → cpm_model).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibration.ballbar_fits._gauss_newton import gauss_newton
from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.simulation import ballbar_lengths_mm
from calibration.plans.planning import BallbarPlan, PlanSpec
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import integer
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel

__all__ = ["MonteCarloSpread", "PlanComparison", "compare_monte_carlo"]


@dataclass(frozen=True)
class MonteCarloSpread:
    """Refits of one design: sample std (ddof = 1) of the fit variables (fit units).

    std_free: s_i unbounded (the estimator the linearised σ describes); std_bounded:
    s_i ≥ 0 (``fit_ballbar``'s); circle_error_um: [N] the circle error of every
    bounded refit, or None.
    """

    sigma_predicted: np.ndarray
    std_free: np.ndarray
    std_bounded: np.ndarray
    circle_error_um: np.ndarray | None


@dataclass(frozen=True)
class PlanComparison:
    """Monte Carlo calibrations on the plan and on the reference, same noise draws' law."""

    n_runs: int
    seed: int
    noise_um: float
    plan: MonteCarloSpread
    reference: MonteCarloSpread | None
    seconds: float


_CHUNK = 250


def _spread(
    d_mm: np.ndarray,
    jacobian: np.ndarray,
    sigma: np.ndarray,
    truth: ReducedParams,
    x_lin: np.ndarray,
    spec: PlanSpec,
    n_runs: int,
    rng: np.random.Generator,
    circle_error: Callable[[ReducedModel, ReducedModel], float] | None,
) -> MonteCarloSpread:
    d0 = np.asarray(truth.d0_mm, dtype=float)
    m = d_mm.shape[0]
    problem = build_ballbar_problem(m, spec.fit_length_offset)
    true_length = ballbar_lengths_mm(truth, d_mm, spec.center_mm)
    norms = np.linalg.norm(jacobian, axis=0)
    half_width_mm = spec.noise_um * 1e-3
    free_runs: list[np.ndarray] = []
    bounded_runs: list[np.ndarray] = []
    done = 0
    mapped: dict[int, object] = {}
    while done < n_runs:
        size = min(_CHUNK, n_runs - done)
        lengths = true_length[:, None] + rng.uniform(-half_width_mm, half_width_mm, (m, size))
        fun = mapped.setdefault(size, problem.jacobian.map(size))
        x0 = np.tile(x_lin, (size, 1))
        for runs, is_bounded in ((free_runs, False), (bounded_runs, True)):
            x, _, _ = gauss_newton(
                fun, x0, d_mm, lengths, spec.center_mm, d0, norms, bounded=is_bounded
            )
            runs.append(x)
        done += size
    free, bounded = np.vstack(free_runs), np.vstack(bounded_runs)
    circle = None
    if circle_error is not None:
        from cpm_model.kinematics.reduced_model import ReducedModel

        truth_model = ReducedModel(truth)
        circle = np.array(
            [
                float(circle_error(truth_model, ReducedModel(FIT_LAYOUT.to_params(x, d0))))
                for x in bounded
            ]
        )
        circle.setflags(write=False)
    out = [free.std(axis=0, ddof=1), bounded.std(axis=0, ddof=1)]
    for arr in out:
        arr.setflags(write=False)
    return MonteCarloSpread(
        sigma_predicted=sigma, std_free=out[0], std_bounded=out[1], circle_error_um=circle
    )


def compare_monte_carlo(
    plan: BallbarPlan,
    n_runs: int = 500,
    seed: int = 0,
    circle_error: Callable[[object, object], float] | None = None,
) -> PlanComparison:
    """N simulated QC10 calibrations (uniform ±noise_um) on the plan and on the reference.

    The true machine is ``plan.truth``; each dataset is refitted from the truth with the
    batched Gauss–Newton (free and bounded). circle_error(truth_model, controller_model)
    → µm, if given, scores every bounded refit (controller = ReducedModel(fit)).
    """
    if not isinstance(plan, BallbarPlan):
        raise InputError(f"plan: expected a BallbarPlan, got {type(plan).__name__}")
    n_runs = integer(n_runs, "monte-carlo runs", 2)
    seed = integer(seed, "seed", 0)
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    args = (plan.truth, plan.x_lin, plan.spec, n_runs, rng, circle_error)
    ours = _spread(plan.poses.d_mm, plan.jacobian, plan.stats.sigma, *args)
    ref = None
    if plan.reference is not None:
        # set with the reference
        assert plan.reference_stats is not None and plan.reference_jacobian is not None
        ref = _spread(
            plan.reference.d_mm, plan.reference_jacobian, plan.reference_stats.sigma, *args
        )
    return PlanComparison(
        n_runs=n_runs,
        seed=seed,
        noise_um=plan.spec.noise_um,
        plan=ours,
        reference=ref,
        seconds=time.perf_counter() - start,
    )
