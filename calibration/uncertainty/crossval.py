"""k-fold cross-validation of a calibration: prediction RMS on held-out poses.

The fit RMS of a least-squares calibration is optimistic: the fitted parameters
have absorbed part of the noise. Cross-validation refits without a fold of poses
and predicts the held-out ones; each pose is held out exactly once.

Folds are deterministic, interleaved by pose index: with k folds, fold f holds
the rows f, f + k, f + 2k, … (0-based, file order). A campaign in visiting order
(spiral, hemisphere by hemisphere) then leaves out poses spread over every bar
length and elevation, never a contiguous block.

Ball bar: each fold is refitted by the vectorised bounded Gauss–Newton of
:func:`calibration.ballbar_fits.lsq.solve_lsq` (the solver ``fit_ballbar`` uses for
large campaigns; same layout, same bounds, same δl choice) started at the full
fit; the held-out residuals h_j = ‖p_j − (q̄ + δq)‖ − (l_j + δl) are evaluated
with the fold's parameters.

Expected ratio under white noise (ground truth for a linear model, first order
for the reduced model): with J the fit's Jacobian [m x p] and σ² the noise
variance, E[Σ fit residual²] = σ² (m − p), and the prediction error of a
held-out pose j of fold f has E[e_j²] = σ² (1 + J_j (J_tᵀ J_t)⁻¹ J_jᵀ), J_t the
rows of the training poses. So

    expected ratio = √((1 + mean_j leverage_j) · m / (m − p)),

1.52 for the default campaign (m = 32, p = 9 of the scale model, k = 8): more
than √(m / (m − p)) = 1.18, since a held-out pose's leverage exceeds p / m. Over
simulated default campaigns with noise alone the ratio over its expectation
spreads from 0.82 to 1.21 (5–95 %), 1.32 at 99 %. A ratio well above it says the
residuals carry structure the model lacks: a 10 µm guide bow (the error budget's
straightness) lifts it by ~35 %. Errors that vary from pose to pose like noise
(the 10 mm-pitch periodic error) and errors the parameters absorb (a thermal drift
aliased into the scale, see the repeats of :mod:`calibration.plans.planning`) do not
lift it. Near an active bound (a γ at zero in the paper model) the linear
expectation is approximate.

Position: each fold is refitted by :func:`calibration.position_fits.fit.fit_position`
(least squares) and the held-out 3-D positions are predicted with the fold's
plane model; the ratio is to the fit's 3-D position RMS. The expectation is
given for the plane residuals the fit minimises (leverage formula on the plane
Jacobian, all three limbs' rows of a pose held out together); for the 3-D error it
is approximate: over 100 simulated campaigns (Gaussian 10 µm) the ratio of the mean
squared errors is 1.08 against 1.09 expected at 50 poses, 1.47 against 1.58 at 12.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.fit import BallbarFit
from calibration.ballbar_fits.lsq import LinearBallbarModel, solve_lsq
from calibration.campaigns.measurements import PositionMeasurements
from calibration.position_fits.fit import PositionFit, fit_position
from cpm_model.core.exceptions import CpmError, InputError
from cpm_model.core.jsonable import to_json_builtin
from cpm_model.core.validation import integer
from cpm_model.kinematics.fit_layout import FitLayout
from cpm_model.kinematics.plane_model import PlaneModel

__all__ = [
    "BatchCrossValidation",
    "CrossValidation",
    "DEFAULT_FOLDS",
    "FOLDS_METHOD",
    "cross_validate_ballbar",
    "cross_validate_batch",
    "cross_validate_position",
    "cross_validation_section",
    "expected_ratio",
    "interleaved_folds",
]

DEFAULT_FOLDS = 8
"""Folds of the report's cross-validation (fewer when the campaign is small)."""

FOLDS_METHOD = (
    "interleaved by pose index: fold f holds rows f, f + k, f + 2k, ... (0-based, file "
    "order); each pose is held out once"
)


@dataclass(frozen=True)
class CrossValidation:
    """Result of a k-fold cross-validation.

    folds: the held-out rows of each fold (0-based), k = len(folds); prediction_rms_um:
    RMS over every held-out pose of its prediction error [µm] (ball bar: length;
    position: 3-D distance); fold_rms_um: [k] the same per fold; fit_rms_um: the
    full fit's residual RMS [µm]; ratio: prediction over fit RMS; expected_ratio:
    the white-noise expectation (module docstring); failed: folds whose refit
    failed (excluded); seconds: wall time.
    """

    folds: tuple[tuple[int, ...], ...]
    prediction_rms_um: float
    fold_rms_um: np.ndarray
    fit_rms_um: float
    ratio: float
    expected_ratio: float
    failed: tuple[int, ...]
    seconds: float

    @property
    def k(self) -> int:
        """Number of folds."""
        return len(self.folds)


def interleaved_folds(n_rows: int, k: int) -> tuple[np.ndarray, ...]:
    """The k folds of n_rows poses, interleaved by index (module docstring)."""
    n_rows = integer(n_rows, "n_rows", minimum=2)
    k = integer(k, "k", minimum=2)
    if k > n_rows:
        raise InputError(f"k: {k} folds for {n_rows} poses; expected at most {n_rows}")
    return tuple(np.arange(f, n_rows, k) for f in range(k))


def _rows(folds: Sequence[np.ndarray]) -> tuple[tuple[int, ...], ...]:
    """The folds' held-out rows as plain integers (the results' ``folds``)."""
    return tuple(tuple(int(j) for j in f) for f in folds)


def _folds_for(
    n_rows: int, n_params: int, k: int | None, rows_per_pose: int = 1
) -> tuple[np.ndarray, ...] | None:
    """The folds, k reduced (from DEFAULT_FOLDS) until every training set is redundant."""
    if k is not None:
        folds = interleaved_folds(n_rows, k)
        train = n_rows - max(f.size for f in folds)
        if train * rows_per_pose <= n_params:
            raise InputError(
                f"k: {k} folds leave {train} training poses for {n_params} parameters; "
                "expected more rows than parameters"
            )
        return folds
    for k_try in range(min(DEFAULT_FOLDS, n_rows), 1, -1):
        folds = interleaved_folds(n_rows, k_try)
        if (n_rows - max(f.size for f in folds)) * rows_per_pose > n_params:
            return folds
    return None


def expected_ratio(
    jacobian: ArrayLike, folds: Iterable[Sequence[int] | np.ndarray], rows_per_pose: int = 1
) -> float:
    """√((1 + mean leverage of the held-out rows) · n / (n − p)) (module docstring).

    jacobian: [n x p] rows; folds: held-out pose indices; rows_per_pose: rows of a
    pose (position: 3, limb-major blocks of n / 3 rows).
    """
    J = np.asarray(jacobian, dtype=float)
    n, p = J.shape
    m = n // rows_per_pose
    lev = []
    for fold in folds:
        rows = np.concatenate([fold + i * m for i in range(rows_per_pose)])
        keep = np.ones(n, dtype=bool)
        keep[rows] = False
        A = J[keep]
        norms = np.linalg.norm(A, axis=0)
        norms = np.where(norms > 0, norms, 1.0)
        pinv = np.linalg.pinv((A / norms).T @ (A / norms))
        Jh = J[rows] / norms
        lev.append(np.einsum("ij,jk,ik->i", Jh, pinv, Jh))
    mean_lev = float(np.mean(np.concatenate(lev)))
    return math.sqrt((1.0 + mean_lev) * n / (n - p))


def _result(
    folds: Sequence[np.ndarray],
    errors: Sequence[np.ndarray | None],
    fit_rms_um: float,
    expected: float,
    failed: Sequence[int],
    start: float,
) -> CrossValidation:
    held = [e for e in errors if e is not None]
    all_sq = np.concatenate([e**2 for e in held]) if held else np.array([np.nan])
    fold_rms = np.array([np.nan if e is None else math.sqrt(np.mean(e**2)) for e in errors])
    pred = math.sqrt(float(np.mean(all_sq))) * 1e3
    fold_rms = fold_rms * 1e3
    fold_rms.setflags(write=False)
    return CrossValidation(
        folds=_rows(folds),
        prediction_rms_um=pred,
        fold_rms_um=fold_rms,
        fit_rms_um=float(fit_rms_um),
        ratio=pred / fit_rms_um if fit_rms_um > 0 else math.inf,
        expected_ratio=expected,
        failed=tuple(failed),
        seconds=time.perf_counter() - start,
    )


def cross_validate_ballbar(fit: BallbarFit, k: int | None = None) -> CrossValidation | None:
    """k-fold prediction RMS of a ball-bar fit (module docstring); None when the campaign
    is too small for any redundant training set. k: folds (default: DEFAULT_FOLDS, fewer
    for small campaigns)."""
    if not isinstance(fit, BallbarFit):
        raise InputError(f"fit: expected a BallbarFit, got {type(fit).__name__}")
    start = time.perf_counter()
    meas = fit.measurements
    m, p = meas.n_poses, len(fit.names)
    folds = _folds_for(m, p, k)
    if folds is None:
        return None
    d, length = np.asarray(meas.d_mm), np.asarray(meas.length_mm)
    errors: list[np.ndarray | None] = []
    failed: list[int] = []
    for f, held in enumerate(folds):
        keep = np.ones(m, dtype=bool)
        keep[held] = False
        try:
            res = solve_lsq(
                d[keep], length[keep], fit.center_mm, fit.d0_mm, fit.x, layout=fit.layout
            )
        except CpmError:
            errors.append(None)
            failed.append(f)
            continue
        model = LinearBallbarModel(res.x, fit.center_mm, fit.d0_mm, fit.layout)
        h = model.residuals_mm(d[held], length[held])
        errors.append(np.asarray(h, dtype=float).reshape(-1))
    expected = expected_ratio(fit.jacobian, folds)
    return _result(folds, errors, fit.rms_um, expected, failed, start)


def cross_validate_position(fit: PositionFit, k: int | None = None) -> CrossValidation | None:
    """k-fold prediction RMS of the 3-D positions of a position fit (module docstring);
    None when the campaign is too small."""
    if not isinstance(fit, PositionFit):
        raise InputError(f"fit: expected a PositionFit, got {type(fit).__name__}")
    start = time.perf_counter()
    meas = fit.measurements
    m = meas.n_poses
    folds = _folds_for(m, 12, k, rows_per_pose=3)
    if folds is None:
        return None
    d0 = np.asarray(fit.params.d0_mm, dtype=float)
    errors: list[np.ndarray | None] = []
    failed: list[int] = []
    for f, held in enumerate(folds):
        keep = np.ones(m, dtype=bool)
        keep[held] = False
        train = PositionMeasurements(d_mm=meas.d_mm[keep], p_mm=meas.p_mm[keep])
        try:
            sub = fit_position(train, d0, method="least-squares")
        except CpmError:
            errors.append(None)
            failed.append(f)
            continue
        pred = PlaneModel(sub.params).forward(meas.d_mm[held])
        errors.append(np.linalg.norm(meas.p_mm[held] - pred, axis=1))
    expected = expected_ratio(fit.jacobian, folds, rows_per_pose=3)
    return _result(folds, errors, fit.rms_um, expected, failed, start)


def cross_validation_section(cv: CrossValidation | None, what: str) -> dict:
    """The ``report.cross_validation`` object (JSON-able); what: the prediction error."""
    if cv is None:
        return {
            "k": None,
            "prediction_rms_um": None,
            "note": "too few poses for a training set with more rows than parameters",
        }
    return {
        "k": cv.k,
        "folds": FOLDS_METHOD,
        "fold_rows": [list(f) for f in cv.folds],
        "prediction_error": what,
        "prediction_rms_um": to_json_builtin(cv.prediction_rms_um),
        "fold_prediction_rms_um": to_json_builtin(np.asarray(cv.fold_rms_um)),
        "fit_rms_um": to_json_builtin(cv.fit_rms_um),
        "ratio": to_json_builtin(cv.ratio),
        "expected_ratio_white_noise": to_json_builtin(cv.expected_ratio),
        "failed_folds": list(cv.failed),
        "seconds": cv.seconds,
        "explanation": (
            "each fold is refitted without its poses and predicts them; ratio = prediction "
            "RMS / fit RMS. Under white noise alone the ratio is expected near "
            "sqrt((1 + mean leverage of the held-out poses) * n / (n - p)) (linearised); "
            "well above it, the residuals carry structure the model lacks"
        ),
    }


@dataclass(frozen=True)
class BatchCrossValidation:
    """k-fold cross-validation of many ball-bar datasets of one shape (batch path).

    prediction_ms_um2: [S] mean squared prediction error over every held-out pose
    [µm²]; fit_ms_um2: [S] mean squared residual of the full fit [µm²]; converged:
    [S] the full fit and every fold converged; folds: as :func:`interleaved_folds`,
    k = len(folds).
    """

    folds: tuple[tuple[int, ...], ...]
    prediction_ms_um2: np.ndarray
    fit_ms_um2: np.ndarray
    converged: np.ndarray
    seconds: float

    @property
    def k(self) -> int:
        """Number of folds."""
        return len(self.folds)

    @property
    def ratio(self) -> np.ndarray:
        """[S] prediction RMS over fit RMS."""
        return np.sqrt(self.prediction_ms_um2 / self.fit_ms_um2)


def cross_validate_batch(
    d_mm: ArrayLike,
    length_mm: ArrayLike,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    layout: FitLayout,
    k: int = DEFAULT_FOLDS,
    x0: ArrayLike | None = None,
) -> BatchCrossValidation:
    """The cross-validation of :func:`cross_validate_ballbar` for S datasets at once.

    d_mm: [m x 3] readings shared by the datasets; length_mm: [S x m] [mm]; layout:
    the fit layout (bounded as ``fit_ballbar``); x0: start of the fits (default the
    nominal machine; each fold starts at its dataset's full fit). The full fit and
    the folds' refits are :func:`calibration.ballbar_fits.batch.fit_ballbar_batch` (compiled
    bounded Gauss–Newton, the same KKT point as ``fit_ballbar``).
    """
    from calibration.ballbar_fits.batch import fit_ballbar_batch

    start = time.perf_counter()
    d = np.asarray(d_mm, dtype=float)
    lengths = np.atleast_2d(np.asarray(length_mm, dtype=float))
    m = d.shape[0]
    folds = interleaved_folds(m, k)
    full = fit_ballbar_batch(d, lengths, center_mm, d0_mm, x0=x0, layout=layout)
    x_full = np.asarray(full.x)
    converged = np.array(full.converged, dtype=bool)
    sq = np.zeros(lengths.shape[0])
    for held in folds:
        keep = np.ones(m, dtype=bool)
        keep[held] = False
        sub = fit_ballbar_batch(
            d[keep], lengths[:, keep], center_mm, d0_mm, x0=x_full, layout=layout
        )
        converged &= np.asarray(sub.converged, dtype=bool)
        for s in range(lengths.shape[0]):
            model = LinearBallbarModel(sub.x[s], center_mm, d0_mm, layout)
            h = model.residuals_mm(d[held], lengths[s, held])
            sq[s] += float(np.sum(np.asarray(h) ** 2))
    pred = sq / m * 1e6
    fit_ms = np.asarray(full.rms_um) ** 2
    for arr in (pred, fit_ms, converged):
        arr.setflags(write=False)
    return BatchCrossValidation(
        folds=_rows(folds),
        prediction_ms_um2=pred,
        fit_ms_um2=fit_ms,
        converged=converged,
        seconds=time.perf_counter() - start,
    )
