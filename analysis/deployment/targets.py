"""Controller targets of `cpm codegen`: one registry, one entry a target.

A target turns a parameter set (and the machine it belongs to) into the files a
controller builds or loads. The built-in targets are ``c`` (`analysis.deployment.c_code`:
CasADi C sources) and ``linuxcnc`` (`analysis.deployment.linuxcnc`: a kinematics component and
a sample configuration). Another target is one module that defines a
`ControllerTarget` and either calls `register_target` (from Python) or is named in
the ``cpm.targets`` entry-point group of its distribution (then ``cpm codegen
--target NAME`` finds it); ``docs/design.md`` has a worked example.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from importlib.metadata import entry_points
from pathlib import Path

from cpm_model.core.exceptions import InputError

__all__ = [
    "ControllerTarget",
    "ENTRY_POINT_GROUP",
    "available_targets",
    "register_target",
    "target",
]

ENTRY_POINT_GROUP = "cpm.targets"
"""Entry-point group whose objects are `ControllerTarget`s found by `available_targets`."""


@dataclass(frozen=True)
class ControllerTarget:
    """A code-generation target.

    name: the ``--target`` value; summary: one line for the help; files(): the names
    of the files it writes into its folder (checked before anything is computed);
    write(params, out_dir, machine, force, source): writes them, returns the paths
    (params: PlaneParams or ReducedParams; machine: the `MachineSpec`; source: the
    parameter file's name, a label for comments). gravity: write also takes
    ``loaded=`` (a `cpm_model.weight.loaded_kinematics.LoadedKinematics`: ``--gravity``).
    """

    name: str
    summary: str
    files: Callable[[], tuple[str, ...]]
    write: Callable[..., list[Path]]
    gravity: bool = False

    def __post_init__(self) -> None:
        if not self.name.isidentifier() or not self.name.islower():
            raise InputError(f"target name: expected a lower-case identifier, got {self.name!r}")


def _c_files() -> tuple[str, ...]:
    from analysis.deployment.c_code import GENERATED_FILES

    return GENERATED_FILES


def _c_write(params, out_dir, machine, force: bool = False, source: str | None = None, loaded=None):
    from analysis.deployment.c_code import write_sources

    return write_sources(params, out_dir, force=force, source=source, loaded=loaded)


def _linuxcnc_files() -> tuple[str, ...]:
    from analysis.deployment.linuxcnc import component_files

    return component_files()


def _linuxcnc_write(
    params, out_dir, machine, force: bool = False, source: str | None = None, loaded=None
):
    from analysis.deployment.linuxcnc import write_linuxcnc_component

    # the sample configuration's joint limits are the machine's strokes
    return write_linuxcnc_component(
        params,
        out_dir,
        strokes_mm=machine.strokes_mm,
        force=force,
        source=source,
        machine_record=machine.record(),
        loaded=loaded,
    )


_REGISTRY: dict[str, ControllerTarget] = {
    t.name: t
    for t in (
        ControllerTarget(
            "c", "CasADi C sources (cc -O2 *.c -lm)", _c_files, _c_write, gravity=True
        ),
        ControllerTarget(
            "linuxcnc",
            "a LinuxCNC 2.9 kinematics module (halcompile) and a sample configuration",
            _linuxcnc_files,
            _linuxcnc_write,
            gravity=True,
        ),
    )
}


def register_target(new: ControllerTarget) -> ControllerTarget:
    """Add a target (InputError if the name is taken by another one); returns it."""
    if not isinstance(new, ControllerTarget):
        raise InputError(f"target: expected a ControllerTarget, got {type(new).__name__}")
    known = _REGISTRY.get(new.name)
    if known is not None and known is not new:
        raise InputError(f"target {new.name!r}: already registered")
    _REGISTRY[new.name] = new
    return new


def available_targets() -> dict[str, ControllerTarget]:
    """The registered targets and those of the ``cpm.targets`` entry points, by name."""
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name not in _REGISTRY:
            register_target(ep.load())
    return dict(_REGISTRY)


def target(name: str) -> ControllerTarget:
    """The target `name`; InputError listing the available ones."""
    if name in _REGISTRY:  # a registered one without a scan of the entry points (~15 ms)
        return _REGISTRY[name]
    targets = available_targets()
    if name not in targets:
        raise InputError(
            f"--target: unknown target {name!r} (expected one of {', '.join(targets)})"
        )
    return targets[name]
