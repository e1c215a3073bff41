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
from pathlib import Path

from cpm_model.core.exceptions import InputError
from cpm_model.core.registry import Registry

__all__ = [
    "ControllerTarget",
    "ENTRY_POINT_GROUP",
    "TARGETS",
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


def _builtin() -> tuple[ControllerTarget, ...]:
    return (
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


TARGETS: Registry[ControllerTarget] = Registry(
    "target",
    ControllerTarget,
    builtins=_builtin,
    group=ENTRY_POINT_GROUP,
    unknown="--target: unknown target {name!r} (expected one of {names})",
)
"""The targets by name: the built-in ones, those registered, those of the entry points."""


# The registry's methods under the names the CLI and extensions use.
register_target = TARGETS.register
available_targets = TARGETS.all
target = TARGETS.get
