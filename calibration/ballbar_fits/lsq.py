"""Large ball-bar campaigns: vectorised residuals and Jacobian, bounded Gauss–Newton.

In the reduced model the ball-centre position is linear in the readings,
p_j = M(x) d_j + b(x) (reduced frame, mm), with M = ∂p/∂d [3 x 3] and b = p(d = 0)
[3] taken from ``ballbar_problem.position_expr`` (CasADi, differentiated there
once, for any number of poses). Eq. 16 and its Jacobian then cost a few numpy
matrix products per campaign:

    h_j = ‖r_j‖ − (l_j + δl),  r_j = M d_j + b − (q̄ + δq),  u_j = r_j / ‖r_j‖,
    ∂h_j/∂x = u_jᵀ (∂M/∂x d_j + ∂b/∂x − ∂δq/∂x) − ∂δl/∂x.

The fit is the bounded Gauss–Newton iteration of ``calibration.ballbar_fits._gauss_newton``
(exact active-set step for s_i ≥ 0 on the column-scaled Jacobian), with the
linearised problem reduced to p x p by a QR factorisation of [A | b] and a
backtracking line search on Σh², so the cost is linear in the poses and the memory
a few [m x p] arrays. ``fit_ballbar`` uses it for campaigns of more than
``ballbar.IPOPT_MAX_POSES`` poses and reaches the same KKT point as IPOPT + polish.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits._gauss_newton import STEP_TOL, bounded_lsq, physical_bound
from calibration.ballbar_fits.platform_point import position_expr
from cpm_model.core.exceptions import ConvergenceError, CpmError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, FitLayout

__all__ = ["LinearBallbarModel", "LsqResult", "solve_lsq"]

_MAX_HALVINGS = 30
_STEP_POSES = 32
"""STEP_TOL holds for this many poses; round-off in the step grows like √m."""


@lru_cache(maxsize=4)
def _terms(n_params: int, layout: FitLayout) -> ca.Function:
    """(x [p], d0 [3]) → (M [3 x 3], ∂vec_r(M)/∂x [9 x p], b [3], ∂b/∂x [3 x p])."""
    x = ca.SX.sym("x", n_params)
    d = ca.SX.sym("d_mm", 3)
    d0 = ca.SX.sym("d0_mm", 3)
    p = position_expr(x, d, d0, layout)
    M = ca.jacobian(p, d)
    if ca.depends_on(M, d):
        raise CpmError("ballbar_lsq: the position model is not linear in the readings")
    b = ca.substitute(p, d, ca.DM.zeros(3))
    m_rows = ca.vec(M.T)  # row-major: entry 3 i + k is M[i, k]
    return ca.Function(
        "ballbar_linear_terms",
        [x, d0],
        [M, ca.jacobian(m_rows, x), b, ca.jacobian(b, x)],
    )


def _offset_slots(n_params: int) -> tuple[list[int], int | None]:
    names = FIT_LAYOUT.names(n_params > FIT_LAYOUT.size(False))
    dq = [names.index(n) for n in ("dq_x", "dq_y", "dq_z")]
    return dq, (names.index("dl") if "dl" in names else None)


class LinearBallbarModel:
    """Eq. 16 at fit variables x [p] (9 or 10, fit units) about the pivot center_mm
    with offsets d0_mm [mm], for any number of poses (module docstring).

    J = Wᵀ B with W = [u_i d_k, u_i (i, k = 1..3), 1] [13 x m] and B [13 x p] the
    derivatives of M, b, δq and δl, so JᵀJ = Bᵀ (WᵀW) B needs one pass over the poses.
    """

    def __init__(
        self, x: ArrayLike, center_mm: ArrayLike, d0_mm: ArrayLike, layout: FitLayout = FIT_LAYOUT
    ) -> None:
        self.x = np.asarray(x, dtype=float)
        self.layout = layout
        p = self.x.size
        terms = _terms(p, layout)(self.x, np.asarray(d0_mm, dtype=float))
        M, dM, b, db = (np.array(v) for v in terms)
        dq, dl = _offset_slots(p)
        self.M = M
        self.offset = b.reshape(-1) - np.asarray(center_mm, dtype=float) - self.x[dq]
        self.dl_mm = float(self.x[dl]) if dl is not None else 0.0
        # row 4 i + k (k < 3) of B: ∂M[i, k]/∂x; row 4 i + 3: ∂(b − δq)_i/∂x; row 12: −∂δl/∂x
        B = np.zeros((13, p))
        for i in range(3):
            B[4 * i : 4 * i + 3] = dM[3 * i : 3 * i + 3]
            B[4 * i + 3] = db[i]
            B[4 * i + 3, dq[i]] -= 1.0
        if dl is not None:
            B[12, dl] = -1.0
        self.B = B

    def residuals_mm(self, d_mm: ArrayLike, length_mm: ArrayLike) -> np.ndarray:
        """h_mm [m] at readings d_mm [m x 3] and bar lengths length_mm [m]."""
        return self._residuals(*_as_arrays(d_mm, length_mm))[0]

    def residuals_jacobian(
        self, d_mm: ArrayLike, length_mm: ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        """(h_mm [m], J [m x p] = ∂h/∂x in fit units) at readings d_mm [m x 3]."""
        return self._residuals_jacobian(*_as_arrays(d_mm, length_mm))

    # poses are columns ([3 x m] readings): products with 3-wide rows are slow in BLAS
    def _residuals(self, d_t: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h [m], r [3 x m] = M d + b − (q̄ + δq)) for readings d_t [3 x m]."""
        r = self.M @ d_t + self.offset[:, None]
        return np.sqrt(np.einsum("ij,ij->j", r, r)) - (length + self.dl_mm), r

    def weights(self, d_t: np.ndarray, length: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(h [m], W [13 x m]) with J = Wᵀ B (class docstring)."""
        h, r = self._residuals(d_t, length)
        u = r / (h + length + self.dl_mm)
        W = np.empty((13, d_t.shape[1]))
        for i in range(3):
            np.multiply(u[i], d_t, out=W[4 * i : 4 * i + 3])
            W[4 * i + 3] = u[i]
        W[12] = 1.0
        return h, W

    def _residuals_jacobian(
        self, d_t: np.ndarray, length: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(h [m], J [m x p]), in blocks of poses."""
        m = d_t.shape[1]
        h = np.empty(m)
        J = np.empty((m, self.x.size))
        for k in range(0, m, _BLOCK):
            h[k : k + _BLOCK], W = self.weights(d_t[:, k : k + _BLOCK], length[k : k + _BLOCK])
            J[k : k + _BLOCK] = (self.B.T @ W).T
        return h, J


_BLOCK = 1 << 15
"""Poses per block when accumulating JᵀJ (keeps the work arrays in cache)."""


def _as_arrays(d_mm: ArrayLike, length_mm: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """(readings [3 x m] C-ordered, lengths [m]) from d_mm [m x 3]."""
    d_t = np.ascontiguousarray(np.asarray(d_mm, dtype=float).T)
    return d_t, np.asarray(length_mm, dtype=float)


def _gram(model: LinearBallbarModel, d: np.ndarray, length: np.ndarray) -> np.ndarray:
    """[J h]ᵀ [J h] [(p + 1) x (p + 1)], accumulated over blocks of poses."""
    p = model.x.size
    gram = np.zeros((14, 14))
    for k in range(0, d.shape[1], _BLOCK):
        h, W = model.weights(d[:, k : k + _BLOCK], length[k : k + _BLOCK])
        Wh = np.vstack([W, h])
        gram += Wh @ Wh.T
    B = np.zeros((14, p + 1))
    B[:13, :p] = model.B
    B[13, p] = 1.0
    return B.T @ gram @ B


def _reduced(G: np.ndarray, norms: np.ndarray, shift: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R [p x p], c [p]) with ‖R y − c‖² = ‖A y − b‖² + const, A = J / norms,
    b = A shift − h, from the Gram matrix G of [J h] (Cholesky of AᵀA)."""
    p = norms.size
    ata = G[:p, :p] / np.outer(norms, norms)
    ath = G[:p, p] / norms
    atb = ata @ shift - ath
    try:
        low = np.linalg.cholesky(ata)
    except np.linalg.LinAlgError:
        raise ConvergenceError(
            "ball-bar fit: singular normal equations (the poses do not identify every parameter)"
        ) from None
    return low.T, np.linalg.solve(low, atb)


@dataclass(frozen=True)
class LsqResult:
    """Result of :func:`solve_lsq`: x [p] (fit units), active [p] (s_i held at 0),
    residuals_mm [m] and jacobian [m x p] at x, steps taken, seconds of wall time."""

    x: np.ndarray
    active: np.ndarray
    residuals_mm: np.ndarray
    jacobian: np.ndarray
    steps: int
    seconds: float


def solve_lsq(
    d_mm: ArrayLike,
    length_mm: ArrayLike,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    x0: ArrayLike,
    bounded: bool | None = None,
    max_iter: int = 50,
    layout: FitLayout = FIT_LAYOUT,
) -> LsqResult:
    """min Σ h_j² from x0 [p] (fit units), the axis variables ≥ 0 when ``bounded``
    (default: the layout's ``axes.bounded``; module docstring).

    Stops when the column-scaled step (≈ mm of residual-vector norm) is below
    STEP_TOL √(m / 32). Raises ConvergenceError when no descent step exists or
    after ``max_iter`` steps.
    """
    start = time.perf_counter()
    bounded = physical_bound(layout) if bounded is None else bool(bounded)
    d, length = _as_arrays(d_mm, length_mm)
    x = np.array(x0, dtype=float)
    p = x.size
    slots = list(layout.axis_slots)
    on_slots = np.zeros(p)
    on_slots[slots] = 1.0
    if bounded:
        x[slots] = np.clip(x[slots], 0.0, None)
    tol = STEP_TOL * max(1.0, math.sqrt(d.shape[1] / _STEP_POSES))
    model = LinearBallbarModel(x, center_mm, d0_mm, layout)
    G = _gram(model, d, length)
    norms = np.sqrt(np.diag(G)[:p])
    norms = np.where(norms > 0, norms, 1.0)
    ssr = G[p, p]
    for step in range(1, max_iter + 1):
        shift = x * norms * on_slots
        R, c = _reduced(G, norms, shift)
        y, active = bounded_lsq(R[None], c[None], bounded)
        delta = y[0] - shift
        step_max = float(np.max(np.abs(delta)))
        t = 1.0
        for _ in range(_MAX_HALVINGS):
            x_try = x + t * delta / norms
            if bounded:
                x_try[slots] = np.where(active[0, slots], 0.0, np.fmax(x_try[slots], 0.0))
            trial = LinearBallbarModel(x_try, center_mm, d0_mm, layout)
            G_try = _gram(trial, d, length)
            ssr_try = G_try[p, p]
            if ssr_try <= ssr or t * step_max < tol:
                break
            t /= 2.0
        if not np.isfinite(ssr_try) or (ssr_try > ssr and step_max >= 1e3 * tol):
            raise ConvergenceError(
                "ball-bar fit: Gauss-Newton found no descent step (the lengths do not fit "
                "the reduced model: wrong ball centre, units or readings?)"
            )
        x, model, G, ssr = x_try, trial, G_try, ssr_try
        if t * step_max < tol:
            h, J = model._residuals_jacobian(d, length)
            return LsqResult(x, active[0], h, J, step, time.perf_counter() - start)
    raise ConvergenceError(f"ball-bar fit: Gauss-Newton did not converge in {max_iter} steps")
