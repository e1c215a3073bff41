"""Optimal design of ball-bar campaigns: information, criteria, Fedorov exchange, D bound.

Information. The identified parameters are the ball-bar fit variables
x = [s1, s2, θz, s3, θx, θy, δq (3) (, δl)] of :mod:`calibration.ballbar_fits.problem`
(s_i = 1 − cos γ_i). Each candidate j contributes the row f_j = ∂h_j/∂x of the
bar-length residual; the Fisher information of a design is M = Σ f_j f_jᵀ / σ²
with σ = noise_um/√3 (QC10: uniform in ±noise_um). The predicted standard
deviations are √diag(M⁻¹), exactly the linearised σ of
:func:`calibration.statistics.identifiability.linearised_statistics` at the true noise.

Criteria (Kiefer's alphabet), on the *scaled* parameters x̃ = S x, where S
multiplies the dimensionless variables (s_i, θ in rad) by a characteristic length
L (default: the largest bar length, the size of the region the calibration
covers, so L·δθ is the position error an angle error causes across it) and keeps
δq, δl in mm; M̃ = S⁻¹ M S⁻¹ [1/mm²]:

- D: maximise det(M̃)^(1/p). Independent of S (S changes det by a constant), so
  D plans and D ratios do not depend on L;
- A: minimise trace(M̃⁻¹) [mm²], the sum of the scaled variances;
- E: maximise λ_min(M̃) [1/mm²], the worst-determined scaled direction.

With L = 150 mm, L·σ_θ ≈ 0.4 µm while σ_δq,z ≈ 2 µm, so A and E over all
parameters mostly plan for the fixed-ball position δq, a nuisance for
compensation. ``kinematic_only`` restricts A and E to the six β′ variables
(trace and largest eigenvalue of their block of M̃⁻¹, δq and δl eliminated; then
L only rescales the criterion, since s and θ are both unitless).

Exchange. Modified Fedorov exchange (Cook & Nachtsheim 1980): for each design
point in turn, the best swap with any unused candidate is found in closed form
(D: Fedorov's determinant ratio (1 − d_i)(1 + d_j) + d_ij²; A: the Woodbury
rank-2 update; E: batched eigenvalues), re-evaluated from scratch and accepted
only if it improves the criterion, so the criterion never decreases; passes
repeat until no swap improves. A candidate is used at most once (no replicated
poses). Start 0 is the paper-style pattern snapped to the nearest candidates (so
the plan is never worse than it), the others are random subsets from
``default_rng(seed)``; the best end point wins. The plan is deterministic for a
fixed seed.

Bound. The approximate-design (weights) D-optimum on the same candidates, from the
multiplicative algorithm, bounds det(M̃/n)^(1/p) of *every* n-pose design from
above (Kiefer–Wolfowitz: the D-efficiency of weights w is ≥ p / max_j d_j(w)); the
report gives the plan's D-efficiency against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.problem import build_ballbar_problem
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import integer
from cpm_model.kinematics.eta_slots import BETA_SLOTS

__all__ = [
    "CRITERIA",
    "DEFAULT_STARTS",
    "DesignStats",
    "ExchangeResult",
    "UNITLESS_SLOTS",
    "d_optimal_bound",
    "design_stats",
    "exchange",
    "parameter_scale",
    "pose_jacobian",
]

CRITERIA = ("A", "D", "E")
"""Optimality criteria (module docstring)."""
DEFAULT_STARTS = 4
"""Exchange starts: the snapped paper-style pattern plus random subsets."""
UNITLESS_SLOTS = BETA_SLOTS
"""Fit-variable slots without a length unit (s_i, θ): scaled by the characteristic length."""
_MAX_PASSES = 100
_REL_TOL = 1e-10
_BOUND_ITERATIONS = 400


def pose_jacobian(
    x: ArrayLike,
    d_mm: ArrayLike,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    fit_length_offset: bool = False,
) -> np.ndarray:
    """Rows f_j = ∂h_j/∂x [m x p] (fit units) at the fit variables x, readings d_mm [m x 3].

    The bar length l_j enters h_j as a constant, so the rows do not depend on it.
    """
    d = np.asarray(d_mm, dtype=float)
    problem = build_ballbar_problem(1, fit_length_offset)
    fun = problem.jacobian.map(d.shape[0])
    _, J = fun(
        np.asarray(x, dtype=float),
        d.T,
        np.zeros(d.shape[0]),
        np.asarray(center_mm, dtype=float),
        np.asarray(d0_mm, dtype=float),
    )
    return np.array(J, dtype=float).reshape(d.shape[0], problem.n_params)


def parameter_scale(n_params: int, length_scale_mm: float) -> np.ndarray:
    """S [p]: L for the unitless variables (s_i, θ), 1 for δq, δl (x̃ = S x in mm)."""
    scale = np.ones(n_params)
    scale[list(UNITLESS_SLOTS)] = float(length_scale_mm)
    return scale


def _objective(
    M: np.ndarray, criterion: str, subset: Sequence[int] | np.ndarray | None = None
) -> float:
    """The maximised objective of a noise-free scaled information M̃ (−inf if singular).

    D: log det M̃; A: −trace(C_SS); E: −λ_max(C_SS), C = M̃⁻¹, S = subset (None: all).
    """
    sign, logdet = np.linalg.slogdet(M)
    if sign <= 0 or not np.isfinite(logdet) or _rank_deficient(M):
        return -np.inf
    if criterion == "D":
        return float(logdet)
    cov = np.linalg.inv(M)
    if subset is not None:
        cov = cov[np.ix_(np.asarray(subset), np.asarray(subset))]
    if criterion == "A":
        return -float(np.trace(cov))
    return -float(np.linalg.eigvalsh(cov)[-1])


def _rank_deficient(M: np.ndarray) -> bool:
    eig = np.linalg.eigvalsh(M)
    return bool(eig[0] <= eig[-1] * M.shape[0] * 1e-13)


@dataclass(frozen=True)
class DesignStats:
    """Predicted statistics of a design (module docstring).

    sigma: [p] predicted σ of the fit variables (fit units: s, rad, mm);
    D: det(M̃)^(1/p) [1/mm²] over all parameters; A: trace(C_SS) [mm²];
    E: 1/λ_max(C_SS) [1/mm²] (= λ_min(M̃) when S is every parameter), with
    C = M̃⁻¹, the noise included (M̃ = S⁻¹ FᵀF S⁻¹ / σ²) and S the A/E subset.
    """

    sigma: np.ndarray
    D: float
    A: float
    E: float

    def improvement_over(self, other: DesignStats) -> dict[str, float]:
        """Ratios > 1 when this design is better: D, A (other/this), E, σ ratios."""
        ratio = other.sigma / self.sigma
        return {
            "D": self.D / other.D,
            "A": other.A / self.A,
            "E": self.E / other.E,
            "sigma_ratio_geometric_mean": float(np.exp(np.mean(np.log(ratio)))),
        }


def design_stats(
    jacobian: ArrayLike,
    noise_sigma_mm: float,
    length_scale_mm: float,
    subset: Sequence[int] | np.ndarray | None = None,
) -> DesignStats:
    """σ and the D, A, E criteria of a design with rows J [n x p] (fit units).

    subset: parameter indices of the A and E criteria (None: all).
    """
    J = np.asarray(jacobian, dtype=float)
    scale = parameter_scale(J.shape[1], length_scale_mm)
    Js = J / scale / noise_sigma_mm
    M = Js.T @ Js
    if _rank_deficient(M):
        raise InputError("design: the poses do not identify every parameter (singular JᵀJ)")
    cov_scaled = np.linalg.inv(M)
    sigma = np.sqrt(np.diag(cov_scaled)) / scale
    sigma.setflags(write=False)
    if subset is None:
        sub = cov_scaled
    else:
        rows = np.asarray(subset)
        sub = cov_scaled[np.ix_(rows, rows)]
    return DesignStats(
        sigma=sigma,
        D=float(np.exp(np.linalg.slogdet(M)[1] / M.shape[0])),
        A=float(np.trace(sub)),
        E=float(1.0 / np.linalg.eigvalsh(sub)[-1]),
    )


# --------------------------------------------------------------------------- exchange


@dataclass(frozen=True)
class ExchangeResult:
    """Outcome of the exchange: chosen candidate indices [n] and the objective history.

    history: the maximised objective (D: log det M̃; A: −trace C_SS; E: −λ_max C_SS,
    noise-free scaled units, C = M̃⁻¹) at the start and after every accepted swap of
    the winning start; start: which start won (0 = the given initial design);
    passes: its passes over the design; starts_objective: end value of every start.
    """

    indices: np.ndarray
    history: tuple[float, ...]
    start: int
    passes: int
    starts_objective: tuple[float, ...]


def _swap_scores(
    F: np.ndarray,
    M: np.ndarray,
    idx: np.ndarray,
    i: int,
    criterion: str,
    subset: Sequence[int] | np.ndarray | None,
) -> np.ndarray:
    """Objective after replacing design point idx[i] by each candidate (−inf: not allowed).

    With U = [f_j, f_i] and C = diag(1, −1), M' = M + U C Uᵀ; Fedorov's ratio
    det M'/det M = (1 + a_j)(1 − b) + c_j² (a_j = f_jᵀM⁻¹f_j, b = f_iᵀM⁻¹f_i,
    c_j = f_iᵀM⁻¹f_j) and Woodbury M'⁻¹ = M⁻¹ − M⁻¹U K⁻¹ UᵀM⁻¹, K = C⁻¹ + UᵀM⁻¹U.
    """
    Minv = np.linalg.inv(M)
    fi = F[idx[i]]
    G = F @ Minv  # rows (M⁻¹ f_j)ᵀ
    a = np.einsum("nj,nj->n", G, F)
    gi = Minv @ fi
    b = float(fi @ gi)
    c = F @ gi
    ratio = (1.0 + a) * (1.0 - b) + c * c
    ok = ratio > 1e-12
    score = np.full(F.shape[0], -np.inf)
    if criterion == "D":
        score[ok] = np.linalg.slogdet(M)[1] + np.log(ratio[ok])
    else:
        # K = [[1 + a, c], [c, b − 1]], det K = −ratio
        k_inv = np.empty((int(ok.sum()), 2, 2))
        k_inv[:, 0, 0] = (b - 1.0) / -ratio[ok]
        k_inv[:, 1, 1] = (1.0 + a[ok]) / -ratio[ok]
        k_inv[:, 0, 1] = k_inv[:, 1, 0] = -c[ok] / -ratio[ok]
        mu = np.stack([G[ok], np.broadcast_to(gi, G[ok].shape)], axis=2)  # [N x p x 2]
        if subset is not None:
            mu = mu[:, subset, :]
            base = Minv[np.ix_(np.asarray(subset), np.asarray(subset))]
        else:
            base = Minv
        cov = base[None] - mu @ k_inv @ mu.transpose(0, 2, 1)
        if criterion == "A":
            score[ok] = -np.einsum("nii->n", cov)
        else:
            score[ok] = -np.linalg.eigvalsh(cov)[:, -1]
    score[idx] = -np.inf  # each candidate at most once (this also excludes idx[i] itself)
    return score


def _better(value: float, current: float) -> bool:
    return bool(np.isfinite(value) and value > current + _REL_TOL * max(1.0, abs(current)))


def _exchange_from(
    F: np.ndarray,
    idx: np.ndarray,
    criterion: str,
    subset: Sequence[int] | np.ndarray | None,
) -> tuple[np.ndarray, list[float], int]:
    idx = np.array(idx)
    M = F[idx].T @ F[idx]
    current = _objective(M, criterion, subset)
    history = [current]
    for passes in range(1, _MAX_PASSES + 1):
        improved = False
        for i in range(idx.size):
            score = _swap_scores(F, M, idx, i, criterion, subset)
            j = int(np.argmax(score))
            if not _better(score[j], current):
                continue
            M_new = M - np.outer(F[idx[i]], F[idx[i]]) + np.outer(F[j], F[j])
            value = _objective(M_new, criterion, subset)  # from scratch: only real gains count
            if _better(value, current):
                idx[i], M, current = j, M_new, value
                history.append(current)
                improved = True
        if not improved:
            return idx, history, passes
    return idx, history, _MAX_PASSES


def _random_start(F: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    for _ in range(50):
        idx = rng.choice(F.shape[0], n, replace=False)
        if not _rank_deficient(F[idx].T @ F[idx]):
            return idx
    raise InputError("exchange: no random subset of the candidates identifies every parameter")


def exchange(
    rows: ArrayLike,
    n: int,
    criterion: str = "D",
    starts: int = DEFAULT_STARTS,
    seed: int = 0,
    initial: Sequence[int] | np.ndarray | None = None,
    subset: Sequence[int] | np.ndarray | None = None,
) -> ExchangeResult:
    """Modified Fedorov exchange over candidate rows [N x p] (scaled units) for n poses.

    initial: optional [n] distinct candidate indices used as start 0; the other starts
    are random subsets from ``default_rng(seed)``; subset: parameter indices of the A
    and E criteria (None: all). Returns the best end point.
    """
    F = np.asarray(rows, dtype=float)
    if criterion not in CRITERIA:
        raise InputError(f"criterion: expected one of {', '.join(CRITERIA)}, got {criterion!r}")
    n = integer(n, "n", F.shape[1])
    if n > F.shape[0]:
        raise InputError(f"exchange: {n} poses requested from {F.shape[0]} candidates")
    rng = np.random.default_rng(seed)
    best = None
    ends = []
    for start in range(integer(starts, "starts", 1)):
        if start == 0 and initial is not None:
            idx = np.array(initial, dtype=int)
            if idx.shape != (n,) or np.unique(idx).size != n:
                raise InputError(f"exchange: initial design must be {n} distinct indices")
            if _rank_deficient(F[idx].T @ F[idx]):
                idx = _random_start(F, n, rng)
        else:
            idx = _random_start(F, n, rng)
        idx, history, passes = _exchange_from(F, idx, criterion, subset)
        ends.append(history[-1])
        if best is None or history[-1] > best[1][-1]:
            best = (idx, history, start, passes)
    assert best is not None  # starts >= 1
    idx, history, start, passes = best
    idx = np.array(idx)
    idx.setflags(write=False)
    return ExchangeResult(
        indices=idx,
        history=tuple(float(h) for h in history),
        start=start,
        passes=passes,
        starts_objective=tuple(float(e) for e in ends),
    )


def d_optimal_bound(rows: ArrayLike, iterations: int = _BOUND_ITERATIONS) -> tuple[float, float]:
    """Upper bound on det(FᵀF/n)^(1/p) of any design on the candidate rows [N x p].

    Multiplicative algorithm for the approximate D-optimal weights w; with
    d_j = f_jᵀ M(w)⁻¹ f_j, det(M*)^(1/p) ≤ det(M(w))^(1/p) · max_j d_j / p.
    Returns (bound, max_j d_j / p); the latter → 1 at the optimum.
    """
    F = np.asarray(rows, dtype=float)
    N, p = F.shape
    w = np.full(N, 1.0 / N)
    for _ in range(iterations):
        M = (F.T * w) @ F
        dv = np.einsum("nj,jk,nk->n", F, np.linalg.inv(M), F)
        w = w * dv / p
        w /= w.sum()
    M = (F.T * w) @ F
    dv = np.einsum("nj,jk,nk->n", F, np.linalg.inv(M), F)
    excess = float(dv.max() / p)
    return float(np.exp(np.linalg.slogdet(M)[1] / p)) * excess, excess
