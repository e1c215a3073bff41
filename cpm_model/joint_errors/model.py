"""Per-joint error parameters of the full 3-PRRR chain and the error-model file.

Joints (names as in the generated URDF): ``limb{i}_P`` prismatic (reading d_i),
``limb{i}_A``, ``limb{i}_M``, ``limb{i}_B`` revolute, and the two platform welds
``closedloop2``, ``closedloop3`` (where limbs 2 and 3 meet the platform; the platform
is part of limb 1).

Each joint has a local basis: its home axis a and two unit vectors b_x, b_y ⟂ a
(b_y = a × b_x). For a revolute joint b_x is the direction, in the plane normal to
a, of the link that arrives at it (as in Denavit–Hartenberg, the twist between two
axes is taken about the link between them): M: A→M, B: M→B; A (no link before it
in that plane): A→M. For a prismatic joint b_x is the unit
e_k × a of the base axis e_k least aligned with a. Parameters (angles [rad] inside,
[deg] in files; offsets [mm]):

- revolute, group ``axis``: ``twist`` (axis rotated about b_x, the twist between
  adjacent axes) and ``tilt`` (about b_y: in the plane of the link, Hayati's β);
  group ``offset``: ``offset_x``, ``offset_y`` (the axis line moved along b_x, b_y).
- prismatic, group ``axis``: ``dir_x``, ``dir_y`` (direction rotated about b_x, b_y);
  group ``offset``: ``d0`` (reading offset δd0 along the direction).
- every joint, group ``placement``: ``rot_x``, ``rot_y``, ``rot_z`` [rad] and
  ``pos_x``, ``pos_y``, ``pos_z`` [mm]: a constant rigid error of the joint's frame
  (base-frame components, rotation about the joint's home point) that moves the joint
  and everything after it. The welds have only this group.

Axis reference (``axis_reference``, default ``"home"``): with ``"home"`` the two angle
errors of every axis are rotations of its home axis, as above. With ``"previous"`` the
angle errors of a revolute joint are taken relative to the previous revolute axis of
its limb as it is after its own errors (Denavit–Hartenberg sense: the twist between
two adjacent axes, about the common normal of the two): for A the reference is its
home axis; for M the actual A axis a_A', for B the actual M axis a_M'. The local basis
then follows the reference: b_x' is the arriving link (M: A→M, B: M→B) made
perpendicular to the reference axis, b_y' = a' × b_x'; the axis is R(b_y', tilt)
R(b_x', twist) a' (offsets and prismatic joints keep their home basis). When both
angles of the joints are selected, the two references are related to first order by an
invertible linear map of each limb's angles, so first-order ranks do not depend on the
choice (values do); with one angle alone they can differ.

Error-model file (TOML)::

    name = "revolute-parallelism"      # optional, one line
    axis_reference = "home"            # optional: "home" (default) or "previous"
    [[errors]]
    joints = "limb*_[AMB]"             # fnmatch pattern(s) on joint names (str or list)
    params = ["axis"]                  # groups and/or parameter names

The selected parameters are the union over the tables, in joint order then parameter
order. The keys are declared by the schema `cpm_model.joint_errors.model_schema`. An optional
``[stiffness]`` table declares the compliance of the chain; it is read by
`cpm_model.joint_errors.compliance` (format in its module docstring).

Built-in presets: ``all`` (groups ``axis`` and ``offset`` of every joint:
3 × (3 + 3 × 4) = 45 parameters) and ``all+placement`` (also ``placement`` of every
joint and weld: + 14 × 6 = 84).
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass
from pathlib import Path

from cpm_model.core.exceptions import InputError
from cpm_model.core.file_limits import MAX_NAME_CHARS  # the cap of the name, re-exported
from cpm_model.core.guarded_files import parse_toml, read_input_text, shorten

__all__ = [
    "AXIS_REFERENCES",
    "ErrorModel",
    "ErrorParameter",
    "JOINT_NAMES",
    "MAX_NAME_CHARS",
    "PARAMETER_GROUPS",
    "PRESETS",
    "error_model",
    "example_error_model_names",
    "example_error_model_path",
    "joint_kind",
    "load_error_model",
    "parse_error_model",
]


JOINT_NAMES = (
    *(f"limb{i}_{j}" for i in (1, 2, 3) for j in ("P", "A", "M", "B")),
    "closedloop2",
    "closedloop3",
)
"""Every joint that carries error parameters, chain order."""

_PLACEMENT = ("rot_x", "rot_y", "rot_z", "pos_x", "pos_y", "pos_z")

PARAMETER_GROUPS = {
    "revolute": {"axis": ("twist", "tilt"), "offset": ("offset_x", "offset_y")},
    "prismatic": {"axis": ("dir_x", "dir_y"), "offset": ("d0",)},
    "weld": {},
}
"""Parameter groups per joint kind (``placement`` is common to all kinds)."""

AXIS_REFERENCES = ("home", "previous")
"""What the angle errors of a revolute axis rotate (module docstring)."""

_ANGLES = {"twist", "tilt", "dir_x", "dir_y", "rot_x", "rot_y", "rot_z"}

PRESETS = {
    "all": ((("*",), ("axis", "offset")),),
    "all+placement": ((("*",), ("axis", "offset", "placement")),),
}
"""Built-in error models: name → ((patterns, groups-or-names), ...)."""


def joint_kind(joint: str) -> str:
    """'prismatic', 'revolute' or 'weld' of a joint name of `JOINT_NAMES`."""
    if joint.startswith("closedloop"):
        return "weld"
    return "prismatic" if joint.endswith("_P") else "revolute"


def _groups(kind: str) -> dict:
    return {**PARAMETER_GROUPS[kind], "placement": _PLACEMENT}


@dataclass(frozen=True)
class ErrorParameter:
    """One error parameter: joint name, parameter name; `is_angle` → rad, else mm."""

    joint: str
    name: str

    @property
    def is_angle(self) -> bool:
        """True for an angle [rad], False for an offset [mm]."""
        return self.name in _ANGLES

    @property
    def label(self) -> str:
        """``joint.name`` as in reports."""
        return f"{self.joint}.{self.name}"

    @property
    def unit(self) -> str:
        """'deg' (file and report unit of angles) or 'mm'."""
        return "deg" if self.is_angle else "mm"


@dataclass(frozen=True)
class ErrorModel:
    """A named selection of per-joint error parameters (chain order, no repeats);
    axis_reference: one of AXIS_REFERENCES (module docstring)."""

    name: str
    parameters: tuple[ErrorParameter, ...]
    axis_reference: str = "home"

    def __post_init__(self) -> None:
        if self.axis_reference not in AXIS_REFERENCES:
            raise InputError(
                f"error model {self.name!r}: axis_reference must be one of "
                f"{', '.join(AXIS_REFERENCES)}, got {self.axis_reference!r}"
            )
        params = tuple(self.parameters)
        if not params or not all(isinstance(p, ErrorParameter) for p in params):
            raise InputError(f"error model {self.name!r}: expected at least one parameter")
        if len(set(params)) != len(params):
            raise InputError(f"error model {self.name!r}: repeated parameters")
        object.__setattr__(self, "parameters", params)

    @property
    def labels(self) -> tuple[str, ...]:
        """``joint.name`` of every parameter."""
        return tuple(p.label for p in self.parameters)

    def __len__(self) -> int:
        return len(self.parameters)


def _select(rules, name: str, where: str, axis_reference: str = "home") -> ErrorModel:
    chosen: set[tuple[str, str]] = set()
    for k, (patterns, wanted) in enumerate(rules):
        joints = [j for j in JOINT_NAMES if any(fnmatch.fnmatchcase(j, p) for p in patterns)]
        if not joints:
            raise InputError(
                f"{where}: errors[{k}].joints {shorten(list(patterns))} matches no joint; "
                f"joints are {', '.join(JOINT_NAMES)}"
            )
        used = set()
        for joint in joints:
            groups = _groups(joint_kind(joint))
            for item in wanted:
                if item in groups:
                    chosen.update((joint, p) for p in groups[item])
                    used.add(item)
                elif any(item in g for g in groups.values()):
                    chosen.add((joint, item))
                    used.add(item)
        unknown = [w for w in wanted if w not in used]
        if unknown:
            raise InputError(
                f"{where}: errors[{k}].params {shorten(unknown)} apply to none of {joints}; groups "
                "are axis, offset, placement; names twist, tilt, offset_x, offset_y, "
                "dir_x, dir_y, d0, rot_x, rot_y, rot_z, pos_x, pos_y, pos_z"
            )
    ordered = []
    for joint in JOINT_NAMES:
        for names in _groups(joint_kind(joint)).values():
            ordered += [ErrorParameter(joint, p) for p in names if (joint, p) in chosen]
    return ErrorModel(name=name, parameters=tuple(ordered), axis_reference=axis_reference)


def parse_error_model(text: str, source: str = "<error model>") -> ErrorModel:
    """An `ErrorModel` from the text of an error-model file (module docstring), checked
    by `cpm_model.joint_errors.model_schema.ErrorModelFile`; InputError naming `source` and the
    key."""
    from cpm_model.core.schema import validate
    from cpm_model.joint_errors.model_schema import ErrorModelFile

    checked = validate(ErrorModelFile, parse_toml(text, source), source)
    rules = [(tuple(table.joints), tuple(table.params)) for table in checked.errors]
    name = Path(source).stem if checked.name is None else checked.name
    return _select(rules, name, source, checked.axis_reference)


def load_error_model(path) -> ErrorModel:
    """`parse_error_model` of a file read by the guarded input layer
    (`cpm_model.core.guarded_files.read_input_text`: regular file, size cap, UTF-8)."""
    text = read_input_text(path, "a UTF-8 TOML error-model file")
    return parse_error_model(text, str(path))


def error_model(spec: str) -> ErrorModel:
    """A preset name of `PRESETS` or the path of an error-model file."""
    if spec in PRESETS:
        return _select(PRESETS[spec], spec, f"preset {spec}")
    return load_error_model(spec)


def example_error_model_names() -> tuple[str, ...]:
    """Names of the error-model files shipped with cpm (package data
    ``cpm_model/error_models/NAME.toml``; in a clone also ``error_models/``), sorted."""
    from importlib.resources import files

    folder = files("cpm_model") / "error_models"
    return tuple(sorted(f.name[:-5] for f in folder.iterdir() if f.name.endswith(".toml")))


def example_error_model_path(name: str) -> Path:
    """Path of the shipped error-model file `name` (see `example_error_model_names`),
    e.g. for ``cpm errors study --errors PATH``; InputError naming the known names."""
    from importlib.resources import files

    names = example_error_model_names()
    if name not in names:
        raise InputError(f"error model {name!r}: expected one of {', '.join(names)}")
    return Path(str(files("cpm_model") / "error_models" / f"{name}.toml"))
