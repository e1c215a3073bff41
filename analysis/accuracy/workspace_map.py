"""Workspace maps: position error before/after compensation and predicted accuracy.

The grid is the actuator stroke box (400 × 400 × 300 mm for the default machine)
sampled every `spacing_mm`; its commanded points are the nominal positions of the
grid readings, p_cmd = d + d̄0 (base frame, eq. 1).

- :func:`position_error_map`: |p_act − p_cmd| with p_act = truth.forward(
  controller.inverse(p_cmd)), the commanded points through the controller into
  the truth, in their common frame. A ball-bar calibration fixes the machine only
  up to a rigid motion (and its reduced frame is not the base frame), so the raw
  map contains whatever rigid offset separates the two frames; `align="centre"`
  removes the error at the box centre (like a ball-bar pivot), `align="rigid"`
  the least-squares rigid motion over the grid.
- :func:`fit_position_covariance_mm2` / :func:`fit_sigma_map`: the predicted
  position accuracy after a ball-bar fit: the covariance Σ_x of the fit variables
  propagated through the CasADi Jacobian ∂p/∂x (reduced frame), Σ_p = J Σ_x Jᵀ.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from analysis.circle_tests.plots import new_figure, save_figure_png
from calibration.ballbar_fits.problem import position_expr
from calibration.statistics.identifiability import linearised_statistics
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import frozen_vector
from cpm_model.kinematics.reduced_model import ReducedModel

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from analysis.circle_tests.simulation import KinematicModel
    from calibration.ballbar_fits.fit import BallbarFit

__all__ = [
    "ALIGNMENTS",
    "WorkspaceMap",
    "commanded_grid_mm",
    "fit_position_covariance_mm2",
    "fit_sigma_map",
    "map_slices_figure",
    "position_error_map",
    "save_map_slices_png",
    "stroke_grid",
]

ALIGNMENTS = ("none", "centre", "rigid")
"""Ways to compare actual and commanded points: raw, common box centre, best rigid fit."""

_UM_PER_MM = 1000.0


def stroke_grid(spacing_mm: float = 20.0, *, strokes_mm: ArrayLike) -> tuple[np.ndarray, ...]:
    """Reading grid axes (d1, d2, d3) [mm] over [0, Δd_i], ends included, step ≤ spacing_mm."""
    strokes = frozen_vector(strokes_mm, 3, "strokes_mm")
    spacing = float(spacing_mm)
    if not math.isfinite(spacing) or spacing <= 0:
        raise InputError(f"spacing_mm: expected a spacing > 0 mm, got {spacing_mm!r}")
    axes = []
    for s in strokes:
        if s <= 0:
            raise InputError(f"strokes_mm: expected strokes > 0 mm, got {strokes.tolist()}")
        axes.append(np.linspace(0.0, s, int(math.ceil(s / spacing - 1e-9)) + 1))
    return tuple(axes)


def commanded_grid_mm(d_axes_mm: Sequence[ArrayLike], d0_mm: ArrayLike) -> np.ndarray:
    """Commanded points p_cmd = d + d̄0 (n1, n2, n3, 3) of a reading grid [mm, base frame]."""
    d = np.stack(np.meshgrid(*d_axes_mm, indexing="ij"), axis=-1)
    return d + np.asarray(d0_mm, dtype=float)


@dataclass(frozen=True)
class WorkspaceMap:
    """A scalar field over the stroke-box grid.

    d_axes_mm: reading grid axes (d1 (n1,), d2 (n2,), d3 (n3,)) [mm];
    p_cmd_mm: (n1, n2, n3, 3) commanded points [mm, base frame];
    value_um: (n1, n2, n3) the field [µm]; label: what the field is.
    """

    d_axes_mm: tuple[np.ndarray, ...]
    p_cmd_mm: np.ndarray
    value_um: np.ndarray
    label: str

    def __post_init__(self) -> None:
        shape = tuple(len(a) for a in self.d_axes_mm)
        if len(shape) != 3:
            raise InputError("d_axes_mm: expected three grid axes")
        if np.shape(self.value_um) != shape or np.shape(self.p_cmd_mm) != shape + (3,):
            raise InputError(
                f"WorkspaceMap: expected value_um {shape} and p_cmd_mm {shape + (3,)}, got "
                f"{np.shape(self.value_um)} and {np.shape(self.p_cmd_mm)}"
            )

    @property
    def max_um(self) -> float:
        """Largest value over the grid [µm]."""
        return float(np.max(self.value_um))

    @property
    def rms_um(self) -> float:
        """RMS value over the grid [µm]."""
        return float(np.sqrt(np.mean(np.square(self.value_um))))


def _rigid_fit(p_from: np.ndarray, p_to: np.ndarray) -> np.ndarray:
    """p_from (M, 3) moved by the least-squares rigid motion onto p_to (Kabsch)."""
    from scipy.spatial.transform import Rotation  # scipy loads in ~1 s: only when used

    c_from, c_to = p_from.mean(axis=0), p_to.mean(axis=0)
    rot, _ = Rotation.align_vectors(p_to - c_to, p_from - c_from)
    return rot.apply(p_from - c_from) + c_to


def position_error_map(
    truth: KinematicModel,
    controller: KinematicModel,
    spacing_mm: float = 20.0,
    align: str = "none",
    label: str | None = None,
    *,
    strokes_mm: ArrayLike,
    d0_mm: ArrayLike,
) -> WorkspaceMap:
    """|p_act − p_cmd| [µm] over the stroke box, p_act = truth.forward(controller.inverse(p_cmd)).

    align: "none" (raw, common frame), "centre" (translate so the box centre has no
    error) or "rigid" (remove the least-squares rigid motion over the grid). The
    controller's readings are not checked against the strokes. strokes_mm, d0_mm: the
    machine's stroke box and nominal offsets the commanded grid p = d + d̄0 spans.
    """
    if align not in ALIGNMENTS:
        raise InputError(f"align: expected one of {ALIGNMENTS}, got {align!r}")
    axes = stroke_grid(spacing_mm, strokes_mm=strokes_mm)
    p_cmd = commanded_grid_mm(axes, d0_mm)
    flat = p_cmd.reshape(-1, 3)
    p_act = np.asarray(truth.forward(controller.inverse(flat)), dtype=float)
    if align == "centre":
        centre = commanded_grid_mm([[0.5 * a[-1]] for a in axes], d0_mm).reshape(3)
        centre_act = np.asarray(truth.forward(controller.inverse(centre)), dtype=float)
        p_act = p_act - centre_act + centre
    elif align == "rigid":
        p_act = _rigid_fit(p_act, flat)
    err = np.linalg.norm(p_act - flat, axis=-1) * _UM_PER_MM
    return WorkspaceMap(
        d_axes_mm=axes,
        p_cmd_mm=p_cmd,
        value_um=err.reshape(p_cmd.shape[:-1]),
        label=label or f"|p_act − p_cmd| (align {align})",
    )


def fit_position_covariance_mm2(
    x: ArrayLike,
    cov_x: ArrayLike,
    d0_mm: ArrayLike,
    d_mm: ArrayLike,
    reference_d_mm: ArrayLike | None = None,
) -> np.ndarray:
    """Covariance of p(d) [mm²], shape (..., 3, 3), from a ball-bar fit's Σ_x (fit units).

    x = [s1, s2, θz, s3, θx, θy, δq (, δl)] with s_i = 1 − cos γ_i (see
    ``calibration.ballbar_fits.problem``): unlike η, this stays regular at γ_i = 0.
    Σ_p = J Σ_x Jᵀ with J = ∂p/∂x (CasADi, reduced frame). With `reference_d_mm`
    (readings [3]) it is the covariance of the displacement p(d) − p(d_ref) instead,
    free of the lever arm to the reduced frame's origin (about 1 m away).
    """
    x = np.asarray(x, dtype=float).reshape(-1)
    cov = np.asarray(cov_x, dtype=float)
    if cov.shape != (x.size, x.size) or not np.all(np.isfinite(cov)):
        raise InputError(f"cov_x: expected a finite {x.size}x{x.size} matrix, got {cov.shape}")
    d = np.asarray(d_mm, dtype=float)
    flat = d.reshape(-1, 3)
    xs = ca.SX.sym("x", x.size)
    ds = ca.SX.sym("d_mm", 3)
    p = position_expr(xs, ds, ca.DM(np.asarray(d0_mm, dtype=float)))
    jac_fun = ca.Function("p_x_jacobian", [xs, ds], [ca.jacobian(p, xs)])
    jac = np.array(jac_fun.map(flat.shape[0])(ca.DM(x), ca.DM(flat.T)))
    jac = jac.reshape(3, flat.shape[0], x.size).transpose(1, 0, 2)
    if reference_d_mm is not None:
        jac = jac - np.array(jac_fun(ca.DM(x), ca.DM(np.asarray(reference_d_mm, dtype=float))))
    cov_p = np.einsum("nij,jk,nlk->nil", jac, cov, jac)
    return cov_p.reshape(d.shape[:-1] + (3, 3))


def fit_sigma_map(
    fit: BallbarFit,
    spacing_mm: float = 20.0,
    label: str | None = None,
    *,
    strokes_mm: ArrayLike,
    d0_mm: ArrayLike,
) -> WorkspaceMap:
    """Predicted accuracy √trace(Σ) [µm] over the stroke box after a ball-bar fit.

    Σ is the covariance of the compensated displacement from the box centre,
    p(d) − p(d_centre) (a ball bar sees no rigid offset of the whole workspace).
    fit: a ``calibration.ballbar_fits.fit.BallbarFit``; Σ_x is its linearised covariance
    (residual variance, ``calibration.statistics.identifiability``); evaluated at the readings
    the calibrated controller uses for the commanded points. strokes_mm, d0_mm: as in
    `position_error_map`.
    """
    stats = linearised_statistics(fit.jacobian, fit.residuals_mm, fit.names)
    axes = stroke_grid(spacing_mm, strokes_mm=strokes_mm)
    p_cmd = commanded_grid_mm(axes, d0_mm)
    d = ReducedModel(fit.params).inverse(p_cmd)
    centre = ReducedModel(fit.params).inverse(p_cmd[tuple(n // 2 for n in p_cmd.shape[:3])])
    cov_p = fit_position_covariance_mm2(fit.x, stats.covariance, fit.d0_mm, d, centre)
    total = np.sqrt(np.clip(np.trace(cov_p, axis1=-2, axis2=-1), 0.0, None)) * _UM_PER_MM
    return WorkspaceMap(
        d_axes_mm=axes,
        p_cmd_mm=p_cmd,
        value_um=total,
        label=label or "predicted σ of p − p_centre",
    )


def map_slices_figure(maps: Sequence[WorkspaceMap], n_slices: int = 3) -> Figure:
    """Heat-map slices: one row per map, columns at n_slices heights d3 (bottom … top).

    Each panel is the map over commanded x, y [mm, base frame] at one grid level of
    d3 (labelled with its commanded z); each row has its own colour scale [µm].
    """
    maps = list(maps)
    if not maps:
        raise InputError("maps: expected at least one WorkspaceMap")
    if n_slices < 1:
        raise InputError(f"n_slices: expected >= 1, got {n_slices}")
    fig = new_figure(3.6 * n_slices + 1.0, 3.3 * len(maps) + 0.4)
    grid = fig.add_gridspec(len(maps), n_slices + 1, width_ratios=[1.0] * n_slices + [0.06])
    for row, wmap in enumerate(maps):
        n3 = len(wmap.d_axes_mm[2])
        levels = np.unique(np.round(np.linspace(0, n3 - 1, n_slices)).astype(int))
        vmax = max(float(np.max(wmap.value_um)), 1e-12)
        x = wmap.p_cmd_mm[:, 0, 0, 0]
        y = wmap.p_cmd_mm[0, :, 0, 1]
        image = None
        for col, k in enumerate(levels):
            ax = fig.add_subplot(grid[row, col])
            image = ax.imshow(
                wmap.value_um[:, :, k].T,
                origin="lower",
                extent=(x[0], x[-1], y[0], y[-1]),
                vmin=0.0,
                vmax=vmax,
                cmap="viridis",
                aspect="equal",
            )
            z = wmap.p_cmd_mm[0, 0, k, 2]
            ax.set_title(f"{wmap.label}\nz = {z:g} mm (d3 = {wmap.d_axes_mm[2][k]:g})", fontsize=8)
            ax.set_xlabel("x [mm]", fontsize=8)
            ax.set_ylabel("y [mm]", fontsize=8)
            ax.tick_params(labelsize=7)
        cax = fig.add_subplot(grid[row, n_slices])
        assert image is not None  # n_slices >= 1
        fig.colorbar(image, cax=cax).set_label("µm", fontsize=8)
    fig.tight_layout()
    return fig


def save_map_slices_png(
    maps: Sequence[WorkspaceMap], path: str | Path, force: bool = False
) -> Path:
    """Write the heat-map slices of `maps` as one PNG, atomically."""
    return save_figure_png(map_slices_figure(maps), path, force=force)
