"""Analysis of a machine file: assembly over the stroke box, singularity margins,
workspace and ball-bar set-up (what `cpm machine check` and `cpm machine show` print).

With parallel revolute axes in each limb the platform only translates, and its
point P(d) is the plane model of the design, affine in the readings d (base
frame, mm). Limb i closes when its two links span the in-plane vector
w_i(d) = A_i → B_i (B_i = P + attach_i, axial offsets removed, projected normal to
u_i2), i.e. when |ℓ_i1 − ℓ_i2| < |w_i| < ℓ_i1 + ℓ_i2. The margins are exact over the
box, not only on the grid: w_i is affine in d, so max |w_i| lies at a corner and
min |w_i| is a convex box-constrained least-squares problem (solved on each of the
27 faces of the box).

Definitions (reported with the reading where they occur):

- elbow bend φ_i: angle between the link directions A→M and M→B, from
  |w|² = ℓ1² + ℓ2² + 2 ℓ1 ℓ2 cos φ; φ = 0 is the stretched singularity, φ = 180 deg
  the folded one. elbow margin = min over the box of min(φ, 180 deg − φ) [deg]
  (so min sin φ = sin(margin)); stretch margin = ℓ1 + ℓ2 − max |w| [mm]; fold
  margin = min |w| − |ℓ1 − ℓ2| [mm].
- normals σ_min: smallest singular value of the [3 x 3] matrix of revolute-axis
  directions u_i2 (the plane model's constraint matrix): 1 for orthogonal axes,
  0 when the three planes do not meet in a point. It does not depend on d.
- workspace: the image of the box under P(d), a parallelepiped (base frame): its
  axis-aligned range and volume |det ∂P/∂d| Π Δd_i.
- ball-bar: the readings at the pivot, and for each bar length the smallest
  reading slack over the upper hemisphere (z ≥ pivot z) about the pivot [mm]:
  negative when part of that hemisphere lies outside the strokes.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cpm_model.core.exceptions import GeometryError
from cpm_model.core.validation import float_triple
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "LimbMargins",
    "MachineCheck",
    "check_machine",
    "limb_margins",
    "machine_summary",
    "require_assembly",
]

_FEASIBLE_TOL = 1e-9  # relative slack when testing a face minimiser against the box
_FIT_TOL_MM = 1e-9  # a hemisphere touching a stroke end still fits


def _fmt_d(d: Iterable[float]) -> str:
    return "(" + ", ".join(f"{float(v) + 0.0:g}" for v in d) + ")"


def _bend_deg(reach: float, l1: float, l2: float) -> float:
    """Elbow bend φ [deg] for an in-plane reach, NaN when the links cannot span it."""
    cos_phi = (reach**2 - l1**2 - l2**2) / (2.0 * l1 * l2)
    if not -1.0 <= cos_phi <= 1.0:
        return math.nan
    return math.degrees(math.acos(cos_phi))


def _affine_elbows(spec: MachineSpec) -> tuple[np.ndarray, np.ndarray]:
    """w_i(d) = c_i + G_i d: c [3 limbs, 3], G [3 limbs, 3, 3 readings]."""
    strokes = np.array(spec.strokes_mm)
    c = spec.elbow_vectors_mm(np.zeros(3))
    cols = spec.elbow_vectors_mm(np.diag(strokes))  # [reading k, limb, 3]
    g = (cols - c[None]) / strokes[:, None, None]
    return c, np.transpose(g, (1, 2, 0))


def _min_norm_on_box(c: np.ndarray, g: np.ndarray, upper: np.ndarray) -> tuple[float, np.ndarray]:
    """min over 0 ≤ d ≤ upper of |c + G d| and its minimiser: the convex problem's
    minimiser lies in the relative interior of one face, where it is the
    least-squares solution over the free readings."""
    best, best_d = math.inf, np.zeros(3)
    for state in itertools.product((0, 1, 2), repeat=3):  # lower, upper, free
        d = np.where(np.array(state) == 1, upper, 0.0)
        free = [k for k in range(3) if state[k] == 2]
        if free:
            rhs = -(c + g @ d)
            x = np.linalg.lstsq(g[:, free], rhs, rcond=None)[0]
            tol = _FEASIBLE_TOL * upper[free]
            if np.any(x < -tol) or np.any(x > upper[free] + tol):
                continue
            d[free] = np.clip(x, 0.0, upper[free])
        value = float(np.linalg.norm(c + g @ d))
        if value < best:
            best, best_d = value, d
    return best, best_d


@dataclass(frozen=True)
class LimbMargins:
    """Elbow margins of one limb over the stroke box (mm, deg; readings d in mm).

    limb: 1, 2, 3. reach_*_mm: extreme in-plane distance |A→B| and the reading
    where it occurs. stretch_margin_mm = ℓ1 + ℓ2 − reach_max; fold_margin_mm =
    reach_min − |ℓ1 − ℓ2| (negative: cannot assemble there). bend_min_deg /
    bend_max_deg: elbow bend at reach_max / reach_min (NaN where it cannot
    assemble). elbow_margin_deg = min(bend_min, 180 − bend_max), at elbow_margin_d_mm.
    """

    limb: int
    link_lengths_mm: tuple[float, float]
    reach_min_mm: float
    reach_min_d_mm: tuple[float, float, float]
    reach_max_mm: float
    reach_max_d_mm: tuple[float, float, float]
    stretch_margin_mm: float
    fold_margin_mm: float
    bend_min_deg: float
    bend_max_deg: float
    elbow_margin_deg: float
    elbow_margin_d_mm: tuple[float, float, float]

    @property
    def assembles(self) -> bool:
        """The two links span A→B strictly inside their range over the whole box."""
        return self.stretch_margin_mm > 0.0 and self.fold_margin_mm > 0.0

    def to_json(self) -> dict:
        """Plain dict (JSON-ready; NaN as None), units in the keys."""
        return {
            "limb": self.limb,
            "link_lengths_mm": list(self.link_lengths_mm),
            "reach_min_mm": self.reach_min_mm,
            "reach_min_at_d_mm": list(self.reach_min_d_mm),
            "reach_max_mm": self.reach_max_mm,
            "reach_max_at_d_mm": list(self.reach_max_d_mm),
            "stretch_margin_mm": self.stretch_margin_mm,
            "fold_margin_mm": self.fold_margin_mm,
            "bend_min_deg": _json_float(self.bend_min_deg),
            "bend_max_deg": _json_float(self.bend_max_deg),
            "elbow_margin_deg": _json_float(self.elbow_margin_deg),
            "elbow_margin_at_d_mm": list(self.elbow_margin_d_mm),
            "assembles": self.assembles,
        }


def _json_float(x: float) -> float | None:
    return None if math.isnan(x) else x


@dataclass(frozen=True)
class MachineCheck:
    """Outcome of :func:`check_machine` (mm, mm³, deg; positions in the base frame).

    assembles: every limb closes over the whole stroke box. failure: one line
    naming the file, the limb and the reading (the first failing corner of the
    box in the order of `itertools.product`, else the interior point), or None;
    failure_d_mm: that reading. grid_points / grid_failures: the n³ grid
    checked and how many of its readings fail. normals_sigma_min: see the module.
    jacobian_sigma_mm_per_mm: singular values (max, min) of ∂P/∂d, constant.
    workspace_*: range and volume of P over the box; home_platform_mm: P at d = 0.
    ballbar_pivot_d_mm: readings at the pivot (plane model of the design);
    ballbar_margins_mm: per bar length, the smallest reading slack over the upper
    hemisphere (negative: outside the strokes).
    """

    name: str
    source: str
    fingerprint: str
    strokes_mm: tuple[float, float, float]
    assembles: bool
    failure: str | None
    failure_d_mm: tuple[float, float, float] | None
    grid_points: int
    grid_failures: int
    normals_sigma_min: float
    jacobian_sigma_mm_per_mm: tuple[float, float]
    limbs: tuple[LimbMargins, LimbMargins, LimbMargins]
    home_platform_mm: tuple[float, float, float]
    workspace_min_mm: tuple[float, float, float]
    workspace_max_mm: tuple[float, float, float]
    workspace_volume_mm3: float
    ballbar_pivot_d_mm: tuple[float, float, float]
    ballbar_lengths_mm: tuple[float, ...]
    ballbar_margins_mm: tuple[float, ...]

    @property
    def elbow_margin(self) -> LimbMargins:
        """The limb with the smallest elbow margin (NaN margins count as smallest)."""
        return min(
            self.limbs,
            key=lambda m: -math.inf if math.isnan(m.elbow_margin_deg) else m.elbow_margin_deg,
        )

    @property
    def ballbar_fits(self) -> bool:
        """Every upper hemisphere of the set-up lies inside the strokes."""
        return all(m >= -_FIT_TOL_MM for m in self.ballbar_margins_mm)

    def raise_if_failed(self) -> None:
        """GeometryError (exit code 2) with `failure` if the chain does not assemble."""
        if not self.assembles:
            raise GeometryError(self.failure)

    def to_json(self) -> dict:
        """Plain dict (JSON-ready), units in the keys, frame named."""
        worst = self.elbow_margin
        return {
            "name": self.name,
            "source": self.source,
            "fingerprint": self.fingerprint,
            "frame": "base",
            "strokes_mm": list(self.strokes_mm),
            "assembles": self.assembles,
            "failure": self.failure,
            "failure_d_mm": None if self.failure_d_mm is None else list(self.failure_d_mm),
            "grid_points": self.grid_points,
            "grid_failures": self.grid_failures,
            "normals_sigma_min": self.normals_sigma_min,
            "jacobian_sigma_mm_per_mm": list(self.jacobian_sigma_mm_per_mm),
            "elbow_margin_deg": _json_float(worst.elbow_margin_deg),
            "elbow_margin_limb": worst.limb,
            "elbow_margin_at_d_mm": list(worst.elbow_margin_d_mm),
            "limbs": [m.to_json() for m in self.limbs],
            "workspace": {
                "home_platform_mm": list(self.home_platform_mm),
                "min_mm": list(self.workspace_min_mm),
                "max_mm": list(self.workspace_max_mm),
                "volume_mm3": self.workspace_volume_mm3,
            },
            "ballbar": {
                "pivot_d_mm": list(self.ballbar_pivot_d_mm),
                "lengths_mm": list(self.ballbar_lengths_mm),
                "hemisphere_margin_mm": list(self.ballbar_margins_mm),
                "fits": self.ballbar_fits,
            },
        }

    def text(self) -> str:
        """Human-readable report (several lines)."""
        verdict = "assembles over the whole stroke box" if self.assembles else "DOES NOT ASSEMBLE"
        lines = [
            f"machine {self.name!r} ({self.source}), fingerprint {self.fingerprint}",
            f"chain: {verdict} (8 corners, exact extremes, grid of {self.grid_points} "
            f"readings: {self.grid_failures} failing)",
        ]
        if self.failure:
            lines.append(f"  {self.failure}")
        worst = self.elbow_margin
        where = f"d_mm = {_fmt_d(worst.elbow_margin_d_mm)}"
        if math.isnan(worst.elbow_margin_deg):
            margin = f"smallest elbow margin: none, limb {worst.limb} cannot assemble at {where}"
        else:
            margin = (
                f"smallest elbow margin: {worst.elbow_margin_deg:.3f} deg (limb {worst.limb} "
                f"at {where})"
            )
        lines += [
            f"{margin}; revolute-axis matrix sigma_min {self.normals_sigma_min:.6g}",
            *_limb_table(self.limbs),
        ]
        lo, hi = self.workspace_min_mm, self.workspace_max_mm
        lines += [
            f"workspace (base frame): x {lo[0]:.3f} .. {hi[0]:.3f}, y {lo[1]:.3f} .. {hi[1]:.3f},"
            f" z {lo[2]:.3f} .. {hi[2]:.3f} mm; volume {self.workspace_volume_mm3 / 1e6:.6g} L;"
            f" home P = {_fmt_d(self.home_platform_mm)} mm",
            f"dP/dd singular values: {self.jacobian_sigma_mm_per_mm[0]:.9g} .. "
            f"{self.jacobian_sigma_mm_per_mm[1]:.9g} mm/mm",
            f"ball-bar pivot at d_mm = {_fmt_d(np.round(self.ballbar_pivot_d_mm, 6))}; upper "
            "hemisphere margins "
            + ", ".join(
                f"r {r:g}: {m:.3f} mm"
                for r, m in zip(self.ballbar_lengths_mm, self.ballbar_margins_mm, strict=True)
            )
            + ("" if self.ballbar_fits else " (OUTSIDE the strokes)"),
        ]
        return "\n".join(lines)


_LIMB_COLUMNS = (
    ("limb", 5),
    ("links [mm]", 17),
    ("reach min..max [mm]", 22),
    ("stretch / fold margin [mm]", 26),
    ("bend min..max [deg]", 20),
)


def _bend_text(bend_deg: float) -> str:
    return f"{'-' if math.isnan(bend_deg) else f'{bend_deg:.3f}':>8}"


def _limb_table(limbs: Iterable[LimbMargins]) -> list[str]:
    """The per-limb margin table of `MachineCheck.text`: right-aligned columns under
    their headers; a bend the links cannot reach is "-" (the limb cannot assemble)."""

    def row(cells: Iterable[object]) -> str:
        return "  ".join(f"{c:>{w}}" for c, (_, w) in zip(cells, _LIMB_COLUMNS, strict=True))

    lines = [row([name for name, _ in _LIMB_COLUMNS])]
    for m in limbs:
        cells = [
            str(m.limb),
            f"{m.link_lengths_mm[0]:g} + {m.link_lengths_mm[1]:g}",
            f"{m.reach_min_mm:9.3f} .. {m.reach_max_mm:9.3f}",
            f"{m.stretch_margin_mm:9.3f} / {m.fold_margin_mm:9.3f}",
            f"{_bend_text(m.bend_min_deg)} .. {_bend_text(m.bend_max_deg)}",
        ]
        cells[0] += " " if m.assembles else "*"
        lines.append(row(cells))
    if not all(m.assembles for m in limbs):
        lines.append("  * cannot assemble somewhere in the stroke box (negative margin)")
    return lines


def _limb_margins(spec: MachineSpec, i: int, c: np.ndarray, g: np.ndarray) -> LimbMargins:
    upper = np.array(spec.strokes_mm)
    l1, l2 = spec.limbs[i].link_lengths_mm
    corners = np.array(list(itertools.product(*[(0.0, s) for s in upper])))
    corner_reach = np.linalg.norm(c + corners @ g.T, axis=1)
    k = int(np.argmax(corner_reach))
    reach_max, d_max = float(corner_reach[k]), corners[k]
    reach_min, d_min = _min_norm_on_box(c, g, upper)
    bend_min, bend_max = _bend_deg(reach_max, l1, l2), _bend_deg(reach_min, l1, l2)
    stretched, folded = bend_min, 180.0 - bend_max
    if math.isnan(stretched) or math.isnan(folded):
        margin, where = math.nan, d_max if math.isnan(stretched) else d_min
    elif stretched <= folded:
        margin, where = stretched, d_max
    else:
        margin, where = folded, d_min
    return LimbMargins(
        limb=i + 1,
        link_lengths_mm=(l1, l2),
        reach_min_mm=reach_min,
        reach_min_d_mm=float_triple(d_min),
        reach_max_mm=reach_max,
        reach_max_d_mm=float_triple(d_max),
        stretch_margin_mm=l1 + l2 - reach_max,
        fold_margin_mm=reach_min - abs(l1 - l2),
        bend_min_deg=bend_min,
        bend_max_deg=bend_max,
        elbow_margin_deg=margin,
        elbow_margin_d_mm=float_triple(where),
    )


def _closes(reach: np.ndarray, spec: MachineSpec) -> np.ndarray:
    """[..., 3 limbs] bool: the links span the reach strictly."""
    lengths = np.array([limb.link_lengths_mm for limb in spec.limbs])
    return (reach > np.abs(lengths[:, 0] - lengths[:, 1])) & (reach < lengths.sum(axis=1))


def _failure(
    spec: MachineSpec, margins: Iterable[LimbMargins]
) -> tuple[str | None, tuple[float, float, float] | None]:
    upper = np.array(spec.strokes_mm)
    corners = np.array(list(itertools.product(*[(0.0, s) for s in upper])))
    ok = _closes(spec.reach_mm(corners), spec)
    reach = spec.reach_mm(corners)
    for n, d in enumerate(corners):
        for i in range(3):
            if not ok[n, i]:
                l1, l2 = spec.limbs[i].link_lengths_mm
                return (
                    f"{spec.source}: limb[{i + 1}]: the chain cannot assemble at the corner "
                    f"d_mm = {_fmt_d(d)} of the stroke box: A->B distance {reach[n, i]:.6g} mm, "
                    f"links {l1:g} + {l2:g} mm span only {abs(l1 - l2):g} .. {l1 + l2:g} mm",
                    float_triple(d),
                )
    for m in margins:
        if not m.assembles:
            l1, l2 = m.link_lengths_mm
            return (
                f"{spec.source}: limb[{m.limb}]: the chain cannot assemble inside the stroke "
                f"box at d_mm = {_fmt_d(np.round(m.reach_min_d_mm, 6))}: A->B distance "
                f"{m.reach_min_mm:.6g} mm, links {l1:g} + {l2:g} mm fold to {abs(l1 - l2):g} mm "
                "at least",
                m.reach_min_d_mm,
            )
    return None, None


def _hemisphere_margins(spec: MachineSpec) -> tuple[np.ndarray, tuple[float, ...]]:
    """Pivot readings and, per bar length, min slack of the readings over the upper
    hemisphere: reading k is a_kᵀ p + b_k with a_k = u_k2 / cos γ_k."""
    prm = spec.plane_params()
    pivot = np.array(spec.ballbar.pivot_mm)
    a = prm.normals / np.cos(prm.gamma_rad)[:, None]
    d_pivot = (prm.normals @ pivot - prm.n_mm) / np.cos(prm.gamma_rad) - prm.d0_mm

    def hemi_max(vec: np.ndarray) -> np.ndarray:  # max of vecᵀv over unit v with v_z ≥ 0
        return np.where(
            vec[:, 2] >= 0.0, np.linalg.norm(vec, axis=1), np.hypot(vec[:, 0], vec[:, 1])
        )

    up, down = hemi_max(a), hemi_max(-a)
    upper = np.array(spec.strokes_mm)
    margins = []
    for r in spec.ballbar.lengths_mm:
        slack = np.concatenate([upper - (d_pivot + r * up), d_pivot - r * down])
        margins.append(float(slack.min()))
    return d_pivot, tuple(margins)


def limb_margins(spec: MachineSpec) -> tuple[LimbMargins, LimbMargins, LimbMargins]:
    """The elbow margins of the three limbs over the stroke box (exact, see the module
    docstring), limb order."""
    c, g = _affine_elbows(spec)
    return (
        _limb_margins(spec, 0, c[0], g[0]),
        _limb_margins(spec, 1, c[1], g[1]),
        _limb_margins(spec, 2, c[2], g[2]),
    )


def check_machine(spec: MachineSpec, grid: int = 11) -> MachineCheck:
    """Check a machine: assembly over the stroke box (corners, exact extremes, and a
    grid of `grid` ³ readings), elbow and axis margins, workspace and ball-bar set-up."""
    if isinstance(grid, bool) or not isinstance(grid, int) or grid < 2:
        raise GeometryError(f"grid: expected an integer >= 2, got {grid!r}")
    margins = limb_margins(spec)
    failure, failure_d = _failure(spec, margins)
    upper = np.array(spec.strokes_mm)
    axes = [np.linspace(0.0, s, grid) for s in upper]
    readings = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    grid_ok = _closes(spec.reach_mm(readings), spec).all(axis=1)
    corners = np.array(list(itertools.product(*[(0.0, s) for s in upper])))
    p_corners = spec.platform_mm(corners)
    prm = spec.plane_params()
    jac = np.linalg.solve(prm.normals, np.diag(np.cos(prm.gamma_rad)))  # ∂P/∂d
    sigma_j = np.linalg.svd(jac, compute_uv=False)
    d_pivot, bb_margins = _hemisphere_margins(spec)
    return MachineCheck(
        name=spec.name,
        source=spec.source,
        fingerprint=spec.fingerprint(),
        strokes_mm=spec.strokes_mm,
        assembles=failure is None,
        failure=failure,
        failure_d_mm=failure_d,
        grid_points=int(readings.shape[0]),
        grid_failures=int((~grid_ok).sum()),
        normals_sigma_min=float(np.linalg.svd(prm.normals, compute_uv=False)[-1]),
        jacobian_sigma_mm_per_mm=(float(sigma_j[0]), float(sigma_j[-1])),
        limbs=margins,
        home_platform_mm=float_triple(spec.platform_mm(np.zeros(3))),
        workspace_min_mm=float_triple(p_corners.min(axis=0)),
        workspace_max_mm=float_triple(p_corners.max(axis=0)),
        workspace_volume_mm3=float(abs(np.linalg.det(jac)) * np.prod(upper)),
        ballbar_pivot_d_mm=float_triple(d_pivot),
        ballbar_lengths_mm=spec.ballbar.lengths_mm,
        ballbar_margins_mm=bb_margins,
    )


def require_assembly(spec: MachineSpec, grid: int = 11) -> MachineCheck:
    """`check_machine`, raising GeometryError (exit 2) naming the failing reading."""
    report = check_machine(spec, grid)
    report.raise_if_failed()
    return report


def machine_summary(spec: MachineSpec) -> str:
    """Summary of a machine file (`cpm machine show`): its keys and its plane model."""
    prm = spec.plane_params()
    lines = [
        f"machine {spec.name!r} ({spec.source}), fingerprint {spec.fingerprint()}",
        f"strokes_mm = {_fmt_d(spec.strokes_mm)}   d0_mm = {_fmt_d(spec.d0_mm)}",
        "frame: base (all positions and directions)",
    ]
    for i, limb in enumerate(spec.limbs):
        lines += [
            f"limb {i + 1}: rail {_fmt_d(limb.rail_point_mm)} mm along "
            f"{_fmt_d(limb.prismatic_axis)}, revolute axes {_fmt_d(limb.revolute_axis)} "
            f"(gamma {np.degrees(prm.gamma_rad[i]):.6g} deg)",
            f"        carriage {_fmt_d(limb.carriage_mm)} mm, links {limb.link_lengths_mm[0]:g} + "
            f"{limb.link_lengths_mm[1]:g} mm (elbow {limb.elbow:+d}), attach "
            f"{_fmt_d(np.round(limb.attach_mm, 9) + 0.0)} mm, n = {prm.n_mm[i]:.6g} mm",
        ]
    bb, mat, sec = spec.ballbar, spec.material, spec.sections
    lines += [
        f"ball-bar: pivot {_fmt_d(bb.pivot_mm)} mm, lengths {_fmt_d(bb.lengths_mm)} mm, "
        f"range +/-{bb.range_mm:g} mm, accuracy +/-{bb.accuracy_um:g} um, {bb.poses} poses",
        f"material: {mat.density_kg_m3:g} kg/m^3, E = {mat.youngs_modulus_gpa:g} GPa; links: tube "
        f"{sec.link_outer_diameter_mm:g} x {sec.link_wall_mm:g} mm; platform "
        f"{sec.platform_thickness_mm:g} mm thick",
        f"home platform point P = {_fmt_d(np.round(spec.platform_mm(np.zeros(3)), 9))} mm",
        *_load_lines(spec),
    ]
    return "\n".join(lines)


def _load_lines(spec: MachineSpec) -> list[str]:
    """The machine's weight, payload, gravity and stiffness (`cpm_model.machines.loads`)."""
    from cpm_model.machines.loads import machine_loads

    loads = machine_loads(spec)
    pay = spec.payload
    payload = (
        "none"
        if pay is None
        else f"{pay.mass_kg:g} kg at {_fmt_d(pay.com_mm)} mm (platform frame)"
        + (f", {pay.source}" if pay.source else "")
    )
    stiffness = spec.stiffness()
    compliance = (
        "none declared (rigid: no deflection under gravity)"
        if stiffness is None
        else f"bearings {stiffness.bearing_Nm_per_rad:g} N*m/rad ({stiffness.bearing_source})"
        + ("" if stiffness.material is None else ", links bending and torsion")
        + ("" if not stiffness.guide_slots() else f", guides ({stiffness.guide_source})")
    )
    return [
        f"loads: moving bodies and payload {loads.total_mass_kg:.4g} kg; payload {payload}; "
        f"gravity {_fmt_d(spec.gravity_m_s2)} m/s^2 (base frame)",
        f"stiffness: {compliance}",
    ]
