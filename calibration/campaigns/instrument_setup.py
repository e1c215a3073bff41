"""The ball-bar instrument and the set-up of a real campaign.

Instrument: a ball bar of the QC10/QC20 class measures only within a small range
about each of its calibrated (nominal) lengths — the bar is assembled from
extensions to a nominal length and its transducer reads a deviation of the order
of ±1 mm. :class:`BallbarInstrument` holds the nominal lengths [mm], that range
±range_mm and the accuracy ±accuracy_um; :meth:`BallbarInstrument.check` refuses a
campaign with a reading outside the range, naming the row, unless the caller widens
the range explicitly.

Set-up: the fixed ball (the pivot) is located *with the machine* before the run.
The operator commands the controller in use (the nominal one before any
calibration) to the nominal pivot q̄, brings the centring cup (or a setting ball)
on the platform there, and clamps the fixed ball's magnetic mount so that the ball
sits in the cup; the platform then leaves for the first pose. The true ball is
therefore where the machine actually is when its controller is at q̄:

    pivot_true = truth.forward(controller.inverse(q̄)) + ε   (truth frame)

with ε the operator's centring error (a few µm with a centring cup). The campaign
poses are commanded about q̄ in the controller's frame as before, so every bar
length stays within the machine's kinematic error of its nominal length (a few
hundred µm for the default truth) instead of the 2.6 mm offset of a ball placed at
q̄ + δq with δq unrelated to the machine.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from calibration.campaigns.measurements import MIN_LENGTH_MM, BallbarMeasurements
from calibration.campaigns.simulation import simulate_ballbar
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import bounded_float, frozen_vector, point_mm
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import NominalParams, PlaneParams, ReducedParams
from cpm_model.kinematics.reduced_model import ReducedModel

__all__ = [
    "BallbarInstrument",
    "located_pivot_mm",
    "setup_truth",
    "simulate_ballbar_setup",
    "simulate_located_campaign",
]

_UM_PER_MM = 1000.0


def _lengths(value, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected lengths in mm, got {value!r}") from None
    if arr.size < 1 or not np.all(np.isfinite(arr)) or np.any(arr < MIN_LENGTH_MM):
        raise InputError(f"{name}: expected finite lengths >= {MIN_LENGTH_MM:g} mm, got {value!r}")
    arr = np.sort(arr)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class BallbarInstrument:
    """A ball bar: nominal (calibrated) lengths, measuring range and accuracy.

    nominal_lengths_mm: the lengths the bar is assembled to [mm] (sorted);
    range_mm: it reads within ±range_mm of a nominal length [mm];
    accuracy_um: ±accuracy of a reading [µm] (uniform noise in simulations).
    """

    nominal_lengths_mm: np.ndarray
    range_mm: float
    accuracy_um: float

    @classmethod
    def of(cls, machine) -> BallbarInstrument:
        """The ball bar of `machine` (a `MachineSpec`: its ``[ballbar]`` lengths,
        range and accuracy)."""
        bb = machine.ballbar
        return cls(bb.lengths_mm, range_mm=bb.range_mm, accuracy_um=bb.accuracy_um)

    def __post_init__(self) -> None:
        lengths = _lengths(self.nominal_lengths_mm, "nominal_lengths_mm")
        rng = bounded_float(self.range_mm, "range_mm", 0.0, strict=True)
        if lengths.size > 1 and np.min(np.diff(lengths)) <= 2.0 * rng:
            raise InputError(
                f"nominal_lengths_mm: {lengths.tolist()} mm are closer than twice the range "
                f"±{rng:g} mm: a reading would not say which length it belongs to"
            )
        object.__setattr__(self, "nominal_lengths_mm", lengths)
        object.__setattr__(self, "range_mm", rng)
        object.__setattr__(self, "accuracy_um", bounded_float(self.accuracy_um, "accuracy_um", 0.0))

    def nominal_for(self, length_mm) -> np.ndarray:
        """[n] the nominal length nearest to each reading [mm]."""
        lengths = np.asarray(length_mm, dtype=float).reshape(-1)
        k = np.argmin(np.abs(lengths[:, None] - self.nominal_lengths_mm[None, :]), axis=1)
        return self.nominal_lengths_mm[k]

    def deviation_mm(self, length_mm) -> np.ndarray:
        """[n] reading minus its nearest nominal length [mm]."""
        lengths = np.asarray(length_mm, dtype=float).reshape(-1)
        return lengths - self.nominal_for(lengths)

    def out_of_range(self, length_mm, widen_mm: float = 0.0) -> np.ndarray:
        """[n] True where a reading is outside ±(range_mm + widen_mm) of its nominal length."""
        widen = bounded_float(widen_mm, "widen_mm", 0.0)
        return np.abs(self.deviation_mm(length_mm)) > self.range_mm + widen

    def check(self, measurements, widen_mm: float = 0.0) -> None:
        """Raise InputError naming the first row (1-based data row) outside the range.

        measurements: BallbarMeasurements or [n] lengths [mm]; widen_mm: an explicit
        widening of the range [mm] (for a bar with a longer transducer, say).
        """
        lengths = (
            measurements.length_mm
            if isinstance(measurements, BallbarMeasurements)
            else np.asarray(measurements, dtype=float).reshape(-1)
        )
        bad = self.out_of_range(lengths, widen_mm)
        if not np.any(bad):
            return
        j = int(np.argmax(bad))
        nominal = float(self.nominal_for(lengths[j : j + 1])[0])
        limit = self.range_mm + float(widen_mm)
        raise InputError(
            f"row {j + 1}: length {lengths[j]:.4f} mm is {lengths[j] - nominal:+.4f} mm from the "
            f"nominal length {nominal:g} mm, outside the bar's range ±{limit:g} mm "
            f"({int(np.sum(bad))} of {lengths.size} rows); locate the pivot with the machine "
            f"or widen the range explicitly"
        )

    def to_dict(self) -> dict:
        """JSON-ready description (mm, µm)."""
        return {
            "nominal_lengths_mm": self.nominal_lengths_mm.tolist(),
            "range_mm": self.range_mm,
            "accuracy_um": self.accuracy_um,
        }


def _controller(truth: ReducedParams, controller):
    if controller is None:
        return NominalModel(NominalParams(d0_mm=truth.d0_mm))
    if not callable(getattr(controller, "inverse", None)):
        raise InputError(f"controller: expected a model with inverse(), got {controller!r}")
    return controller


def located_pivot_mm(
    truth: ReducedParams,
    controller,
    center_mm,
    centring_error_um=(0.0, 0.0, 0.0),
) -> np.ndarray:
    """The true fixed-ball centre after the set-up (module docstring), truth frame [mm].

    truth.forward(controller.inverse(q̄)) + ε; controller: the model the operator
    drives with (None: the nominal controller of truth's d̄0); center_mm: q̄, the
    nominal pivot (base frame) [mm]; centring_error_um:
    ε, the operator's centring error [µm] (truth frame).
    """
    if not isinstance(truth, ReducedParams):
        raise InputError(f"truth: expected ReducedParams, got {type(truth).__name__}")
    ctrl = _controller(truth, controller)
    centre = point_mm(center_mm, "center_mm")
    eps = frozen_vector(centring_error_um, 3, "centring_error_um") / _UM_PER_MM
    d = np.asarray(ctrl.inverse(centre), dtype=float)
    return ReducedModel(truth).forward(d) + eps


def setup_truth(
    truth: ReducedParams,
    controller,
    center_mm,
    centring_error_um=(0.0, 0.0, 0.0),
) -> ReducedParams:
    """truth with δq replaced by the located pivot: δq = pivot_true − q̄ (reduced frame)."""
    pivot = located_pivot_mm(truth, controller, center_mm, centring_error_um)
    return dataclasses.replace(truth, dq_mm=pivot - point_mm(center_mm, "center_mm"))


def simulate_ballbar_setup(
    truth: ReducedParams,
    machine,
    controller=None,
    centring_error_um=(0.0, 0.0, 0.0),
    instrument: BallbarInstrument | None = None,
    center_mm=None,
    n: int | None = None,
    seed: int | None = 0,
    widen_mm: float = 0.0,
) -> tuple[BallbarMeasurements, ReducedParams]:
    """A simulated campaign on `machine` (a `MachineSpec`) with the pivot located by
    the machine (module docstring).

    Returns (measurements, the truth it was simulated from: ``setup_truth``). The
    pattern radii are the instrument's nominal lengths (None: the machine's ball
    bar, `BallbarInstrument.of`); center_mm, n: None for the machine's; noise
    uniform in ±instrument.accuracy_um; the readings are checked against the
    instrument's range (InputError naming the row unless widened by widen_mm).
    """
    instrument = BallbarInstrument.of(machine) if instrument is None else instrument
    if not isinstance(instrument, BallbarInstrument):
        raise InputError(f"instrument: expected BallbarInstrument, got {instrument!r}")
    center_mm = machine.ballbar.pivot_mm if center_mm is None else center_mm
    placed = setup_truth(truth, controller, center_mm, centring_error_um)
    meas = simulate_ballbar(
        placed,
        machine,
        center_mm=center_mm,
        radii_mm=instrument.nominal_lengths_mm,
        n=n,
        noise_um=instrument.accuracy_um,
        seed=seed,
    )
    instrument.check(meas, widen_mm)
    return meas, placed


def simulate_located_campaign(
    truth: ReducedParams | PlaneParams,
    machine,
    *,
    center_mm,
    radii_mm,
    n: int,
    noise_um: float,
    seed: int | None,
    locate_pivot: bool = True,
    centring_error_um=(0.0, 0.0, 0.0),
    order: str = "spiral",
    repeats: int = 0,
    deflection=None,
    thermal=None,
) -> BallbarMeasurements:
    """A simulated campaign of a reduced or plane truth on `machine` (a `MachineSpec`).

    order, repeats: the visiting order and repeated reference poses of the pattern
    (:func:`calibration.campaigns.simulation.ballbar_pattern`; a random order drawn with `seed`).

    The pattern about q̄ = center_mm [mm]; locate_pivot: the ball located with the
    nominal controller at q̄ plus centring_error_um [µm] (truth frame), else at q̄ + δq
    (reduced truth; a plane truth has no δq: the ball at q̄, base frame). Noise uniform
    in ±noise_um [µm], ``default_rng(seed)``. deflection: as
    `calibration.campaigns.simulation.simulate_ballbar`; a located ball also sits where the
    deflected platform put it. thermal: a `calibration.campaigns.thermal.TemperatureRamp` of the
    campaign (None: at 20 °C).
    """
    ball = None  # the ball at q̄ (a reduced truth adds its δq)
    q = point_mm(center_mm, "center_mm")
    d_q = NominalModel(NominalParams(d0_mm=truth.d0_mm)).inverse(q)
    sag = np.zeros(3) if deflection is None or not locate_pivot else deflection(d_q[None, :])[0]
    fam = family_of(truth)  # InputError for anything but a registered parameter set
    if locate_pivot and isinstance(truth, ReducedParams):  # the pivot in its fitted δq
        truth = setup_truth(truth, None, center_mm, centring_error_um)
        truth = dataclasses.replace(truth, dq_mm=np.asarray(truth.dq_mm) + sag)
    elif locate_pivot:  # another family: the ball where its located platform put it
        eps = frozen_vector(centring_error_um, 3, "centring_error_um") / _UM_PER_MM
        ball = fam.model(truth).forward(d_q) + sag + eps
    return simulate_ballbar(
        truth,
        machine,
        center_mm,
        radii_mm,
        n,
        noise_um=noise_um,
        seed=seed,
        order=order,
        repeats=repeats,
        ball_mm=ball,
        deflection=deflection,
        thermal=thermal,
    )
