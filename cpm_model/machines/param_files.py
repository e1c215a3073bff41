"""Parameter files: JSON in millimetres and degrees.

The two models' objects::

    reduced: {"model": "reduced", "gamma_deg": [g1, g2, g3], "theta_deg": [tx, ty, tz],
              "dq_mm": [x, y, z], "dl_mm": 0.0, "d0_mm": [..3], "scale": [k1, k2, k3]}
             (dq, dl, d0, scale optional; scale: per-axis reading scale k_i,
             dimensionless, 1 = nominal, default [1, 1, 1])
    plane:   {"model": "plane", "limbs": [{"u": [ux, uy, uz], "gamma_deg": g, "n_mm": n} x3],
              "d0_mm": [..3]}                                        (d0 optional)

A calibration result is a parameter file plus a "report" object, kept as it is.

A file made for a machine other than the embedded default carries
"machine": {"name", "fingerprint"} (`MachineSpec.record`); reading it for another
machine (the embedded default when none is given) is an InputError. A file
without the key is accepted for any machine, and a missing d0_mm is the machine's d̄0.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from cpm_model.core.exceptions import CpmError, InputError
from cpm_model.core.guarded_files import atomic_write_text, check_nesting, read_input_text, shorten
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

_REDUCED_KEYS = {
    "model",
    "gamma_deg",
    "theta_deg",
    "dq_mm",
    "dl_mm",
    "d0_mm",
    "scale",
    "report",
    "machine",
}
_PLANE_KEYS = {"model", "limbs", "d0_mm", "report", "machine"}
_LIMB_KEYS = {"u", "gamma_deg", "n_mm"}


def _numbers(obj: dict, key: str, size: int, where: str, default=None) -> list[float]:
    if key not in obj:
        if default is None:
            raise InputError(f"{where}: missing key '{key}' (expected {size} numbers)")
        return list(default)
    value = obj[key]
    if (
        not isinstance(value, list)
        or len(value) != size
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
    ):
        raise InputError(
            f"{where}: key '{key}': expected a list of {size} numbers, got {_short(value)}"
        )
    if not all(_finite(v) for v in value):
        raise InputError(f"{where}: key '{key}': expected finite numbers, got {_short(value)}")
    return [float(v) for v in value]


def _finite(value) -> bool:
    """math.isfinite that also rejects integers too large for a float."""
    try:
        return math.isfinite(value)
    except OverflowError:
        return False


def _short(value) -> str:
    """repr(value) cut to one short line."""
    return shorten(repr(value))


def _bounded(values: list[float], key: str, limit_deg: float, where: str) -> list[float]:
    for k, v in enumerate(values):
        if abs(v) >= limit_deg:
            raise InputError(
                f"{where}: key '{key}'[{k}] = {v:g} deg; expected |{key}| < {limit_deg:g} deg"
            )
    return values


def _number(obj: dict, key: str, where: str, default=None) -> float:
    if key not in obj:
        if default is None:
            raise InputError(f"{where}: missing key '{key}' (expected a number)")
        return float(default)
    value = obj[key]
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not _finite(value):
        raise InputError(f"{where}: key '{key}': expected a finite number, got {_short(value)}")
    return float(value)


def _check_keys(obj: dict, allowed: set[str], where: str) -> None:
    unknown = sorted(set(obj) - allowed)
    if unknown:
        raise InputError(f"{where}: unknown key '{unknown[0]}' (expected one of {sorted(allowed)})")


def _machine(machine):
    from cpm_model.machines.machine_file import MachineSpec

    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    return machine


def params_from_dict(obj, machine, source: str = "<params>") -> PlaneParams | ReducedParams:
    """Parse a parameter-file object; InputError naming `source` and the key.

    machine: the `MachineSpec` the file is read for: a
    "machine" record must match it; its d̄0 is the default of a missing d0_mm.
    """
    machine = _machine(machine)
    if not isinstance(obj, dict):
        raise InputError(f"{source}: expected a JSON object, got {type(obj).__name__}")
    model = obj.get("model")
    if "model" not in obj:
        raise InputError(f'{source}: missing key \'model\' (expected "reduced" or "plane")')
    if "report" in obj and not isinstance(obj["report"], dict):
        raise InputError(
            f"{source}: key 'report': expected an object, got {type(obj['report']).__name__}"
        )
    if "machine" in obj:
        machine.check_record(obj["machine"], source)
    try:
        if model == "reduced":
            _check_keys(obj, _REDUCED_KEYS, source)
            gamma = _bounded(_numbers(obj, "gamma_deg", 3, source), "gamma_deg", 90.0, source)
            theta = _bounded(_numbers(obj, "theta_deg", 3, source), "theta_deg", 45.0, source)
            return ReducedParams(
                gamma_rad=np.radians(gamma),
                theta_rad=np.radians(theta),
                dq_mm=_numbers(obj, "dq_mm", 3, source, default=(0.0, 0.0, 0.0)),
                dl_mm=_number(obj, "dl_mm", source, default=0.0),
                d0_mm=_numbers(obj, "d0_mm", 3, source, default=machine.d0_mm),
                scale=_numbers(obj, "scale", 3, source, default=(1.0, 1.0, 1.0)),
            )
        if model == "plane":
            _check_keys(obj, _PLANE_KEYS, source)
            limbs = obj.get("limbs")
            if not isinstance(limbs, list) or len(limbs) != 3:
                raise InputError(f"{source}: key 'limbs': expected a list of 3 limb objects")
            normals, gamma, offsets = [], [], []
            for i, limb in enumerate(limbs):
                where = f"{source}: limbs[{i}]"
                if not isinstance(limb, dict):
                    raise InputError(f"{where}: expected an object with keys u, gamma_deg, n_mm")
                _check_keys(limb, _LIMB_KEYS, where)
                normals.append(_numbers(limb, "u", 3, where))
                gamma += _bounded([_number(limb, "gamma_deg", where)], "gamma_deg", 90.0, where)
                offsets.append(_number(limb, "n_mm", where))
            return PlaneParams(
                normals=normals,
                gamma_rad=np.radians(gamma),
                n_mm=offsets,
                d0_mm=_numbers(obj, "d0_mm", 3, source, default=machine.d0_mm),
            )
    except InputError as exc:
        msg = str(exc)
        raise InputError(msg if msg.startswith(source) else f"{source}: {msg}") from None
    raise InputError(f'{source}: key \'model\': expected "reduced" or "plane", got {_short(model)}')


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
    text = json.dumps(params_to_dict(params, report, machine), indent=2, allow_nan=False) + "\n"
    return atomic_write_text(path, text, force=force)
