"""The embedded default machine: the prototype CPM of the paper.

Table 1 of the paper lost its labels; its values are assigned here as follows
(all mm, base frame, Z up, the platform hanging below the rails):

====  ======  ==========================================================
row   value   used as
====  ======  ==========================================================
1     225.0   d̄01, X actuator offset
2     226.8   d̄02, Y actuator offset
3     914.4   d̄03 of the source's frame; not used: d̄03 = −680.0 here so
              the 300 mm Z stroke spans both hemispheres of the experiment
4     223.9   e_x, X offset of the Z rail
5     0.0     e_y, Y offset of the Z rail
6     400.0   e_z, the Y rail runs 400 mm below the X rail; the X limb's
              carriage drops its first revolute axis by the same 400 mm
7     373.0   ℓ_11 = ℓ_12, the two links of the X limb
8     406.0   ℓ_21 = ℓ_22, the two links of the Y limb
9     384.0   ℓ_31 = ℓ_32, the two links of the Z limb
10    105.0   platform radius: B_i on a horizontal circle about P
====  ======  ==========================================================

The plane model does not depend on link lengths (paper, section 3), so this
assignment only has to give a chain that assembles over the whole stroke box,
which the tests check.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.geometry import FullGeometry, LimbDesign, assemble
from cpm_model.kinematics.params import NominalParams, ReducedParams

__all__ = [
    "BALLBAR_ACCURACY_UM",
    "BALLBAR_POSES",
    "BALL_CENTER_MM",
    "BALL_RADII_MM",
    "CIRCLE_RADIUS_MM",
    "D0_MM",
    "PAPER_AFTER_UM",
    "PAPER_BEFORE_UM",
    "PAPER_BETA_DEG",
    "PAPER_DQ_MM",
    "RANDOM_TRUTH_ANGLE_DEG",
    "RANDOM_TRUTH_DQ_MM",
    "STROKES_MM",
    "TABLE1_MM",
    "default_designs",
    "default_truth",
    "nominal_geometry",
    "nominal_params",
    "random_truth",
    "stroke_box_mm",
]

STROKES_MM = (400.0, 400.0, 300.0)
"""Actuator strokes Δd_i: readings d_i lie in [0, Δd_i] [mm]."""

D0_MM = (225.0, 226.8, -680.0)
"""Nominal actuator offsets d̄0 [mm]."""

TABLE1_MM = (225.0, 226.8, 914.4, 223.9, 0.0, 400.0, 373.0, 406.0, 384.0, 105.0)
"""Table 1 of the paper ("optimized design parameters"), in its order."""

BALL_CENTER_MM = (430.0, 430.0, -530.0)
"""Nominal fixed-ball centre q̄ of the ball-bar experiment, base frame [mm]."""

BALL_RADII_MM = (100.0, 150.0)
"""Ball-bar lengths (hemisphere radii) of the paper's campaign [mm]."""

BALLBAR_POSES = 32
"""Number of ball-bar poses of the paper's campaign."""

BALLBAR_ACCURACY_UM = 0.5
"""Renishaw QC10 accuracy ±0.5 µm."""

CIRCLE_RADIUS_MM = 150.0
"""Radius of the paper's XY circular test [mm]."""

PAPER_BETA_DEG = (0.000, -0.001, 0.113, -0.006, -0.061, 0.133)
"""Identified β′ = [γ1, γ2, θz, γ3, θx, θy] of section 5 [deg]."""

PAPER_DQ_MM = (-0.018, 0.017, 1.030)
"""Identified fixed-ball centre error δq of section 5 [mm]."""

PAPER_BEFORE_UM = 534.0
"""Max |radial error| of the paper's XY circle before calibration (Fig. 7) [µm]."""

PAPER_AFTER_UM = 128.0
"""Max |radial error| of the paper's XY circle after calibration (Fig. 8) [µm]."""

RANDOM_TRUTH_ANGLE_DEG = 0.15
"""Half-width of the uniform γ_i and θ_k of `random_truth` [deg]: the paper's largest
identified angle (θy = 0.133°) rounded up."""

RANDOM_TRUTH_DQ_MM = 1.0
"""Half-width of the uniform δq_k of `random_truth` [mm]: a fixed ball set up to about a
millimetre (the paper's identified δq_z is 1.03 mm)."""

_E_X, _E_Y, _E_Z = TABLE1_MM[3], TABLE1_MM[4], TABLE1_MM[5]
_LINKS = TABLE1_MM[6:9]
_PLATFORM_RADIUS = TABLE1_MM[9]


def stroke_box_mm() -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of the actuator-reading box [mm]."""
    return np.zeros(3), np.array(STROKES_MM)


def nominal_params() -> NominalParams:
    """Nominal model of the default machine."""
    return NominalParams(d0_mm=np.array(D0_MM))


def _attach(angle_deg: float) -> np.ndarray:
    a = np.radians(angle_deg)
    return _PLATFORM_RADIUS * np.array([np.cos(a), np.sin(a), 0.0])


def default_designs() -> tuple[LimbDesign, LimbDesign, LimbDesign]:
    """Nominal limb designs of the default machine (see the module table)."""
    ex, ey, ez = np.eye(3)
    rails = (np.zeros(3), np.array([0.0, 0.0, -_E_Z]), np.array([_E_X, _E_Y, 0.0]))
    carriages = (np.array([0.0, 0.0, -_E_Z]), np.zeros(3), np.zeros(3))
    attach = (_attach(270.0), _attach(180.0), _attach(225.0))
    designs = []
    for i, axis in enumerate((ex, ey, ez)):
        designs.append(
            LimbDesign(
                rail_point_mm=rails[i],
                prismatic_axis=axis,
                d0_mm=D0_MM[i],
                d0_error_mm=0.0,
                revolute_axis=axis,
                carriage_mm=carriages[i],
                link_lengths_mm=np.array([_LINKS[i], _LINKS[i]]),
                axial_offsets_mm=np.zeros(2),
                attach_mm=attach[i],
                elbow=1,
            )
        )
    return designs[0], designs[1], designs[2]


def nominal_geometry() -> FullGeometry:
    """Full-chain geometry of the nominal default machine."""
    return assemble(default_designs())


def default_truth() -> ReducedParams:
    """Default simulated truth: the paper's identified result (section 5), δl = 0."""
    return ReducedParams.from_beta(
        np.radians(PAPER_BETA_DEG), d0_mm=D0_MM, dq_mm=PAPER_DQ_MM, dl_mm=0.0
    )


def random_truth(seed: int, d0_mm: ArrayLike) -> ReducedParams:
    """A random plausible machine (reduced model, reduced frame), reproducible by `seed`.

    γ_i and θ_k uniform in ±RANDOM_TRUTH_ANGLE_DEG, δq_k uniform in
    ±RANDOM_TRUTH_DQ_MM, δl = 0 and scale k = 1 (drawn from
    ``numpy.random.default_rng(seed)`` in the order γ, θ, δq), so every angle stays far
    below the plausibility limit of 1°.

    Args:
        seed: random seed, an integer >= 0.
        d0_mm: the machine's nominal actuator offsets d̄0 [mm] (not drawn).
    """
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed: expected an integer >= 0, got {seed!r}")
    rng = np.random.default_rng(int(seed))
    angle_rad = np.radians(RANDOM_TRUTH_ANGLE_DEG)
    return ReducedParams(
        gamma_rad=rng.uniform(-angle_rad, angle_rad, 3),
        theta_rad=rng.uniform(-angle_rad, angle_rad, 3),
        d0_mm=d0_mm,  # type: ignore[arg-type]  # converted by ReducedParams
        dq_mm=rng.uniform(-RANDOM_TRUTH_DQ_MM, RANDOM_TRUTH_DQ_MM, 3),
    )
