"""Identifiability of a least-squares fit: covariance, correlation, observability.

For a fit with residuals r [m] and identification Jacobian J = ∂r/∂x [m x p] at
the optimum (x in the fit's own units):

- residual variance σ² = SSR / (m − p), covariance cov = σ² (JᵀJ)⁻¹, standard
  deviations √diag(cov), correlation cov_ij / (sd_i sd_j);
- the singular values, condition number and observability indices are computed on
  the *column-scaled* Jacobian J_s = J D⁻¹ with D = diag(‖J_k‖₂): every column has
  unit 2-norm, so the indices do not depend on the units of the parameters (rad vs
  mm vs 1 − cos γ) and cov = σ² D⁻¹ (J_sᵀ J_s)⁻¹ D⁻¹ is computed from the
  well-conditioned J_s.

Observability indices, σ1 ≥ … ≥ σL the L = p singular values of J_s, m rows. Sources:
A. Nahvi and J. M. Hollerbach, "The noise amplification index for optimal pose
selection in robot calibration", ICRA 1996 (studylib.net/doc/14041874), whose
introduction recalls O1 (product of the singular values), O2 (condition number) and
O3 (minimum singular value) and defines O4; Y. Sun and J. M. Hollerbach,
"Observability index selection for robot calibration", ICRA 2008, for the O1
normalisation and O5. (The OCR'd 1996 abstract reads "ratio of maximum singular value
to condition number", which would equal O3; the index is σL / (σ1/σL) = σL²/σ1.)

- O1 (Borm & Menq 1991, D-optimality): (σ1 σ2 ⋯ σL)^(1/L) / √m;
- O2 (Driels & Pathre 1990, inverse condition number): σL / σ1;
- O3 (Nahvi, Hollerbach & Hassan 1994, minimum singular value, E-optimality): σL;
- O4 (Nahvi & Hollerbach 1996, noise amplification index): σL² / σ1
  (= σL divided by the condition number σ1/σL);
- O5 (Sun & Hollerbach 2008, A-optimality): 1 / Σ_i (1/σi).

Larger is better for all five.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError

__all__ = [
    "CORRELATION_LIMIT",
    "Identifiability",
    "linearised_statistics",
    "observability_indices",
    "schur_combinations",
]

CORRELATION_LIMIT = 0.95
"""Parameter pairs with |correlation| above this are flagged."""


def observability_indices(singular_values: ArrayLike, n_rows: int) -> dict[str, float]:
    """O1–O5 (module docstring) from the singular values of a column-scaled Jacobian."""
    sv = np.sort(np.asarray(singular_values, dtype=float))[::-1]
    if sv.size == 0 or n_rows < 1:
        raise InputError("observability: expected at least one singular value and one row")
    smax, smin = float(sv[0]), float(sv[-1])
    with np.errstate(divide="ignore"):
        o1 = float(np.exp(np.mean(np.log(sv)))) / np.sqrt(n_rows) if smin > 0 else 0.0
        o5 = 1.0 / float(np.sum(1.0 / sv)) if smin > 0 else 0.0
    return {
        "O1_borm_menq": o1,
        "O2_driels_pathre": smin / smax if smax > 0 else 0.0,
        "O3_nahvi_hollerbach": smin,
        "O4_noise_amplification": smin**2 / smax if smax > 0 else 0.0,
        "O5_sun_hollerbach": o5,
    }


@dataclass(frozen=True)
class Identifiability:
    """Linearised statistics of a fit (module docstring), fit units throughout.

    names: [p] parameter names; sigma_residual: √(SSR/(m − p)) in residual units;
    covariance, correlation: [p x p]; std: [p]; column_norms: [p] ‖J_k‖₂;
    singular_values: [p] of the column-scaled Jacobian, descending.
    """

    names: tuple[str, ...]
    n_rows: int
    sigma_residual: float
    covariance: np.ndarray
    std: np.ndarray
    correlation: np.ndarray
    column_norms: np.ndarray
    singular_values: np.ndarray

    @property
    def rank_deficient(self) -> bool:
        """σL ≤ σ1 · max(m, p) · eps: some direction is not identifiable at all."""
        sv = self.singular_values
        return bool(sv[-1] <= sv[0] * max(self.n_rows, sv.size) * np.finfo(float).eps)

    @property
    def condition_number(self) -> float:
        """σ1 / σL of the column-scaled Jacobian (inf if rank deficient)."""
        if self.rank_deficient:
            return float("inf")
        return float(self.singular_values[0] / self.singular_values[-1])

    @property
    def observability(self) -> dict[str, float]:
        """O1–O5 of the column-scaled Jacobian."""
        return observability_indices(self.singular_values, self.n_rows)

    def correlated_pairs(self, limit: float = CORRELATION_LIMIT) -> list[tuple[str, str, float]]:
        """Pairs (a, b, ρ) with |ρ| > limit, strongest first."""
        p = len(self.names)
        pairs = [
            (self.names[i], self.names[k], float(self.correlation[i, k]))
            for i in range(p)
            for k in range(i + 1, p)
            if abs(self.correlation[i, k]) > limit
        ]
        return sorted(pairs, key=lambda t: -abs(t[2]))


def linearised_statistics(
    jacobian: ArrayLike, residuals: ArrayLike, names: Sequence[str]
) -> Identifiability:
    """Statistics of a fit from its Jacobian J [m x p] and residuals r [m] at the optimum.

    With m ≤ p (no redundancy) σ, the covariance and the correlation are nan; the
    singular values and observability indices are still computed.
    """
    J = np.asarray(jacobian, dtype=float)
    r = np.asarray(residuals, dtype=float).reshape(-1)
    names = tuple(names)
    m, p = J.shape
    if r.shape != (m,) or len(names) != p:
        raise InputError(f"linearised_statistics: J is {m} x {p} but got {r.size} residuals")
    norms = np.linalg.norm(J, axis=0)
    safe = np.where(norms > 0, norms, 1.0)
    Js = J / safe
    _, sv, vt = np.linalg.svd(Js, full_matrices=False)
    # without redundancy (m ≤ p) the noise, hence every σ, is unknown: nan
    sigma2 = float(r @ r) / (m - p) if m > p else float("nan")
    tiny = sv[0] * max(m, p) * np.finfo(float).eps if sv[0] > 0 else 1.0
    inv_sv2 = np.where(sv > tiny, 1.0 / np.maximum(sv, tiny) ** 2, np.inf)
    with np.errstate(invalid="ignore"):
        cov_scaled = (vt.T * np.where(np.isfinite(inv_sv2), inv_sv2, 0.0)) @ vt
    cov = sigma2 * cov_scaled / np.outer(safe, safe)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    if np.any(~np.isfinite(inv_sv2)) or np.any(norms == 0):
        # rank deficient: the unidentifiable directions have unbounded variance
        null = vt[~np.isfinite(inv_sv2)]
        bad = np.any(np.abs(null) > 1e-6, axis=0) | (norms == 0)
        std = np.where(bad, np.inf, std)
    # the correlation does not depend on σ²: from the scaled (JᵀJ)⁻¹ (0 where unbounded)
    diag = np.sqrt(np.clip(np.diag(cov_scaled), 0.0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_scaled / np.outer(diag, diag)
    corr = np.where(
        np.isfinite(corr) & np.isfinite(std)[:, None] & np.isfinite(std)[None, :], corr, 0.0
    )
    np.fill_diagonal(corr, 1.0)
    for arr in (cov, std, corr, norms, sv):
        arr.setflags(write=False)
    return Identifiability(
        names=names,
        n_rows=m,
        sigma_residual=float(np.sqrt(sigma2)),
        covariance=cov,
        std=std,
        correlation=corr,
        column_norms=norms,
        singular_values=sv,
    )


def schur_combinations(
    j_fit: ArrayLike, j_extra: ArrayLike, rtol: float = 1e-10
) -> tuple[np.ndarray, np.ndarray]:
    """The information on extra parameters left once the fitted ones absorb theirs.

    j_fit [n x p], j_extra [n x m]: Jacobian columns of the fitted and of the extra
    parameters (same rows and units). Returns (λ [m], V [m x m]): the eigenvalues,
    largest first (clipped at 1e-300), and unit eigenvectors of the Schur complement
    J_eᵀ (I − P) J_e, P the projector on the range of j_fit (its singular values
    above rtol × the largest). The combination c_k = v_kᵀ e is estimated with
    σ_k = σ_noise / √λ_k; each v_k's largest component is positive.
    """
    jx = np.asarray(j_fit, dtype=float)
    je = np.asarray(j_extra, dtype=float)
    u, s, _ = np.linalg.svd(jx, full_matrices=False)
    q = u[:, s > rtol * s.max()]
    perp = je - q @ (q.T @ je)
    lam, vec = np.linalg.eigh(perp.T @ perp)
    order = np.argsort(lam)[::-1]
    lam, vec = np.clip(lam[order], 1e-300, None), vec[:, order]
    signs = np.where(vec[np.argmax(np.abs(vec), axis=0), np.arange(vec.shape[1])] < 0, -1.0, 1.0)
    return lam, vec * signs
