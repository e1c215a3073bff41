"""The slots of the reduced model's parameter vectors β′ and η (eq. 14–17) and the
accessors that read them, for numpy arrays and CasADi expressions alike.

β′ = [γ1, γ2, θz, γ3, θx, θy] [rad] (eq. 14); η = [β′ (6), δq (3) [mm], δl (1) [mm]]
(eq. 15). `cpm_model.kinematics.fit_layout` builds the fit vectors on these slots; this module
depends on none of the parameter classes (they use it).
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from types import ModuleType
from typing import TYPE_CHECKING, Any, Protocol, TypeVar

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    import casadi as ca

__all__ = [
    "BETA_NAMES",
    "BETA_SLOTS",
    "BETA_SYMBOLS",
    "DL_SLOT",
    "DQ_SLOTS",
    "ETA_NAMES",
    "ETA_UNITS",
    "GAMMA_SLOTS",
    "Numeric",
    "THETA_SLOTS",
    "beta_from_params",
    "beta_gamma",
    "beta_items",
    "beta_theta",
    "eta_beta",
    "eta_dl",
    "eta_dq",
    "eta_from_params",
    "gamma_from_s",
    "place",
    "s_from_gamma",
]

GAMMA_SLOTS = (0, 1, 3)
"""Slots of γ1, γ2, γ3 in β′ and η (and of the per-axis fit variables in x)."""

THETA_SLOTS = (4, 5, 2)
"""Slots of θx, θy, θz in β′, η and x (θ listed in the order of ReducedParams)."""

BETA_SLOTS = (0, 1, 2, 3, 4, 5)
"""Slots of β′ (the angular parameters) in η and x."""

DQ_SLOTS = (6, 7, 8)
"""Slots of δq_x, δq_y, δq_z in η and x."""

DL_SLOT = 9
"""Slot of δl in η (and in x when the bar offset is fitted)."""

BETA_NAMES = ("gamma1", "gamma2", "theta_z", "gamma3", "theta_x", "theta_y")
"""Names of β′ in order (eq. 14), all radians."""

BETA_SYMBOLS = ("γ1", "γ2", "θz", "γ3", "θx", "θy")
"""Symbols of β′ in order, for reports."""

ETA_NAMES = (*BETA_NAMES, "dq_x", "dq_y", "dq_z", "dl")
"""Names of η in order; units in ETA_UNITS."""

ETA_UNITS = ("rad",) * 6 + ("mm",) * 4
"""Units of η in order."""

_N_ETA = len(ETA_NAMES)


Numeric = TypeVar("Numeric", bound="float | np.ndarray | ca.SX | ca.MX | ca.DM")
"""A number, numpy array or CasADi expression; the accessors return the kind they are given."""


class _Parameters(Protocol):
    """What the accessors read of a ReducedParams (this module imports no parameter class)."""

    @property
    def gamma_rad(self) -> np.ndarray: ...
    @property
    def theta_rad(self) -> np.ndarray: ...
    @property
    def dq_mm(self) -> np.ndarray: ...
    @property
    def dl_mm(self) -> float: ...


def _casadi(value: object) -> ModuleType | None:
    """The casadi module if `value` is a CasADi object, else None (casadi not imported)."""
    ca = sys.modules.get("casadi")
    if ca is not None and isinstance(value, (ca.SX, ca.MX, ca.DM)):
        return ca
    return None


def _take(vector: Numeric, slots: Sequence[int]) -> Numeric:
    """vector[slots]: a CasADi column, or numpy along the last axis."""
    ca = _casadi(vector)
    if ca is not None:
        return ca.vertcat(*(vector[k] for k in slots))  # type: ignore[index]  # CasADi here
    return np.asarray(vector, dtype=float)[..., list(slots)]  # type: ignore[return-value]


def place(groups: Iterable[tuple[Sequence[int], ArrayLike]], size: int) -> np.ndarray:
    """A numpy vector [size] from (slots, values) pairs; scalar values fill every slot."""
    out = np.zeros(size)
    for slots, values in groups:
        out[list(slots)] = np.broadcast_to(np.asarray(values, dtype=float), (len(slots),))
    return out


# ------------------------------------------------------------------ γ ↔ s = 1 − cos γ
def s_from_gamma(
    gamma_rad: Numeric,
) -> Numeric:
    """s = 1 − cos γ [1], computed as 2 sin²(γ/2) (no cancellation near γ = 0)."""
    ca = _casadi(gamma_rad)
    if ca is not None:
        return 2.0 * ca.sin(gamma_rad / 2.0) ** 2  # type: ignore[operator]  # CasADi here
    return 2.0 * np.sin(np.asarray(gamma_rad, dtype=float) / 2.0) ** 2


def gamma_from_s(s: Numeric) -> Numeric:
    """γ = arccos(1 − s) ≥ 0 [rad] (s clipped at 0), computed as 2 asin(√(s/2))."""
    ca = _casadi(s)
    if ca is not None:
        return 2.0 * ca.asin(ca.sqrt(ca.fmax(s, 0.0) / 2.0))
    s = np.clip(np.asarray(s, dtype=float), 0.0, None)
    return 2.0 * np.arcsin(np.sqrt(s / 2.0))


# ------------------------------------------------------------------ β′ and η
def beta_gamma(beta_rad: Numeric) -> Numeric:
    """(γ1, γ2, γ3) [rad] of β′ (or of η)."""
    return _take(beta_rad, GAMMA_SLOTS)


def beta_theta(beta_rad: Numeric) -> Numeric:
    """(θx, θy, θz) [rad] of β′ (or of η)."""
    return _take(beta_rad, THETA_SLOTS)


def eta_beta(eta: Numeric) -> Numeric:
    """β′ [6] [rad] of η."""
    return _take(eta, BETA_SLOTS)


def eta_dq(eta: Numeric) -> Numeric:
    """δq [3] [mm] of η."""
    return _take(eta, DQ_SLOTS)


def eta_dl(eta: Numeric) -> Numeric:
    """δl [mm] of η (a CasADi scalar, or numpy along the last axis)."""
    ca = _casadi(eta)
    if ca is not None:
        return eta[DL_SLOT]  # type: ignore[index, return-value]  # a CasADi column here
    return np.asarray(eta, dtype=float)[..., DL_SLOT]  # type: ignore[return-value]


def beta_items(gamma: Iterable[Any], theta: Iterable[Any]) -> list[Any]:
    """Any per-limb items (γ1, γ2, γ3) and (θx, θy, θz) as a list in β′ order."""
    out: list[Any] = [None] * len(BETA_SLOTS)
    for slots, values in ((GAMMA_SLOTS, gamma), (THETA_SLOTS, theta)):
        for k, value in zip(slots, values, strict=True):
            out[k] = value
    return out


def beta_from_params(params: _Parameters) -> np.ndarray:
    """β′ [6] [rad] of a ReducedParams (eq. 14 order)."""
    return place([(GAMMA_SLOTS, params.gamma_rad), (THETA_SLOTS, params.theta_rad)], 6)


def eta_from_params(params: _Parameters) -> np.ndarray:
    """η [10] = [β′ (rad), δq (mm), δl (mm)] of a ReducedParams."""
    return place(
        [
            (GAMMA_SLOTS, params.gamma_rad),
            (THETA_SLOTS, params.theta_rad),
            (DQ_SLOTS, params.dq_mm),
            ((DL_SLOT,), params.dl_mm),
        ],
        _N_ETA,
    )
