"""Instruments of a calibration campaign: one registry, one entry an instrument.

An instrument is what a campaign is measured with, and four things follow from it: the
campaign file it writes (its CSV columns, read and written), a simulated campaign on a
known machine, the fit that identifies the parameters from its readings (its residual)
and the report of that fit (the ``report`` object of FIT.json). An `Instrument` holds
the four as functions of the machine (a `MachineSpec`), so a script or a command can
run any campaign the same way::

    bar = instrument("ballbar")
    meas = bar.read("meas.csv", machine)
    fit = bar.fit(meas, machine)
    report = bar.report(fit, machine)

The built-in instruments wrap the library's functions unchanged: ``ballbar``
(`calibration.campaigns.measurements` ball-bar CSV, the located set-up of
`calibration.campaigns.instrument_setup`, `calibration.ballbar_fits.fit.fit_ballbar`,
`calibration.reports.fit_report.ballbar_report`), ``position`` (the position CSV in the
base frame, `calibration.campaigns.simulation.simulate_position`,
`calibration.position_fits.fit.fit_position`, `position_report`) and ``tracker`` (the same
CSV with the points in a laser tracker's own frame,
`calibration.position_fits.tracker.fit_tracker_position`,
`calibration.reports.tracker_report.tracker_report`). Another instrument is one module
that defines an `Instrument` and either calls `register_instrument` (from Python) or is
named in the ``cpm.instruments`` entry-point group of its distribution;
``docs/design.md`` and ``tests/calibration/test_instruments.py`` have a worked example
(a plane-mirror laser interferometer).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from cpm_model.core.exceptions import InputError
from cpm_model.core.registry import Registry

__all__ = [
    "ENTRY_POINT_GROUP",
    "INSTRUMENTS",
    "Instrument",
    "instrument",
    "instruments",
    "register_instrument",
]

ENTRY_POINT_GROUP = "cpm.instruments"
"""Entry-point group whose objects are `Instrument`s found by `instruments`."""


@dataclass(frozen=True)
class Instrument:
    """A campaign's instrument: its file, simulation, fit and report.

    name: a lower-case identifier; summary: one line for a listing; header: the CSV
    columns its campaign file starts with, in order (optional columns may follow);
    kind: the class of its measurements (what read and simulate return, fit takes).

    ``read(path, machine)`` → measurements: the campaign file, validated for `machine`
    (a `MachineSpec`; one-line InputError naming the file and line);
    ``write(meas, path, machine, force=False, **options)`` → Path: the file read reads
    back; ``simulate(truth, machine, **options)`` → measurements: a seeded campaign on
    the true parameters `truth` (PlaneParams or ReducedParams);
    ``fit(meas, machine, **options)`` → a fit object whose ``params`` are the identified
    parameter set (what FIT.json holds);
    ``report(fit, machine, **options)`` → dict: the FIT.json ``report`` object (JSON
    builtins, with a ``flags`` list).
    The options are each instrument's own keywords (documented on its functions).
    """

    name: str
    summary: str
    header: tuple[str, ...]
    kind: type
    read: Callable[..., Any]
    write: Callable[..., Path]
    simulate: Callable[..., Any]
    fit: Callable[..., Any]
    report: Callable[..., dict]

    def __post_init__(self) -> None:
        name = self.name
        if not isinstance(name, str) or not name.isidentifier() or not name.islower():
            raise InputError(f"instrument name: expected a lower-case identifier, got {name!r}")
        header = tuple(self.header) if isinstance(self.header, (tuple, list)) else None
        if not header or not all(isinstance(c, str) and c for c in header):
            raise InputError(
                f"instrument {self.name!r}: header: expected column names, got {self.header!r}"
            )
        object.__setattr__(self, "header", header)
        if not isinstance(self.kind, type):
            raise InputError(
                f"instrument {self.name!r}: kind: expected the measurement class, got {self.kind!r}"
            )
        for part in ("read", "write", "simulate", "fit", "report"):
            if not callable(getattr(self, part)):
                raise InputError(f"instrument {self.name!r}: {part}: expected a function")


# --------------------------------------------------------------------------- ball bar


def _ballbar_write(meas, path, machine, force: bool = False) -> Path:
    from calibration.campaigns.measurements import write_ballbar_csv

    return write_ballbar_csv(meas, path, force=force, machine=machine)


def _ballbar_simulate(
    truth, machine, seed: int | None = 0, noise_um: float | None = None, **options
):
    """The machine's ``[ballbar]`` campaign about its pivot, the ball located with the
    nominal controller (`simulate_located_campaign`; center_mm, radii_mm, n: the
    machine's unless given), noise uniform in ±noise_um [µm] (None: the bar's accuracy)."""
    from calibration.campaigns.instrument_setup import simulate_located_campaign

    bb = machine.ballbar
    options.setdefault("center_mm", bb.pivot_mm)
    options.setdefault("radii_mm", bb.lengths_mm)
    options.setdefault("n", bb.poses)
    noise = bb.accuracy_um if noise_um is None else noise_um
    return simulate_located_campaign(truth, machine, noise_um=noise, seed=seed, **options)


def _ballbar_fit(
    meas, machine, model: str = "scale", fit_length_offset: bool = False, center_mm=None
):
    """The reduced model (eq. 15–17) about center_mm (None: the machine's pivot): the
    poses checked for identifiability, the readings for the bar's range, then
    `fit_ballbar`; model: "scale" (per-axis k_i) or "paper" (the paper's γ_i)."""
    from calibration.ballbar_fits.fit import fit_ballbar
    from calibration.campaigns.instrument_setup import BallbarInstrument
    from calibration.uncertainty.pre_fit_checks import check_ballbar_campaign
    from cpm_model.kinematics.fit_layout import LAYOUTS

    if model not in LAYOUTS:
        raise InputError(f"model: expected one of {', '.join(LAYOUTS)}, got {model!r}")
    pivot = machine.ballbar.pivot_mm if center_mm is None else center_mm
    check_ballbar_campaign(meas, "campaign", pivot, fit_length_offset, machine.d0_mm)
    BallbarInstrument.of(machine).check(meas)
    return fit_ballbar(
        meas, pivot, machine.d0_mm, fit_length_offset=fit_length_offset, layout=LAYOUTS[model]
    )


def _ballbar_report(fit, machine, **options) -> dict:
    """`ballbar_report` with the bar's accuracy from the machine (unless the options give
    it, or declare `inputs`, which hold their own)."""
    from calibration.reports.fit_report import ballbar_report

    if "inputs" not in options:
        options.setdefault("accuracy_um", machine.ballbar.accuracy_um)
    return ballbar_report(fit, **options)


# --------------------------------------------------------------------------- position


def _position_write(meas, path, machine, force: bool = False, frame: str | None = None) -> Path:
    from calibration.campaigns.measurements import write_position_csv

    return write_position_csv(meas, path, force=force, frame=frame, machine=machine)


def _position_simulate(truth, machine, **options):
    from calibration.campaigns.simulation import simulate_position

    return simulate_position(truth, machine, **options)


def _position_fit(meas, machine, method: str = "auto"):
    from calibration.position_fits.fit import fit_position

    return fit_position(meas, machine.d0_mm, method=method)


def _position_report(fit, machine, folds: int | None = None) -> dict:
    from calibration.reports.fit_report import position_report

    return position_report(fit, folds=folds)


# --------------------------------------------------------------------------- tracker


def _tracker_simulate(truth, machine, registration=None, **options):
    """`simulate_position`, the points then seen by a tracker whose frame maps to the
    truth's by `registration` (a `calibration.position_fits.tracker.Registration`,
    tracker → truth frame; None: the truth's own frame)."""
    from dataclasses import replace

    from calibration.campaigns.simulation import simulate_position

    meas = simulate_position(truth, machine, **options)
    if registration is None:
        return meas
    return replace(meas, p_mm=registration.to_tracker(meas.p_mm))


def _tracker_fit(meas, machine):
    from calibration.position_fits.tracker import fit_tracker_position

    return fit_tracker_position(meas, d0_mm=machine.d0_mm)


def _tracker_report(fit, machine, folds: int | None = None) -> dict:
    from calibration.reports.tracker_report import tracker_report

    return tracker_report(fit, folds=folds)


def _builtin() -> tuple[Instrument, ...]:
    from calibration.campaigns.measurements import (
        BALLBAR_HEADER,
        POSITION_HEADER,
        BallbarMeasurements,
        PositionMeasurements,
        read_ballbar_csv,
        read_position_csv,
    )

    return (
        Instrument(
            "ballbar",
            "a ball bar about a fixed pivot: lengths (eq. 15-17, reduced frame)",
            BALLBAR_HEADER,
            BallbarMeasurements,
            read_ballbar_csv,
            _ballbar_write,
            _ballbar_simulate,
            _ballbar_fit,
            _ballbar_report,
        ),
        Instrument(
            "position",
            "platform points in the base frame, e.g. a laser tracker (eq. 10-13)",
            POSITION_HEADER,
            PositionMeasurements,
            read_position_csv,
            _position_write,
            _position_simulate,
            _position_fit,
            _position_report,
        ),
        Instrument(
            "tracker",
            "platform points in a laser tracker's own frame, the registration fitted",
            POSITION_HEADER,
            PositionMeasurements,
            read_position_csv,
            _position_write,
            _tracker_simulate,
            _tracker_fit,
            _tracker_report,
        ),
    )


INSTRUMENTS: Registry[Instrument] = Registry(
    "instrument", Instrument, builtins=_builtin, group=ENTRY_POINT_GROUP
)
"""The instruments by name: the built-in ones (added on first use), those registered,
those of the entry points."""


# The registry's methods under the names the CLI and extensions use.
register_instrument = INSTRUMENTS.register
instruments = INSTRUMENTS.all
instrument = INSTRUMENTS.get
