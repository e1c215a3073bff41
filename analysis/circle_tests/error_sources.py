"""Non-kinematic error sources of a circular test, applied to actuator readings.

A circular test drives the controller's commanded actuator readings
d_cmd_mm (time order, one period of the periodic steady state, uniformly spaced in
time, i.e. constant feed) through, in this order,

1. :class:`ServoLag` — each axis's position loop (first-order, time constant τ_i)
   makes the axis follow its command late;
2. :class:`Backlash` — lost motion between the servo-controlled screw and the
   carriage: after every direction reversal the carriage stands still until the
   screw has moved the backlash;
3. :class:`CyclicError` — a periodic (screw pitch) error of each actuator;

and the result is the carriage position that the true machine's forward
kinematics receives. Axis i is actuator i (X, Y, Z limbs). Every quantity here is
an actuator reading or an error of one [mm or µm as named]; nothing depends on a
Cartesian frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import partial

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import bounded_vector, check_fields, finite_float, frozen_vector

__all__ = ["Backlash", "CyclicError", "ErrorSources", "ServoLag", "fine_samples_needed"]

_UM_PER_MM = 1000.0


def _readings(d_mm: ArrayLike) -> np.ndarray:
    d = np.asarray(d_mm, dtype=float)
    if d.ndim != 2 or d.shape[1] != 3 or d.shape[0] < 2:
        raise InputError(f"d_mm: expected readings of shape (M >= 2, 3), got {d.shape}")
    return d


@dataclass(frozen=True)
class Backlash:
    """Reversal backlash (lost motion) of each actuator [µm], X, Y, Z limbs.

    Model: a play (dead band) of total width b_i centred on the command. The
    carriage position x follows the screw position u as
    x_k = clip(x_{k-1}, u_k − b_i/2, u_k + b_i/2): moving forward it lags by b_i/2,
    moving back it leads by b_i/2 (i.e. lags in the new direction), and after each
    reversal it stands still until u has moved b_i. Centring the band keeps the
    mean position unbiased, as after a kinematic calibration.
    """

    backlash_um: np.ndarray

    def __post_init__(self) -> None:
        check_fields(self, backlash_um=partial(bounded_vector, size=3, low=0.0, unit="µm"))

    @property
    def is_zero(self) -> bool:
        """True when no axis has backlash."""
        return not np.any(self.backlash_um)

    def apply(self, u_mm: ArrayLike) -> np.ndarray:
        """Carriage positions (M, 3) [mm] for screw positions u_mm (M, 3), periodic.

        u_mm is one period in time order; the play runs over two periods from a
        centred start and the second is returned (the periodic steady state: every
        moving axis reverses within a period). The play is rate independent but
        reacts to the input's extremes: sample finely enough that the sampled
        extremes are the true ones (see `circle.run_circle_test`).
        """
        u = _readings(u_mm)
        out = u.copy()
        half = self.backlash_um / (2.0 * _UM_PER_MM)
        for i in range(3):
            if half[i] == 0.0:
                continue
            h = float(half[i])
            col = u[:, i].tolist()
            x = col[0]
            for _ in range(2):
                res = []
                for ui in col:
                    lo, hi = ui - h, ui + h
                    if x < lo:
                        x = lo
                    elif x > hi:
                        x = hi
                    res.append(x)
            out[:, i] = res
        return out


@dataclass(frozen=True)
class ServoLag:
    """Following error of each axis's position loop at the test feed [µm].

    following_error_um[i] = τ_i · F: the steady following error of axis i moving
    alone at the path feed F, for a first-order position loop of time constant
    τ_i = 1/Kv_i. It is proportional to the feed. On a circle of radius R the
    angular rate is ω = F/R, so ωτ_i = following_error_i / R and each harmonic k
    of the axis command is filtered by 1 / (1 + j k ω τ_i) (exact steady state).

    Equal lags on two axes only delay the point along the path (a tangential lag):
    the radius shrinks by ≈ e²/(2R), second order in the feed. A mismatch between
    the two axes of the plane gives the direction-dependent ball-bar signature
    ±(e_a − e_b)/2 · sin 2φ (+ for CCW, − for CW), first order in the feed.
    """

    following_error_um: np.ndarray

    def __post_init__(self) -> None:
        check_fields(self, following_error_um=partial(frozen_vector, size=3))

    @classmethod
    def from_time_constants(cls, time_constant_ms: ArrayLike, feed_mm_per_min: float) -> ServoLag:
        """From loop time constants τ_i [ms] and the path feed F [mm/min]."""
        tau_s = frozen_vector(time_constant_ms, 3, "time_constant_ms") / 1000.0
        feed_mm_s = finite_float(feed_mm_per_min, "feed_mm_per_min") / 60.0
        return cls(following_error_um=tau_s * feed_mm_s * _UM_PER_MM)

    @property
    def is_zero(self) -> bool:
        """True when no axis lags."""
        return not np.any(self.following_error_um)

    def apply(self, d_mm: ArrayLike, path_radius_mm: float) -> np.ndarray:
        """Axis positions (M, 3) [mm] for commands d_mm (M, 3): one period, uniform in time.

        path_radius_mm: radius R of the commanded circle, which sets ωτ_i = e_i / R.
        """
        d = _readings(d_mm)
        radius = finite_float(path_radius_mm, "path_radius_mm")
        if radius <= 0:
            raise InputError(f"path_radius_mm: expected > 0, got {radius}")
        omega_tau = self.following_error_um / _UM_PER_MM / radius
        spectrum = np.fft.rfft(d, axis=0)
        k = np.arange(spectrum.shape[0])[:, None]
        spectrum = spectrum / (1.0 + 1j * k * omega_tau[None, :])
        return np.fft.irfft(spectrum, n=d.shape[0], axis=0)


@dataclass(frozen=True)
class CyclicError:
    """Periodic (screw pitch) error of each actuator.

    amplitude_um[i] [µm] and pitch_mm[i] [mm]: the carriage of actuator i sits at
    d_i + a_i sin(2π d_i / λ_i) when its reading is d_i (phase zero at d_i = 0).
    """

    amplitude_um: np.ndarray
    pitch_mm: np.ndarray

    def __post_init__(self) -> None:
        check_fields(
            self,
            amplitude_um=(partial(frozen_vector, size=3), "amplitude"),
            pitch_mm=partial(bounded_vector, size=3, low=0.0, strict=True, unit="mm"),
        )

    @property
    def is_zero(self) -> bool:
        """True when no axis has a cyclic error."""
        return not np.any(self.amplitude_um)

    def apply(self, d_mm: ArrayLike) -> np.ndarray:
        """Carriage positions (..., 3) [mm] for readings d_mm (..., 3)."""
        d = np.asarray(d_mm, dtype=float)
        return d + self.amplitude_um / _UM_PER_MM * np.sin(2.0 * np.pi * d / self.pitch_mm)


@dataclass(frozen=True)
class ErrorSources:
    """The optional non-kinematic error sources of a simulated machine (any may be None)."""

    backlash: Backlash | None = None
    servo_lag: ServoLag | None = None
    cyclic: CyclicError | None = None

    def __post_init__(self) -> None:
        for name, kind in (
            ("backlash", Backlash),
            ("servo_lag", ServoLag),
            ("cyclic", CyclicError),
        ):
            value = getattr(self, name)
            if value is not None and not isinstance(value, kind):
                raise InputError(f"{name}: expected {kind.__name__} or None, got {value!r}")

    @property
    def needs_fine_sampling(self) -> bool:
        """True if a source reacts to the input's extremes (backlash)."""
        return self.backlash is not None and not self.backlash.is_zero

    def apply(self, d_cmd_mm: ArrayLike, path_radius_mm: float) -> np.ndarray:
        """Carriage positions (M, 3) [mm] for commanded readings (M, 3), one period in time."""
        d = _readings(d_cmd_mm)
        if self.servo_lag is not None and not self.servo_lag.is_zero:
            d = self.servo_lag.apply(d, path_radius_mm)
        if self.backlash is not None and self.needs_fine_sampling:
            d = self.backlash.apply(d)
        if self.cyclic is not None and not self.cyclic.is_zero:
            d = self.cyclic.apply(d)
        return d

    def to_dict(self) -> dict:
        """JSON-ready description (µm, mm)."""
        out: dict = {}
        if self.backlash is not None:
            out["backlash_um"] = self.backlash.backlash_um.tolist()
        if self.servo_lag is not None:
            out["servo_following_error_um"] = self.servo_lag.following_error_um.tolist()
        if self.cyclic is not None:
            out["cyclic_amplitude_um"] = self.cyclic.amplitude_um.tolist()
            out["cyclic_pitch_mm"] = self.cyclic.pitch_mm.tolist()
        return out


def fine_samples_needed(radius_mm: float, tolerance_mm: float = 1e-6) -> int:
    """Samples per revolution so a sampled extreme is within tolerance of the true one.

    The sag of a sinusoid of amplitude R sampled M times a period is ≤ R π² / (2 M²).
    """
    return int(math.ceil(math.pi * math.sqrt(radius_mm / (2.0 * tolerance_mm))))
