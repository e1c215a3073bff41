"""Ball-bar calibration (eq. 15–17): min_η Σ_j h_j(η)², solved with IPOPT.

Campaigns of more than ``SYMBOLIC_MAX_POSES`` poses are solved by the vectorised
bounded Gauss–Newton of :mod:`calibration.ballbar_fits.lsq` instead (``solver="auto"``):
its cost is linear in the poses (10^6 poses in seconds), IPOPT's per-pose symbolic
problem is not; both end on the same KKT point.

The fit variables are x = [s1, s2, θz, s3, θx, θy, δq (3) (, δl)] with
s_i = 1 − cos γ_i ≥ 0 (see :mod:`calibration.ballbar_fits.problem`): the nominal start
γ = 0 is a zero-gradient saddle of the cost in γ (cos γ is even), but not in s,
where the gradient at s = 0 is generally non-zero and points into s > 0 whenever
the data contain an incident angle. The fitted γ_i = arccos(1 − s_i) ≥ 0: the sign
of γ_i cannot be identified from lengths. When the data push s_i against its bound
(γ_i = 0 fits best), the bound is active and γ_i is reported as "at zero, within
noise".

That is the paper's model (``layout=FIT_LAYOUT``, the default of this function). The
scale model (``layout=SCALE_LAYOUT``, the default of ``cpm calibrate ballbar``) fits
e_i = 1 − k_i cos γ_i unbounded in the same slots and reads it back as a per-axis
scale k_i = 1 − e_i with γ_i = 0: lengths identify only the product k_i cos γ_i, and a
real axis (lead screw, encoder) has scale errors of either sign, which the bound
s_i ≥ 0 cannot fit (it then invents an incident angle). The start e = 0 (k = 1) is
no saddle: ∂h/∂e_i is the same non-zero derivative as ∂h/∂s_i.

δl is fixed at 0 by default, as in the paper (the bar is calibrated against a
length standard); ``fit_length_offset=True`` fits it too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from calibration.ballbar_fits._gauss_newton import gauss_newton, physical_bound
from calibration.ballbar_fits.problem import (
    SYMBOLIC_MAX_POSES,
    build_ballbar_problem,
    pack_parameters,
)
from calibration.campaigns.measurements import BallbarMeasurements
from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.validation import frozen_vector
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, LAYOUTS, FitLayout
from cpm_model.kinematics.params import ReducedParams

__all__ = [
    "BallbarFit",
    "GAUSS_NEWTON_STATUS",
    "SOLVERS",
    "fit_ballbar",
    "solve_ipopt",
]

_SUCCESS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")

GAUSS_NEWTON_STATUS = "Gauss_Newton_Converged"
"""``BallbarFit.status`` of a fit solved by the vectorised Gauss–Newton."""

SOLVERS = ("auto", "ipopt", "gauss-newton")
"""``fit_ballbar`` solvers: auto is IPOPT up to SYMBOLIC_MAX_POSES poses, else Gauss–Newton."""


@dataclass(frozen=True)
class BallbarFit:
    """Result of a ball-bar calibration.

    params: fitted ReducedParams (reduced frame), γ_i ≥ 0.
    x: [p] fit variables (in ``layout``), names: their names.
    residuals_mm: [n] h_j at the fit [mm]; jacobian: [n x p] ∂h/∂x (fit units).
    gamma_at_zero: [3] the bound s_i ≥ 0 is active (γ_i = 0 fits best); always False
    for an unbounded layout (the scale model).
    center_mm: nominal fixed-ball centre q̄ used [mm]; d0_mm: d̄0 used [mm].
    measurements: the campaign that was fitted.
    status, iterations: IPOPT's return status and iteration count; polish_steps: the
    bounded Gauss–Newton steps that polish IPOPT's interior-point answer (exact on an
    active bound s_i = 0); solve_time_s: wall time of IPOPT + polish [s].
    solver: "ipopt", or "gauss-newton" (then status is GAUSS_NEWTON_STATUS, iterations
    the Gauss–Newton steps and polish_steps 0).
    layout: the fit layout (``FIT_LAYOUT``, the paper's γ model, or ``SCALE_LAYOUT``).
    """

    params: ReducedParams
    x: np.ndarray
    names: tuple[str, ...]
    residuals_mm: np.ndarray
    jacobian: np.ndarray
    gamma_at_zero: np.ndarray
    center_mm: np.ndarray
    d0_mm: np.ndarray
    measurements: BallbarMeasurements
    fit_length_offset: bool
    status: str
    iterations: int
    polish_steps: int
    solve_time_s: float
    solver: str = "ipopt"
    layout: FitLayout = FIT_LAYOUT

    @property
    def model(self) -> str:
        """The fit model's name: "scale" or "paper" (the keys of ``LAYOUTS``)."""
        return next((k for k, v in LAYOUTS.items() if v == self.layout), "custom")

    @property
    def scale(self) -> np.ndarray:
        """[3] the identified products k_i cos γ_i [1] (1 = nominal axis)."""
        return np.asarray(self.layout.factors(self.x), dtype=float)

    @property
    def n_poses(self) -> int:
        """Number of poses n."""
        return int(self.residuals_mm.size)

    @property
    def distance_mm(self) -> np.ndarray:
        """[n] model ball-centre distances ‖p(d_j) − (q̄ + δq)‖ = h_j + l_j + δl [mm]."""
        return self.residuals_mm + self.measurements.length_mm + self.params.dl_mm

    @property
    def rms_um(self) -> float:
        """RMS of the residuals [µm]."""
        return float(np.sqrt(np.mean(self.residuals_mm**2)) * 1e3)

    @property
    def max_abs_um(self) -> float:
        """Largest |residual| [µm]."""
        return float(np.max(np.abs(self.residuals_mm)) * 1e3)


def _check_inputs(meas: BallbarMeasurements, n_params: int) -> None:
    if not isinstance(meas, BallbarMeasurements):
        raise InputError(f"expected BallbarMeasurements, got {type(meas).__name__}")
    if meas.n_poses <= n_params:
        raise InputError(
            f"{meas.n_poses} ball-bar poses for {n_params} parameters: "
            f"at least {n_params + 1} are needed"
        )


def solve_ipopt(problem, meas: BallbarMeasurements, center_mm, d0_mm, z0, free_s: bool = False):
    """One IPOPT solve; returns (z, status, iterations, seconds). Raises ConvergenceError."""
    par = pack_parameters(meas.d_mm, meas.length_mm, center_mm, d0_mm)
    lbz = np.array(problem.lbz)
    if free_s:
        slots = problem.layout.axis_slots
        lbz[slots] = -problem.ubz[slots]
    build = getattr(problem.solver, "function", None)  # build a lazy solver untimed
    solver = build() if build is not None else problem.solver
    start = time.perf_counter()
    sol = solver(x0=z0, p=par, lbx=lbz, ubx=problem.ubz)
    seconds = time.perf_counter() - start
    stats = solver.stats()
    status = str(stats.get("return_status", "unknown"))
    z = np.array(sol["x"], dtype=float).reshape(-1)
    if status not in _SUCCESS or not np.all(np.isfinite(z)):
        raise ConvergenceError(
            f"ball-bar fit: IPOPT stopped with status {status} after "
            f"{stats.get('iter_count', '?')} iterations"
        )
    return z, status, int(stats.get("iter_count", -1)), seconds


def _check_sanity_bounds(problem, z: np.ndarray) -> None:
    """ConvergenceError if a variable ended on a finite bound other than a physical one."""
    lower = np.isfinite(problem.lbz) & (z - problem.lbz < 1e-6)
    if problem.layout.axes.bounded:
        lower[problem.layout.axis_slots] = False
    upper = np.isfinite(problem.ubz) & (problem.ubz - z < 1e-6)
    if np.any(lower | upper):
        k = int(np.argmax(lower | upper))
        raise ConvergenceError(
            f"ball-bar fit: {problem.names[k]} ended on its sanity bound; the lengths do not "
            "fit the reduced model (wrong ball centre, units or readings?)"
        )


def fit_ballbar(
    meas: BallbarMeasurements,
    center_mm,
    d0_mm,
    fit_length_offset: bool = False,
    x0=None,
    solver: str = "auto",
    layout: FitLayout = FIT_LAYOUT,
) -> BallbarFit:
    """Identify η = [β′, δq (, δl)] from a ball-bar campaign (eq. 17).

    center_mm: nominal fixed-ball centre q̄ (reduced frame) [mm]; d0_mm: d̄0 [mm];
    x0: start in fit units (default: the nominal machine, x = 0); solver: one of
    SOLVERS; layout: FIT_LAYOUT (the paper's γ model) or SCALE_LAYOUT (module
    docstring).
    Raises InputError for too few poses, ConvergenceError if the solver fails or the
    solution sits on a sanity bound (|θ| = 40°, γ = 60°: the data do not fit).
    """
    if solver not in SOLVERS:
        raise InputError(f"solver: expected one of {', '.join(SOLVERS)}, got {solver!r}")
    if not isinstance(layout, FitLayout):
        raise InputError(f"layout: expected a FitLayout, got {type(layout).__name__}")
    _check_inputs(meas, layout.size(fit_length_offset))
    problem = build_ballbar_problem(meas.n_poses, bool(fit_length_offset), layout)
    bounded = physical_bound(layout)
    centre = frozen_vector(center_mm, 3, "center_mm")
    d0 = frozen_vector(d0_mm, 3, "d0_mm")
    scale = problem.scale
    z0 = (
        np.zeros(problem.n_params)
        if x0 is None
        else frozen_vector(x0, problem.n_params, "x0") / scale
    )
    if solver == "gauss-newton" or (solver == "auto" and meas.n_poses > SYMBOLIC_MAX_POSES):
        return _fit_gauss_newton(problem, meas, centre, d0, z0 * scale)
    for lazy in (problem.jacobian, problem.solver):  # build them untimed, as before
        getattr(lazy, "function", lambda: None)()
    z, status, iterations, seconds = solve_ipopt(problem, meas, centre, d0, z0)
    _check_sanity_bounds(problem, z)
    # IPOPT's barrier leaves a weakly active bound s_i ≥ 0 at s_i ~ tol / multiplier
    # (~1e-4 σ); a few bounded Gauss–Newton steps land exactly on the KKT point.
    start = time.perf_counter()
    x_ipopt = z * scale
    _, J0 = problem.jacobian(x_ipopt, meas.d_mm.T, meas.length_mm, centre, d0)
    norms = np.linalg.norm(np.array(J0), axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    x, active, steps = gauss_newton(
        problem.jacobian,
        x_ipopt[None, :],
        meas.d_mm,
        meas.length_mm[:, None],
        centre,
        d0,
        norms,
        bounded=bounded,
        max_iter=10,
    )
    seconds += time.perf_counter() - start
    x = x[0]
    at_zero = active[0, layout.axis_slots] & bounded
    h, J = problem.jacobian(x, meas.d_mm.T, meas.length_mm, centre, d0)
    residuals = np.array(h, dtype=float).reshape(-1)
    jacobian = np.array(J, dtype=float)
    arrays = (x, residuals, jacobian, at_zero)
    solve = {"status": status, "iterations": iterations, "polish_steps": steps}
    return _ballbar_fit(problem, meas, centre, d0, arrays, solve_time_s=seconds, **solve)


def _fit_gauss_newton(problem, meas: BallbarMeasurements, centre, d0, x0) -> BallbarFit:
    """fit_ballbar by the vectorised bounded Gauss–Newton (calibration.ballbar_fits.lsq)."""
    from calibration.ballbar_fits.lsq import solve_lsq

    layout = problem.layout
    result = solve_lsq(meas.d_mm, meas.length_mm, centre, d0, x0, layout=layout)
    _check_sanity_bounds(problem, result.x / problem.scale)
    at_zero = result.active[list(layout.axis_slots)] & physical_bound(layout)
    arrays = (result.x, result.residuals_mm, result.jacobian, at_zero)
    solve = {"status": GAUSS_NEWTON_STATUS, "iterations": result.steps, "polish_steps": 0}
    solve |= {"solve_time_s": result.seconds, "solver": "gauss-newton"}
    return _ballbar_fit(problem, meas, centre, d0, arrays, **solve)


def _ballbar_fit(problem, meas, centre, d0, arrays, **solve) -> BallbarFit:
    """The read-only BallbarFit of (x, residuals [mm], Jacobian, γ-at-zero flags);
    solve: status, iterations, polish_steps, solve_time_s (and solver)."""
    x, residuals, jacobian, at_zero = arrays
    for arr in arrays:
        arr.setflags(write=False)
    return BallbarFit(
        params=problem.layout.to_params(x, d0),
        x=x,
        names=problem.names,
        residuals_mm=residuals,
        jacobian=jacobian,
        gamma_at_zero=at_zero,
        center_mm=centre,
        d0_mm=d0,
        measurements=meas,
        fit_length_offset=problem.fit_length_offset,
        layout=problem.layout,
        **solve,
    )
