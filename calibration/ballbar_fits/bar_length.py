"""The bar's own calibration: its lengths' uncertainty propagated into the fit, and δl.

A ball bar's lengths come from its calibration certificate with a standard
uncertainty U [µm]. The fit takes them as exact. A bar longer by δ than assumed
makes every residual of its poses larger by δ at the true machine (the centre
distance is l_j + δ, the model reads l_j), so to first order the fit moves by

    ∂x/∂δ_b = −(JᵀJ)⁻¹ Jᵀ 1_b,

1_b the indicator of the rows measured with bar length b (rows are assigned to the
nearest nominal length). Lengths are taken as calibrated independently (one
certificate value per length, each with U): cov_bar = U² Σ_b S_b S_bᵀ; σ_bar is its
diagonal's root and the combined σ = √(σ_fit² + σ_bar²), σ_fit the residual-based
σ of the report. The sensitivity to a common error of all lengths (S = Σ_b S_b, a
bar 1 µm longer at every length) is given too.

``--fit-length-offset`` adds δl, one offset common to every reading: it absorbs a
common length error exactly (S = 0 for it) but not independent errors of different
lengths, and it costs σ(k): the report gives σ(k), σ(θ), σ(δq) with and without δl
fitted, both from the fit's Jacobian (with or without the column ∂h/∂δl = −1) and the
fit's residual σ.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.fit import BallbarFit
from cpm_model.core.exceptions import InputError
from cpm_model.core.jsonable import to_json_builtin
from cpm_model.kinematics.fit_layout import DL_SLOT, DQ_SLOTS, THETA_SLOTS

__all__ = ["BarLengthPropagation", "bar_length_propagation", "bar_length_section"]


@dataclass(frozen=True)
class BarLengthPropagation:
    """First-order effect of the bar lengths on a ball-bar fit (module docstring).

    nominal_mm: the nominal lengths; rows: poses per length; uncertainty_um: U (None:
    not given); sensitivity: [n_lengths x p] ∂x/∂δ_b (fit units per mm);
    common: [p] ∂x/∂δ for all lengths together; sigma_fit: [p] residual-based σ;
    sigma_bar, sigma_combined: [p] (None without U); sigma_without_dl,
    sigma_with_dl: [9] σ of the kinematic and pivot variables (slots 0–8) without and
    with δl fitted (fit units).
    """

    nominal_mm: tuple[float, ...]
    rows: tuple[int, ...]
    uncertainty_um: float | None
    sensitivity: np.ndarray
    common: np.ndarray
    sigma_fit: np.ndarray
    sigma_bar: np.ndarray | None
    sigma_combined: np.ndarray | None
    sigma_without_dl: np.ndarray
    sigma_with_dl: np.ndarray


def _std(J: np.ndarray, sigma: float) -> np.ndarray:
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Js = J / norms
    return sigma * np.sqrt(np.clip(np.diag(np.linalg.pinv(Js.T @ Js)), 0.0, None)) / norms


def bar_length_propagation(
    fit: BallbarFit, nominal_mm: ArrayLike, uncertainty_um: float | None = None
) -> BarLengthPropagation:
    """The bar lengths' effect on `fit` (module docstring). nominal_mm: the bar's
    nominal lengths [mm]; uncertainty_um: their standard uncertainty U [µm] (≥ 0)."""
    if not isinstance(fit, BallbarFit):
        raise InputError(f"fit: expected a BallbarFit, got {type(fit).__name__}")
    nominal = np.array(nominal_mm, dtype=float).reshape(-1)
    if nominal.size < 1 or not np.all(np.isfinite(nominal)):
        raise InputError("nominal_mm: expected the bar's nominal lengths in mm")
    if uncertainty_um is not None and not (math.isfinite(uncertainty_um) and uncertainty_um >= 0):
        raise InputError(f"uncertainty_um: expected a finite number >= 0, got {uncertainty_um}")
    length = np.asarray(fit.measurements.length_mm, dtype=float)
    group = np.argmin(np.abs(length[:, None] - nominal[None, :]), axis=1)
    J = np.asarray(fit.jacobian, dtype=float)
    m, p = J.shape
    pinv = np.linalg.pinv(J)
    S = np.array([-pinv @ (group == b).astype(float) for b in range(nominal.size)])
    sigma_res = math.sqrt(float(np.sum(np.asarray(fit.residuals_mm) ** 2)) / (m - p))
    sigma_fit = _std(J, sigma_res)
    sigma_bar = combined = None
    if uncertainty_um is not None:
        sigma_bar = uncertainty_um * 1e-3 * np.sqrt(np.sum(S**2, axis=0))
        combined = np.sqrt(sigma_fit**2 + sigma_bar**2)
    if fit.fit_length_offset:
        with_dl = sigma_fit[:DL_SLOT]
        without_dl = _std(np.delete(J, DL_SLOT, axis=1), sigma_res)
    else:
        without_dl = sigma_fit
        with_dl = _std(np.column_stack([J, -np.ones(m)]), sigma_res)[:DL_SLOT]
    arrays = [S, S.sum(axis=0), sigma_fit, without_dl, with_dl]
    arrays += [a for a in (sigma_bar, combined) if a is not None]
    for arr in arrays:
        arr.setflags(write=False)
    return BarLengthPropagation(
        nominal_mm=tuple(float(v) for v in nominal),
        rows=tuple(int(np.sum(group == b)) for b in range(nominal.size)),
        uncertainty_um=None if uncertainty_um is None else float(uncertainty_um),
        sensitivity=S,
        common=S.sum(axis=0),
        sigma_fit=sigma_fit,
        sigma_bar=sigma_bar,
        sigma_combined=combined,
        sigma_without_dl=without_dl,
        sigma_with_dl=with_dl,
    )


def _physical(values: ArrayLike, slots: Sequence[int]) -> dict[str, Any]:
    """k [ppm], θ [deg], δq [mm] of fit-unit values (k = 1 − v: σ and |shift| alike)."""
    v = np.asarray(values, dtype=float)
    return {
        "scale_ppm": to_json_builtin(v[list(slots)] * 1e6),
        "theta_deg": to_json_builtin(np.degrees(v[list(THETA_SLOTS)])),
        "dq_mm": to_json_builtin(v[list(DQ_SLOTS)]),
    }


def bar_length_section(prop: BarLengthPropagation, axis_slots: Sequence[int]) -> dict[str, Any]:
    """The ``report.bar_length`` object (JSON-able)."""
    shift = {}
    for name, sens in (("common", prop.common), *zip(_labels(prop), prop.sensitivity, strict=True)):
        per_um = sens * 1e-3  # x shift per +1 µm [fit units]
        out = _physical(per_um, axis_slots)
        out["scale_ppm"] = to_json_builtin(-per_um[list(axis_slots)] * 1e6)  # k = 1 − v
        shift[name] = out
    section = {
        "nominal_lengths_mm": list(prop.nominal_mm),
        "rows_per_length": list(prop.rows),
        "uncertainty_um": prop.uncertainty_um,
        "shift_per_um_longer": shift,
        "sigma_fit": _physical(prop.sigma_fit, axis_slots),
        "sigma_bar": None if prop.sigma_bar is None else _physical(prop.sigma_bar, axis_slots),
        "sigma_combined": (
            None if prop.sigma_combined is None else _physical(prop.sigma_combined, axis_slots)
        ),
        "length_offset": {
            "sigma_without_dl": _physical(prop.sigma_without_dl, axis_slots),
            "sigma_with_dl": _physical(prop.sigma_with_dl, axis_slots),
            "explanation": (
                "--fit-length-offset fits one offset dl common to every reading: it absorbs "
                "a common error of the bar lengths exactly, not independent errors of "
                "different lengths, and enlarges sigma(k) from sigma_without_dl to "
                "sigma_with_dl (the fit's Jacobian with / without the dl column, the fit's "
                "residual sigma)"
            ),
        },
        "explanation": (
            "first order: dx/d(delta_b) = -(J^T J)^-1 J^T 1_b, rows assigned to the nearest "
            "nominal length; lengths calibrated independently, each with standard "
            "uncertainty U: sigma_bar = U sqrt(sum_b S_b^2); sigma_combined = "
            "sqrt(sigma_fit^2 + sigma_bar^2); shift_per_um_longer: the change of k [ppm], "
            "theta [deg], dq [mm] if a bar is 1 um longer than assumed (common: all lengths)"
        ),
    }
    return section


def _labels(prop: BarLengthPropagation) -> list[str]:
    return [f"{v:g}_mm" for v in prop.nominal_mm]
