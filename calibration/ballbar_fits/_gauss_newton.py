"""Batched Gauss–Newton for the ball-bar problem, with the bounds s_i ≥ 0 (private).

Each step solves the linearised least-squares problem exactly under the bounds:
min ‖J δ + h‖² subject to s + δ_s ≥ 0, for N datasets at once. With three bounded
variables all 2³ active sets are candidates; each is solved on the normal equations
of the column-scaled Jacobian, and the feasible candidate of lowest cost is the
exact optimum of the convex subproblem (its own active set is among the
candidates). Used to polish IPOPT's interior-point answer onto an active bound and
for the Monte Carlo refits.

The step is written once, as a CasADi expression (:func:`gn_update_expr`, with the
bounds switched on or off by a 0/1 *input*, so one function serves both): the numpy
driver :func:`gauss_newton` evaluates it as a cached ``casadi.Function`` mapped over
the datasets, and :mod:`calibration.ballbar_fits.batch` inlines it after the problem's Jacobian
into one (optionally compiled) Gauss–Newton step.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import casadi as ca
import numpy as np

from cpm_model.core.exceptions import ConvergenceError, CpmError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT

__all__ = [
    "STEP_TOL",
    "bounded_lsq",
    "bounded_lsq_expr",
    "gauss_newton",
    "gauss_newton_campaign",
    "gn_update_expr",
    "physical_bound",
    "update_function",
]

STEP_TOL = 1e-10
"""Stop when every scaled step (≈ mm of residual) is below this; round-off is ~1e-12."""


def physical_bound(layout) -> bool:
    """Whether the layout's axis variables carry a physical bound (held at 0 here).

    Raises CpmError for a physical bound other than 0, which these solvers do not handle.
    """
    axes = layout.axes
    if not axes.bounded:
        return False
    if axes.lower != 0.0:
        raise CpmError(
            f"Gauss–Newton: the axis bound {axes.lower!r} of {type(axes).__name__} is not 0; "
            "only a physical bound at 0 is supported"
        )
    return True


def _masks(n_params: int, bounded: bool) -> list[np.ndarray]:
    """Candidate active sets (True = s_i held at 0); the first one is all free."""
    if not bounded:
        return [np.zeros(n_params, dtype=bool)]
    out = []
    for combo in itertools.product((False, True), repeat=len(FIT_LAYOUT.axis_slots)):
        mask = np.zeros(n_params, dtype=bool)
        mask[FIT_LAYOUT.axis_slots] = combo
        out.append(mask)
    return out


def _cholesky_solve(M, r):
    """y = M⁻¹ r for a symbolic SPD M [n x n] (Cholesky, written out); NaN if M is not SPD.
    The same operations as `_cholesky_expr`, replayed by CasADi from one function per
    size (writing them out in Python costs ~70 ms a call)."""
    return _cholesky_function(M.shape[0])(M, r)


@lru_cache(maxsize=32)
def _cholesky_function(n: int) -> ca.Function:
    M, r = ca.SX.sym("M", n, n), ca.SX.sym("r", n)
    return ca.Function(f"cholesky_solve_{n}", [M, r], [_cholesky_expr(M, r)])


def _cholesky_expr(M, r):
    """`_cholesky_solve` written out (SX)."""
    n = M.shape[0]
    low = [[None] * n for _ in range(n)]
    for j in range(n):
        diag = M[j, j] - sum((low[j][k] ** 2 for k in range(j)), ca.SX(0))
        low[j][j] = ca.sqrt(diag)
        for i in range(j + 1, n):
            off = M[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), ca.SX(0))
            low[i][j] = off / low[j][j]
    z = [None] * n
    for i in range(n):
        z[i] = (r[i] - sum((low[i][k] * z[k] for k in range(i)), ca.SX(0))) / low[i][i]
    y = [None] * n
    for i in reversed(range(n)):
        y[i] = (z[i] - sum((low[k][i] * y[k] for k in range(i + 1, n)), ca.SX(0))) / low[i][i]
    return ca.vertcat(*y)


def bounded_lsq_expr(A, b, bounded):
    """Symbolic min ‖A y − b‖², y_s ≥ 0 on ``FIT_LAYOUT.axis_slots`` when ``bounded`` is 1.

    A: SX [m x p] (column-scaled), b: SX [m], bounded: SX or number, 1 or 0 (0: only
    the all-free candidate counts, an ordinary least-squares solve). Returns
    (y [p], active [p] (1 where y is held at 0), cost); cost is inf when no candidate
    is feasible and finite (singular normal matrix).
    """
    p = A.shape[1]
    ata = ca.mtimes(A.T, A)
    atb = ca.mtimes(A.T, b)
    slots = FIT_LAYOUT.axis_slots
    best = ca.SX.zeros(p)
    best_mask = ca.SX.zeros(p)
    best_cost = ca.SX(np.inf)
    for index, mask in enumerate(_masks(p, True)):
        free = [int(i) for i in np.flatnonzero(~mask)]
        y = ca.SX.zeros(p)
        y[free] = _cholesky_solve(ata[free, free], atb[free])
        resid = ca.mtimes(A, y) - b
        cost = ca.sumsqr(resid)
        feasible = ca.logic_all(y[slots] >= 0)
        allowed = ca.if_else(bounded, feasible, 1 if index == 0 else 0)
        cost = ca.if_else(allowed, cost, np.inf)
        better = cost < best_cost
        best = ca.if_else(better, y, best)
        best_mask = ca.if_else(better, ca.DM(mask.astype(float)), best_mask)
        best_cost = ca.if_else(better, cost, best_cost)
    return best, best_mask, best_cost


def gn_update_expr(x, h, J, norms, bounded):
    """One bounded Gauss–Newton step, symbolically (all SX).

    x: [p] fit units; h: [m] residuals and J: [m x p] ∂h/∂x at x; norms: [p] column
    scaling; bounded: 1 or 0. Returns (x_next [p], active [p], step_max, cost):
    step_max = max |δ| of the scaled step (≈ mm of residual), x_next NaN and
    step_max inf when no candidate step is feasible (cost inf).
    """
    m, p = J.shape
    slots = FIT_LAYOUT.axis_slots
    A = J / ca.repmat(norms.T, m, 1)
    # solve for y = δ + x̃ with x̃ = x on the s slots only (small numbers, so the
    # normal equations lose no precision): min ‖A y − (A x̃ − h)‖², y_s ≥ 0
    on_slots = np.zeros(p)
    on_slots[slots] = 1.0
    shift = x * norms * ca.DM(on_slots)
    y, active, cost = bounded_lsq_expr(A, ca.mtimes(A, shift) - h, bounded)
    delta = y - shift
    x_next = x + delta / norms
    clipped = ca.if_else(active[slots], 0.0, ca.fmax(x_next[slots], 0.0))
    x_next[slots] = ca.if_else(bounded, clipped, x_next[slots])
    ok = cost < np.inf
    x_next = ca.if_else(ok, x_next, ca.DM.nan(p))
    step_max = ca.if_else(ok, ca.norm_inf(delta), np.inf)
    return x_next, active, step_max, cost


@lru_cache(maxsize=32)
def update_function(n_rows: int, n_params: int) -> ca.Function:
    """casadi.Function gn_update: (x[p], h[m], J[m x p], norms[p], bounded) →
    (x_next[p], active[p], step_max, cost), built once per shape."""
    x = ca.SX.sym("x", n_params)
    h = ca.SX.sym("h", n_rows)
    J = ca.SX.sym("J", n_rows, n_params)
    norms = ca.SX.sym("norms", n_params)
    bounded = ca.SX.sym("bounded")
    out = gn_update_expr(x, h, J, norms, bounded)
    return ca.Function(
        "gn_update",
        [x, h, J, norms, bounded],
        list(out),
        ["x", "h", "J", "norms", "bounded"],
        ["x_next", "active", "step_max", "cost"],
    )


@lru_cache(maxsize=32)
def _lsq_function(n_rows: int, n_params: int) -> ca.Function:
    A = ca.SX.sym("A", n_rows, n_params)
    b = ca.SX.sym("b", n_rows)
    bounded = ca.SX.sym("bounded")
    return ca.Function("bounded_lsq", [A, b, bounded], list(bounded_lsq_expr(A, b, bounded)))


@lru_cache(maxsize=64)
def _mapped(fun: ca.Function, n: int) -> ca.Function:
    return fun if n == 1 else fun.map(n)


def bounded_lsq(A: np.ndarray, b: np.ndarray, bounded: bool) -> tuple[np.ndarray, np.ndarray]:
    """Batched min ‖A_k y_k − b_k‖², y_s ≥ 0 on ``FIT_LAYOUT.axis_slots`` if ``bounded``.

    A: [N x m x p] (column-scaled), b: [N x m]. Returns y [N x p] and the active
    mask [N x p] (True where y is held at 0 by its bound).
    """
    n, m, p = A.shape
    fun = _mapped(_lsq_function(m, p), n)
    a_cols = np.asarray(A, dtype=float).transpose(1, 0, 2).reshape(m, n * p)  # [m x N p]
    y, active, cost = fun(a_cols, np.asarray(b, dtype=float).T, float(bool(bounded)))
    if not np.all(np.isfinite(np.array(cost))):
        raise ConvergenceError("Gauss–Newton: no feasible step (singular Jacobian?)")
    return np.array(y).T, np.array(active).T > 0.5


def gauss_newton(
    fun, x_start, d_mm, lengths, center_mm, d0_mm, norms, bounded: bool, max_iter: int = 30
) -> tuple[np.ndarray, np.ndarray, int]:
    """Refit N datasets from x_start [N x p] (fit units).

    fun: the problem's jacobian Function, mapped over N if N > 1; lengths: [m x N];
    norms: [p] column norms used to scale the Jacobian. Returns x [N x p], the
    active mask [N x p] of the last step and the number of steps.
    """
    x = np.array(x_start, dtype=float)
    n, p = x.shape
    m = lengths.shape[0]
    slots = FIT_LAYOUT.axis_slots
    if bounded:
        x[:, slots] = np.clip(x[:, slots], 0.0, None)
    update = _mapped(update_function(m, p), n)
    flag = float(bool(bounded))
    norms = np.asarray(norms, dtype=float)
    for step in range(1, max_iter + 1):
        h, J = fun(x.T, d_mm.T, lengths, center_mm, d0_mm)
        x_next, active, step_max, _ = update(x.T, h, J, norms, flag)
        step_max = np.array(step_max).reshape(-1)
        if not np.all(np.isfinite(step_max)):
            raise ConvergenceError("Gauss–Newton: no feasible step (singular Jacobian?)")
        x = np.array(x_next).T
        if np.max(step_max) < STEP_TOL:
            return x, np.array(active).T > 0.5, step
    raise ConvergenceError(f"Gauss–Newton did not converge in {max_iter} steps")


def gauss_newton_campaign(
    fun, x0, meas, center_mm, d0_mm, max_iter: int = 30, bounded: bool = True
) -> tuple[np.ndarray, np.ndarray, int]:
    """Gauss–Newton (`gauss_newton`) of one campaign `meas` from x0 [p] (fit units).

    fun: the problem's jacobian Function (or a function of the same arguments); the
    Jacobian is scaled by its column norms at x0 (a zero column by 1); bounded: hold
    the axis variables ≥ 0. Returns x [p], the active mask [p] of the last step and
    the number of steps.
    """
    x0 = np.asarray(x0, dtype=float)
    _, jac0 = fun(x0, meas.d_mm.T, meas.length_mm, center_mm, d0_mm)
    norms = np.linalg.norm(np.array(jac0), axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    x, active, steps = gauss_newton(
        fun,
        x0[None, :],
        meas.d_mm,
        meas.length_mm[:, None],
        center_mm,
        d0_mm,
        norms,
        bounded=bounded,
        max_iter=max_iter,
    )
    return x[0], active[0], steps
