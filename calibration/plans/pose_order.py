"""Visiting order of a ball-bar campaign, and repeated reference poses for the drift.

A campaign's poses are read one after the other, so a slow drift (the screws warming
by ΔT over the campaign) adds an error that grows with the row's time. In the
spiral order of :func:`calibration.campaigns.simulation.ballbar_pattern` (hemisphere by
hemisphere, elevation rising) time is tied to the bar length and the elevation, and
the drift aliases into the per-axis scale: 0.5 K (11.5 ppm/K) biases k3 by several
residual σ (+22 ppm, 4.5σ; tests/calibration/test_pose_order.py). Orders
(:data:`ORDERS`):

- ``spiral``: the pattern's own order (kept for comparison and old campaigns);
- ``interleaved``: deterministic, the van der Corput (base-2 radical inverse)
  permutation of the pattern's index: the pose of index j is visited at the rank
  of the bit-reversed j, so consecutive rows alternate between the bar lengths and
  jump across elevations, and every half, quarter, … of the campaign samples the
  whole pattern;
- ``random``: a permutation drawn from ``numpy.random.default_rng(seed)``;
- ``balanced`` (the default of ``cpm plan ballbar``): from the interleaved order,
  pairwise swaps of poses until no swap lowers Σ_i ‖B_i‖², B_i the first-order bias
  of the fit (each parameter in units of its σ) from a thermal drift of screw i
  linear in time, B_i = (JᵀJ)⁻¹ Jᵀ (τ ∘ w_i) with τ the centred time of each row and
  w_i the bar lengths' change per unit strain of screw i (carriage at d_i (1 + ε),
  :func:`thermal_drift_columns`). What no order removes is the mean: the fit
  returns the machine near its mid-campaign temperature (k_i + κ_i ΔT / 2).

Repeats (``repeats = N``): N reference poses, the N poses of largest reading norm
‖d‖ (the drift of a screw grows with its reading; ties by index), are taken out of
the order and read at the start, in the middle and at the end of the campaign (the
same readings three times: rows 0..N−1, N + ⌊(m − N)/2⌋ …, the last N rows), so a
campaign of m poses has m + 2N rows. :func:`repeat_drift` estimates the drift from
any campaign with identical readings at different rows.

Drift estimate: for every repeated reading, the change of its length from its first
to its last visit, Δ_j [µm]; under noise alone (σ per reading) each Δ_j has
standard deviation σ√2, so χ² = Σ (Δ_j / (σ√2))² / N has mean 1 and standard
deviation √(2/N) (Gaussian noise). The drift is flagged when χ² > 1 + 3√(2/N).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.ballbar_poses import BallbarPattern
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import integer

__all__ = [
    "ORDERS",
    "RepeatDrift",
    "order_campaign",
    "order_indices",
    "repeat_drift",
    "thermal_drift_columns",
    "visiting_rows",
]

ORDERS = ("spiral", "interleaved", "random", "balanced")
"""Visiting orders of a campaign (module docstring)."""


def _radical_inverse(j: np.ndarray) -> np.ndarray:
    """Base-2 radical inverse of non-negative integers (van der Corput)."""
    out = np.zeros(j.shape, dtype=float)
    j = j.copy()
    scale = 0.5
    while np.any(j):
        out += (j & 1) * scale
        j >>= 1
        scale /= 2.0
    return out


def order_indices(n: int, order: str, seed: int | None = 0) -> np.ndarray:
    """Pattern indices [n] in visiting order (module docstring)."""
    n = integer(n, "n")
    if order not in ORDERS:
        raise InputError(f"order: expected one of {', '.join(ORDERS)}, got {order!r}")
    if order == "spiral":
        return np.arange(n)
    if order == "balanced":
        raise InputError("order 'balanced': use visiting_rows (it needs the Jacobian)")
    if order == "interleaved":
        return np.argsort(_radical_inverse(np.arange(n)), kind="stable")
    return np.random.default_rng(seed).permutation(n)


def thermal_drift_columns(d_mm: ArrayLike, center_mm: ArrayLike, d0_mm: ArrayLike) -> np.ndarray:
    """w [n x 3] [mm]: the change of each bar length per unit thermal strain of screw i
    (carriage at d_i (1 + ε_i), fixed bearing at d_i = 0), on the nominal machine
    (p = d + d̄0 [mm], pivot center_mm): w_ji = u_ji d_ji, u_j the unit bar direction."""
    d = np.asarray(d_mm, dtype=float)
    r = d + np.asarray(d0_mm, dtype=float) - np.asarray(center_mm, dtype=float)
    return r / np.linalg.norm(r, axis=1)[:, None] * d


def _drift_vectors(jacobian: np.ndarray, drift: np.ndarray) -> np.ndarray:
    """c_j [m x 3p]: pose j's share of the fit's first-order bias per unit centred time,
    for a drift of each screw (columns of `drift`), each parameter in units of its σ."""
    J = np.asarray(jacobian, dtype=float)
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Js = J / norms
    G_inv = np.linalg.pinv(Js.T @ Js)
    sigma = np.sqrt(np.clip(np.diag(G_inv), 1e-300, None))
    base = (Js @ G_inv) / sigma  # row j: (G⁻¹ J_jᵀ)ᵀ / σ
    w = np.asarray(drift, dtype=float)
    w = w / np.where(np.linalg.norm(w, axis=0) > 0, np.linalg.norm(w, axis=0), 1.0)
    return np.hstack([base * w[:, [i]] for i in range(w.shape[1])])


def _balance(c: np.ndarray, tau: np.ndarray, fixed: np.ndarray, perm: np.ndarray) -> np.ndarray:
    """Pairwise swaps of the poses over the time slots until no swap lowers ‖B‖²,
    B = fixed + Σ_s τ_s c_perm(s) (at most 100 sweeps)."""
    perm = perm.copy()
    B = fixed + tau @ c[perm]
    for _ in range(100):
        improved = False
        for a in range(perm.size):
            dc = c[perm[a]] - c[perm]  # [n x q] swap a ↔ b
            trial = B + (tau - tau[a])[:, None] * dc
            gain = np.einsum("ij,ij->i", trial, trial) - B @ B
            b = int(np.argmin(gain))
            if gain[b] < -1e-12 * max(1.0, B @ B):
                B = trial[b]
                perm[a], perm[b] = perm[b], perm[a]
                improved = True
        if not improved:
            break
    return perm


def visiting_rows(
    d_mm: ArrayLike,
    order: str,
    repeats: int = 0,
    seed: int | None = 0,
    *,
    jacobian: ArrayLike | None = None,
    drift: ArrayLike | None = None,
) -> np.ndarray:
    """Row indices into d_mm [n x 3] in visiting order, with N = repeats reference poses
    read at the start, middle and end (m + 2N rows; module docstring). ``balanced``
    needs jacobian [n x p] (fit units, rows of d_mm) and drift [n x 3], the length
    change per unit thermal strain of each screw (:func:`thermal_drift_columns`)."""
    d = np.asarray(d_mm, dtype=float)
    n = d.shape[0]
    repeats = integer(repeats, "repeats", minimum=0)
    if repeats and n - repeats < 2:
        raise InputError(
            f"repeats: {repeats} reference poses of {n}; expected at most {n - 2} "
            "(two other poses at least)"
        )
    ref = np.sort(np.argsort(-np.linalg.norm(d, axis=1), kind="stable")[:repeats])
    rest = np.setdiff1d(np.arange(n), ref)
    if order == "balanced":
        rest = _balanced(rest, ref, jacobian, drift, n)
    else:
        rest = rest[order_indices(rest.size, order, seed)]
    return _with_repeats(rest, ref)


def _with_repeats(rest: np.ndarray, ref: np.ndarray) -> np.ndarray:
    if not ref.size:
        return rest
    half = rest.size // 2
    return np.concatenate([ref, rest[:half], ref, rest[half:], ref])


def _balanced(
    rest: np.ndarray,
    ref: np.ndarray,
    jacobian: ArrayLike | None,
    drift: ArrayLike | None,
    n: int,
) -> np.ndarray:
    """The non-reference poses ordered by :func:`_balance` from the interleaved order."""
    if jacobian is None or drift is None:
        raise InputError("order 'balanced': needs the campaign's Jacobian and drift columns")
    J = np.asarray(jacobian, dtype=float)
    w = np.asarray(drift, dtype=float)
    if J.ndim != 2 or J.shape[0] != n or w.shape != (n, 3):
        raise InputError(
            f"jacobian, drift: expected [{n} x p] and [{n} x 3] rows, got {J.shape}, {w.shape}"
        )
    c = _drift_vectors(J, w)
    rows = _with_repeats(np.arange(rest.size), np.full(ref.size, -1))
    t = np.arange(1, rows.size + 1) / rows.size  # time fraction of each row
    tau = t - t.mean()
    slots = rows >= 0
    fixed = np.zeros(c.shape[1])
    if ref.size:
        ref_tau = tau[~slots].reshape(3, ref.size).sum(axis=0)
        fixed = ref_tau @ c[ref]
    start = rest[order_indices(rest.size, "interleaved")]
    return _balance(c, tau[slots], fixed, start)


def order_campaign(
    pattern: BallbarPattern,
    order: str,
    repeats: int = 0,
    seed: int | None = 0,
    *,
    center_mm: ArrayLike | None = None,
    d0_mm: ArrayLike | None = None,
) -> BallbarPattern:
    """The pattern's poses in visiting order, reference poses repeated (module
    docstring); ``balanced`` is linearised at the nominal machine (x = 0) about the
    pivot center_mm with offsets d0_mm [mm] (both needed for ``balanced`` only)."""
    jacobian = drift = None
    if order == "balanced":
        from calibration.plans.optimal_design import pose_jacobian
        from cpm_model.kinematics.fit_layout import FIT_LAYOUT

        if center_mm is None or d0_mm is None:
            raise InputError("order 'balanced': needs center_mm and d0_mm")
        n_params = FIT_LAYOUT.size(False)
        jacobian = pose_jacobian(np.zeros(n_params), pattern.d_mm, center_mm, d0_mm)
        drift = thermal_drift_columns(pattern.d_mm, center_mm, d0_mm)
    rows = visiting_rows(pattern.d_mm, order, repeats, seed, jacobian=jacobian, drift=drift)
    return BallbarPattern(
        p_mm=pattern.p_mm[rows],
        d_mm=pattern.d_mm[rows],
        radius_mm=pattern.radius_mm[rows],
        azimuth_deg=pattern.azimuth_deg[rows],
        elevation_deg=pattern.elevation_deg[rows],
    )


@dataclass(frozen=True)
class RepeatDrift:
    """Drift from the repeated readings of a campaign (module docstring).

    rows: per repeated reading, its rows (0-based, file order); change_um: [N] length
    at the last visit minus the first [µm]; mean_change_um, rms_change_um: over the
    readings; sigma_um: the noise per reading used; chi2: Σ (Δ/(σ√2))² / N;
    limit: 1 + 3√(2/N); flagged: chi2 > limit.
    """

    rows: tuple[tuple[int, ...], ...]
    change_um: np.ndarray
    mean_change_um: float
    rms_change_um: float
    sigma_um: float
    chi2: float
    limit: float
    flagged: bool


def repeat_drift(d_mm: ArrayLike, length_mm: ArrayLike, sigma_um: float) -> RepeatDrift | None:
    """The drift of a campaign's repeated readings (identical d at different rows), or
    None when no reading is repeated. sigma_um: noise of one reading [µm] (> 0)."""
    d = np.asarray(d_mm, dtype=float)
    length = np.asarray(length_mm, dtype=float)
    _, inverse, counts = np.unique(d, axis=0, return_inverse=True, return_counts=True)
    inverse = np.asarray(inverse).reshape(-1)
    groups = [np.flatnonzero(inverse == g) for g in np.flatnonzero(counts > 1)]
    if not groups:
        return None
    groups.sort(key=lambda rows: rows[0])
    change = np.array([(length[g[-1]] - length[g[0]]) * 1e3 for g in groups])
    n = change.size
    sigma = float(sigma_um)
    chi2 = float(np.sum((change / (sigma * math.sqrt(2.0))) ** 2) / n) if sigma > 0 else math.inf
    limit = 1.0 + 3.0 * math.sqrt(2.0 / n)
    change.setflags(write=False)
    return RepeatDrift(
        rows=tuple(tuple(int(r) for r in g) for g in groups),
        change_um=change,
        mean_change_um=float(np.mean(change)),
        rms_change_um=float(np.sqrt(np.mean(change**2))),
        sigma_um=sigma,
        chi2=chi2,
        limit=limit,
        flagged=bool(chi2 > limit),
    )
