"""Parameter families: what the library needs to know of a kind of parameter set, once.

A `ParameterFamily` describes one parameter class (``ReducedParams``, ``PlaneParams``):
its name (the ``model`` key of its parameter files), the frame its positions are in,
its kinematic model, the flat parameter vector of the generated C code (names with
units, the vector of a set, CasADi fk/ik expressions of it) and the few facts the
simulation and export code asks of it (the per-axis reading scale, the plane model in
slider travel, the ball-bar errors it carries, the tilt of its frame). Modules that
used to branch on the class ask `family_of(params)` instead; a new family registered
with `register_family` goes through them unchanged (a test registers the nominal
model as a third family, ``tests/cpm_model/test_families.py``).

Every parameter class of a family has ``d0_mm``, the nominal actuator offsets d̄0 [mm]
(the ball-bar pattern and the generated ball-bar residual are placed with it).
Frames: ``base`` (the machine's nominal frame) or ``reduced`` (eq. 14).

CasADi is imported when a model or an expression is built, not with this module
(parameter files read without it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.eta_slots import BETA_NAMES
from cpm_model.kinematics.params import PlaneParams, ReducedParams

__all__ = [
    "FRAMES",
    "PLANE",
    "ParameterFamily",
    "REDUCED",
    "families",
    "family",
    "family_of",
    "register_family",
]

FRAMES = ("base", "reduced")
"""The frames a family's positions can be in."""


def _ones(params) -> np.ndarray:
    return np.ones(3)


def _no_ball_errors(params) -> tuple[np.ndarray, float]:
    return np.zeros(3), 0.0


def _no_tilt(params) -> float:
    return 0.0


@dataclass(frozen=True)
class ParameterFamily:
    """One parameter family (module docstring).

    name: its name, the ``model`` key of its parameter files ("reduced", "plane").
    params_type: its parameter class (frozen dataclass with ``d0_mm`` [mm]).
    frame: the frame of its positions, one of `FRAMES`.
    model: params → its kinematic model (``forward``/``inverse`` numpy over (..., 3)
    mm, ``forward_fun``/``inverse_fun`` casadi.Functions d_mm[3] ↔ p_mm[3]).
    vector_names: names with units of its flat parameter vector (the ``params``
    input of the generated ``cpm_fk_param``/``cpm_ik_param``).
    vector_doc: one paragraph on that vector (the generated README's).
    to_vector: params → that vector (numpy, len(vector_names)).
    vector_exprs: (vec, d_mm, p_mm) CasADi SX → (p_mm(d, vec), d_mm(p, vec)).
    plane_of_travel: params → the `PlaneParams` of the same kinematics in slider
    travel q = k d (k = reading_scale), in the family's frame; None: no plane model.
    reading_scale: params → per-axis reading scale k [3] [1] (default ones).
    ballbar_errors: params → (δq [3] mm, δl mm) the set carries for ball-bar use
    (eq. 15; default zeros: the ball where the campaign puts it, the bar as read).
    frame_tilt_rad: params → bound on the rotation between its frame and the base
    frame [rad] (default 0).
    """

    name: str
    params_type: type
    frame: str
    model: Callable[[Any], Any]
    vector_names: tuple[str, ...]
    vector_doc: str
    to_vector: Callable[[Any], np.ndarray]
    vector_exprs: Callable[[Any, Any, Any], tuple[Any, Any]]
    plane_of_travel: Callable[[Any], PlaneParams] | None = None
    reading_scale: Callable[[Any], np.ndarray] = _ones
    ballbar_errors: Callable[[Any], tuple[np.ndarray, float]] = _no_ball_errors
    frame_tilt_rad: Callable[[Any], float] = _no_tilt

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.isidentifier():
            raise InputError(f"family name: expected an identifier, got {self.name!r}")
        if not isinstance(self.params_type, type):
            raise InputError(f"family {self.name!r}: params_type: expected a class")
        if self.frame not in FRAMES:
            raise InputError(
                f"family {self.name!r}: frame: expected one of {FRAMES}, got {self.frame!r}"
            )
        object.__setattr__(self, "vector_names", tuple(self.vector_names))


_REGISTRY: dict[str, ParameterFamily] = {}


def register_family(fam: ParameterFamily) -> ParameterFamily:
    """Register `fam` (returned); InputError when its name or class is taken."""
    if not isinstance(fam, ParameterFamily):
        raise InputError(f"register_family: expected a ParameterFamily, got {type(fam).__name__}")
    for other in _REGISTRY.values():
        if other.name == fam.name or other.params_type is fam.params_type:
            raise InputError(
                f"register_family: family {other.name!r} ({other.params_type.__name__}) "
                f"is registered; expected a new name and class, got {fam.name!r} "
                f"({fam.params_type.__name__})"
            )
    _REGISTRY[fam.name] = fam
    return fam


def families() -> tuple[ParameterFamily, ...]:
    """The registered families, in registration order (reduced, plane, then others)."""
    return tuple(_REGISTRY.values())


def family(name: str) -> ParameterFamily:
    """The family called `name`; InputError naming the registered ones otherwise."""
    try:
        return _REGISTRY[name]
    except (KeyError, TypeError):
        raise InputError(
            f"parameter family: expected one of {sorted(_REGISTRY)}, got {name!r}"
        ) from None


def family_of(params: object) -> ParameterFamily:
    """The family of a parameter set (its class or the nearest registered base class);
    InputError naming the registered classes otherwise."""
    by_type = {fam.params_type: fam for fam in _REGISTRY.values()}
    for cls in type(params).__mro__:
        if cls in by_type:
            return by_type[cls]
    expected = " or ".join(f.params_type.__name__ for f in _REGISTRY.values())
    raise InputError(f"params: expected {expected}, got {type(params).__name__}")


# ------------------------------------------------------------------ the reduced family
_D0_NAMES = tuple(f"d0_{i}_mm" for i in (1, 2, 3))
_SCALE_NAMES = ("scale1", "scale2", "scale3")


def _reduced_model(params: ReducedParams):
    from cpm_model.kinematics.reduced_model import ReducedModel

    return ReducedModel(params)


def _reduced_vector(params: ReducedParams) -> np.ndarray:
    return np.concatenate([params.beta_rad, params.d0_mm, params.scale])


def _reduced_exprs(vec, d, p):
    from cpm_model.kinematics.reduced_model import forward_expr, inverse_expr

    beta, d0, k = vec[0:6], vec[6:9], vec[9:12]
    return forward_expr(beta, d0, d, k), inverse_expr(beta, d0, p, k)


def _reduced_plane(params: ReducedParams) -> PlaneParams:
    """Rows u_i2 of θ, γ, n = 0, offsets k d̄0 (the plane rows in q = k d)."""
    if not params.has_scale:
        return params.to_plane()
    return PlaneParams(
        normals=params.normals,
        gamma_rad=params.gamma_rad,
        n_mm=np.zeros(3),
        d0_mm=params.d0_mm * params.scale,
    )


REDUCED = register_family(
    ParameterFamily(
        name="reduced",
        params_type=ReducedParams,
        frame="reduced",
        model=_reduced_model,
        vector_names=tuple(f"{name}_rad" for name in BETA_NAMES) + _D0_NAMES + _SCALE_NAMES,
        vector_doc="β′ = [γ1, γ2, θz, γ3, θx, θy] in the order of eq. 14 [rad], then d̄0 [mm].",
        to_vector=_reduced_vector,
        vector_exprs=_reduced_exprs,
        plane_of_travel=_reduced_plane,
        reading_scale=lambda params: np.array(params.scale, dtype=float),
        ballbar_errors=lambda params: (params.dq_mm, params.dl_mm),
        frame_tilt_rad=lambda params: float(np.linalg.norm(params.theta_rad)),
    )
)
"""The reduced model (eq. 14) of β′, d̄0 and the scale k, with δq and δl for the ball
bar, in the reduced frame; its vector (12) is β′ [rad], d̄0 [mm], k1..3 [1]."""


# ------------------------------------------------------------------ the plane family
def _plane_model(params: PlaneParams):
    from cpm_model.kinematics.plane_model import PlaneModel

    return PlaneModel(params)


def _plane_vector(params: PlaneParams) -> np.ndarray:
    return np.concatenate([params.normals.ravel(), params.gamma_rad, params.n_mm, params.d0_mm])


def _plane_exprs(vec, d, p):
    import casadi as ca

    from cpm_model.kinematics.plane_model import forward_expr, inverse_expr

    rows = [vec[3 * i : 3 * i + 3].T / ca.norm_2(vec[3 * i : 3 * i + 3]) for i in range(3)]
    normals = ca.vertcat(*rows)
    gamma, offsets, d0 = vec[9:12], vec[12:15], vec[15:18]
    return (
        forward_expr(normals, gamma, offsets, d0, d),
        inverse_expr(normals, gamma, offsets, d0, p),
    )


PLANE = register_family(
    ParameterFamily(
        name="plane",
        params_type=PlaneParams,
        frame="base",
        model=_plane_model,
        vector_names=(
            tuple(f"u{i}2_{axis}" for i in (1, 2, 3) for axis in "xyz")
            + tuple(f"gamma{i}_rad" for i in (1, 2, 3))
            + tuple(f"n{i}_mm" for i in (1, 2, 3))
            + _D0_NAMES
        ),
        vector_doc=(
            "The three plane normals u_i2 row by row (each normalised inside, so only "
            "its direction counts: with γ and n these are the 12 plane parameters), "
            "the incident angles γ1..3 [rad], the offsets n1..3 [mm], then d̄0 [mm]."
        ),
        to_vector=_plane_vector,
        vector_exprs=_plane_exprs,
        plane_of_travel=lambda params: params,
    )
)
"""The plane model (eq. 2–7) of the normals, γ, n and d̄0, in the base frame; its
vector (18) is rows u_12, u_22, u_32 (x, y, z), γ1..3 [rad], n1..3 [mm], d̄0 [mm]."""
