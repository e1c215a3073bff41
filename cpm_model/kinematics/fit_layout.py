"""The layout of the reduced model's parameter vectors (eq. 14–17), defined once.

β′ = [γ1, γ2, θz, γ3, θx, θy] [rad] is the paper's order (eq. 14). The ball-bar
vector η = [β′ (6), δq (3) [mm], δl (1) [mm]] appends the fixed-ball centre error
and the bar offset (eq. 15). The slots below index β′ and η alike:

    γ1, γ2, γ3 → GAMMA_SLOTS = (0, 1, 3)
    θx, θy, θz → THETA_SLOTS = (4, 5, 2)   (the order of ``ReducedParams.theta_rad``)
    δq         → DQ_SLOTS = (6, 7, 8);   δl → DL_SLOT = 9

The fit vector x of the ball-bar identification has the same slots, with a per-axis
fit variable in the γ slots instead of γ (:class:`FitLayout`). Two are defined:

- :class:`IncidentAngleAxes` (the paper's model, ``FIT_LAYOUT``): s_i = 1 − cos γ_i ≥ 0,
  regular at γ = 0 where γ itself is a zero-gradient saddle of the cost;
- :class:`ScaleAxes` (``SCALE_LAYOUT``): e_i = 1 − k_i cos γ_i, unbounded, k_i the
  per-axis reading scale. Lengths identify only the product k_i cos γ_i; the fit
  reports it as a scale k_i (γ_i = 0) and γ_i = arccos k_i only as an interpretation.

Both share the factor c_i = 1 − v_i of the reading, so the residuals of the two models
are the same function of x: the models differ only in the bound (s_i ≥ 0) and in how
x is read back into parameters. Another per-axis parameterisation is another
:class:`AxisParameterisation`; callers go through :class:`FitLayout` and do not change.

The accessors (``beta_gamma``, ``eta_dq``, ``FitLayout.theta_rad``, …) and the γ ↔ s
conversions accept numpy arrays or CasADi expressions (SX, MX, DM) and return the
same kind; numpy inputs may be stacked, with the parameters on the last axis. The
builders (``place``, ``*_from_params``, ``FitLayout.vector``) return numpy vectors.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.validation import frozen_vector
from cpm_model.kinematics.eta_slots import (
    _N_ETA,
    DL_SLOT,
    DQ_SLOTS,
    ETA_NAMES,
    ETA_UNITS,
    GAMMA_SLOTS,
    THETA_SLOTS,
    Numeric,
    _casadi,
    _take,
    eta_beta,
    eta_dl,
    eta_dq,
    gamma_from_s,
    place,
    s_from_gamma,
)
from cpm_model.kinematics.params import ReducedParams

__all__ = [
    "AxisParameterisation",
    "FIT_LAYOUT",
    "FitLayout",
    "IncidentAngleAxes",
    "LAYOUTS",
    "SCALE_LAYOUT",
    "ScaleAxes",
    "params_from_beta",
    "params_from_eta",
]


def params_from_beta(
    beta_rad: ArrayLike,
    d0_mm: ArrayLike,
    dq_mm: ArrayLike = (0.0, 0.0, 0.0),
    dl_mm: float = 0.0,
) -> ReducedParams:
    """ReducedParams of β′ [6] [rad] (eq. 14 order), d̄0, δq [mm] and δl [mm]."""
    return ReducedParams.from_beta(beta_rad, d0_mm, dq_mm, dl_mm)


def params_from_eta(eta: ArrayLike, d0_mm: ArrayLike) -> ReducedParams:
    """ReducedParams of η [10] = [β′ (rad), δq (mm), δl (mm)] and d̄0 [mm]."""
    e = frozen_vector(eta, _N_ETA, "eta")
    return params_from_beta(eta_beta(e), d0_mm, eta_dq(e), float(eta_dl(e)))


# ------------------------------------------------------------------ fit variables
@dataclass(frozen=True)
class AxisParameterisation:
    """How the fit vector carries, per axis i, the factor c_i of (d_i + d̄0_i) in eq. 14.

    symbol: the fit variables are named symbol1..3; unit, definition: for reports;
    typical: typical magnitude (the solver works on x / typical);
    lower, upper: the bounds of the fit variable; bounded: ``lower`` is a physical
    bound (an active one is reported, and the Gauss–Newton solvers hold it exactly;
    they support a physical bound at 0 only), otherwise both are sanity bounds only.
    """

    symbol: str
    unit: str
    definition: str
    typical: float
    lower: float
    upper: float
    bounded: bool = True

    def factor(self, v: Numeric) -> Numeric:
        """c_i of the fit variables v [..., 3] (numpy or CasADi)."""
        raise NotImplementedError

    def from_params(self, params: ReducedParams) -> np.ndarray:
        """The fit variables [3] of a ReducedParams."""
        raise NotImplementedError

    def params_fields(self, v: np.ndarray) -> dict[str, Any]:
        """ReducedParams keyword arguments of the fit variables v [3]."""
        raise NotImplementedError

    def gamma_rad(self, v: Numeric) -> Numeric:
        """The incident angles γ_i ≥ 0 [rad] the fit variables v [..., 3] stand for."""
        raise NotImplementedError


@dataclass(frozen=True)
class IncidentAngleAxes(AxisParameterisation):
    """s_i = 1 − cos γ_i ≥ 0 (so c_i = 1 − s_i), γ_i ≤ 60° as a sanity bound."""

    symbol: str = "s"
    unit: str = "1"
    definition: str = "s_i = 1 - cos(gamma_i) [1]"
    typical: float = 1e-5
    lower: float = 0.0
    upper: float = 1.0 - np.cos(np.radians(60.0))

    def factor(self, v: Numeric) -> Numeric:
        """c_i = cos γ_i = 1 − s_i."""
        return 1 - v  # type: ignore[return-value]  # the kind of v

    def from_params(self, params: ReducedParams) -> np.ndarray:
        """s_i = 1 − k_i cos γ_i of the parameters (even in γ; < 0 when k_i cos γ_i > 1)."""
        return _deficit(params)

    def params_fields(self, v: np.ndarray) -> dict[str, Any]:
        """γ_i = arccos(1 − s_i) ≥ 0 (s clipped at 0)."""
        return {"gamma_rad": gamma_from_s(v)}

    def gamma_rad(self, v: Numeric) -> Numeric:
        """γ_i = arccos(1 − s_i) ≥ 0 (s clipped at 0)."""
        return gamma_from_s(v)


def _deficit(params: ReducedParams) -> np.ndarray:
    """1 − k_i cos γ_i [3] of a ReducedParams, as k (1 − cos γ) − (k − 1) (no cancellation)."""
    k = np.asarray(params.scale, dtype=float)
    return k * s_from_gamma(params.gamma_rad) - (k - 1.0)


@dataclass(frozen=True)
class ScaleAxes(AxisParameterisation):
    """e_i = 1 − k_i cos γ_i, unbounded (so c_i = 1 − e_i); read back as a scale k_i = 1 − e_i
    with γ_i = 0. |e_i| ≤ 0.5 is a sanity bound only."""

    symbol: str = "e"
    unit: str = "1"
    definition: str = "e_i = 1 - k_i cos(gamma_i) [1], unbounded (scale k_i = 1 - e_i)"
    typical: float = 1e-5
    lower: float = -0.5
    upper: float = 0.5
    bounded: bool = False

    def factor(self, v: Numeric) -> Numeric:
        """c_i = k_i cos γ_i = 1 − e_i."""
        return 1 - v  # type: ignore[return-value]  # the kind of v

    def from_params(self, params: ReducedParams) -> np.ndarray:
        """e_i = 1 − k_i cos γ_i of the parameters."""
        return _deficit(params)

    def params_fields(self, v: np.ndarray) -> dict[str, Any]:
        """k_i = 1 − e_i, γ_i = 0 (the product is all the lengths identify)."""
        v = np.asarray(v, dtype=float)
        return {"gamma_rad": np.zeros(3), "scale": 1.0 - v}

    def gamma_rad(self, v: Numeric) -> Numeric:
        """γ_i = arccos k_i [rad] when k_i = 1 − e_i ≤ 1 and the lead is assumed exact;
        NaN where k_i > 1 (a long lead or scale, no γ stands for it)."""
        ca = _casadi(v)
        if ca is not None:
            return gamma_from_s(v)
        arr = np.asarray(v, dtype=float)
        return np.where(arr >= 0.0, gamma_from_s(arr), np.nan)  # type: ignore[return-value]


@dataclass(frozen=True)
class FitLayout:
    """The ball-bar fit vector x: η with the axis parameterisation in the γ slots.

    x = [a1, a2, θz, a3, θx, θy, δq (3) (, δl)], a_i the axis fit variables (today
    s_i = 1 − cos γ_i), θ [rad], δq and δl [mm]; 9 values, 10 when δl is fitted.
    """

    axes: AxisParameterisation = field(default_factory=IncidentAngleAxes)

    def size(self, fit_length_offset: bool) -> int:
        """Number of fit variables p (9, or 10 with δl)."""
        return _N_ETA if fit_length_offset else _N_ETA - 1

    @property
    def axis_slots(self) -> list[int]:
        """Slots of the three axis fit variables in x (those of γ in η), for indexing."""
        return list(GAMMA_SLOTS)

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the three axis fit variables (e.g. s1, s2, s3)."""
        return tuple(f"{self.axes.symbol}{i}" for i in (1, 2, 3))

    def names(self, fit_length_offset: bool = True) -> tuple[str, ...]:
        """Names of the fit variables in order."""
        names = list(ETA_NAMES)
        for slot, name in zip(GAMMA_SLOTS, self.axis_names, strict=True):
            names[slot] = name
        return tuple(names[: self.size(fit_length_offset)])

    def units(self, fit_length_offset: bool = True) -> tuple[str, ...]:
        """Units of the fit variables in order."""
        units = list(ETA_UNITS)
        for slot in GAMMA_SLOTS:
            units[slot] = self.axes.unit
        return tuple(units[: self.size(fit_length_offset)])

    @property
    def definition(self) -> str:
        """One line saying what the fit variables are, with units."""
        return f"{self.axes.definition}, theta [rad], dq and dl [mm]"

    def vector(
        self,
        axes: ArrayLike,
        theta_rad: ArrayLike,
        dq_mm: ArrayLike,
        dl_mm: ArrayLike,
        fit_length_offset: bool,
    ) -> np.ndarray:
        """x from its parts: axis fit variables [3], (θx, θy, θz), δq [3], δl (scalars
        fill every slot of their part)."""
        return place(
            [
                (GAMMA_SLOTS, axes),
                (THETA_SLOTS, theta_rad),
                (DQ_SLOTS, dq_mm),
                ((DL_SLOT,), dl_mm),
            ],
            _N_ETA,
        )[: self.size(fit_length_offset)]

    def from_params(self, params: ReducedParams, fit_length_offset: bool = False) -> np.ndarray:
        """x of a ReducedParams (δl included only when fit_length_offset)."""
        return self.vector(
            self.axes.from_params(params),
            params.theta_rad,
            params.dq_mm,
            params.dl_mm,
            fit_length_offset,
        )

    def to_params(self, x: ArrayLike, d0_mm: ArrayLike) -> ReducedParams:
        """ReducedParams of x [9 or 10] and d̄0 [mm] (δl = 0 when x has 9 values)."""
        x = np.asarray(x, dtype=float)
        return ReducedParams(
            **self.axes.params_fields(self.axis_values(x)),
            theta_rad=self.theta_rad(x),
            d0_mm=d0_mm,  # type: ignore[arg-type]  # ReducedParams converts it
            dq_mm=self.dq_mm(x),
            dl_mm=float(x[DL_SLOT]) if x.size > DL_SLOT else 0.0,
        )

    def axis_values(self, x: Numeric) -> Numeric:
        """The axis fit variables [..., 3] of x."""
        return _take(x, GAMMA_SLOTS)

    def factors(self, x: Numeric) -> Numeric:
        """c_i [..., 3], the factors of (d_i + d̄0_i) in eq. 14, of x."""
        return self.axes.factor(self.axis_values(x))

    def gamma_rad(self, x: Numeric) -> Numeric:
        """γ_i ≥ 0 [rad] [..., 3] of x (for the scale model: the interpretation
        arccos k_i, NaN where k_i > 1)."""
        return self.axes.gamma_rad(self.axis_values(x))

    def theta_rad(self, x: Numeric) -> Numeric:
        """(θx, θy, θz) [rad] [..., 3] of x."""
        return _take(x, THETA_SLOTS)

    def dq_mm(self, x: Numeric) -> Numeric:
        """δq [mm] [..., 3] of x."""
        return _take(x, DQ_SLOTS)

    def dl_mm(self, x: Numeric) -> Numeric:
        """δl [mm] of a 10-value x (CasADi scalar or numpy along the last axis)."""
        return eta_dl(x)

    def typical(self, fit_length_offset: bool = True) -> np.ndarray:
        """Typical magnitudes of the fit variables (the solver works on x / typical)."""
        return self.vector(self.axes.typical, 1e-3, 1.0, 1.0, fit_length_offset)


FIT_LAYOUT = FitLayout()
"""The layout of the paper's ball-bar fit (s_i = 1 − cos γ_i ≥ 0)."""

SCALE_LAYOUT = FitLayout(axes=ScaleAxes())
"""The layout of the scale fit (e_i = 1 − k_i cos γ_i unbounded; k_i reported)."""

LAYOUTS = {"scale": SCALE_LAYOUT, "paper": FIT_LAYOUT}
"""The ball-bar fit models by name (``--model``): the scale model and the paper's γ model."""
