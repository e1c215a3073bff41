"""Parameter files: JSON in millimetres and degrees.

The two models' objects::

    reduced: {"model": "reduced", "gamma_deg": [g1, g2, g3], "theta_deg": [tx, ty, tz],
              "dq_mm": [x, y, z], "dl_mm": 0.0, "d0_mm": [..3], "scale": [k1, k2, k3]}
             (dq, dl, d0, scale optional; scale: per-axis reading scale k_i,
             dimensionless, 1 = nominal, default [1, 1, 1])
    plane:   {"model": "plane", "limbs": [{"u": [ux, uy, uz], "gamma_deg": g, "n_mm": n} x3],
              "d0_mm": [..3]}                                        (d0 optional)

A calibration result is a parameter file plus a "report" object, kept as it is.
The keys' types and ranges are declared by the schema (`cpm_model.machines.param_schema`); a
file is written by `cpm_model.core.guarded_files.json_text` (finite numbers only).

A file made for a machine other than the embedded default carries
"machine": {"name", "fingerprint"} (`MachineSpec.record`); reading it for another
machine (the embedded default when none is given) is an InputError. A file
without the key is accepted for any machine, and a missing d0_mm is the machine's d̄0.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from cpm_model.core.exceptions import CpmError, InputError
from cpm_model.core.guarded_files import (
    atomic_write_text,
    check_nesting,
    json_text,
    read_input_text,
    shorten,
)
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.params import PlaneParams, ReducedParams

__all__ = [
    "load_params",
    "model_of",
    "params_from_dict",
    "params_to_dict",
    "read_param_file",
    "save_params",
]


def _short(value) -> str:
    """repr(value) cut to one short line."""
    return shorten(repr(value))


def _machine(machine):
    from cpm_model.machines.machine_file import MachineSpec

    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    return machine


def params_from_dict(obj, machine, source: str = "<params>") -> PlaneParams | ReducedParams:
    """Parse a parameter-file object, checked by the schema (`cpm_model.machines.param_schema`);
    InputError naming `source` and the key.

    machine: the `MachineSpec` the file is read for: a
    "machine" record must match it; its d̄0 is the default of a missing d0_mm.
    """
    from cpm_model.core.schema import got, validate
    from cpm_model.machines.param_schema import PlaneFile, ReducedFile

    machine = _machine(machine)
    if not isinstance(obj, dict):
        raise InputError(f"{source}: expected a JSON object, got {got(obj)}")
    if "model" not in obj:
        raise InputError(f'{source}: model: missing key (expected "reduced" or "plane")')
    kind = obj["model"]
    schema = (
        {"reduced": ReducedFile, "plane": PlaneFile}.get(kind) if isinstance(kind, str) else None
    )
    if schema is None:
        raise InputError(f'{source}: model: expected "reduced" or "plane", got {got(obj["model"])}')
    if "machine" in obj:
        machine.check_record(obj["machine"], source)
    checked = validate(schema, obj, source, table="an object")
    d0_mm = machine.d0_mm if checked.d0_mm is None else checked.d0_mm
    try:
        if isinstance(checked, ReducedFile):
            return ReducedParams(
                gamma_rad=np.radians(checked.gamma_deg),
                theta_rad=np.radians(checked.theta_deg),
                dq_mm=checked.dq_mm,
                dl_mm=checked.dl_mm,
                d0_mm=d0_mm,
                scale=checked.scale,
            )
        return PlaneParams(
            normals=[limb.u for limb in checked.limbs],
            gamma_rad=np.radians([limb.gamma_deg for limb in checked.limbs]),
            n_mm=[limb.n_mm for limb in checked.limbs],
            d0_mm=d0_mm,
        )
    except InputError as exc:  # the geometry: unit, independent directions; the scale
        raise InputError(f"{source}: {exc}") from None


def params_to_dict(
    params: PlaneParams | ReducedParams, report: dict | None = None, machine=None
) -> dict:
    """Parameter-file object (mm, deg) of a parameter set, with an optional report;
    "machine" holds the record of `machine` unless it is None or the embedded default."""
    from cpm_model.machines.machine_file import machine_record

    name = family_of(params).name
    if name not in _WRITERS:
        raise CpmError(f"params_to_dict: the {name} family has no parameter-file format")
    out = {"model": name, **_WRITERS[name](params)}
    record = machine_record(machine)
    if record is not None:
        out["machine"] = record
    if report is not None:
        out["report"] = report
    return out


def _reduced_dict(params: ReducedParams) -> dict:
    return {
        "gamma_deg": np.degrees(params.gamma_rad).tolist(),
        "theta_deg": np.degrees(params.theta_rad).tolist(),
        "dq_mm": params.dq_mm.tolist(),
        "dl_mm": params.dl_mm,
        "d0_mm": params.d0_mm.tolist(),
        "scale": params.scale.tolist(),
    }


def _plane_dict(params: PlaneParams) -> dict:
    return {
        "limbs": [
            {
                "u": params.normals[i].tolist(),
                "gamma_deg": float(np.degrees(params.gamma_rad[i])),
                "n_mm": float(params.n_mm[i]),
            }
            for i in range(3)
        ],
        "d0_mm": params.d0_mm.tolist(),
    }


_WRITERS = {"reduced": _reduced_dict, "plane": _plane_dict}
"""The parameter-file object (but its "model" key) of each family that has a file format."""


def read_param_file(path) -> dict:
    """The raw JSON object of a parameter file; InputError for missing or non-JSON files."""
    path = Path(path)
    text = read_input_text(path, "a JSON parameter file")
    try:
        obj = json.loads(text, parse_constant=_reject_constant, object_pairs_hook=_no_duplicates)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: line {exc.lineno}: not valid JSON ({exc.msg})") from None
    except InputError as exc:  # a duplicate key or a non-finite constant
        raise InputError(f"{path}: {exc}") from None
    except RecursionError:
        raise InputError(f"{path}: JSON nested too deeply; expected a parameter file") from None
    except ValueError as exc:  # e.g. an integer of more than 4300 digits
        raise InputError(f"{path}: not a usable JSON number ({_short(str(exc))})") from None
    check_nesting(obj, str(path))
    return obj


def _reject_constant(name: str):
    raise InputError(f"non-finite number {name} (expected finite numbers)")


def _no_duplicates(pairs: list) -> dict:
    obj = {}
    for key, value in pairs:
        if key in obj:
            raise InputError(f"key {key!r} appears twice in one object (expected it once)")
        obj[key] = value
    return obj


def load_params(path, machine) -> PlaneParams | ReducedParams:
    """Load a `reduced` or `plane` parameter file (a calibration result works too)
    for `machine` (None: the embedded default; see `params_from_dict`)."""
    try:
        obj = read_param_file(path)
    except InputError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith(str(path)) else f"{path}: {msg}") from None
    return params_from_dict(obj, source=str(path), machine=machine)


def model_of(params: PlaneParams | ReducedParams):
    """The kinematic model of a parameter set (`ParameterFamily.model`): PlaneModel of
    plane, ReducedModel of reduced (CasADi is loaded then, not with the files)."""
    return family_of(params).model(params)


def save_params(
    params, path, report: dict | None = None, force: bool = False, machine=None
) -> Path:
    """Write a parameter file atomically (refuses to overwrite unless `force`),
    recording `machine` (see `params_to_dict`)."""
    text = json_text(params_to_dict(params, report, machine), str(path))
    return atomic_write_text(path, text, force=force)
