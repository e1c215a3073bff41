"""Checks of a measurement campaign before a fit: enough distinct poses, full rank.

Each raises InputError, one line naming the measurement file, the repeated rows or
the parameters the poses cannot identify.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.problem import build_ballbar_problem
from calibration.campaigns.fast_checks import duplicate_rows, tall_svd
from calibration.campaigns.measurements import BallbarMeasurements, PositionMeasurements
from cpm_model.core.exceptions import InputError

__all__ = ["check_ballbar_campaign", "check_position_campaign"]

_RANK_TOL = 1e-9
"""σ_min / σ_max of the column-scaled Jacobian below which a direction is unidentifiable."""

_NULL_SHARE = 0.05
"""A parameter is named unidentifiable when its share of a null direction exceeds this."""

_BALLBAR_LABELS = {
    "s1": "gamma1",
    "s2": "gamma2",
    "s3": "gamma3",
    "theta_x": "theta_x",
    "theta_y": "theta_y",
    "theta_z": "theta_z",
    "dq_x": "dq_x",
    "dq_y": "dq_y",
    "dq_z": "dq_z",
    "dl": "dl",
}
"""Parameter names (file units) of the ball-bar fit variables."""


def _too_few_distinct(
    path: str, n: int, distinct: int, dup: tuple[int, int] | None, need: int, what: str
) -> None:
    if distinct >= need:
        return
    repeated = f" (data rows {dup[0]} and {dup[1]} are the same pose)" if dup else ""
    raise InputError(
        f"{path}: {n} rows but only {distinct} distinct poses{repeated}; {what} needs at "
        f"least {need} distinct poses"
    )


def check_ballbar_campaign(
    meas: BallbarMeasurements,
    path: str,
    center_mm: ArrayLike,
    fit_length_offset: bool,
    d0_mm: ArrayLike,
) -> None:
    """Enough distinct poses, and a full-rank Jacobian at the nominal machine (eq. 16)
    of nominal offsets d0_mm [mm].

    Raises InputError naming the file and the parameters the poses cannot identify.
    """
    n_params = 10 if fit_length_offset else 9
    if meas.n_poses <= n_params:
        raise InputError(
            f"{path}: {meas.n_poses} poses for {n_params} unknowns; the ball-bar calibration "
            f"needs more poses than unknowns (at least {n_params + 1})"
        )
    distinct, dup = duplicate_rows(meas.d_mm)
    _too_few_distinct(path, meas.n_poses, distinct, dup, n_params + 1, "the ball-bar calibration")
    problem = build_ballbar_problem(meas.n_poses, bool(fit_length_offset))
    _, jac = problem.jacobian(
        np.zeros(n_params),
        meas.d_mm.T,
        meas.length_mm,
        np.asarray(center_mm),
        np.array(d0_mm, dtype=float),
    )
    names = [_BALLBAR_LABELS[name] for name in problem.names]
    _check_rank(np.array(jac, dtype=float), names, path, "ball-bar")


def _check_rank(jac: np.ndarray, names: list[str], path: str, what: str) -> None:
    """InputError naming the parameters in the null space of the column-scaled J."""
    norms = np.linalg.norm(jac, axis=0)
    scaled = jac / np.where(norms > 0, norms, 1.0)
    _, sv, vt = tall_svd(scaled)
    null = sv <= _RANK_TOL * sv[0] if sv[0] > 0 else np.ones(sv.size, dtype=bool)
    if not np.any(null) and np.all(norms > 0):
        return
    share = np.max(np.abs(vt[null]), axis=0) if np.any(null) else np.zeros(len(names))
    bad = [n for n, s, c in zip(names, share, norms, strict=True) if s > _NULL_SHARE or c == 0]
    rank = int(np.sum(~null))
    raise InputError(
        f"{path}: degenerate poses, the {what} Jacobian has rank {rank} of {len(names)}: "
        f"{', '.join(bad)} cannot be identified; use poses spread over the workspace"
    )


def check_position_campaign(meas: PositionMeasurements, path: str) -> None:
    """At least 4 distinct poses, and per limb a differenced eq. 11 system of rank 3."""
    distinct, dup = duplicate_rows(np.column_stack([meas.d_mm, meas.p_mm]))
    if meas.n_poses < 4:
        raise InputError(
            f"{path}: {meas.n_poses} poses; the position calibration needs at least 4 "
            "(4 per limb, eq. 13)"
        )
    _too_few_distinct(path, meas.n_poses, distinct, dup, 4, "the position calibration")
    p, d = meas.p_mm, meas.d_mm
    for i, axis in enumerate("XYZ"):
        if np.ptp(d[:, i]) <= 1e-9 * max(1.0, float(np.max(np.abs(d[:, i])))):
            raise InputError(
                f"{path}: column d{i + 1}_mm is constant ({d[0, i]:g} mm): limb {i + 1} ({axis}) "
                f"gamma{i + 1} and n{i + 1} cannot be identified (they only act through "
                f"d{i + 1}); move actuator {i + 1} between poses"
            )
        system = np.column_stack([p - p.mean(0), -(d[:, i] - d[:, i].mean())])
        _, sv, _ = tall_svd(system / np.maximum(np.abs(system).max(0), 1e-300))
        if sv[2] <= _RANK_TOL * sv[0]:  # rank 3: one solution [u; cos γ] up to scale
            raise InputError(
                f"{path}: degenerate poses for limb {i + 1} ({axis}): the differenced eq. 11 "
                f"system [dp, -dd{i + 1}] has rank {int(np.sum(sv > _RANK_TOL * sv[0]))}, "
                "needs 3, so "
                f"u{i + 1}, gamma{i + 1} and n{i + 1} cannot be identified (points collinear "
                "or coplanar); use poses that span the stroke box in all three axes"
            )
