"""Simulated measurement campaigns from a known ("true") machine.

Ball-bar (the paper's section 5 pattern): the fixed ball sits at the nominal centre
q̄ (the machine's ``[ballbar] pivot_mm``), the platform ball is commanded to points on
the *upper* hemispheres (z ≥ z_q̄) of the bar lengths about q̄ (``lengths_mm``; 100 and
150 mm on the built-in machine), the poses split evenly between them (16 each of 32),
with the nominal inverse kinematics d = p − d̄0 (eq. 1). On each hemisphere
the poses follow an equal-area golden-angle spiral: pose k of c has elevation
asin((k + ½)/c) (1.8° … 75.5° for c = 16, equal-area bands, so no cluster at the
pole) and azimuth k·137.5° (the golden angle) plus a stagger of 180°/c · r for
the r-th hemisphere, so the two spheres interleave in azimuth. The lengths the
machine would show are computed from the true model:

- ``ReducedParams`` truth (reduced frame): l = ‖p_true(d) − (q̄ + δq)‖ − δl
  (:meth:`ReducedModel.bar_length`);
- ``PlaneParams`` truth (base frame): l = ‖PlaneModel.forward(d) − q̄‖.

QC10 noise is uniform in ±noise_um (default: the machine's ``accuracy_um``), seeded.
With a temperature ramp (`calibration.campaigns.thermal.TemperatureRamp`) the readings stay the
commanded counts while the true displacements expand, D = d (1 + α (T − 20)); the
lengths are the truth's at D, and with a bar α the bar reads L / (1 + α_b (T − 20));
the campaign carries ``t_s``, ``temp_C`` (and ``bar_temp_C``).

Position (laser tracker): n readings uniform over the stroke box, p from the true
model (plane: base frame; reduced: reduced frame), noise Gaussian (σ = noise_um)
or uniform (±noise_um) on every coordinate, seeded.
"""

from __future__ import annotations

import math

import numpy as np

from calibration.campaigns.ballbar_poses import BallbarPattern
from calibration.campaigns.measurements import (
    MIN_LENGTH_MM,
    BallbarMeasurements,
    PositionMeasurements,
)
from calibration.campaigns.thermal import TemperatureRamp, expansion_factors
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import noise_level_um, point_mm, positive_int
from cpm_model.kinematics.families import family_of
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "BallbarPattern",
    "ballbar_lengths_mm",
    "ballbar_pattern",
    "positions_mm",
    "simulate_ballbar",
    "simulate_position",
]

_GOLDEN_ANGLE_RAD = math.pi * (3.0 - math.sqrt(5.0))


def _radii(value) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise InputError(f"radii: expected radii in mm, got {value!r}") from None
    if arr.size < 1 or not np.all(np.isfinite(arr)) or np.any(arr < MIN_LENGTH_MM):
        raise InputError(
            f"radii: expected finite hemisphere radii >= {MIN_LENGTH_MM:g} mm, got {value!r}"
        )
    return arr


def ballbar_pattern(
    machine: MachineSpec,
    center_mm=None,
    radii_mm=None,
    n: int | None = None,
    d0_mm=None,
    order: str = "spiral",
    repeats: int = 0,
    seed: int | None = 0,
) -> BallbarPattern:
    """The upper-hemisphere spiral pattern (module docstring), checked against the
    machine's strokes.

    center_mm, radii_mm, n: pivot (base frame) [mm], bar lengths [mm] and pose count
    (None: the machine's ``[ballbar]``); d0_mm: nominal offsets (None: the machine's).
    The n poses are split over the radii as evenly as possible (the first radii get
    the extra ones). Raises InputError naming the first pose outside the strokes.
    order, repeats, seed: the visiting order and the reference poses read again in the
    middle and at the end (:mod:`calibration.plans.pose_order`; ``balanced`` is computed on
    the nominal machine's Jacobian); the default keeps the spiral order.
    """
    bb = machine.ballbar
    centre = point_mm(bb.pivot_mm if center_mm is None else center_mm, "center")
    radii = _radii(bb.lengths_mm if radii_mm is None else radii_mm)
    n = positive_int(bb.poses if n is None else n, "n")
    d0 = np.array(machine.d0_mm if d0_mm is None else d0_mm, dtype=float)
    counts = [n // radii.size + (k < n % radii.size) for k in range(radii.size)]
    rad, az, el = [], [], []
    for r_index, (radius, count) in enumerate(zip(radii, counts, strict=True)):
        k = np.arange(count)
        rad.append(np.full(count, radius))
        el.append(np.arcsin((k + 0.5) / count))
        az.append(np.mod(k * _GOLDEN_ANGLE_RAD + r_index * np.pi / count, 2 * np.pi))
    rad, az, el = (np.concatenate(a) for a in (rad, az, el))
    direction = np.column_stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    p = centre + rad[:, None] * direction
    d = p - d0
    bad = machine.stroke_violation(d)
    if bad is not None:
        j, _, what = bad
        raise InputError(
            f"pose {j + 1} (radius {rad[j]:g} mm, azimuth {np.degrees(az[j]):.1f} deg, "
            f"elevation {np.degrees(el[j]):.1f} deg): {what}; move the centre or shrink the radii"
        )
    pattern = BallbarPattern(
        p_mm=p,
        d_mm=d,
        radius_mm=rad,
        azimuth_deg=np.degrees(az),
        elevation_deg=np.degrees(el),
    )
    if order == "spiral" and not repeats:
        return pattern
    from calibration.plans.pose_order import order_campaign

    return order_campaign(pattern, order, repeats, seed, center_mm=centre, d0_mm=d0)


def ballbar_lengths_mm(
    truth: ReducedParams | PlaneParams, d_mm, center_mm, deflection_mm=None
) -> np.ndarray:
    """Noise-free bar lengths [n] [mm] the true machine shows at readings d_mm [n x 3].

    ‖p(d) + δ − (q̄ + δq)‖ − δl in the truth's frame (eq. 15), with the δq, δl its
    family carries (`ParameterFamily.ballbar_errors`: a reduced truth's; none for a
    plane truth, the ball at q̄ in the base frame); δ the platform's deflection
    deflection_mm [n x 3] (e.g. under gravity, `cpm_model.weight.deflection`;
    default 0), in the truth's frame.
    """
    centre = point_mm(center_mm, "center")
    p = positions_mm(truth, d_mm)
    if deflection_mm is not None:
        p = p + np.asarray(deflection_mm, dtype=float).reshape(p.shape)
    dq_mm, dl_mm = family_of(truth).ballbar_errors(truth)
    return np.linalg.norm(p - (centre + dq_mm), axis=-1) - dl_mm


def positions_mm(truth: ReducedParams | PlaneParams, d_mm) -> np.ndarray:
    """Noise-free platform points [n x 3] [mm] of the true machine (its own frame,
    `ParameterFamily.frame`), by its family's model."""
    return family_of(truth).model(truth).forward(d_mm)


def simulate_ballbar(
    truth: ReducedParams | PlaneParams,
    machine: MachineSpec,
    center_mm=None,
    radii_mm=None,
    n: int | None = None,
    noise_um: float | None = None,
    seed: int | None = 0,
    order: str = "spiral",
    repeats: int = 0,
    ball_mm=None,
    deflection=None,
    thermal: TemperatureRamp | None = None,
) -> BallbarMeasurements:
    """A simulated ball-bar campaign on `machine`: pattern readings and noisy true lengths.

    truth: the true machine (its d̄0 places the pattern); center_mm, radii_mm, n,
    order, repeats: as `ballbar_pattern` (None: the machine's ``[ballbar]``; a random
    order is drawn with `seed`); noise: uniform in ±noise_um [µm] (None: the machine's
    ``accuracy_um``), generator ``default_rng(seed)``; ball_mm: where the fixed ball
    is, as `ballbar_lengths_mm` takes it (None: at center_mm, the pattern's centre);
    deflection: None or a function readings [n x 3] → platform deflection [n x 3] mm
    (truth frame) added at every pose (e.g. `cpm_model.weight.deflection.gravity_deflection`).
    thermal: a temperature ramp over the rows (module docstring; None: all at 20 °C,
    no time or temperature columns).
    """
    center_mm = machine.ballbar.pivot_mm if center_mm is None else center_mm
    noise = noise_level_um(machine.ballbar.accuracy_um if noise_um is None else noise_um)
    pattern = ballbar_pattern(
        machine,
        center_mm,
        radii_mm,
        n,
        d0_mm=truth.d0_mm,
        order=order,
        repeats=repeats,
        seed=seed,
    )
    sag = None if deflection is None else deflection(pattern.d_mm)
    ball = center_mm if ball_mm is None else ball_mm
    if thermal is None:
        length = ballbar_lengths_mm(truth, pattern.d_mm, ball, sag)
        rng = np.random.default_rng(seed)
        length = length + rng.uniform(-noise, noise, length.shape) * 1e-3
        return BallbarMeasurements(d_mm=pattern.d_mm, length_mm=length)
    n_rows = pattern.d_mm.shape[0]
    temp = thermal.temperatures_C(n_rows)
    alpha = np.asarray(thermal.scale_alpha_ppm_per_K)
    displacement = pattern.d_mm * expansion_factors(temp[:, None], alpha)
    length = ballbar_lengths_mm(truth, displacement, ball, sag)
    rng = np.random.default_rng(seed)
    length = length + rng.uniform(-noise, noise, length.shape) * 1e-3
    bar_temp = None
    if thermal.bar_alpha_ppm_per_K is not None:
        bar_temp = temp
        length = length / expansion_factors(temp, thermal.bar_alpha_ppm_per_K)
    return BallbarMeasurements(
        d_mm=pattern.d_mm,
        length_mm=length,
        t_s=thermal.times_s(n_rows),
        temp_C=temp,
        bar_temp_C=bar_temp,
    )


def simulate_position(
    truth: ReducedParams | PlaneParams,
    machine: MachineSpec,
    n: int = 50,
    noise_um: float = 10.0,
    noise: str = "gaussian",
    seed: int | None = 0,
    deflection=None,
) -> PositionMeasurements:
    """A simulated laser-tracker campaign: n readings uniform in the machine's stroke box.

    p = true model (plane: base frame; reduced: reduced frame) plus noise on every
    coordinate: ``noise="gaussian"`` (σ = noise_um) or ``"uniform"`` (±noise_um) [µm];
    deflection: as `simulate_ballbar`, added to every point.
    """
    n = positive_int(n, "n")
    level = noise_level_um(noise_um)
    if noise not in ("gaussian", "uniform"):
        raise InputError(f"noise: expected 'gaussian' or 'uniform', got {noise!r}")
    rng = np.random.default_rng(seed)
    d = rng.uniform(0.0, 1.0, (n, 3)) * np.array(machine.strokes_mm, dtype=float)
    p = positions_mm(truth, d)
    if deflection is not None:
        p = p + np.asarray(deflection(d), dtype=float).reshape(p.shape)
    if noise == "gaussian":
        p = p + rng.normal(0.0, level, p.shape) * 1e-3
    else:
        p = p + rng.uniform(-level, level, p.shape) * 1e-3
    return PositionMeasurements(d_mm=d, p_mm=p)
