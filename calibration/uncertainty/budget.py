"""Uncertainty budget of a ball-bar fit: contributions, combined and expanded uncertainty.

Every contribution is a bar-length error of the campaign's rows propagated through
the fit to first order: the fit moves by δx = J⁺ δL (J [m x p] the fit's Jacobian in
fit units, δL [mm] the error of the measured lengths), so a contribution whose δL
has covariance C_L adds J⁺ C_L J⁺ᵀ to the covariance of x. Contributions:

- ``instrument`` and ``residual_non_kinematic``: the white scatter of the readings,
  one type-A estimate σ_w² = ‖r‖²/ν_w of the residuals r: without declared terms
  σ̂² = SSR/(m − p), ν_w = m − p; with them, r's part outside the span of the
  declared terms' vectors too (their shapes fitted out, ν_w = m − p − their rank), so
  that their effect is not counted twice (unless that leaves no dof: then σ̂ and
  ν = m − p, which counts part of it twice). Of σ_w², the instrument holds at most its
  accuracy/√3 (uniform ± accuracy); the rest is non-kinematic error the model lacks,
  treated as white (uncorrelated from pose to pose): cov = σ² (JᵀJ)⁻¹. Correlated
  errors (a bowed guide, a screw's periodic error) are mostly absorbed by the
  parameters and hardly show in σ̂: the white term under-states them (its interval
  covers the truth in as few as 0 % of the default budget's campaigns,
  docs/concepts/uncertainty.md); they are the declared terms'.
- ``bar_calibration``: each nominal length's certificate uncertainty U [µm], lengths
  independent (:mod:`calibration.ballbar_fits.bar_length`); not given: 0.
- ``centring``: the located ball sits ε from where the machine was at the set-up
  position (:mod:`calibration.campaigns.instrument_setup`); a pivot shift is a change of δq
  exactly, so ε
  enters δq (read as the machine's offset at the set-up) and nothing else, nor the
  compensated circle (pivoted at the machine's own centre); standard uncertainty per
  axis [µm] given, else 0.
- ``temperature_measurement``: with a thermal model (α_i [ppm/K] per axis) the fit
  refers the axes to a reference temperature through the measured temperature; an
  error u_T [K] of that one reading strains every screw by α_i u_T together
  (length change per unit strain on the fitted machine, by forward differences);
  no thermal model or no u_T: 0.
- ``drift``: from the fit's repeated readings
  (:func:`calibration.plans.pose_order.repeat_drift`): a strain ε common to the screws,
  linear in the time fraction of the row (t_j = (j + 1)/m, row order), is fitted to the
  repeats' changes; the fit's bias for that drift, scaled by √(ε̂² + u(ε̂)²), is the
  contribution (not corrected); no repeats: 0.
- declared terms (:class:`SystematicTerm`, e.g. an error budget's backlash, periodic
  error, straightness, thermal drift, built by the caller): ``fixed`` terms are known
  systematic effects: their bias J⁺ v is the ``correction`` (the interval is about
  x + correction; the fit's x is kept); ``sign`` terms flip with an unknown sign ±1 per
  vector, ``phase`` terms are cos φ v₀ + sin φ v₁ with φ uniform.

Combined: u_c = √diag(Σ cov) (correlations held: every covariance is [p x p]).
Expanded: without sign/phase terms, U95 = k u_c with k = t₀.₉₇₅(ν_eff), ν_eff by
Welch–Satterthwaite (the white term's ν_w, the others type B, ν = ∞). Sign and
phase terms are far from Gaussian (a ±1 sign is two points), so with them U95 is the
95 % quantile of |δx| of the linear model (the declared distributions sampled, the
other terms Gaussian; :data:`SAMPLES` draws, seed 0), and k = U95/u_c.

The circle after compensation (when the bar lengths are declared): the radial error of
the compensated XY circle of the longest bar length about the fit's pivot (controller
frame) is, to first order, R δx (R by forward differences of the circular test, truth =
the fit); its pointwise u_c and U95, and the 95 % quantile of max |radial error|, come
from the same covariances and samples.

What the instrument and the set-up declare (accuracy, bar lengths and their
uncertainty, centring, temperature, the thermal model, the declared terms) is one
:class:`BudgetInputs`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.bar_length import bar_length_propagation
from calibration.ballbar_fits.fit import BallbarFit
from calibration.plans.pose_order import RepeatDrift, repeat_drift
from cpm_model.core.exceptions import InputError
from cpm_model.core.jsonable import to_json_builtin
from cpm_model.core.validation import (
    bounded_float,
    bounded_vector,
    check_fields,
    noise_level_um,
    vector3,
)
from cpm_model.kinematics.fit_layout import FitLayout
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.kinematics.report_units import report_unit

__all__ = [
    "BudgetInputs",
    "CONTRIBUTIONS",
    "DISTRIBUTIONS",
    "SAMPLES",
    "SystematicTerm",
    "UncertaintyBudget",
    "student_t_975",
    "uncertainty_budget",
    "uncertainty_section",
]

CONTRIBUTIONS = (
    "instrument",
    "residual_non_kinematic",
    "bar_calibration",
    "centring",
    "temperature_measurement",
    "drift",
)
"""The contributions every report lists (module docstring), before any declared terms."""

DISTRIBUTIONS = ("fixed", "sign", "phase")
"""How a declared term's coefficients are distributed (module docstring)."""

SAMPLES = 20000
"""Draws of the linear model for U95 when sign or phase terms are declared."""

_Z975 = 1.959963984540054  # 0.975 quantile of N(0, 1)
_GAUSS_NODES = 64
_NEWTON_STEPS = 6
_CORNISH_FISHER_NU = 1e4
_CIRCLE_POINTS = 72
_CIRCLE_SAMPLES = 2000  # draws for max |radial error| when U95 needs no sampling
_STEP = 1e-7  # forward-difference step of the circle's sensitivity [fit units]
_STRAIN_STEP = 1e-6


@dataclass(frozen=True)
class SystematicTerm:
    """A declared error of the campaign as bar-length errors of its rows.

    name: its label; vectors_mm: [q x m] length errors [mm] (fixed: their sum is the
    term; sign: each row of q flips with its own sign ±1; phase: q = 2, cos φ v₀ +
    sin φ v₁, φ uniform); drift: True for a term in time (then the repeat-based drift
    is not counted again); note: how it was obtained.
    """

    name: str
    vectors_mm: np.ndarray
    distribution: str
    drift: bool = False
    note: str = ""

    def __post_init__(self) -> None:
        v = np.atleast_2d(np.array(self.vectors_mm, dtype=float))
        if v.ndim != 2 or not np.all(np.isfinite(v)):
            raise InputError(f"{self.name}: vectors_mm: expected finite [q x m] lengths in mm")
        if self.distribution not in DISTRIBUTIONS:
            raise InputError(
                f"{self.name}: distribution: expected one of {DISTRIBUTIONS}, "
                f"got {self.distribution!r}"
            )
        if self.distribution == "phase" and v.shape[0] != 2:
            raise InputError(f"{self.name}: a phase term needs 2 vectors, got {v.shape[0]}")
        v.setflags(write=False)
        object.__setattr__(self, "vectors_mm", v)

    def covariance_mm2(self) -> np.ndarray:
        """[m x m] covariance of the term's length errors (fixed: 0, it is known)."""
        v = self.vectors_mm
        if self.distribution == "fixed":
            return np.zeros((v.shape[1], v.shape[1]))
        weight = 0.5 if self.distribution == "phase" else 1.0
        return weight * v.T @ v

    def draw_mm(self, rng: np.random.Generator, size: int) -> np.ndarray:
        """[size x m] random length errors of the term (fixed: the known value)."""
        v = self.vectors_mm
        if self.distribution == "fixed":
            return np.tile(v.sum(axis=0), (size, 1))
        if self.distribution == "sign":
            return rng.choice([-1.0, 1.0], (size, v.shape[0])) @ v
        phi = rng.uniform(0.0, 2.0 * np.pi, size)
        return np.column_stack([np.cos(phi), np.sin(phi)]) @ v


def _optional(check: Any) -> Any:
    """`check` for a field that may be None (not given: None kept)."""
    return lambda value, name: None if value is None else check(value, name=name)


def _lengths_mm(value: Any, name: str) -> tuple[float, ...]:
    """One or more lengths > 0 [mm]."""
    size = max(int(np.size(value)), 1)
    return tuple(float(v) for v in bounded_vector(value, size, name, 0.0, "mm", strict=True))


def _per_axis_um(value: Any, name: str) -> np.ndarray:
    """[3] values >= 0 [µm], one value for every axis or one per axis."""
    values = np.ravel(value)
    return bounded_vector(np.repeat(values, 3) if values.size == 1 else values, 3, name, 0.0, "um")


def _terms(value: Any, name: str) -> tuple[SystematicTerm, ...]:
    """A tuple of `SystematicTerm`."""
    terms = tuple(value)
    for term in terms:
        if not isinstance(term, SystematicTerm):
            raise InputError(f"{name}: expected SystematicTerm, got {type(term).__name__}")
    return terms


@dataclass(frozen=True)
class BudgetInputs:
    """What the instrument and the set-up declare for the budget (module docstring).

    accuracy_um: the instrument's ± accuracy [µm] (a machine's ``[ballbar]
    accuracy_um``; its white noise is accuracy/√3); bar_lengths_mm: the bar's nominal
    lengths [mm] (None: not given; given, the report adds ``bar_length`` and the budget
    the compensated XY circle of the longest about the fit's pivot);
    bar_uncertainty_um: their certificate's standard uncertainty [µm];
    centring_uncertainty_um: of the located ball [µm], one value for every axis or one
    per axis (held as 3); temperature_uncertainty_K: of the measured machine
    temperature [K]; thermal_alpha_ppm_per_K: the machine's α per axis [ppm/K] (a
    machine's ``[thermal]``; None: no thermal model); systematic_terms: declared errors
    of the campaign. None: not given (that contribution is 0, its reason stated).
    """

    accuracy_um: float
    bar_lengths_mm: tuple[float, ...] | None = None
    bar_uncertainty_um: float | None = None
    centring_uncertainty_um: np.ndarray | None = None
    temperature_uncertainty_K: float | None = None
    thermal_alpha_ppm_per_K: np.ndarray | None = None
    systematic_terms: tuple[SystematicTerm, ...] = ()

    def __post_init__(self) -> None:
        at_least_0 = functools.partial(bounded_float, low=0.0)
        check_fields(
            self,
            accuracy_um=noise_level_um,
            bar_lengths_mm=_optional(_lengths_mm),
            bar_uncertainty_um=_optional(at_least_0),
            centring_uncertainty_um=_optional(_per_axis_um),
            temperature_uncertainty_K=_optional(at_least_0),
            thermal_alpha_ppm_per_K=_optional(vector3),
            systematic_terms=_terms,
        )


@dataclass(frozen=True)
class _Contribution:
    name: str
    covariance: np.ndarray  # [p x p] fit units
    reason: str | None  # why it is 0 (None: evaluated)
    how: str


@dataclass(frozen=True)
class UncertaintyBudget:
    """The budget of one ball-bar fit (module docstring); fit units, ``names`` order.

    contributions: per name, (u [p], reason it is 0 or None, how it was obtained);
    u_c, nu_eff, k, U95, correction: [p]; method: how U95 was found; circle: the
    compensated circle's radial uncertainty (dict, µm); sigma_residual_mm: σ̂;
    sigma_white_mm: σ_w; sigma_instrument_mm: accuracy/√3; dof: m − p; dof_white:
    ν_w. :meth:`expanded_95` recomputes U95 for another σ_w (the coverage check of
    simulated campaigns).
    """

    names: tuple[str, ...]
    labels: tuple[str, ...]
    units: tuple[str, ...]
    factors: np.ndarray
    values: np.ndarray
    contributions: tuple[_Contribution, ...]
    u_c: np.ndarray
    nu_eff: np.ndarray
    k: np.ndarray
    U95: np.ndarray
    correction: np.ndarray
    method: str
    circle: dict
    sigma_residual_mm: float
    sigma_white_mm: float
    sigma_instrument_mm: float
    dof: int
    dof_white: int
    _white_basis: _WhiteSpace
    _unit_cov: np.ndarray
    _other_cov: np.ndarray
    _samples: np.ndarray | None
    _white: np.ndarray | None

    @property
    def sigma_unit(self) -> np.ndarray:
        """[p] √diag((JᵀJ)⁻¹) [fit units per mm]: σ of the fit for 1 mm of white noise."""
        return np.sqrt(np.clip(np.diag(self._unit_cov), 0.0, None))

    def white_sigma_mm(self, residuals_mm: ArrayLike) -> float:
        """σ_w [mm] of residuals [m] (another campaign's, same readings): their scatter
        beyond the fit and the declared terms' shapes."""
        r = np.asarray(residuals_mm, dtype=float)
        return self._white_basis.norm(r) / math.sqrt(self.dof_white)

    def expanded_95(self, sigma_white_mm: float) -> np.ndarray:
        """[p] U95 (fit units) with σ_w = sigma_white_mm in place of the fit's."""
        sw2 = float(sigma_white_mm) ** 2
        if self._samples is None:
            var_w = sw2 * np.diag(self._unit_cov)
            var = var_w + np.diag(self._other_cov)
            return _student_k(var, var_w, self.dof_white) * np.sqrt(var)
        assert self._white is not None  # drawn with _samples
        draws = self._samples + math.sqrt(sw2) * self._white
        return np.quantile(np.abs(draws), 0.95, axis=0)


def _student_k(var: np.ndarray | float, var_w: np.ndarray | float, dof: float) -> np.ndarray:
    """k = t₀.₉₇₅(ν_eff), ν_eff = u_c⁴ / (u_w⁴ / dof) (Welch–Satterthwaite)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        nu = np.where(var_w > 0, var**2 / (var_w**2 / dof), np.inf)
    return np.where(np.isfinite(nu), student_t_975(np.where(np.isfinite(nu), nu, 1.0)), _Z975)


@functools.cache
def _gauss_legendre() -> tuple[np.ndarray, np.ndarray]:
    return np.polynomial.legendre.leggauss(_GAUSS_NODES)


def _newton_t(v: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Newton steps on the t distribution function at 0.975 from t (ν = v ≥ 1)."""
    if not v.size:
        return t
    t = np.minimum(t, 12.7062047361747)  # ν = 1: tan(0.475 π), the largest
    nodes, weights = _gauss_legendre()
    log_c = np.array([math.lgamma((a + 1) / 2) - math.lgamma(a / 2) for a in v])
    log_c -= 0.5 * np.log(v * math.pi)

    def density(x: np.ndarray) -> np.ndarray:
        return np.exp(log_c[..., None] - (v[..., None] + 1) / 2 * np.log1p(x**2 / v[..., None]))

    for _ in range(_NEWTON_STEPS):
        x = 0.5 * t[:, None] * (nodes[None, :] + 1.0)  # nodes on [0, t]
        cdf = 0.5 + 0.5 * t * np.sum(weights * density(x), axis=1)
        t = t - (cdf - 0.975) / density(t[:, None])[:, 0]
    return t


def student_t_975(nu: ArrayLike) -> np.ndarray:
    """The 0.975 quantile of Student's t with nu ≥ 1 degrees of freedom (inf: normal).

    The Cornish–Fisher expansion in 1/ν (four terms), refined for ν ≤ 1e4 by Newton's
    method on the t distribution function (its density integrated by Gauss–Legendre
    from 0); to 1e-9.
    """
    nu = np.asarray(nu, dtype=float)
    out = np.full(nu.shape, _Z975)
    finite = np.isfinite(nu)
    if not np.any(finite):
        return out
    v = np.maximum(nu[finite], 1.0)
    z = _Z975
    g = (
        (z**3 + z) / 4,
        (5 * z**5 + 16 * z**3 + 3 * z) / 96,
        (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384,
        (79 * z**9 + 776 * z**7 + 1482 * z**5 - 1920 * z**3 - 945 * z) / 92160,
    )
    t = np.asarray(z + sum(gk / v ** (k + 1) for k, gk in enumerate(g)))  # 1e-12 for ν > 1e4
    few = v <= _CORNISH_FISHER_NU
    t[few] = _newton_t(v[few], t[few])
    out[finite] = t
    return out


def _display(fit: BallbarFit) -> tuple[tuple[str, ...], tuple[str, ...], np.ndarray]:
    """(labels, units, factors) of the fit variables in report units."""
    labels, units, factors = [], [], []
    axis = {s: i for i, s in enumerate(fit.layout.axis_slots, start=1)}
    scale = fit.layout.axes.bounded is False
    for k, name in enumerate(fit.names):
        if k in axis:
            i = axis[k]
            labels.append(f"scale{i} (k{i} - 1)" if scale else f"s{i} (1 - cos gamma{i})")
            unit, factor = report_unit(name)
            units.append(unit)
            factors.append(-factor if scale else factor)  # k = 1 − e
        else:
            labels.append(name)
            unit, factor = report_unit(name)
            units.append(unit)
            factors.append(factor)
    return tuple(labels), tuple(units), np.array(factors)


def _pinv(J: np.ndarray) -> np.ndarray:
    """J⁺ [p x m] through the unit-norm columns (as the report's statistics)."""
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    return np.linalg.pinv(J / norms) / norms[:, None]


def _strain_columns(fit: BallbarFit) -> np.ndarray:
    """[m x 3] [mm]: the change of each bar length per unit strain of screw i (carriage
    at d_i (1 + ε), fixed bearing at d_i = 0) on the fitted machine, by forward
    differences."""
    model = ReducedModel(fit.params)
    d = np.asarray(fit.measurements.d_mm, dtype=float)
    base = model.bar_length(d, fit.center_mm)
    out = np.empty((d.shape[0], 3))
    for i in range(3):
        strained = d.copy()
        strained[:, i] *= 1.0 + _STRAIN_STEP
        out[:, i] = (model.bar_length(strained, fit.center_mm) - base) / _STRAIN_STEP
    return out


def _row_time(m: int) -> np.ndarray:
    return np.arange(1, m + 1) / m


def _drift_strain(drift: RepeatDrift, g: np.ndarray, sigma_mm: float) -> tuple[float, float] | None:
    """(ε̂, u(ε̂)) of a common strain linear in time from the repeats' changes."""
    t = _row_time(g.size)
    a = np.array([(t[r[-1]] - t[r[0]]) * g[r[0]] for r in drift.rows])
    norm2 = float(a @ a)
    if norm2 <= 0:
        return None
    eps = float(a @ (np.asarray(drift.change_um) / 1e3)) / norm2
    return eps, sigma_mm * math.sqrt(2.0) / math.sqrt(norm2)


def _unit_columns(A: np.ndarray) -> np.ndarray:
    norms = np.linalg.norm(A, axis=0)
    return A / np.where(norms > 0, norms, 1.0)


@dataclass(frozen=True)
class _WhiteSpace:
    """The residual space left by J's columns and the declared shapes (their span
    removed: what remains of a residual is white scatter), held as an orthonormal basis
    `span` [m x rank] of the removed span (thin: memory O(m · rank), not O(m²));
    dof = m − rank."""

    span: np.ndarray
    dof: int

    def norm(self, r: np.ndarray) -> float:
        """‖r projected on the white space‖ = √(‖r‖² − ‖spanᵀ r‖²)."""
        r = np.asarray(r, dtype=float)
        along = self.span.T @ r
        return math.sqrt(max(float(r @ r) - float(along @ along), 0.0))


def _white_basis(J: np.ndarray, shapes: Sequence[np.ndarray]) -> _WhiteSpace:
    """The `_WhiteSpace` of the fit's Jacobian J [m x p] and the declared shapes."""
    cols = np.column_stack([_unit_columns(J)] + [_unit_columns(v.T) for v in shapes])
    u, sv, _ = np.linalg.svd(cols, full_matrices=False)
    rank = int(np.sum(sv > sv[0] * 1e-9)) if sv.size else 0
    return _WhiteSpace(u[:, :rank], cols.shape[0] - rank)


def _psd_draws(cov: np.ndarray, rng: np.random.Generator, size: int) -> np.ndarray:
    """[size x p] draws of N(0, cov) (cov symmetric, positive semi-definite)."""
    w, v = np.linalg.eigh(0.5 * (cov + cov.T))
    root = v * np.sqrt(np.clip(w, 0.0, None))
    return rng.standard_normal((size, cov.shape[0])) @ root.T


def _circle_sensitivity(
    layout: FitLayout,
    x: np.ndarray,
    d0_mm: ArrayLike,
    radius_mm: float,
    center_mm: ArrayLike | None,
) -> np.ndarray:
    """R [points x p] [mm per fit unit]: radial error of the XY circle of radius_mm about
    center_mm (controller frame) per error of the controller's fit variables x (in
    `layout`, truth = x)."""
    x, d0 = np.asarray(x, dtype=float), d0_mm
    truth = ReducedModel(layout.to_params(x, d0))
    centre = np.asarray(center_mm, dtype=float)
    phi = 2.0 * np.pi * np.arange(_CIRCLE_POINTS) / _CIRCLE_POINTS
    cmd = centre + radius_mm * np.column_stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)])

    def radial(xc: np.ndarray) -> np.ndarray:
        ctrl = ReducedModel(layout.to_params(xc, d0))
        p = truth.forward(ctrl.inverse(cmd))
        c_act = truth.forward(ctrl.inverse(centre))
        return np.linalg.norm(p - c_act, axis=-1) - radius_mm

    base = radial(x)
    out = np.empty((phi.size, x.size))
    for k in range(x.size):
        step = np.zeros_like(x)
        step[k] = _STEP
        out[:, k] = (radial(x + step) - base) / _STEP
    return out


def uncertainty_budget(fit: BallbarFit, inputs: BudgetInputs) -> UncertaintyBudget:
    """The budget of `fit` for what `inputs` declare (module docstring); the drift from
    the fit's repeated readings, the circle from the declared bar lengths."""
    if not isinstance(inputs, BudgetInputs):
        raise InputError(f"inputs: expected BudgetInputs, got {type(inputs).__name__}")
    if not isinstance(fit, BallbarFit):
        raise InputError(f"fit: expected a BallbarFit, got {type(fit).__name__}")
    J = np.asarray(fit.jacobian, dtype=float)
    m, p = J.shape
    if m <= p:
        raise InputError(f"uncertainty: {m} poses for {p} parameters; no residual dof")
    P = _pinv(J)
    unit_cov = P @ P.T
    dof = m - p
    res = np.asarray(fit.residuals_mm, dtype=float)
    sigma_hat = math.sqrt(float(res @ res) / dof)
    sigma_instr = inputs.accuracy_um / math.sqrt(3.0) / 1e3
    terms = inputs.systematic_terms
    strain = _strain_columns(fit)  # [m x 3]
    zero = np.zeros((p, p))
    contrib: dict[str, _Contribution] = {}

    # declared terms: their shapes are fitted out of the residuals before the white scatter
    declared = []
    shapes = []
    for term in terms:
        if term.vectors_mm.shape[1] != m:
            raise InputError(f"{term.name}: {term.vectors_mm.shape[1]} rows, the fit has {m}")
        declared.append(_Contribution(term.name, P @ term.covariance_mm2() @ P.T, None, term.note))
        shapes.append(term.vectors_mm)
    white_basis = _white_basis(J, shapes)
    crowded = white_basis.dof < 1  # the shapes leave no dof: the plain residuals
    if crowded:
        white_basis = _white_basis(J, [])
    dof_w = white_basis.dof
    sigma_w = white_basis.norm(res) / math.sqrt(dof_w)
    sw2 = sigma_w**2
    s_instr2 = min(sw2, sigma_instr**2)
    white_how = f"residual sigma {sigma_hat * 1e3:.4g} um (type A, nu = {dof})"
    if terms and crowded:
        white_how += "; the declared terms' shapes leave no dof, so they are not fitted out"
    elif terms:
        white_how = (
            f"residual sigma {sigma_w * 1e3:.4g} um after the declared terms' "
            f"{m - p - dof_w} shapes are fitted out too (type A, nu = {dof_w})"
        )
    contrib["instrument"] = _Contribution(
        "instrument",
        s_instr2 * unit_cov,
        None,
        f"its share of the white scatter, at most accuracy/sqrt(3) = {sigma_instr * 1e3:.4g} um; "
        + white_how,
    )
    contrib["residual_non_kinematic"] = _Contribution(
        "residual_non_kinematic",
        (sw2 - s_instr2) * unit_cov,
        None,
        "white scatter beyond the instrument, uncorrelated from pose to pose; " + white_how,
    )
    bar_lengths_mm, bar_uncertainty_um = inputs.bar_lengths_mm, inputs.bar_uncertainty_um
    if bar_lengths_mm is None or bar_uncertainty_um is None:
        contrib["bar_calibration"] = _Contribution("bar_calibration", zero, "not given", "")
    else:
        prop = bar_length_propagation(fit, bar_lengths_mm, bar_uncertainty_um)
        S = prop.sensitivity  # [n_lengths x p] per mm
        contrib["bar_calibration"] = _Contribution(
            "bar_calibration",
            (bar_uncertainty_um / 1e3) ** 2 * S.T @ S,
            None,
            f"certificate uncertainty {bar_uncertainty_um:g} um per nominal length, lengths "
            "independent",
        )
    dq = [k for k, name in enumerate(fit.names) if name.startswith("dq")]
    if inputs.centring_uncertainty_um is None:
        contrib["centring"] = _Contribution("centring", zero, "not given", "")
    else:
        u = inputs.centring_uncertainty_um / 1e3
        cov = np.zeros((p, p))
        cov[dq, dq] = u**2
        contrib["centring"] = _Contribution(
            "centring",
            cov,
            None,
            f"{', '.join(f'{v * 1e3:g}' for v in u)} um per axis; enters dq only",
        )
    alpha, u_t = inputs.thermal_alpha_ppm_per_K, inputs.temperature_uncertainty_K
    if alpha is None:
        contrib["temperature_measurement"] = _Contribution(
            "temperature_measurement", zero, "no thermal model", ""
        )
    elif u_t is None:
        contrib["temperature_measurement"] = _Contribution(
            "temperature_measurement", zero, "not given", ""
        )
    else:
        v = P @ (strain @ (alpha * 1e-6)) * u_t
        contrib["temperature_measurement"] = _Contribution(
            "temperature_measurement",
            np.outer(v, v),
            None,
            f"u_T {u_t:g} K of one machine temperature, alpha "
            f"{', '.join(f'{a:g}' for a in alpha)} ppm/K",
        )
    held = any(t.drift and np.any(t.vectors_mm) for t in terms)
    meas = fit.measurements
    drift = None if held else repeat_drift(meas.d_mm, meas.length_mm, sigma_instr * 1e3)
    if held:
        contrib["drift"] = _Contribution("drift", zero, "held by the declared drift term", "")
    elif drift is None:
        contrib["drift"] = _Contribution("drift", zero, "no repeated poses", "")
    else:
        g = strain.sum(axis=1)
        est = _drift_strain(drift, g, sigma_instr)
        if est is None:
            contrib["drift"] = _Contribution("drift", zero, "repeats at zero drift sensitivity", "")
        else:
            eps, u_eps = est
            v = P @ (_row_time(m) * g)
            contrib["drift"] = _Contribution(
                "drift",
                (eps**2 + u_eps**2) * np.outer(v, v),
                None,
                f"common screw strain {eps * 1e6:+.3g} +/- {u_eps * 1e6:.2g} ppm over the "
                f"campaign from {len(drift.rows)} repeated readings, linear in row time",
            )
    all_contrib = tuple(contrib[name] for name in CONTRIBUTIONS) + tuple(declared)
    total: np.ndarray = sum(c.covariance for c in all_contrib)  # type: ignore[assignment]  # arrays
    var = np.clip(np.diag(total), 0.0, None)
    u_c = np.sqrt(var)
    white_cov = contrib["instrument"].covariance + contrib["residual_non_kinematic"].covariance
    other_cov = total - white_cov
    correction = np.zeros(p)
    for term in terms:
        if term.distribution == "fixed":
            correction -= P @ term.vectors_mm.sum(axis=0)
    random_terms = [t for t in terms if t.distribution != "fixed"]
    samples = white = None
    rng = np.random.default_rng(0)
    if random_terms:
        gauss_other = other_cov - sum(P @ t.covariance_mm2() @ P.T for t in random_terms)
        samples = _psd_draws(gauss_other, rng, SAMPLES)
        for t in random_terms:
            samples += t.draw_mm(rng, SAMPLES) @ P.T
        white = _psd_draws(unit_cov, rng, SAMPLES)
        draws = samples + math.sqrt(sw2) * white
        U95 = np.quantile(np.abs(draws), 0.95, axis=0)
        with np.errstate(divide="ignore", invalid="ignore"):
            k = np.where(u_c > 0, U95 / u_c, np.nan)
        nu = np.full(p, np.nan)
        method = (
            f"95 % quantile of |dx| of the linear model ({SAMPLES} draws, seed 0): the "
            "declared sign and phase terms are not Gaussian; k = U95 / u_c"
        )
    else:
        var_w = np.diag(white_cov)
        k = _student_k(var, var_w, dof_w)
        with np.errstate(divide="ignore", invalid="ignore"):
            nu = np.where(var_w > 0, var**2 / (var_w**2 / dof_w), np.inf)
        U95 = k * u_c
        draws = None if bar_lengths_mm is None else _psd_draws(total, rng, _CIRCLE_SAMPLES)
        method = f"k = t_0.975(nu_eff), nu_eff by Welch-Satterthwaite (white term nu = {dof_w})"
    circle = {}
    if bar_lengths_mm is not None:  # the XY circle of the longest length about the pivot
        # Gaussian: the pointwise k of the white term's nu (the radial error's own nu_eff
        # would differ little); sampled: the quantiles of the draws
        k_circle = None if random_terms else float(_student_k(1.0, 1.0, dof_w))
        circle = _circle_section(
            fit, max(bar_lengths_mm), all_contrib, total, draws, correction, k_circle
        )
    labels, units, factors = _display(fit)
    arrays = [u_c, nu, k, U95, correction, unit_cov, other_cov]
    for arr in arrays:
        arr.setflags(write=False)
    return UncertaintyBudget(
        names=tuple(fit.names),
        labels=labels,
        units=units,
        factors=factors,
        values=np.asarray(fit.x, dtype=float),
        contributions=all_contrib,
        u_c=u_c,
        nu_eff=nu,
        k=k,
        U95=U95,
        correction=correction,
        method=method,
        circle=circle,
        sigma_residual_mm=sigma_hat,
        sigma_white_mm=sigma_w,
        sigma_instrument_mm=sigma_instr,
        dof=dof,
        dof_white=dof_w,
        _white_basis=white_basis,
        _unit_cov=unit_cov,
        _other_cov=other_cov,
        _samples=samples,
        _white=white,
    )


def _circle_section(
    fit: BallbarFit,
    radius_mm: float,
    contributions: Sequence[_Contribution],
    total: np.ndarray,
    draws: np.ndarray | None,
    correction: np.ndarray,
    gaussian_k: float | None,
) -> dict[str, Any]:
    """The compensated circle's radial uncertainty [µm] (module docstring): the XY
    circle of radius_mm about the fit's pivot."""
    center_mm = fit.center_mm
    R = _circle_sensitivity(fit.layout, fit.x, fit.d0_mm, float(radius_mm), center_mm)

    def pointwise(cov: np.ndarray) -> np.ndarray:  # [points] u of the radial error [mm]
        return np.sqrt(np.clip(np.sum((R @ cov) * R, axis=1), 0.0, None))

    per = {c.name: float(np.max(pointwise(c.covariance))) * 1e3 for c in contributions}
    u_point = pointwise(total)
    bias = R @ (-correction)  # the declared fixed terms' radial error [mm]
    radial = draws @ R.T + bias  # [samples x points], the fit's x uncorrected
    if gaussian_k is None:
        U95_point = np.quantile(np.abs(radial - bias), 0.95, axis=0)
    else:
        U95_point = gaussian_k * u_point
    return {
        "plane": "XY",
        "radius_mm": float(radius_mm),
        "center_mm": to_json_builtin(np.asarray(center_mm, dtype=float)),
        "frame": "controller (base), pivot at the machine's own centre",
        "points": int(R.shape[0]),
        "contributions_max_um": {name: to_json_builtin(v) for name, v in per.items()},
        "u_c_max_um": float(np.max(u_point) * 1e3),
        "U95_max_um": float(np.max(U95_point) * 1e3),
        "declared_bias_max_abs_um": float(np.max(np.abs(bias)) * 1e3),
        "max_abs_radial_error_95_um": float(np.quantile(np.max(np.abs(radial), axis=1), 0.95))
        * 1e3,
        "explanation": (
            "radial error of the compensated circle = R dx to first order (R by forward "
            "differences of the circular test, truth = the fit): u_c_max_um, U95_max_um the "
            "largest pointwise values; max_abs_radial_error_95_um the 95 % quantile of "
            "max |radial error| over the circle, the declared fixed terms' bias included "
            "(the fit's parameters are written uncorrected)"
        ),
    }


def uncertainty_section(budget: UncertaintyBudget) -> dict:
    """The ``report.uncertainty`` object (JSON-able; report units in the keys)."""
    rows = []
    for k, name in enumerate(budget.names):
        unit, f = budget.units[k], float(budget.factors[k])
        value = budget.values[k] * f
        corr = budget.correction[k] * f
        rows.append(
            {
                "parameter": budget.labels[k],
                "fit_variable": name,
                "unit": unit,
                f"value_{unit}": to_json_builtin(value),
                f"contributions_{unit}": {
                    c.name: to_json_builtin(math.sqrt(max(c.covariance[k, k], 0.0)) * abs(f))
                    for c in budget.contributions
                },
                f"u_c_{unit}": to_json_builtin(budget.u_c[k] * abs(f)),
                "nu_eff": to_json_builtin(budget.nu_eff[k]),
                "k": to_json_builtin(budget.k[k]),
                f"U95_{unit}": to_json_builtin(budget.U95[k] * abs(f)),
                f"correction_{unit}": to_json_builtin(corr),
                f"interval_95_{unit}": to_json_builtin(
                    [value + corr - budget.U95[k] * abs(f), value + corr + budget.U95[k] * abs(f)]
                ),
            }
        )
    return {
        "parameters": rows,
        "contributions": [
            {
                "name": c.name,
                "evaluated": c.reason is None,
                "reason": c.reason,
                "how": c.how,
            }
            for c in budget.contributions
        ],
        "sigma_residual_um": budget.sigma_residual_mm * 1e3,
        "sigma_white_um": budget.sigma_white_mm * 1e3,
        "sigma_instrument_um": budget.sigma_instrument_mm * 1e3,
        "dof": budget.dof,
        "dof_white": budget.dof_white,
        "expanded": budget.method,
        "circle_after_compensation": budget.circle or None,
        "explanation": (
            "standard uncertainties by first-order propagation through the fit's Jacobian "
            "(dx = J+ dL); u_c: root sum of squares of the contributions' covariances; "
            "the 95 % interval is value + correction +/- U95 (correction: the declared "
            "known systematic terms; the written parameters are the fit's)"
        ),
    }
