"""An error budget as declared terms of the uncertainty budget, and the coverage check.

:func:`budget_terms` turns each source of an :class:`analysis.accuracy.error_budget.ErrorBudget`
into the bar-length errors it adds to a campaign's rows (on the given machine, the
poses in visiting order), as :class:`calibration.uncertainty.budget.SystematicTerm`:

- backlash along the campaign's known path and thermal growth linear in time:
  ``fixed`` (the budget states their values; their first-order bias is the report's
  correction);
- straightness: one vector per guide (1 × its sag, sign +1), ``sign`` (each ±1);
- periodic error: per axis the two quadratures (phase 0 and π/2), ``phase``.

Each vector is the change of the budget's noise-free lengths with that source alone
(:func:`analysis.accuracy.error_budget.budget_lengths_mm`), so the terms are as linear as the
budget is in its unknowns (the combined effect of several sources is their sum to
first order).

:func:`coverage_95`: for every campaign of a
:class:`~analysis.accuracy.error_budget.BudgetMonteCarlo`
the 95 % interval the report would state (the report's budget, its U95 recomputed with
that campaign's white scatter σ_w, interpolated between :data:`_GRID` values; σ_w from
its readings' deviation from the truth's lengths projected off the fit's and the
declared terms' shapes, its residuals to first order; Jacobian and terms those of the
fitted machine, equal to first order) and whether it holds the truth; the fraction per
parameter, and the same
for the white-noise interval t σ̂ √diag((JᵀJ)⁻¹) a report without declared terms would
give (which under-covers where the budget's errors are correlated across poses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from analysis.accuracy.error_budget import (
    BudgetDraw,
    BudgetMonteCarlo,
    ErrorBudget,
    budget_lengths_mm,
)
from calibration.uncertainty.budget import SystematicTerm, UncertaintyBudget, student_t_975
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.machine_file import MachineSpec

__all__ = ["Coverage", "budget_terms", "coverage_95"]

_GRID = 33
"""U95 is evaluated at this many σ_w from 0 to the largest of the runs and interpolated."""


def budget_terms(
    budget: ErrorBudget,
    truth: ReducedParams,
    machine: MachineSpec,
    d_mm: ArrayLike,
    center_mm: ArrayLike,
    start_mm: ArrayLike,
) -> tuple[SystematicTerm, ...]:
    """The budget's sources as declared terms (module docstring) for the poses d_mm
    [n x 3] in visiting order; truth: the machine with its pivot (reduced frame);
    center_mm: q̄ [mm]; start_mm: the set-up position (readings) [mm]."""
    if not isinstance(budget, ErrorBudget):
        raise InputError(f"budget: expected ErrorBudget, got {budget!r}")
    d = np.asarray(d_mm, dtype=float)
    zero = np.zeros(3)

    def lengths(draw: BudgetDraw | None = None, **fields: Any) -> np.ndarray:
        part = ErrorBudget(approach=budget.approach, **fields)
        return budget_lengths_mm(truth, part, d, center_mm, machine, start_mm, draw)

    base = lengths()
    terms = []
    if np.any(budget.backlash_um):
        v = lengths(backlash_um=budget.backlash_um) - base
        note = f"backlash {_um(budget.backlash_um)} um along the campaign's path"
        terms.append(SystematicTerm("backlash", v, "fixed", note=note))
    if budget.thermal_delta_K and np.any(budget.thermal_ppm_per_K):
        kappa, delta = budget.thermal_ppm_per_K, budget.thermal_delta_K
        v = lengths(thermal_ppm_per_K=kappa, thermal_delta_K=delta)
        note = (
            f"thermal growth {_um(budget.thermal_ppm_per_K)} ppm/K x {budget.thermal_delta_K:g} K "
            "linear in time over the campaign"
        )
        terms.append(SystematicTerm("thermal_drift", v - base, "fixed", drift=True, note=note))
    if np.any(budget.straightness_um):
        rows = []
        for i in range(3):
            sag = np.zeros(3)
            sag[i] = budget.straightness_um[i]
            rows.append(lengths(straightness_um=sag) - base)
        note = f"guide bows {_um(budget.straightness_um)} um, sign of each unknown (+/-1)"
        terms.append(SystematicTerm("straightness", np.array(rows), "sign", note=note))
    for i in range(3):
        amplitude = budget.periodic_amplitude_um[i]
        if not amplitude:
            continue
        a = np.zeros(3)
        a[i] = amplitude
        quadratures = []
        for phase in (0.0, math.pi / 2):
            phi = zero.copy()
            phi[i] = phase
            draw = BudgetDraw(periodic_phase_rad=phi)
            v = lengths(draw, periodic_amplitude_um=a, periodic_pitch_mm=budget.periodic_pitch_mm)
            quadratures.append(v - base)
        note = (
            f"screw {i + 1}: {amplitude:g} um at a {budget.periodic_pitch_mm[i]:g} mm pitch, "
            "phase uniform"
        )
        terms.append(SystematicTerm(f"periodic{i + 1}", np.array(quadratures), "phase", note=note))
    return tuple(terms)


def _um(values: ArrayLike) -> str:
    return ", ".join(f"{v:g}" for v in np.asarray(values, dtype=float))


@dataclass(frozen=True)
class Coverage:
    """Coverage of the 95 % intervals over simulated campaigns (``names`` order).

    coverage: [p] fraction of the campaigns whose interval (value + correction ± U95)
    holds the truth; coverage_white: [p] the same for t σ̂ √diag((JᵀJ)⁻¹);
    n_runs: campaigns; binomial_sd: √(0.95 · 0.05 / n_runs).
    """

    names: tuple[str, ...]
    labels: tuple[str, ...]
    coverage: np.ndarray
    coverage_white: np.ndarray
    n_runs: int

    @property
    def binomial_sd(self) -> float:
        """Standard deviation of a coverage fraction of 0.95 over n_runs campaigns."""
        return math.sqrt(0.95 * 0.05 / self.n_runs)

    def to_dict(self) -> dict:
        """The ``report.uncertainty.coverage_95`` object (without the command's fields)."""
        return {
            "n_runs": self.n_runs,
            "binomial_sd": self.binomial_sd,
            "parameters": [
                {
                    "parameter": label,
                    "fit_variable": name,
                    "coverage": float(c),
                    "coverage_white_noise_interval": float(w),
                }
                for name, label, c, w in zip(
                    self.names, self.labels, self.coverage, self.coverage_white, strict=True
                )
            ],
        }


def coverage_95(bmc: BudgetMonteCarlo, budget: UncertaintyBudget) -> Coverage:
    """The coverage of `budget`'s intervals over the campaigns of `bmc` (module docstring);
    bmc and budget must share the readings and the fit variables."""
    if tuple(bmc.names) != tuple(budget.names):
        raise InputError(f"coverage: fit variables {bmc.names} and {budget.names} differ")
    x = np.asarray(bmc.x, dtype=float)
    n, p = x.shape
    if n < 1:
        raise InputError("coverage: no converged campaign")
    m = budget.dof + p
    sigma = np.asarray(bmc.rms_um, dtype=float) / 1e3 * math.sqrt(m / budget.dof)
    deviation = np.asarray(bmc.lengths_mm) - np.asarray(bmc.kinematic_lengths_mm)
    error = x + budget.correction - np.asarray(bmc.x_true, dtype=float)
    sigma_w = np.array([budget.white_sigma_mm(dev) for dev in deviation])  # first order
    grid = np.linspace(0.0, float(np.max(sigma_w)), _GRID)
    table = np.array([budget.expanded_95(s) for s in grid])  # [grid x p]
    U95 = np.column_stack([np.interp(sigma_w, grid, table[:, j]) for j in range(p)])
    covered = np.abs(error) <= U95
    unit = budget.sigma_unit
    white = student_t_975(budget.dof) * sigma[:, None] * unit[None, :]
    raw = np.abs(x - np.asarray(bmc.x_true, dtype=float)) <= white
    return Coverage(
        names=tuple(budget.names),
        labels=tuple(budget.labels),
        coverage=covered.mean(axis=0),
        coverage_white=raw.mean(axis=0),
        n_runs=n,
    )
