"""Thermal expansion of a campaign: its readings and bar lengths brought to 20 °C.

The reference temperature is ``REFERENCE_TEMP_C`` (20 °C). Two expansions are modelled:

- **The axes' scales.** Axis i reads its displacement from the datum of its scale or
  screw (the reading d_i = 0) by counting pitches. A scale warmer than 20 °C by
  ΔT_i = T_i − 20 has longer pitches, so the same count is a longer real
  displacement: the reading d_i is the displacement d_i (1 + α_i ΔT_i) of a scale at
  20 °C, α_i [ppm/K] the scale's expansion coefficient (the machine file's
  ``[thermal] scale_alpha_ppm_per_K``). The structure that carries d̄0 is not
  modelled (its expansion is a change of d̄0 and of the frame, outside this model).
  The fit to compensated readings is therefore the machine at 20 °C: its per-axis
  scale k_i is the scale's error at 20 °C.
- **The ball bar.** A bar reading l is the length the bar shows assuming its body is
  at 20 °C (the raw instrument length); at a body temperature T_b the distance between
  the balls is l (1 + α_b (T_b − 20)) (α_b the ``[ballbar] bar_alpha_ppm_per_K``),
  the compensation to 20 °C a ball-bar program applies. A campaign whose lengths were
  already compensated by the instrument's software must not carry ``bar_temp_C``.

The temperatures are the campaign's optional columns (:mod:`calibration.campaigns.columns`):
``temp1_C..temp3_C`` per axis, or ``temp_C`` for all three axes, and ``bar_temp_C``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from calibration.campaigns.measurements import BallbarMeasurements, PositionMeasurements
from cpm_model.core.exceptions import InputError
from cpm_model.machines.machine_file import REFERENCE_TEMP_C, MachineSpec

__all__ = [
    "REFERENCE_TEMP_C",
    "TemperatureRamp",
    "ThermalCompensation",
    "axis_temperatures_C",
    "compensate_ballbar",
    "compensate_campaign",
    "compensate_position",
    "expansion_factors",
    "span_summary",
]

_PPM = 1e-6


def axis_temperatures_C(meas: BallbarMeasurements | PositionMeasurements) -> np.ndarray | None:
    """[n x 3] the temperature of each axis's scale [°C]: ``axis_temp_C``, or ``temp_C``
    for all three axes; None when the campaign has neither."""
    if meas.axis_temp_C is not None:
        return np.asarray(meas.axis_temp_C, dtype=float)
    if meas.temp_C is not None:
        return np.repeat(np.asarray(meas.temp_C, dtype=float)[:, None], 3, axis=1)
    return None


def expansion_factors(temp_C: ArrayLike, alpha_ppm_per_K: ArrayLike) -> np.ndarray:
    """1 + α (T − 20) [1] for temperatures temp_C [°C] and coefficients α [ppm/K]
    (broadcast: [n x 3] with [3], or [n] with a scalar)."""
    temp = np.asarray(temp_C, dtype=float)
    alpha = np.asarray(alpha_ppm_per_K, dtype=float)
    return 1.0 + alpha * _PPM * (temp - REFERENCE_TEMP_C)


def compensate_ballbar(
    meas: BallbarMeasurements,
    scale_alpha_ppm_per_K: ArrayLike | None = None,
    bar_alpha_ppm_per_K: float | None = None,
) -> BallbarMeasurements:
    """The campaign at 20 °C: readings d_i (1 + α_i (T_i − 20)) when scale_alpha_ppm_per_K
    [3] is given (the campaign must have axis temperatures), lengths
    l (1 + α_b (T_b − 20)) when bar_alpha_ppm_per_K is given (it must have
    ``bar_temp_C``); the time and temperature columns are kept."""
    d, length = meas.d_mm, meas.length_mm
    if scale_alpha_ppm_per_K is not None:
        d = _compensated_readings(meas, scale_alpha_ppm_per_K)
    if bar_alpha_ppm_per_K is not None:
        if meas.bar_temp_C is None:
            raise InputError("bar_alpha_ppm_per_K: the campaign has no bar_temp_C column")
        length = length * expansion_factors(meas.bar_temp_C, float(bar_alpha_ppm_per_K))
    return dataclasses.replace(meas, d_mm=d, length_mm=length)


def compensate_position(
    meas: PositionMeasurements, scale_alpha_ppm_per_K: ArrayLike
) -> PositionMeasurements:
    """The position campaign with its readings at 20 °C, d_i (1 + α_i (T_i − 20)); the
    measured points are taken as already at 20 °C (the tracker's own compensation)."""
    return dataclasses.replace(meas, d_mm=_compensated_readings(meas, scale_alpha_ppm_per_K))


def _compensated_readings(
    meas: BallbarMeasurements | PositionMeasurements, alpha_ppm_per_K: ArrayLike
) -> np.ndarray:
    temp = axis_temperatures_C(meas)
    if temp is None:
        raise InputError(
            "scale_alpha_ppm_per_K: the campaign has no temperature columns "
            "(temp_C or temp1_C,temp2_C,temp3_C)"
        )
    alpha = np.asarray(alpha_ppm_per_K, dtype=float).reshape(3)
    return meas.d_mm * expansion_factors(temp, alpha)


@dataclass(frozen=True)
class TemperatureRamp:
    """The temperatures of a simulated campaign: every scale and the bar at start_C [°C]
    at the first row and end_C at the last, linear in the row; row j read at
    t = j · seconds_per_row [s]. scale_alpha_ppm_per_K: [3] the true scales' α [ppm/K];
    bar_alpha_ppm_per_K: the true bar's α (None: the bar's temperature is not recorded
    and its length does not change)."""

    start_C: float
    end_C: float
    scale_alpha_ppm_per_K: tuple[float, float, float]
    bar_alpha_ppm_per_K: float | None
    seconds_per_row: float

    def __post_init__(self) -> None:
        for key in ("start_C", "end_C", "seconds_per_row"):
            value = float(getattr(self, key))
            if not np.isfinite(value) or (key != "seconds_per_row" and value < -273.15):
                raise InputError(f"{key}: expected a finite temperature >= -273.15 C, got {value}")
            if key == "seconds_per_row" and value < 0:
                raise InputError(f"seconds_per_row: expected a time >= 0 s, got {value}")
            object.__setattr__(self, key, value)
        alpha = np.asarray(self.scale_alpha_ppm_per_K, dtype=float)
        if alpha.shape != (3,) or not np.all(np.isfinite(alpha)):
            raise InputError("scale_alpha_ppm_per_K: expected 3 finite numbers [ppm/K]")
        object.__setattr__(self, "scale_alpha_ppm_per_K", tuple(float(a) for a in alpha))

    def temperatures_C(self, n: int) -> np.ndarray:
        """[n] the temperature at each row [°C]."""
        return np.linspace(self.start_C, self.end_C, n) if n > 1 else np.array([self.start_C])

    def times_s(self, n: int) -> np.ndarray:
        """[n] the time of each row since the start [s]."""
        return np.arange(n) * self.seconds_per_row


def span_summary(values: ArrayLike) -> dict[str, Any]:
    """{"min", "max", "span", "mean"} of a column (or per axis of an [n x 3] array)."""
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 2:
        return {
            "min": arr.min(0).tolist(),
            "max": arr.max(0).tolist(),
            "span": np.ptp(arr, axis=0).tolist(),
            "mean": arr.mean(0).tolist(),
        }
    return {
        "min": float(arr.min()),
        "max": float(arr.max()),
        "span": float(np.ptp(arr)),
        "mean": float(arr.mean()),
    }


@dataclass(frozen=True)
class ThermalCompensation:
    """What the thermal model did to a campaign.

    scale_alpha_ppm_per_K: [3] the α applied to the readings [ppm/K], None when the
    readings were not compensated; scale_source: where it comes from.
    bar_alpha_ppm_per_K, bar_source: the same for the bar lengths.
    notes: one line per thing not done and why (no ``[thermal]`` table, no
    temperature columns, ...).
    """

    scale_alpha_ppm_per_K: tuple[float, float, float] | None
    scale_source: str | None
    bar_alpha_ppm_per_K: float | None
    bar_source: str | None
    notes: tuple[str, ...]

    @property
    def applied(self) -> bool:
        """Whether readings or lengths were compensated to 20 °C."""
        return self.scale_alpha_ppm_per_K is not None or self.bar_alpha_ppm_per_K is not None


def compensate_campaign(
    meas: BallbarMeasurements | PositionMeasurements, machine: MachineSpec
) -> tuple[BallbarMeasurements | PositionMeasurements, ThermalCompensation]:
    """(the campaign at 20 °C, ThermalCompensation) with the machine's ``[thermal]`` α
    and, for a ball-bar campaign, its ``[ballbar] bar_alpha_ppm_per_K``; each applied
    only when both the machine file and the campaign have what it needs."""
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    notes = []
    temps = axis_temperatures_C(meas)
    scale_alpha = scale_source = None
    thermal = machine.thermal
    if temps is not None and thermal is None:
        notes.append(
            "the campaign has axis temperatures but the machine file has no [thermal] table "
            "(scale_alpha_ppm_per_K): readings not compensated, the fit is the machine at the "
            f"campaign's temperature (mean {float(temps.mean()):.2f} C), not at 20 C"
        )
    elif temps is None and thermal is not None:
        notes.append(
            "the campaign has no temperature columns (temp_C or temp1_C..temp3_C): readings "
            "not compensated, the fit is the machine at the campaign's (unrecorded) temperature"
        )
    elif temps is not None and thermal is not None:
        scale_alpha, scale_source = thermal.scale_alpha_ppm_per_K, thermal.source
    bar_alpha = bar_source = None
    out: BallbarMeasurements | PositionMeasurements
    if isinstance(meas, BallbarMeasurements):
        bar_temp, bb = meas.bar_temp_C, machine.ballbar
        if bar_temp is not None and bb.bar_alpha_ppm_per_K is None:
            notes.append(
                "the campaign has bar_temp_C but the machine file's [ballbar] has no "
                "bar_alpha_ppm_per_K: bar lengths not compensated"
            )
        elif bar_temp is None and bb.bar_alpha_ppm_per_K is not None:
            notes.append(
                "the campaign has no bar_temp_C column: bar lengths taken as at 20 C "
                "(or compensated by the instrument's software)"
            )
        elif bar_temp is not None:
            bar_alpha, bar_source = bb.bar_alpha_ppm_per_K, bb.bar_alpha_source
        out = compensate_ballbar(meas, scale_alpha, bar_alpha)
    elif isinstance(meas, PositionMeasurements):
        out = meas if scale_alpha is None else compensate_position(meas, scale_alpha)
    else:
        raise InputError(f"expected a campaign, got {type(meas).__name__}")
    comp = ThermalCompensation(scale_alpha, scale_source, bar_alpha, bar_source, tuple(notes))
    return out, comp
