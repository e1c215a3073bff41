"""The functions of the `cpm` face: each a few calls into the library, with the
machine as an argument (never a built-in default)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from analysis.circle_tests.metrics import CircleMetrics, circle_metrics
from analysis.circle_tests.simulation import CircleSpec, run_circle_test
from analysis.deployment.c_code import write_sources
from analysis.deployment.linuxcnc import write_linuxcnc_component
from analysis.deployment.robot_export import export_robot as _export_robot
from calibration.ballbar_fits.fit import BallbarFit
from calibration.campaigns.measurements import BallbarMeasurements, PositionMeasurements
from calibration.instruments.registry import instrument
from calibration.position_fits.fit import PositionFit
from cpm_model.kinematics.nominal_model import NominalModel
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines import machine_file, param_files
from cpm_model.machines.builtin import CIRCLE_RADIUS_MM, default_truth

__all__ = [
    "Calibration",
    "MachineSpec",
    "builtin_machine",
    "calibrate_ballbar",
    "calibrate_position",
    "circle_test",
    "export_robot",
    "generate_c",
    "linuxcnc_component",
    "load_machine",
    "load_params",
    "paper_truth",
    "read_ballbar",
    "read_position",
    "save_params",
    "simulate_ballbar",
    "simulate_position",
]

MachineSpec = machine_file.MachineSpec
"""A machine: strokes, d̄0, limbs, ball bar, material, sections
(`cpm_model.machines.machine_file`)."""

_Params = PlaneParams | ReducedParams


@dataclass(frozen=True)
class Calibration:
    """A calibration result: the identified parameters (reduced frame for a ball bar,
    base frame for a position campaign), its report (the FIT.json ``report`` object:
    residual RMS [µm], σ, flags) and the fit itself."""

    params: _Params
    report: dict
    fit: BallbarFit | PositionFit


def builtin_machine() -> MachineSpec:
    """The built-in machine (the paper's prototype)."""
    return machine_file.default_machine()


def load_machine(path: str | Path) -> MachineSpec:
    """A machine file (TOML), validated; InputError names the file and the key."""
    return machine_file.load_machine(path)


def load_params(path: str | Path, machine: MachineSpec) -> _Params:
    """A parameter file (JSON) read for `machine` (its record must match)."""
    return param_files.load_params(path, machine)


def save_params(
    calibration: Calibration | _Params, path: str | Path, machine: MachineSpec, force: bool = False
) -> Path:
    """Write a parameter file (with the report of a `Calibration`) recorded for `machine`."""
    if isinstance(calibration, Calibration):
        params, report = calibration.params, calibration.report
    else:
        params, report = calibration, None
    return param_files.save_params(params, path, report=report, force=force, machine=machine)


def paper_truth(machine: MachineSpec) -> ReducedParams:
    """The paper's identified β′, δq (section 5) on the machine's d̄0: a simulated truth."""
    return dataclasses.replace(default_truth(), d0_mm=np.array(machine.d0_mm))


def simulate_ballbar(
    truth: _Params, machine: MachineSpec, seed: int | None = 0, noise_um: float | None = None
) -> BallbarMeasurements:
    """The machine's ball-bar campaign on `truth`, as ``cpm simulate ballbar``: its
    ``[ballbar]`` bars and poses about the pivot, the ball located with the nominal
    controller (a real set-up), noise uniform in ±noise_um [µm] (None: the bar's
    accuracy)."""
    return instrument("ballbar").simulate(truth, machine, seed=seed, noise_um=noise_um)


def simulate_position(
    truth: _Params, machine: MachineSpec, n: int = 50, noise_um: float = 10.0, seed: int | None = 0
) -> PositionMeasurements:
    """n laser-tracker points uniform in the stroke box, Gaussian noise σ = noise_um [µm]."""
    return instrument("position").simulate(truth, machine, n=n, noise_um=noise_um, seed=seed)


def read_ballbar(path: str | Path, machine: MachineSpec) -> BallbarMeasurements:
    """A ball-bar campaign CSV (``d1_mm,d2_mm,d3_mm,length_mm``) of `machine`."""
    return instrument("ballbar").read(path, machine)


def read_position(path: str | Path, machine: MachineSpec) -> PositionMeasurements:
    """A position campaign CSV (``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm``) of `machine`."""
    return instrument("position").read(path, machine)


def calibrate_ballbar(
    meas: BallbarMeasurements,
    machine: MachineSpec,
    model: str = "scale",
    fit_length_offset: bool = False,
) -> Calibration:
    """Identify the reduced model (eq. 15–17) from a ball-bar campaign about the
    machine's pivot, as ``cpm calibrate ballbar``: the campaign's poses checked for
    identifiability, the readings for the bar's range, then the fit and its report.
    model: "scale" (per-axis scale k_i) or "paper" (the paper's γ_i)."""
    bar = instrument("ballbar")
    fit = bar.fit(meas, machine, model=model, fit_length_offset=fit_length_offset)
    return Calibration(params=fit.params, report=bar.report(fit, machine), fit=fit)


def calibrate_position(meas: PositionMeasurements, machine: MachineSpec) -> Calibration:
    """Identify the plane model (eq. 10–13) from a position campaign (base frame)."""
    position = instrument("position")
    fit = position.fit(meas, machine)
    return Calibration(params=fit.params, report=position.report(fit, machine), fit=fit)


def circle_test(
    truth: _Params,
    machine: MachineSpec,
    controller: _Params | None = None,
    radius_mm: float = CIRCLE_RADIUS_MM,
    plane: str = "XY",
) -> CircleMetrics:
    """ISO 230-4 circular test of `truth` driven by `controller` (None: the machine's
    nominal controller p = d + d̄0) about the machine's ball-bar pivot, inside its
    strokes: max |radial error| and the other metrics [µm]."""
    ctrl = (
        NominalModel(machine.nominal_params())
        if controller is None
        else param_files.model_of(controller)
    )
    pivot = np.array(machine.ballbar.pivot_mm)
    spec = CircleSpec(radius_mm=radius_mm, center_mm=pivot, plane=plane)
    test = run_circle_test(param_files.model_of(truth), ctrl, spec, machine=machine)
    return circle_metrics(test)


def export_robot(
    params: _Params, path: str | Path, machine: MachineSpec, fmt: str = "urdf", force: bool = False
) -> list[Path]:
    """A full-chain URDF (+ loop YAML) or MJCF whose plane model is `params` (a
    scale in the transmission); the machine's design fills what `params` lacks."""
    return _export_robot(params, path, fmt, force=force, machine=machine)


def generate_c(params: _Params, out_dir: str | Path, force: bool = False) -> list[Path]:
    """C code (CasADi) of the calibrated kinematics: cpm_kinematics.c/.h and a README."""
    return write_sources(params, out_dir, force=force)


def linuxcnc_component(
    params: _Params, out_dir: str | Path, machine: MachineSpec, force: bool = False
) -> list[Path]:
    """A LinuxCNC 2.9 kinematics component and a sample configuration whose joint
    limits are the machine's strokes."""
    return write_linuxcnc_component(params, out_dir, strokes_mm=machine.strokes_mm, force=force)
