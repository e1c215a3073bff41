"""What a compatible error mode does beyond the plane model (first order, base frame).

For one error direction e of an `ErrorChain` (physical units: rad, mm) and its
first-order platform shift δp_k [mm] and rotation ω_k [rad] at poses with platform
positions p_k [mm] (readings fixed, chain assembled), `characterise_mode` gives:

- the rotation law: least squares ω_k − ω̄ = −K (p_k − p̄) over the poses (p̄ the mean
  position, b = ω̄ the rotation there), so ω(p) = −K (p − p̄) + b; k = trace(K)/3, the
  isotropic residual ‖K − kI‖/‖K‖ (Frobenius; 0 ⇔ one gain on all axes), the fit
  residual RMS(ω − fit)/RMS(ω − ω̄) (0 ⇔ exactly affine) and the point p0 where the
  fitted rotation vanishes (p̄ + K⁻¹ b);
- the share of the displacement outside the plane model: with `plane_basis` an
  orthonormal basis of the stacked plane-model Jacobian's range, RMS of the part of
  δp not in it / RMS of δp, and the same ratio of sums of squares (its square). Both
  depend on which plane-model-compatible motion accompanies the mode (a compatible
  mode is defined modulo such motions); the part outside does not;
- what the mode is made of in each limb: the actual revolute axes at home
  (`ErrorChain.joint_axes`) and, for each link (A→M, M→B), the twist of the second
  axis relative to the first about the link's common normal (the home link projected
  normal to the limb's design axis u_i2; rotation about it taken positive) and the
  relative tilt about u_i2 × that normal, each divided by the link length ℓ [mm]
  (the distance between the two parallel design axes).

Reading (checked at the design point of the built-in machine and for a constructed
mode, `tests/analysis/test_error_mode.py`): equal twist per unit link length κ in
every link of every limb turns each limb's axes into a linear field (an axis at
in-plane offset r from the first one is the design axis turned about r by κ|r|), and
the platform then turns about its own displacement from the home pose with the same
gain, ω = κ (p − p_home) (k = −κ, p0 = p_home): each limb holds the two rotation
components normal to its axis, each component is held by two limbs, and they agree
for every pose only when κ is the same in all three.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from cpm_model.joint_errors.chain import ErrorChain

__all__ = ["LAW_RTOL", "LinkTwist", "ModeCharacter", "characterise_mode"]

LAW_RTOL = 1e-6
"""Relative residual below which a law of the reading is called exact: affine
rotation, one gain (isotropic K), equal twist per unit length, no relative tilt [-]
(the residuals of an exact law are at the numerical floor, ~1e-14)."""


@dataclass(frozen=True)
class LinkTwist:
    """Relative rotation of the two revolute axes a link joins, at home (base frame).

    limb: 1..3; link: "A-M" or "M-B"; length_mm: distance between the two design
    axes; twist_urad: about the link's common normal; tilt_urad: about u_i2 × normal.
    """

    limb: int
    link: str
    length_mm: float
    twist_urad: float
    tilt_urad: float

    @property
    def twist_per_length_urad_per_mm(self) -> float:
        """twist_urad / length_mm [µrad/mm]."""
        return self.twist_urad / self.length_mm

    def record(self) -> dict:
        """JSON-ready dict."""
        return {
            "limb": self.limb,
            "link": self.link,
            "length_mm": self.length_mm,
            "twist_urad": self.twist_urad,
            "tilt_urad": self.tilt_urad,
            "twist_per_length_urad_per_mm": self.twist_per_length_urad_per_mm,
        }


def _ratio(a: float, b: float) -> float | None:
    return None if b == 0.0 else a / b


def _g(x: float | None) -> str:
    return "—" if x is None else f"{x:.3g}"


@dataclass(frozen=True)
class ModeCharacter:
    """The characterisation of one mode (module docstring); angles in µrad, lengths in
    mm, the rotation gain in µrad/mm, positions in the base frame; poses: how many
    poses the fits use."""

    poses: int
    gain_matrix_urad_per_mm: tuple
    gain_k_urad_per_mm: float
    isotropic_residual: float | None
    rotation_fit_residual: float | None
    rotation_rms_urad: float
    mean_position_mm: tuple
    rotation_at_mean_urad: tuple
    zero_rotation_point_mm: tuple | None
    home_platform_mm: tuple
    displacement_rms_um: float
    outside_plane_rms_um: float
    links: tuple

    @property
    def outside_plane_share(self) -> float | None:
        """RMS of the displacement outside the plane model / RMS of the displacement."""
        return _ratio(self.outside_plane_rms_um, self.displacement_rms_um)

    @property
    def twist_per_length_urad_per_mm(self) -> float:
        """Mean twist per unit link length over the six links [µrad/mm]."""
        return float(np.mean([x.twist_per_length_urad_per_mm for x in self.links]))

    @property
    def twist_per_length_spread(self) -> float | None:
        """(max − min) / max |·| of the six twists per unit length [-]."""
        rates = np.array([x.twist_per_length_urad_per_mm for x in self.links])
        return _ratio(float(np.ptp(rates)), float(np.max(np.abs(rates))))

    @property
    def relative_tilt(self) -> float | None:
        """Largest |relative tilt| / largest |twist| of the six links [-]."""
        tilt = max(abs(x.tilt_urad) for x in self.links)
        return _ratio(tilt, max(abs(x.twist_urad) for x in self.links))

    @property
    def gain_over_twist_per_length(self) -> float | None:
        """−k / κ: 1 when ω = κ (p − p0) with κ the mean twist per unit length [-]."""
        return _ratio(-self.gain_k_urad_per_mm, self.twist_per_length_urad_per_mm)

    @property
    def rotates(self) -> bool:
        """Whether the platform turns: rotation RMS × mean link length above LAW_RTOL ×
        the displacement RMS (a plane-model motion does not turn it)."""
        lever_mm = float(np.mean([x.length_mm for x in self.links]))
        turn_um = 1e-3 * self.rotation_rms_urad * lever_mm
        return turn_um > LAW_RTOL * self.displacement_rms_um and self.isotropic_residual is not None

    def laws(self) -> dict:
        """Which laws of the reading hold within LAW_RTOL (module docstring)."""

        def small(x: float | None) -> bool:
            return x is not None and x < LAW_RTOL

        ratio = self.gain_over_twist_per_length
        zero = self.zero_rotation_point_mm
        home = np.asarray(self.home_platform_mm)
        off_home = np.inf if zero is None else float(np.linalg.norm(np.subtract(zero, home)))
        return {
            "rotates": self.rotates,
            "affine": small(self.rotation_fit_residual),
            "one_gain": small(self.isotropic_residual),
            "equal_twist_per_length": small(self.twist_per_length_spread),
            "no_relative_tilt": small(self.relative_tilt),
            "gain_equals_twist_per_length": ratio is not None and abs(ratio - 1.0) < LAW_RTOL,
            "zero_rotation_at_home": off_home < LAW_RTOL * float(np.linalg.norm(home)),
        }

    def reading(self) -> str:
        """The physical meaning in one or two sentences, from the numbers."""
        laws = self.laws()
        share = self.outside_plane_share
        where = (
            "it does not move the platform"
            if share is None
            else f"{100 * share:.3g} % of its platform displacement RMS "
            f"({100 * share**2:.3g} % of the sum of squares) is outside the plane model"
        )
        if not self.rotates:
            return f"The mode does not rotate the platform; {where}."
        if all(laws.values()):
            return (
                "Equal twist per unit link length: each link twists the next revolute axis "
                f"about their common normal by κ = {self.twist_per_length_urad_per_mm:.4g} "
                "µrad/mm × its length, the same in all six links (spread "
                f"{self.twist_per_length_spread:.1g}, relative tilt {self.relative_tilt:.1g}), "
                "so the platform turns about its own displacement from the home pose, "
                f"ω = κ (p − p_home), exactly affine (fit residual "
                f"{self.rotation_fit_residual:.1g}) with one gain on all axes (k = −κ, "
                f"‖K − kI‖/‖K‖ = {self.isotropic_residual:.1g}), since each rotation "
                "component is held by two limbs that agree only with one κ. It closes "
                "where the sliders run along the revolute axes (γ = 0), so the fan of axes "
                f"does not move in its plane; {where}."
            )
        failed = [name.replace("_", " ") for name, ok in laws.items() if not ok]
        return (
            f"Not the equal-twist mode: {', '.join(failed)} fail within {LAW_RTOL:g} "
            f"(rotation fit residual {_g(self.rotation_fit_residual)}, ‖K − kI‖/‖K‖ "
            f"{_g(self.isotropic_residual)}, twist-per-length spread "
            f"{_g(self.twist_per_length_spread)}); {where}."
        )

    def record(self) -> dict:
        """JSON-ready dict: the numbers, the laws and the reading."""
        return {
            "poses": self.poses,
            "rotation_law": "omega(p) = -K (p - p_mean) + b, base frame",
            "gain_matrix_urad_per_mm": [list(r) for r in self.gain_matrix_urad_per_mm],
            "gain_k_urad_per_mm": self.gain_k_urad_per_mm,
            "isotropic_residual": self.isotropic_residual,
            "rotation_fit_residual": self.rotation_fit_residual,
            "rotation_rms_urad": self.rotation_rms_urad,
            "mean_position_mm": list(self.mean_position_mm),
            "rotation_at_mean_urad": list(self.rotation_at_mean_urad),
            "zero_rotation_point_mm": (
                None if self.zero_rotation_point_mm is None else list(self.zero_rotation_point_mm)
            ),
            "home_platform_mm": list(self.home_platform_mm),
            "displacement_rms_um": self.displacement_rms_um,
            "outside_plane_rms_um": self.outside_plane_rms_um,
            "outside_plane_share": self.outside_plane_share,
            "links": [x.record() for x in self.links],
            "twist_per_length_urad_per_mm": self.twist_per_length_urad_per_mm,
            "twist_per_length_spread": self.twist_per_length_spread,
            "relative_tilt": self.relative_tilt,
            "gain_over_twist_per_length": self.gain_over_twist_per_length,
            "laws": self.laws(),
            "law_rtol": LAW_RTOL,
            "reading": self.reading(),
        }


def _links(chain: ErrorChain, e: np.ndarray | Sequence[float]) -> tuple[LinkTwist, ...]:
    """LinkTwist of the six links for the physical error vector e."""
    axes = chain.joint_axes(e)
    out = []
    for i, limb in enumerate(chain.geometry.limbs, start=1):
        u = np.asarray(limb.revolute_axis, dtype=float)
        for name, link in (("A-M", limb.link1_mm), ("M-B", limb.link2_mm)):
            w = np.asarray(link, dtype=float)
            w = w - (w @ u) * u
            length = float(np.linalg.norm(w))
            normal = w / length
            first, second = name.split("-")
            c = np.cross(axes[f"limb{i}_{first}"], axes[f"limb{i}_{second}"])
            twist = float(np.arcsin(np.clip(c @ normal, -1.0, 1.0)))
            tilt = float(np.arcsin(np.clip(c @ np.cross(u, normal), -1.0, 1.0)))
            out.append(LinkTwist(i, name, length, 1e6 * twist, 1e6 * tilt))
    return tuple(out)


def _rms(x: ArrayLike) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def characterise_mode(
    chain: ErrorChain,
    e: np.ndarray | Sequence[float],
    shift_mm: ArrayLike,
    rotation_rad: ArrayLike,
    positions_mm: ArrayLike,
    plane_basis: ArrayLike,
) -> ModeCharacter:
    """The characterisation (module docstring) of the error vector e [m, rad or mm] of
    `chain` (an ErrorChain), from its first-order platform shift_mm [n x 3], rotation_rad
    [n x 3] at the assembled platform positions_mm [n x 3] (base frame), and an
    orthonormal basis [3n x r] of the plane model's range (stacked like shift_mm)."""
    shift = np.asarray(shift_mm, dtype=float)
    omega = np.asarray(rotation_rad, dtype=float)
    p = np.asarray(positions_mm, dtype=float)
    basis = np.asarray(plane_basis, dtype=float)
    p_mean, w_mean = p.mean(axis=0), omega.mean(axis=0)
    dp, dw = p - p_mean, omega - w_mean
    gain = -np.linalg.lstsq(dp, dw, rcond=None)[0].T  # ω − ω̄ = −K (p − p̄)
    k = float(np.trace(gain) / 3.0)
    size = float(np.linalg.norm(gain))
    spread = _rms(dw)
    fit_residual = _ratio(_rms(dw + dp @ gain.T), spread)
    try:
        zero = tuple(float(x) for x in p_mean + np.linalg.solve(gain, w_mean))
    except np.linalg.LinAlgError:
        zero = None
    flat = shift.ravel()
    outside = flat - basis @ (basis.T @ flat)
    return ModeCharacter(
        poses=len(p),
        gain_matrix_urad_per_mm=tuple(tuple(float(x) for x in 1e6 * r) for r in gain),
        gain_k_urad_per_mm=1e6 * k,
        isotropic_residual=_ratio(float(np.linalg.norm(gain - k * np.eye(3))), size),
        rotation_fit_residual=fit_residual,
        rotation_rms_urad=1e6 * _rms(omega),
        mean_position_mm=tuple(float(x) for x in p_mean),
        rotation_at_mean_urad=tuple(float(x) for x in 1e6 * w_mean),
        zero_rotation_point_mm=zero,
        home_platform_mm=tuple(float(x) for x in chain.geometry.home_platform_mm),
        displacement_rms_um=1e3 * _rms(flat),
        outside_plane_rms_um=1e3 * _rms(outside),
        links=_links(chain, e),
    )
