"""Fast path for many ball-bar calibrations: batched, compiled Gauss–Newton.

Monte Carlo studies and measurement planning run thousands of calibrations of one
problem shape (m poses, δl fitted or not). This module solves them all at once:

- one Gauss–Newton step per dataset is a single CasADi function, the problem's
  residual and Jacobian (``calibration.ballbar_fits.problem``, measurements as inputs)
  followed by the exact bounded least-squares step of ``calibration.ballbar_fits._gauss_newton``
  (the step ``fit_ballbar`` polishes with and ``monte_carlo_ballbar`` refits with);
- ``_STEPS_PER_CALL`` steps are chained into one function, so a call runs a whole
  fit without returning to Python, and ``Function.map`` spreads the datasets over
  the cores (``"thread"``);
- by default the functions are generated as C and compiled into a cached shared
  library (`cpm_model.core.compiled_c.compile_function`, re-exported here), built once per
  shape and machine; without a compiler (or when the build fails) the same functions
  run in CasADi's virtual machine (``compiled=False`` forces that path).

Everything symbolic is built once per problem shape (cached), never per dataset.
The answer is the same as :func:`calibration.ballbar_fits.fit.fit_ballbar` (IPOPT + the
same bounded Gauss–Newton polish), which stays the reference solver; unlike it,
the batch path does not check the sanity bounds (|θ| ≤ 40°): it is meant for
datasets known to be well posed (simulations). Starts at x0 = 0 (the nominal
machine) by default; in s = 1 − cos γ that start is not a saddle (see
``calibration.ballbar_fits.problem``).
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from calibration.ballbar_fits._gauss_newton import STEP_TOL, gn_update_expr, physical_bound
from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.simulation import ballbar_lengths_mm, ballbar_pattern
from cpm_model.core.compiled_c import compile_function, evaluate
from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.validation import noise_level_um, positive_int
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, FitLayout
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "BatchEngine",
    "BatchFit",
    "BatchMonteCarlo",
    "batch_engine",
    "compile_function",
    "fit_ballbar_batch",
    "monte_carlo_batch",
]

_STEPS_PER_CALL = 6
"""Gauss–Newton steps chained in one call (a fit from the nominal machine takes ~5)."""

_MAX_ITER = 30
_SERIAL_BELOW = 64
"""Datasets below this count are solved on one thread (thread start-up dominates)."""


# ---------------------------------------------------------------- the engine
@dataclass(frozen=True, eq=False)
class BatchEngine:
    """Gauss–Newton solve of one problem shape (one dataset; map it for more).

    solve: (x0[p], d_mm[3 x m], length_mm[m], center_mm[3], d0_mm[3], bounded) →
    (x[p], active[p], step_max[1 x K], ssr_mm2): K = ``steps_per_call`` chained
    steps from x0 (bounded 1: s_i ≥ 0; 0: free), the Jacobian columns scaled by
    their norms at x0; the scaled step sizes (≈ mm of residual); Σ h² at x [mm²].
    compiled: a C library (else CasADi's virtual machine).
    """

    n_poses: int
    fit_length_offset: bool
    steps_per_call: int
    solve: ca.Function
    compiled: bool

    @property
    def n_params(self) -> int:
        """Number of fit variables p (9, or 10 with δl)."""
        return FIT_LAYOUT.size(self.fit_length_offset)

    def mapped(self, n_datasets: int) -> ca.Function:
        """``solve`` mapped over k = n_datasets datasets (cached per size; on all cores
        from ``_SERIAL_BELOW`` datasets): every input horizontally stacked, x0 [p x k],
        d_mm [3 x m k], length_mm [m x k], center_mm [3 x k], d0_mm [3 x k], bounded [1 x k]."""
        return _mapped(self, int(n_datasets))


@lru_cache(maxsize=16)
def _symbolic_solve(m: int, fit_length_offset: bool) -> ca.Function:
    """The SX step (Jacobian + bounded GN update) chained into the MX solve, once per shape."""
    problem = build_ballbar_problem(m, fit_length_offset)
    p = problem.n_params
    x = ca.SX.sym("x", p)
    d = ca.SX.sym("d_mm", 3, m)
    length = ca.SX.sym("length_mm", m)
    centre = ca.SX.sym("center_mm", 3)
    d0 = ca.SX.sym("d0_mm", 3)
    norms = ca.SX.sym("norms", p)
    bounded = ca.SX.sym("bounded")
    data = [d, length, centre, d0]
    h, J = problem.jacobian(x, *data)
    tag = f"{m}{'_dl' if fit_length_offset else ''}"
    col = ca.sqrt(ca.sum1(J * J)).T
    norms_fun = ca.Function(f"ballbar_gn_norms_{tag}", [x, *data], [ca.if_else(col > 0, col, 1.0)])
    x_next, active, step_max, _ = gn_update_expr(x, h, J, norms, bounded)
    step = ca.Function(
        f"ballbar_gn_step_{tag}", [x, *data, norms, bounded], [x_next, active, step_max]
    )

    names = ["x0", "d_mm", "length_mm", "center_mm", "d0_mm", "bounded"]
    symbols = (x, *data, bounded)
    args = [ca.MX.sym(name, s.sparsity()) for name, s in zip(names, symbols, strict=True)]
    x0, mx_data, flag = args[0], args[1:5], args[5]
    scale = norms_fun(x0, *mx_data)
    xk, active_k, steps = x0, None, []
    for _ in range(_STEPS_PER_CALL):
        xk, active_k, size = step(xk, *mx_data, scale, flag)
        steps.append(size)
    ssr = ca.sumsqr(problem.residual(xk, *mx_data))
    return ca.Function(
        f"ballbar_gn_solve_{tag}",
        args,
        [xk, active_k, ca.horzcat(*steps), ssr],
        names,
        ["x", "active", "step_max", "ssr_mm2"],
    )


@lru_cache(maxsize=32)
def _engine(m: int, fit_length_offset: bool, compiled: bool) -> BatchEngine:
    solve = _symbolic_solve(m, fit_length_offset)
    if compiled:
        loaded = compile_function([solve], f"cpm_{solve.name()}")
        if loaded is None:
            return _engine(m, fit_length_offset, False)
        solve = loaded[solve.name()]
    return BatchEngine(m, fit_length_offset, _STEPS_PER_CALL, solve, compiled)


def batch_engine(n_poses: int, fit_length_offset: bool = False, compiled=None) -> BatchEngine:
    """The engine for n_poses poses, built once per (shape, compiled) and cached.

    compiled: None (default) compiles when a C compiler works, else falls back to
    CasADi's virtual machine; True requires the compiled path (InputError without a
    compiler); False uses the virtual machine.
    """
    if compiled is not None and not isinstance(compiled, bool):
        raise InputError(f"compiled: expected None, True or False, got {compiled!r}")
    engine = _engine(int(n_poses), bool(fit_length_offset), compiled is not False)
    if compiled is True and not engine.compiled:
        raise InputError(
            "compiled=True: no working C compiler (tried $CC, then cc); install one or "
            "pass compiled=None to fall back to CasADi's virtual machine"
        )
    return engine


@lru_cache(maxsize=64)
def _mapped(engine: BatchEngine, n: int) -> ca.Function:
    if n == 1:
        return engine.solve
    threads = 1 if n < _SERIAL_BELOW else min(os.cpu_count() or 1, n)
    if threads == 1:
        return engine.solve.map(n)
    # every input mapped: with shared (reduce_in) inputs the threaded map measured
    # 2-3x slower per dataset than the serial one (casadi 3.8.2)
    return engine.solve.map(n, "thread", threads)


_evaluate = evaluate

_PER_THREAD = threading.local()


def _evaluate_one(fun: ca.Function, *inputs) -> list[np.ndarray]:
    """`evaluate` for the one-dataset solve, through a FunctionBuffer with input and
    output arrays kept per function and thread (making them, and pointing the buffer
    at new arrays, costs as much as the compiled fit): the inputs are copied in, and
    the outputs are overwritten by the next call on the same thread."""
    runners = getattr(_PER_THREAD, "runners", None)
    if runners is None:
        runners = _PER_THREAD.runners = {}
    runner = runners.get(fun)
    if runner is None:
        buffer, run = fun.buffer()
        args = [np.empty(fun.nnz_in(i)) for i in range(fun.n_in())]
        outputs = [np.empty(fun.nnz_out(i)) for i in range(fun.n_out())]
        for i, arr in enumerate(args):
            buffer.set_arg(i, arr)  # type: ignore[call-arg, arg-type]
        for i, arr in enumerate(outputs):
            buffer.set_res(i, arr)  # type: ignore[call-arg, arg-type]
        runner = runners[fun] = (buffer, run, args, outputs)
    buffer, run, args, outputs = runner
    for i, (arg, value) in enumerate(zip(args, inputs, strict=True)):
        if np.size(value) != arg.size:
            raise InputError(f"{fun.name()}: input {i} has {np.size(value)} values, not {arg.size}")
        arg[:] = np.ravel(value)  # C order: CasADi's column-major nonzeros
    run()
    if buffer.ret() != 0:
        raise ConvergenceError(f"{fun.name()}: evaluation failed (code {buffer.ret()})")
    return outputs


# ---------------------------------------------------------------- results
@dataclass(frozen=True)
class BatchFit:
    """k ball-bar calibrations of one shape (fit units, ``names`` order).

    x: [k x p] fitted variables (s_i = 1 − cos γ_i ≥ 0 when bounded; rad; mm);
    converged: [k] the last step was below the tolerance; iterations: [k] Gauss–Newton
    steps to convergence (``max_iter`` + 1 if not converged); gamma_at_zero: [k x 3]
    the bound s_i ≥ 0 is active; rms_um: [k] residual RMS at x [µm];
    bounded: s_i ≥ 0 imposed; compiled: the C path was used; seconds: wall time;
    layout: the fit layout x is in.
    """

    x: np.ndarray
    converged: np.ndarray
    iterations: np.ndarray
    gamma_at_zero: np.ndarray
    rms_um: np.ndarray
    names: tuple[str, ...]
    d0_mm: np.ndarray
    bounded: bool
    compiled: bool
    seconds: float
    layout: FitLayout = FIT_LAYOUT

    @property
    def n_fits(self) -> int:
        """Number of datasets k."""
        return int(self.x.shape[0])

    @property
    def gamma_rad(self) -> np.ndarray:
        """[k x 3] γ_i = arccos(1 − s_i) ≥ 0 [rad] (s clipped at 0; the scale model:
        the interpretation arccos k_i, NaN where k_i > 1)."""
        return self.layout.gamma_rad(self.x)

    def params(self, index: int) -> ReducedParams:
        """ReducedParams of fit ``index`` (reduced frame)."""
        return self.layout.to_params(self.x[index], self.d0_mm)


@dataclass(frozen=True)
class BatchMonteCarlo:
    """Simulated campaigns of one true machine, each refitted (``monte_carlo_batch``).

    fits: the refits; x_true: [p] the truth in fit units (|γ|), None for a plane
    truth (its parameters are not the fit variables); noise_um: half-width of the
    uniform length noise [µm]; seconds: wall time of simulation + refits.
    """

    fits: BatchFit
    x_true: np.ndarray | None
    noise_um: float
    seed: int | None
    seconds: float

    @property
    def mean(self) -> np.ndarray:
        """[p] mean of the converged refits."""
        return self.fits.x[self.fits.converged].mean(axis=0)

    @property
    def std(self) -> np.ndarray:
        """[p] sample standard deviation (ddof = 1) of the converged refits."""
        return self.fits.x[self.fits.converged].std(axis=0, ddof=1)


# ---------------------------------------------------------------- inputs
def _array(value, name: str, what: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected {what}, got {value!r}") from None
    if not np.isfinite(arr).all():
        raise InputError(f"{name}: expected finite numbers ({what})")
    return arr


def _inputs(d_mm, length_mm, center_mm, d0_mm, x0, n_params):
    """(d [m x 3] shared or [k x m x 3], lengths [k x m], centre, d̄0, x0 [k x p])."""
    d = _array(d_mm, "d_mm", "[n x 3] or [k x n x 3] readings in mm")
    lengths = _array(length_mm, "length_mm", "[n] or [k x n] lengths in mm")
    if d.ndim not in (2, 3) or d.shape[-1] != 3:
        raise InputError(f"d_mm: expected [n x 3] or [k x n x 3] readings, got shape {d.shape}")
    m = d.shape[-2]
    if lengths.ndim == 1:
        lengths = lengths[None, :]
    if lengths.ndim != 2 or lengths.shape[1] != m or lengths.shape[0] < 1:
        raise InputError(f"length_mm: expected [k x {m}] lengths, got shape {lengths.shape}")
    if np.any(lengths <= 0):
        raise InputError("length_mm: expected positive lengths")
    k = lengths.shape[0]
    if d.ndim == 3 and d.shape[0] != k:
        raise InputError(f"d_mm: {d.shape[0]} datasets of readings for {k} of lengths")
    if m <= n_params:
        raise InputError(
            f"{m} ball-bar poses for {n_params} parameters: at least {n_params + 1} are needed"
        )
    centre = _array(center_mm, "center_mm", "3 numbers x,y,z in mm").reshape(-1)
    d0 = _array(d0_mm, "d0_mm", "3 offsets in mm").reshape(-1)
    if centre.shape != (3,) or d0.shape != (3,):
        raise InputError("center_mm, d0_mm: expected 3 numbers each [mm]")
    if x0 is None:
        start = np.zeros((k, n_params))
    else:
        start = _array(x0, "x0", f"[{n_params}] or [k x {n_params}] fit variables")
        if start.shape == (n_params,):
            start = np.tile(start, (k, 1))
        if start.shape != (k, n_params):
            raise InputError(f"x0: expected [{n_params}] or [{k} x {n_params}], got {start.shape}")
    return d, lengths, centre, d0, start


def _check_layout(layout) -> None:
    """InputError unless the layout's reading factor is the engine's c_i = 1 − v_i.

    The engine is built from the paper's layout; layouts with that factor (the paper's
    and the scale model) share its residuals and differ only in bounds.
    """
    if not isinstance(layout, FitLayout):
        raise InputError(f"layout: expected a FitLayout, got {type(layout).__name__}")
    if not _engine_factor(layout):
        raise InputError(
            f"layout: {type(layout.axes).__name__} has another reading factor than the "
            "batch engine's c = 1 - v; fit it with fit_ballbar"
        )


@lru_cache(maxsize=16)
def _engine_factor(layout: FitLayout) -> bool:
    """The layout's reading factor is the engine's (exactly, at three probe values);
    cached per layout (the comparison costs more than a compiled fit's step)."""
    probe = np.array([-0.25, 1e-3, 0.125])
    return bool(np.array_equal(layout.axes.factor(probe), FIT_LAYOUT.axes.factor(probe)))


def _solve(engine, d, lengths, centre, d0, start, bounded, max_iter, layout=FIT_LAYOUT):
    """Chained Gauss–Newton calls until every dataset converged or max_iter steps.

    Arrays are dataset-major and C-ordered, which is CasADi's column-major layout of
    the mapped inputs: x [k x p] ≡ [p x k], d [k x m x 3] ≡ [3 x m k].
    """
    k, m = lengths.shape
    if k == 1 and d.ndim == 2:
        return _solve_one(engine, d, lengths, centre, d0, start, bounded, max_iter, layout)
    slots = layout.axis_slots
    x = np.array(start, dtype=float)
    if bounded:
        x[:, slots] = np.clip(x[:, slots], 0.0, None)
    active = np.zeros(x.shape, dtype=bool)
    iterations = np.full(k, max_iter + 1)
    ssr = np.full(k, np.nan)
    todo = np.arange(k)
    per_call = engine.steps_per_call
    flag = np.array([1.0 if bounded else 0.0])
    for call in range(math.ceil(max_iter / per_call)):
        n = todo.size
        sel = slice(None) if n == k else todo  # no copies on the first call
        if n == 1:  # one dataset: the arrays already have the unmapped layout
            shared = (d if d.ndim == 2 else d[sel], centre, d0, flag)
        else:
            shared = (
                np.broadcast_to(d, (n, m, 3)) if d.ndim == 2 else d[sel],
                np.broadcast_to(centre, (n, 3)),
                np.broadcast_to(d0, (n, 3)),
                np.full(n, flag),
            )
        fun, run = (engine.solve, _evaluate_one) if n == 1 else (engine.mapped(n), _evaluate)
        xs, act, steps, sums = run(fun, x[sel], shared[0], lengths[sel], *shared[1:])
        x[sel] = xs.reshape(n, -1)
        active[sel] = act.reshape(n, -1) > 0.5
        ssr[sel] = sums
        below = steps.reshape(n, per_call) < STEP_TOL
        done = below.any(axis=1) & np.isfinite(sums)
        first = np.argmax(below, axis=1) + 1 + call * per_call
        iterations[todo[done]] = np.minimum(first[done], max_iter + 1)
        todo = todo[~done]
        if todo.size == 0:
            break
    return x, iterations <= max_iter, iterations, active, ssr


def _solve_one(engine, d, lengths, centre, d0, start, bounded, max_iter, layout):
    """`_solve` for one dataset: the same calls and answer, its bookkeeping on Python
    scalars (two dozen numpy operations on arrays of one row cost as much as the
    compiled fit)."""
    x = np.array(start[0], dtype=float)
    if bounded:
        slots = layout.axis_slots
        x[slots] = np.clip(x[slots], 0.0, None)
    flag = np.array([1.0 if bounded else 0.0])
    per_call = engine.steps_per_call
    iterations = max_iter + 1
    for call in range(math.ceil(max_iter / per_call)):
        xs, act, steps, sums = _evaluate_one(engine.solve, x, d, lengths, centre, d0, flag)
        x = xs.copy()  # the buffer's output: the next call overwrites it
        below = [k for k, step in enumerate(steps.tolist()) if step < STEP_TOL]
        if below and math.isfinite(sums[0]):
            iterations = min(below[0] + 1 + call * per_call, max_iter + 1)
            break
    iterations_arr = np.array([iterations])
    active = (act > 0.5).reshape(1, -1)
    return x.reshape(1, -1), iterations_arr <= max_iter, iterations_arr, active, sums.copy()


def fit_ballbar_batch(
    d_mm,
    length_mm,
    center_mm,
    d0_mm,
    x0=None,
    bounded: bool | None = None,
    fit_length_offset: bool = False,
    compiled=None,
    max_iter: int = _MAX_ITER,
    layout: FitLayout = FIT_LAYOUT,
) -> BatchFit:
    """Fit k ball-bar datasets of one shape at once (module docstring).

    d_mm: [n x 3] readings shared by every dataset, or [k x n x 3]; length_mm: [n]
    (k = 1) or [k x n] [mm]; center_mm: nominal fixed-ball centre q̄ [mm]; d0_mm:
    d̄0 [mm]; x0: start, [p] or [k x p] fit units (default 0, the nominal machine);
    bounded: impose s_i = 1 − cos γ_i ≥ 0 (default: as the layout, i.e. as
    ``fit_ballbar``: bounded for the paper's FIT_LAYOUT, free for SCALE_LAYOUT);
    compiled: see :func:`batch_engine`. Non-converged datasets are flagged, not raised.
    """
    max_iter = positive_int(max_iter, "max_iter")
    _check_layout(layout)
    bounded = physical_bound(layout) if bounded is None else bool(bounded)
    start_time = time.perf_counter()
    n_params = layout.size(fit_length_offset)
    d, lengths, centre, d0, start = _inputs(d_mm, length_mm, center_mm, d0_mm, x0, n_params)
    m = lengths.shape[1]
    engine = batch_engine(m, fit_length_offset, compiled)
    x, converged, iterations, active, ssr = _solve(
        engine, d, lengths, centre, d0, start, bounded, max_iter, layout
    )
    rms_um = np.sqrt(ssr / m) * 1e3
    at_zero = active[:, layout.axis_slots] & bounded
    for arr in (x, converged, iterations, at_zero, rms_um, d0):
        arr.setflags(write=False)
    problem = build_ballbar_problem(m, fit_length_offset, layout)
    return BatchFit(
        x=x,
        converged=converged,
        iterations=iterations,
        gamma_at_zero=at_zero,
        rms_um=rms_um,
        names=problem.names,
        d0_mm=d0,
        bounded=bool(bounded),
        compiled=engine.compiled,
        seconds=time.perf_counter() - start_time,
        layout=layout,
    )


def monte_carlo_batch(
    truth: ReducedParams | PlaneParams,
    machine: MachineSpec,
    n_runs: int = 10_000,
    noise_um: float | None = None,
    seed: int | None = 0,
    center_mm=None,
    radii_mm=None,
    n: int | None = None,
    x0=None,
    bounded: bool | None = None,
    fit_length_offset: bool = False,
    compiled=None,
    layout: FitLayout = FIT_LAYOUT,
) -> BatchMonteCarlo:
    """Simulate n_runs ball-bar campaigns of ``truth`` on `machine` and calibrate each one.

    The campaigns are those of :func:`calibration.campaigns.simulation.simulate_ballbar` (the
    pattern of ``ballbar_pattern(machine, center_mm, radii_mm, n)``, None for the
    machine's ``[ballbar]``; noise uniform in ±noise_um, None for its accuracy,
    drawn as one [n_runs x n] array from ``default_rng(seed)``, so run 0 is
    ``simulate_ballbar(truth, machine, ..., seed=seed)``); each is fitted from x0
    (default: the nominal machine) by :func:`fit_ballbar_batch`.
    """
    n_runs = positive_int(n_runs, "n_runs")
    noise = noise_level_um(machine.ballbar.accuracy_um if noise_um is None else noise_um)
    start_time = time.perf_counter()
    center_mm = machine.ballbar.pivot_mm if center_mm is None else center_mm
    pattern = ballbar_pattern(machine, center_mm, radii_mm, n, d0_mm=truth.d0_mm)
    exact = ballbar_lengths_mm(truth, pattern.d_mm, center_mm)
    rng = np.random.default_rng(seed)
    lengths = exact + rng.uniform(-noise, noise, (n_runs, exact.size)) * 1e-3
    fits = fit_ballbar_batch(
        pattern.d_mm,
        lengths,
        center_mm,
        truth.d0_mm,
        x0=x0,
        bounded=bounded,
        fit_length_offset=fit_length_offset,
        compiled=compiled,
        layout=layout,
    )
    x_true = None
    if isinstance(truth, ReducedParams):
        x_true = layout.from_params(truth, fit_length_offset)
        x_true.setflags(write=False)
    return BatchMonteCarlo(
        fits=fits,
        x_true=x_true,
        noise_um=noise,
        seed=seed,
        seconds=time.perf_counter() - start_time,
    )
