"""Monte Carlo check of the linearised ball-bar uncertainty.

About the fitted machine: the lengths it predicts at the measured readings plus
fresh noise, N times, each refitted. The noise is uniform (QC10-like) with the
standard deviation of the fit's residuals, σ̂ = √(SSR/(m − p)), i.e. half-width
√3 σ̂, so the spread is comparable to the linearised σ = √diag(σ̂² (JᵀJ)⁻¹).

Two estimators are refitted on every dataset, warm-started from the fit:

- ``free``: s_i = 1 − cos γ_i unbounded (c_i = cos γ_i may exceed 1). This is the
  estimator the linearisation describes; its spread checks the linearised σ. It is
  also the scale model's estimator (e_i = 1 − k_i cos γ_i unbounded, the same
  residuals): ``bias_free`` and ``rms_error_free`` are that model's bias and RMS error.
- ``bounded``: s_i ≥ 0, the estimator ``fit_ballbar`` actually uses. Away from the
  bound it equals ``free``. When a γ_i is at zero within noise, s_i is truncated at 0
  in about half the refits, and parameters correlated with s_i (on the paper's
  pattern δq_x with s1 at ρ ≈ −0.96) scatter *less* than the linearised σ: there
  the Monte Carlo spread, not σ, is the uncertainty of the result.

For speed the refits use the batch path (:mod:`calibration.ballbar_fits.batch`): Gauss–Newton on
the cached, compiled CasADi residual/Jacobian (``Function.map`` over a chunk of
datasets), each step the exact solution of the linearised least-squares problem
under the bounds (``calibration.ballbar_fits._gauss_newton``).
The first few datasets are also solved with IPOPT (free and bounded) and must agree
with Gauss–Newton to 1e-3 σ, else ConvergenceError.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from calibration.ballbar_fits.batch import fit_ballbar_batch
from calibration.ballbar_fits.fit import BallbarFit, solve_ipopt
from calibration.ballbar_fits.problem import BallbarProblem, build_ballbar_problem
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.validation import integer
from cpm_model.kinematics.fit_layout import FIT_LAYOUT

__all__ = ["MonteCarloResult", "monte_carlo_ballbar"]

_CHUNK = 250
_CHECKS = 3
_CHECK_TOL = 1e-3
"""GN and IPOPT must agree to this fraction of the linearised σ on the checked datasets,
unless GN's sum of squares is the lower one (IPOPT's barrier leaves a weakly active
bound inside, up to ~1e-3 σ; see ``fit_ballbar``): then GN is the better minimiser."""


@dataclass(frozen=True)
class MonteCarloResult:
    """Spread of N refits about the fitted machine (fit units, ``names`` order).

    sigma_linear: [p] linearised σ of the fit; std_free, std_bounded: [p] sample
    standard deviations (ddof = 1) of the two estimators; mean_shift_bounded: [p]
    mean of the bounded refits minus the fit (mean_shift_free: of the free ones);
    gamma_std_bounded_rad: [3] spread of γ_i = arccos(1 − s_i) of the bounded refits;
    check_max_rel_diff: the largest |x_GN − x_IPOPT| / σ on the checked datasets (above
    1e-3 only where GN reaches the lower sum of squares).
    Free and bounded refits both start from the fit's x; for a scale-model fit
    (e_i may be < 0) the bounded refits start from it clipped at e_i = 0.
    """

    n_runs: int
    seed: int | None
    noise_half_width_um: float
    names: tuple[str, ...]
    sigma_linear: np.ndarray
    std_free: np.ndarray
    std_bounded: np.ndarray
    mean_shift_bounded: np.ndarray
    gamma_std_bounded_rad: np.ndarray
    n_checked: int
    check_max_rel_diff: float
    seconds: float
    mean_shift_free: np.ndarray | None = None

    @property
    def ratio_free(self) -> np.ndarray:
        """std_free / sigma_linear, per parameter."""
        return self.std_free / self.sigma_linear

    @property
    def ratio_bounded(self) -> np.ndarray:
        """std_bounded / sigma_linear, per parameter."""
        return self.std_bounded / self.sigma_linear

    @property
    def bias_bounded(self) -> np.ndarray:
        """[p] bias of the bounded estimator about the fitted machine (mean refit − fit)."""
        return self.mean_shift_bounded

    @property
    def bias_free(self) -> np.ndarray | None:
        """[p] bias of the free (scale-model) estimator about the fitted machine (None when
        the result was built without mean_shift_free)."""
        return self.mean_shift_free

    @property
    def rms_error_free(self) -> np.ndarray:
        """[p] RMS of (free refit − fit): √(bias² + (N − 1)/N · std²)."""
        if self.mean_shift_free is None:
            raise InputError("rms_error_free: this MonteCarloResult has no mean_shift_free")
        spread2 = self.std_free**2 * (self.n_runs - 1) / self.n_runs
        return np.sqrt(self.mean_shift_free**2 + spread2)

    @property
    def rms_error_bounded(self) -> np.ndarray:
        """[p] RMS of (bounded refit − fit): √(bias² + (N − 1)/N · std²)."""
        spread2 = self.std_bounded**2 * (self.n_runs - 1) / self.n_runs
        return np.sqrt(self.mean_shift_bounded**2 + spread2)


def _refit(fit: BallbarFit, lengths: np.ndarray, bounded: bool) -> np.ndarray:
    """Refit the datasets lengths [m x N] from the fit (its Jacobian norms as scaling)."""
    out = fit_ballbar_batch(
        fit.measurements.d_mm,
        lengths.T,
        fit.center_mm,
        fit.d0_mm,
        x0=fit.x,
        bounded=bounded,
        fit_length_offset=fit.fit_length_offset,
    )
    if not np.all(out.converged):
        raise ConvergenceError(
            f"Monte Carlo: Gauss–Newton did not converge on {int(np.sum(~out.converged))} "
            f"of {out.n_fits} datasets"
        )
    return np.array(out.x)


def monte_carlo_ballbar(
    fit: BallbarFit,
    n_runs: int = 1000,
    seed: int | None = 0,
    progress: Callable[[int, int], None] | None = None,
) -> MonteCarloResult:
    """Re-simulate noise n_runs times about the fitted machine and refit (module docstring).

    progress(done, total) is called after every chunk of datasets.
    """
    n_runs = integer(n_runs, "n_runs", 2)
    start = time.perf_counter()
    meas = fit.measurements
    # the paper's problem: its bound s_i >= 0 defines the bounded estimator, and its
    # residuals are those of the scale model too (the same function of x)
    problem = build_ballbar_problem(fit.n_poses, fit.fit_length_offset)
    ident = linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names)
    sigma = ident.std
    half_width_mm = math.sqrt(3.0) * ident.sigma_residual
    predicted = np.array(
        problem.residual(fit.x, meas.d_mm.T, np.zeros(fit.n_poses), fit.center_mm, fit.d0_mm)
    ).reshape(-1)
    rng = np.random.default_rng(seed)
    free_runs, bounded_runs = [], []
    done = 0
    while done < n_runs:
        size = min(_CHUNK, n_runs - done)
        lengths = predicted[:, None] + rng.uniform(
            -half_width_mm, half_width_mm, (fit.n_poses, size)
        )
        free_runs.append(_refit(fit, lengths, bounded=False))
        bounded_runs.append(_refit(fit, lengths, bounded=True))
        if done == 0:
            checked, worst = _check_with_ipopt(
                problem, fit, meas, lengths, free_runs[0], bounded_runs[0], sigma
            )
        done += size
        if progress is not None:
            progress(done, n_runs)
    free = np.vstack(free_runs)
    bounded = np.vstack(bounded_runs)
    gamma = FIT_LAYOUT.gamma_rad(bounded)  # the bounded refits are the paper's estimator
    out = [
        sigma,
        free.std(axis=0, ddof=1),
        bounded.std(axis=0, ddof=1),
        bounded.mean(axis=0) - fit.x,
        gamma.std(axis=0, ddof=1),
        free.mean(axis=0) - fit.x,
    ]
    for arr in out:
        arr.setflags(write=False)
    return MonteCarloResult(
        n_runs=int(n_runs),
        seed=seed,
        noise_half_width_um=half_width_mm * 1e3,
        names=fit.names,
        sigma_linear=out[0],
        std_free=out[1],
        std_bounded=out[2],
        mean_shift_bounded=out[3],
        gamma_std_bounded_rad=out[4],
        n_checked=checked,
        check_max_rel_diff=worst,
        seconds=time.perf_counter() - start,
        mean_shift_free=out[5],
    )


def _check_with_ipopt(
    problem: BallbarProblem,
    fit: BallbarFit,
    meas: BallbarMeasurements,
    lengths: np.ndarray,
    free: np.ndarray,
    bounded: np.ndarray,
    sigma: np.ndarray,
) -> tuple[int, float]:
    """Solve the first datasets with IPOPT too; ConvergenceError if GN disagrees and
    does not reach the lower sum of squares. Returns (datasets checked, the largest
    difference [σ])."""
    count = min(_CHECKS, lengths.shape[1])
    worst, worst_gn_higher = 0.0, 0.0

    def sum_of_squares(x: np.ndarray, sample: BallbarMeasurements) -> float:
        r = np.array(
            problem.residual(x, meas.d_mm.T, sample.length_mm, fit.center_mm, fit.d0_mm)
        ).reshape(-1)
        return float(r @ r)

    for k in range(count):
        sample = BallbarMeasurements(d_mm=meas.d_mm, length_mm=lengths[:, k])
        for gn, free_s in ((free[k], True), (bounded[k], False)):
            z, *_ = solve_ipopt(
                problem, sample, fit.center_mm, fit.d0_mm, fit.x / problem.scale, free_s=free_s
            )
            x = z * problem.scale
            diff = float(np.max(np.abs(x - gn) / sigma))
            worst = max(worst, diff)
            if diff > _CHECK_TOL and sum_of_squares(gn, sample) > sum_of_squares(x, sample):
                worst_gn_higher = max(worst_gn_higher, diff)  # else: IPOPT short of a bound
    if worst_gn_higher > _CHECK_TOL:
        raise ConvergenceError(
            f"Monte Carlo: Gauss–Newton and IPOPT disagree by {worst_gn_higher:.2g} σ on a "
            "check dataset (Gauss–Newton's sum of squares the higher)"
        )
    return count, worst
