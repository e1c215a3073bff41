"""Deflection maps kept on disk, so that a command builds a machine's map once.

`cached_deflection_map` returns `deflection_map.deflection_map` of its arguments,
read from ``<compiled.cache_dir()>/deflection-maps/<key>.json`` when an earlier run
stored it. The key is the SHA-256 of the machine file's content (name and ball bar
left out: they do not change the deflection), the map's options, the CasADi version and
the source of the modules the equilibrium comes from, so a change to any of them builds
a new map. A file is written whole (`files.atomic_write_text`) or not at all; one that
cannot be read is built again.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import casadi as ca

from cpm_model.core.compiled_c import cache_dir
from cpm_model.core.guarded_files import json_text, read_input_bytes, read_input_text
from cpm_model.core.validation import float_triple, read_only
from cpm_model.machines.machine_file import MachineSpec
from cpm_model.weight.deflection_map import DEFAULT_SPACING_MM, DeflectionMap

__all__ = ["cached_deflection_map", "map_cache_path"]

_SOURCES = (
    "weight/deflection_map.py",
    "weight/deflection.py",
    "machines/loads.py",
    "joint_errors/compliance.py",
    "joint_errors/chain.py",
    "kinematics/joint_frames.py",
    "machines/stiffness.py",
    "machines/shapes.py",
)


def map_cache_path(machine: MachineSpec, **options: object) -> Path:
    """Where the map of `machine` with `options` (those of `deflection_map`) is kept."""
    content = {k: v for k, v in machine.to_dict().items() if k not in ("name", "ballbar")}
    digest = hashlib.sha256()
    version = ca.__version__  # type: ignore[attr-defined]  # not in CasADi's stubs
    digest.update(json.dumps([content, options, version], sort_keys=True).encode())
    here = Path(__file__).parents[1]
    for name in _SOURCES:
        digest.update(read_input_bytes(here / name, "a cpm source file"))
    return cache_dir() / "deflection-maps" / f"{digest.hexdigest()[:32]}.json"


def _read(path: Path) -> DeflectionMap | None:
    try:
        data = json.loads(read_input_text(path, "a cached deflection map (JSON)"))
        return DeflectionMap(
            grid_mm=tuple(read_only(g) for g in data["grid_mm"]),
            bodies_mm=read_only(data["bodies_mm"]),
            per_kg_mm=read_only(data["per_kg_mm"]),
            reference_kg=float(data["reference_kg"]),
            payload_com_mm=float_triple(data["payload_com_mm"]),
            assumptions=str(data["assumptions"]),
        )
    except Exception:  # a missing, partial or foreign file: build the map again
        return None


def _write(path: Path, table: DeflectionMap) -> None:
    from cpm_model.core.guarded_files import atomic_write_text

    record = {
        "grid_mm": [g.tolist() for g in table.grid_mm],
        "bodies_mm": table.bodies_mm.tolist(),
        "per_kg_mm": table.per_kg_mm.tolist(),
        "reference_kg": table.reference_kg,
        "payload_com_mm": list(table.payload_com_mm),
        "assumptions": table.assumptions,
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
        atomic_write_text(path, json_text(record, str(path), indent=None), force=True)
    except OSError:  # no cache: the map is still returned
        pass


def cached_deflection_map(
    machine: MachineSpec,
    *,
    spacing_mm: float = DEFAULT_SPACING_MM,
    payload_com_mm: Iterable[float] | None = None,
    reference_kg: float | None = None,
) -> DeflectionMap:
    """`deflection_map.deflection_map(machine, ...)`, from the cache when stored there."""
    from cpm_model.weight.deflection_map import deflection_map

    com = None if payload_com_mm is None else [float(v) for v in payload_com_mm]
    options: dict[str, Any] = {
        "spacing_mm": float(spacing_mm),
        "payload_com_mm": com,
        "reference_kg": reference_kg,
    }
    path = map_cache_path(machine, **options)
    table = _read(path)
    if table is None:
        table = deflection_map(machine, **options)
        _write(path, table)
    return table
