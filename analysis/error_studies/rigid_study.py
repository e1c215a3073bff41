"""Rigid compatibility and identifiability of a per-joint error model (first order).

At each pose (readings d [mm]) of a set spanning the stroke box, the error chain
(`cpm_model.joint_errors.chain`) is assembled with zero errors and linearised: closure
Jacobians J_q [12 x 9] (passive angles) and J_e [12 x m] (errors). An error direction
e keeps the rigid chain assemblable to first order at that pose when J_e e ∈ range(J_q);
at every pose when e is in the null space of the stacked (I − J_q J_q⁺) J_e. On that
compatible subspace N [m x c] the platform moves (readings fixed) by
D = P_q dq + P_e with dq = −J_q⁺ J_e; the rank of the stacked D N is
`compatible_platform_rank`. The plane model's 12 parameters (per limb two normal
angles, γ, n) give the stacked plane Jacobian S; platform motions of the full chain
outside range(S) are modes the plane model cannot represent (reported with the
joints that carry them). Identifiability: over the ball-bar pattern, the length
Jacobian [n_jᵀ D_j N, −n_jᵀ] (the last 3 columns: the fixed-ball centre error δq),
or for position data the stacked D_j N; its rank is `identifiable_rank`; the base
parameters are named by QR with column pivoting in the error parameters.

With a stiffness (the error-model file's ``[stiffness]``) the study adds the compliant
equilibrium over the stroke box and its sensitivity (`analysis.error_studies.compliance_study`,
key ``compliance``), and on request the calibration with the extended model and its
mis-specifications (`analysis.error_studies.misspecification`, key ``misspecification``).

Units: angle parameters are scaled by `ROTATION_SCALE_MM` (1 rad ≙ 400 mm), so every
column is in mm per mm; ranks use SVD with the relative tolerance `RANK_RTOL`
(singular values below RANK_RTOL · the largest count as zero) and the singular
values are reported. At γ = 0 the γ directions have no first-order effect (a saddle
of the length cost), so the study also runs at a perturbed design (seeded
`geometry.perturb_design`), off that point.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from cpm_model.joint_errors.model import ErrorModel
    from cpm_model.kinematics.geometry import FullGeometry
    from cpm_model.machines.machine_file import MachineSpec
    from cpm_model.machines.stiffness import ChainStiffness

__all__ = [
    "ErrorStudy",
    "LinearisationResult",
    "MODE_SIZE_DEG",
    "RANK_RTOL",
    "WEAK_BINDING_RATIO",
    "compatibility_poses",
    "error_study_markdown",
    "first_order_binding_mm",
    "nonlinear_check",
    "perturbed_geometry",
    "run_error_study",
    "write_error_study",
]

RANK_RTOL = 1e-8
"""Relative singular-value tolerance of every rank [-]: relative to the stacked J_e
(binding rank), to the platform motion of all errors (platform ranks), to the
matrix itself (identification)."""

WEAK_BINDING_RATIO = 1e-2
"""Binding directions whose singular value is below this fraction of the stacked J_e's
largest are reported as weakly binding (nearly compatible) modes [-]."""

MODE_SIZE_DEG = 0.01
"""Size of a reported mode: its scaled error vector has norm MODE_SIZE_DEG [deg] ×
ROTATION_SCALE_MM (0.01° ≙ 69.8 µm)."""

_GRID = 3


def compatibility_poses(strokes_mm: Iterable[float], n_per_axis: int = _GRID) -> np.ndarray:
    """Grid of readings [n³ x 3, mm] spanning the stroke box (corners included)."""
    axes = [np.linspace(0.0, s, n_per_axis) for s in strokes_mm]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def perturbed_geometry(machine: MachineSpec, seed: int = 0, angle_deg: float = 0.3) -> FullGeometry:
    """A random actual chain near `machine`'s design (`geometry.perturb_design`)."""
    from cpm_model.kinematics.geometry import assemble, perturb_design

    rng = np.random.default_rng(seed)
    designs = [
        perturb_design(ds, rng, angle_rad=np.radians(angle_deg), offset_mm=1.0, length_mm=0.5)
        for ds in machine.designs()
    ]
    return assemble(designs)


def _rank(s: np.ndarray, reference: float | None = None) -> int:
    """Singular values above RANK_RTOL · reference (default: the largest)."""
    ref = (s[0] if s.size else 0.0) if reference is None else reference
    if s.size == 0 or ref == 0.0:
        return 0
    return int(np.sum(s > RANK_RTOL * ref))


def _svd(a: np.ndarray):
    """Singular values and the full [m x m] V^T of `a` [r x m], without forming U
    (full U of the stacked closure rows would be r^2 floats: 69 GiB at 8000 poses)."""
    _, s, vt = np.linalg.svd(a, full_matrices=a.shape[0] < a.shape[1])
    return s, vt


def _scale(model) -> np.ndarray:
    from cpm_model.joint_errors.chain import ROTATION_SCALE_MM

    return np.array([1.0 / ROTATION_SCALE_MM if p.is_angle else 1.0 for p in model.parameters])


def _linearise(chain, d_rows, scale):
    """Per pose: closure projection [12 x m], platform motion D [3 x m] and rotation
    W [3 x m] (×ROTATION_SCALE_MM: mm), per scaled error unit; the largest singular
    value of the stacked J_e (the reference of the binding rank); and the assembled
    platform positions [n x 3, mm, base frame]."""
    from cpm_model.joint_errors.chain import ROTATION_SCALE_MM

    bind, motion, rotation, raw, positions = [], [], [], [], []
    for d in d_rows:
        sol = chain.assemble(d)
        positions.append(sol.platform_position_mm)
        jac = chain.jacobians(sol.q, d)
        jq_pinv = np.linalg.pinv(jac["J_q"])
        je = jac["J_e"] * scale
        bind.append(je - jac["J_q"] @ (jq_pinv @ je))
        raw.append(je)
        dq = -jq_pinv @ je
        motion.append(jac["P_q"] @ dq + jac["P_e"] * scale)
        rotation.append((jac["W_q"] @ dq + jac["W_e"] * scale) * ROTATION_SCALE_MM)
    # reference scale of the closure rows: the largest singular value of the stacked J_e
    reference = float(np.linalg.svd(np.vstack(raw), compute_uv=False)[0])
    return np.array(bind), np.array(motion), np.array(rotation), reference, np.array(positions)


def _plane_jacobian(geometry, d_rows) -> np.ndarray:
    """[K x 3 x 12] platform position w.r.t. the plane parameters (per limb: two
    normal angles, γ [rad, ×ROTATION_SCALE_MM], n [mm]) at the geometry's plane model."""
    import casadi as ca

    from cpm_model.joint_errors.chain import ROTATION_SCALE_MM
    from cpm_model.kinematics.plane_model import forward_expr

    prm = geometry.plane_params()
    x = ca.SX.sym("x", 12)
    d = ca.SX.sym("d", 3)
    rows = []
    for i in range(3):
        u = prm.normals[i]
        k = int(np.argmin(np.abs(u)))
        t1 = np.cross(np.eye(3)[k], u)
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(u, t1)
        v = ca.DM(u) + x[4 * i] * ca.DM(t1) + x[4 * i + 1] * ca.DM(t2)
        rows.append((v / ca.norm_2(v)).T)
    normals = ca.vertcat(*rows)
    gamma = ca.vertcat(*[prm.gamma_rad[i] + x[4 * i + 2] for i in range(3)])
    n = ca.vertcat(*[prm.n_mm[i] + x[4 * i + 3] for i in range(3)])
    p = forward_expr(normals, gamma, n, ca.DM(prm.d0_mm), d)
    scale = np.tile([1 / ROTATION_SCALE_MM] * 3 + [1.0], 3)
    fun = ca.Function("plane_jac", [x, d], [ca.jacobian(p, x)])
    return np.array([np.asarray(fun(np.zeros(12), row)) * scale for row in d_rows])


def _ranked_magnitudes(vector) -> np.ndarray:
    """|vector| relative to its largest entry, to 9 digits: entries equal up to
    rounding (a symmetric design's equal weights) rank by index, whatever the last
    bits of the solves."""
    mag = np.abs(np.asarray(vector, dtype=float))
    return np.round(mag / max(float(mag.max()), 1e-300), 9)


def _oriented(direction) -> np.ndarray:
    """`direction` signed so that its largest entry (`_ranked_magnitudes`; the first of
    equal ones) is positive (a singular vector's sign is arbitrary)."""
    k = int(np.argmax(_ranked_magnitudes(direction)))
    return direction if direction[k] >= 0 else -direction


def _combination(vector, labels, top: int = 4) -> list[dict]:
    order = np.argsort(-_ranked_magnitudes(vector), kind="stable")[:top]
    return [{"parameter": labels[k], "weight": round(float(vector[k]), 4)} for k in order]


class _Signature:
    """What one error direction does at MODE_SIZE_DEG: first-order platform shift and
    rotation over the compatibility poses, its measurement signature on the pattern
    and what a plane-model fit leaves of it, and the nonlinear closure residual."""

    def __init__(self, chain, scale, poses, pattern_motion, plane_fit, bar_dirs):
        from cpm_model.joint_errors.chain import ROTATION_SCALE_MM

        self.chain, self.scale, self.poses = chain, scale, poses
        self.pattern_motion, self.bar_dirs = pattern_motion, bar_dirs
        self.plane_fit = plane_fit
        self.size = np.radians(MODE_SIZE_DEG) * ROTATION_SCALE_MM
        self.rot_scale = ROTATION_SCALE_MM
        self.ends = [(d, chain.assemble(d).q) for d in poses[[0, -1]]]  # error-free starts

    def closure_um(self, direction) -> float:
        """Largest nonlinear closure residual [µm] at the first and last pose of the
        direction (scaled units) at MODE_SIZE_DEG."""
        physical = direction / np.linalg.norm(direction) * self.size * self.scale
        return 1e3 * max(self.chain.solve(d, physical, q).residual_mm for d, q in self.ends)

    def record(self, kind, direction, labels, motion, rotation) -> dict:
        m = len(labels)
        v = direction / np.linalg.norm(direction) * self.size
        shift = (motion.reshape(-1, m) @ v).reshape(-1, 3)
        turn = (rotation.reshape(-1, m) @ v).reshape(-1, 3) / self.rot_scale
        meas = np.einsum("kij,j->ki", self.pattern_motion, v)
        if self.bar_dirs is not None:
            meas = np.einsum("ki,ki->k", self.bar_dirs, meas)
        meas = meas.ravel()
        fitted = self.plane_fit @ np.linalg.lstsq(self.plane_fit, meas, rcond=None)[0]
        residual = self.closure_um(direction) / 1e3
        return {
            "kind": kind,
            "size_deg": MODE_SIZE_DEG,
            "parameters": _combination(v / self.size, labels),
            "max_platform_shift_um": 1e3 * float(np.max(np.linalg.norm(shift, axis=1))),
            "max_platform_rotation_urad": 1e6 * float(np.max(np.linalg.norm(turn, axis=1))),
            "measurement_rms_um": 1e3 * float(np.sqrt(np.mean(meas**2))),
            "after_plane_fit_rms_um": 1e3 * float(np.sqrt(np.mean((meas - fitted) ** 2))),
            "nonlinear_closure_residual_um": 1e3 * residual,
        }

    def character(self, direction, motion, rotation, positions, plane_basis) -> dict:
        """`analysis.error_studies.compatible_mode.characterise_mode` of the direction at
        MODE_SIZE_DEG over
        the compatibility poses (positions [n x 3, mm]; plane_basis: the plane model's
        range, stacked like the platform shifts)."""
        from analysis.error_studies.compatible_mode import characterise_mode

        m = motion.shape[-1]
        v = direction / np.linalg.norm(direction) * self.size
        shift = (motion.reshape(-1, m) @ v).reshape(-1, 3)
        turn = (rotation.reshape(-1, m) @ v).reshape(-1, 3) / self.rot_scale
        found = characterise_mode(self.chain, v * self.scale, shift, turn, positions, plane_basis)
        return found.record()


@dataclass(frozen=True)
class LinearisationResult:
    """Ranks and singular values at one linearisation point (module docstring)."""

    label: str
    gamma_deg: list
    n_parameters: int
    binding_rank: int
    compatible_dimension: int
    compatible_platform_rank: int
    compatible_rotation_rank: int
    plane_rank: int
    plane_missing_rank: int
    identifiable_rank: int
    plane_identifiable_rank: int
    platform_singular_values: list
    identifiable_singular_values: list
    binding_singular_values_tail: list
    base_parameters: list
    modes: list = field(default_factory=list)
    nonlinear: dict = field(default_factory=dict)

    def record(self) -> dict:
        """JSON-ready dict."""
        return dict(self.__dict__)


def _analyse(label, machine, geometry, model, measure, pattern_d, pivot_mm, grid):
    from cpm_model.joint_errors.chain import ErrorChain

    chain = ErrorChain(geometry, model)
    scale = _scale(model)
    labels = list(model.labels)
    m = len(model)
    poses = compatibility_poses(machine.strokes_mm, grid)
    bind, motion, rotation, closure_ref, positions = _linearise(chain, poses, scale)
    s_bind, vt = _svd(bind.reshape(-1, m))
    binding_rank = _rank(s_bind, closure_ref)
    # platform ranks relative to the largest platform motion of any error
    ref = float(np.linalg.svd(motion.reshape(-1, m), compute_uv=False)[0])
    null = vt[binding_rank:].T  # [m x c] compatible directions (scaled units)
    c = null.shape[1]
    stacked = motion.reshape(-1, m) @ null
    s_motion = np.linalg.svd(stacked, compute_uv=False)
    s_rot = np.linalg.svd(rotation.reshape(-1, m) @ null, compute_uv=False)
    plane = _plane_jacobian(geometry, poses).reshape(-1, 12)
    u_p, s_p, _ = np.linalg.svd(plane, full_matrices=False)
    plane_rank = _rank(s_p, ref)
    # full-chain motions outside the plane model's range
    basis = u_p[:, :plane_rank]
    outside = stacked - basis @ (basis.T @ stacked)
    _, s_out, vt_out = np.linalg.svd(outside, full_matrices=False)
    both = np.linalg.svd(np.hstack([plane, stacked]), compute_uv=False)
    missing = _rank(both, ref) - plane_rank
    # identification over the measurement pattern
    _, pmotion, _, _, p_points = _linearise(chain, pattern_d, scale)
    plane_pat = _plane_jacobian(geometry, pattern_d)
    if measure == "ballbar":
        n_dir = p_points - np.asarray(pivot_mm)  # unit bar directions [K x 3]
        n_dir /= np.linalg.norm(n_dir, axis=1)[:, None]
        ident = np.einsum("ki,kij->kj", n_dir, pmotion)  # [K x m] per unit error
        ident_plane = np.einsum("ki,kij->kj", n_dir, plane_pat)
        extra = -n_dir
        extra_labels = ["ball_centre.dq_x", "ball_centre.dq_y", "ball_centre.dq_z"]
    else:
        ident = pmotion.reshape(-1, m)
        ident_plane = plane_pat.reshape(-1, 12)
        extra = np.zeros((ident.shape[0], 0))
        extra_labels = []
    a_comp = np.hstack([ident @ null, extra])
    s_ident = np.linalg.svd(a_comp, compute_uv=False)
    ident_rank = _rank(s_ident)
    s_plane_ident = np.linalg.svd(np.hstack([ident_plane, extra]), compute_uv=False)
    plane_fit = np.hstack([ident_plane, extra])
    signature = _Signature(
        chain, scale, poses, pmotion, plane_fit, n_dir if measure == "ballbar" else None
    )
    modes = []
    for k in range(missing):
        direction = _oriented(null @ vt_out[k])
        mode = signature.record(
            "compatible, outside the plane model", direction, labels, motion, rotation
        )
        mode["character"] = signature.character(direction, motion, rotation, positions, basis)
        modes.append(mode)
    weak = [k for k in range(binding_rank) if s_bind[k] < WEAK_BINDING_RATIO * closure_ref]
    modes += [
        signature.record(
            f"weakly binding (singular value {s_bind[k]:.3g})",
            _oriented(vt[k]),
            labels,
            motion,
            rotation,
        )
        for k in weak
    ]
    # nonlinear confirmation at MODE_SIZE_DEG: a random compatible combination closes
    # (to second order), the most binding direction does not
    rng = np.random.default_rng(0)
    confirm = {
        "size_deg": MODE_SIZE_DEG,
        "binding_residual_um": signature.closure_um(vt[0]),
        "compatible_residual_um": (signature.closure_um(null @ rng.normal(size=c)) if c else None),
    }
    # base parameters: QR with pivoting on the compatible part in parameter coordinates
    import scipy.linalg

    a_named = np.hstack([ident @ null @ null.T, extra])
    _, _, piv = scipy.linalg.qr(a_named, pivoting=True, mode="economic")
    names = labels + extra_labels
    base = [names[k] for k in piv[:ident_rank]]
    gamma = [float(np.degrees(limb.gamma_rad)) for limb in geometry.limbs]
    return LinearisationResult(
        label=label,
        gamma_deg=[round(g, 6) for g in gamma],
        n_parameters=m,
        binding_rank=binding_rank,
        compatible_dimension=c,
        compatible_platform_rank=_rank(s_motion, ref),
        compatible_rotation_rank=_rank(s_rot, ref),
        plane_rank=plane_rank,
        plane_missing_rank=missing,
        identifiable_rank=ident_rank,
        plane_identifiable_rank=_rank(s_plane_ident),
        platform_singular_values=[float(x) for x in s_motion[:16]],
        identifiable_singular_values=[float(x) for x in s_ident[:16]],
        binding_singular_values_tail=[float(x) for x in s_bind[max(binding_rank - 3, 0) :][:6]],
        base_parameters=base,
        modes=modes,
        nonlinear=confirm,
    )


def _pattern(machine):
    """Ball-bar pattern readings [K x 3] and pivot [mm] of the machine's ball-bar spec:
    the upper-hemisphere spiral of `calibration.campaigns.simulation.ballbar_pattern`, checked
    against this machine's strokes (the error names ``[ballbar] pivot_mm``)."""
    from calibration.campaigns.simulation import ballbar_pattern
    from cpm_model.core.exceptions import InputError

    try:
        pattern = ballbar_pattern(machine)
    except InputError as exc:
        raise InputError(f"{machine.source}: [ballbar] pivot_mm, lengths_mm: {exc}") from None
    return pattern.d_mm, np.asarray(machine.ballbar.pivot_mm)


@dataclass(frozen=True)
class ErrorStudy:
    """The study at the machine's own geometry and at a perturbed one."""

    machine: str
    error_model: str
    measure: str
    points: tuple
    compliance: dict | None = None
    misspecification: dict | None = None

    @property
    def headline(self) -> LinearisationResult:
        """The off-saddle point (the perturbed design): the ranks to quote."""
        return self.points[-1]

    def record(self) -> dict:
        """JSON-ready dict; top-level ranks from `headline`."""
        head = self.headline
        return {
            "machine": self.machine,
            "error_model": self.error_model,
            "measure": self.measure,
            "rank_rtol": RANK_RTOL,
            "linearisation_point": head.label,
            "compatible_platform_rank": head.compatible_platform_rank,
            "identifiable_rank": head.identifiable_rank,
            "plane_missing_rank": head.plane_missing_rank,
            "points": [p.record() for p in self.points],
            **({} if self.compliance is None else {"compliance": self.compliance}),
            **(
                {} if self.misspecification is None else {"misspecification": self.misspecification}
            ),
        }


def run_error_study(
    machine: MachineSpec,
    model: ErrorModel,
    measure: str = "ballbar",
    seed: int = 0,
    grid: int = _GRID,
    stiffness: ChainStiffness | None = None,
    stress_free_mm: Sequence[float] | None = None,
    misspec: bool = False,
) -> ErrorStudy:
    """The study of `model` on `machine` (a MachineSpec) at its design geometry and at
    a perturbed design (seed), for ball-bar or position measurements; compatibility
    over a grid^3 grid of readings spanning the stroke box. With `stiffness` (a
    `ChainStiffness`; stress_free_mm overrides its stress-free readings) also the
    compliance section, and with misspec the mis-specification section."""
    from cpm_model.core.exceptions import InputError

    if measure not in ("ballbar", "position"):
        raise InputError(f"measure: expected 'ballbar' or 'position', got {measure!r}")
    if stiffness is None and (stress_free_mm is not None or misspec):
        raise InputError(
            "--stress-free-mm and --misspec need the stiffness: add a [stiffness] table to "
            "the error-model file (format: cpm_model.joint_errors.compliance)"
        )
    sf = (
        None
        if stiffness is None
        else (stiffness.stress_free_mm if stress_free_mm is None else stress_free_mm)
    )
    if sf is not None:
        sf, strokes = np.asarray(sf, dtype=float), np.asarray(machine.strokes_mm)
        if sf.shape != (3,) or np.any(sf < 0) or np.any(sf > strokes):
            key = "--stress-free-mm" if stress_free_mm is not None else "[stiffness] stress_free_mm"
            raise InputError(
                f"{key}: stress-free readings {np.ravel(sf).tolist()} mm: expected three values "
                f"inside the stroke box [0, {strokes.tolist()}] mm"
            )
    pattern_d, pivot = _pattern(machine)
    points = []
    for label, geometry in (
        ("design", machine.geometry()),
        (f"perturbed(seed={seed})", perturbed_geometry(machine, seed)),
    ):
        points.append(_analyse(label, machine, geometry, model, measure, pattern_d, pivot, grid))
    compliance = mis = None
    if stiffness is not None:
        from analysis.error_studies.compliance_study import run_compliance_study

        compliance = run_compliance_study(machine, model, stiffness, stress_free_mm, grid)
    if misspec:
        from analysis.error_studies.misspecification import run_misspecification

        assert stiffness is not None  # refused above without it

        mis = run_misspecification(machine, model, stiffness, stress_free_mm, grid=grid)
    return ErrorStudy(machine.name, model.name, measure, tuple(points), compliance, mis)


def nonlinear_check(
    geometry: FullGeometry,
    model: ErrorModel,
    direction: ArrayLike,
    sizes: Iterable[float],
    d_rows: Iterable[np.ndarray],
) -> list[float]:
    """Largest least-squares closure residual [mm] over poses d_rows for the error
    direction (parameter units rad/mm) scaled to each of `sizes`."""
    from cpm_model.joint_errors.chain import ErrorChain

    chain = ErrorChain(geometry, model)
    direction = np.asarray(direction, dtype=float)
    out = []
    for size in sizes:
        worst = 0.0
        for d in d_rows:
            q0 = chain.assemble(d).q
            worst = max(worst, chain.solve(d, size * direction, q0).residual_mm)
        out.append(worst)
    return out


def _fmt(values, digits: int = 4) -> str:
    return ", ".join(f"{v:.{digits}g}" for v in values)


def _character_lines(c: dict) -> list[str]:
    """Markdown sub-items of a mode's characterisation
    (`analysis.error_studies.compatible_mode`)."""
    zero = c["zero_rotation_point_mm"]
    share = c["outside_plane_share"]
    rates = ", ".join(
        f"{x['limb']}:{x['link']} {x['twist_per_length_urad_per_mm']:.5g}" for x in c["links"]
    )
    return [
        f"  - rotation law (base frame, over {c['poses']} poses): "
        f"ω(p) = −K (p − p̄) + b, k = trace(K)/3 = {c['gain_k_urad_per_mm']:.5g} µrad/mm, "
        f"‖K − kI‖/‖K‖ = {c['isotropic_residual'] or 0.0:.2g}, fit residual "
        f"{c['rotation_fit_residual'] or 0.0:.2g} (relative RMS); ω = 0 at p0 = "
        + ("—" if zero is None else f"({_fmt(zero, 6)}) mm")
        + f" (home platform ({_fmt(c['home_platform_mm'], 6)}) mm)",
        f"  - displacement {c['displacement_rms_um']:.3g} µm RMS, "
        f"{c['outside_plane_rms_um']:.3g} µm RMS outside the plane model: share "
        + (
            "—"
            if share is None
            else f"{100 * share:.3g} % (RMS), {100 * share**2:.3g} % (sum of squares)"
        ),
        f"  - twist per unit link length [µrad/mm] (limb:link): {rates}; spread "
        f"{c['twist_per_length_spread'] or 0.0:.2g}, relative tilt "
        f"{c['relative_tilt'] or 0.0:.2g}, −k/κ = {c['gain_over_twist_per_length'] or 0.0:.6g}",
        f"  - physical meaning: {c['reading']}",
    ]


def error_study_markdown(study: ErrorStudy) -> str:
    """report.md of a study: ranks per linearisation point, singular values, base
    parameters, and the modes the plane model misses or that bind only weakly."""
    lines = [
        f"# Error-model study: {study.error_model} on {study.machine} ({study.measure})",
        "",
        "First-order ranks of the closed-chain error model (SVD, singular values below "
        f"{RANK_RTOL:g} × the largest count as zero; angles scaled by 400 mm). "
        f"Quoted ranks: at `{study.headline.label}` (off the γ = 0 saddle).",
        "",
        "| point | γ [deg] | parameters | binding | compatible | platform-moving "
        "| plane rank | outside plane | identifiable | plane identifiable |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for p in study.points:
        lines.append(
            f"| {p.label} | {_fmt(p.gamma_deg, 3)} | {p.n_parameters} | {p.binding_rank} "
            f"| {p.compatible_dimension} | {p.compatible_platform_rank} | {p.plane_rank} "
            f"| {p.plane_missing_rank} | {p.identifiable_rank} | {p.plane_identifiable_rank} |"
        )
    for p in study.points:
        lines += [
            "",
            f"## {p.label}",
            "",
            f"- platform-motion singular values (compatible subspace): "
            f"{_fmt(p.platform_singular_values)}",
            f"- identification singular values: {_fmt(p.identifiable_singular_values)}",
            f"- smallest binding / largest null singular values: "
            f"{_fmt(p.binding_singular_values_tail)}",
            f"- base parameters (QR with column pivoting): {', '.join(p.base_parameters)}",
            f"- nonlinear closure residual at {p.nonlinear.get('size_deg')}°: most binding "
            f"direction {p.nonlinear.get('binding_residual_um', float('nan')):.3g} µm, a random "
            f"compatible combination {p.nonlinear.get('compatible_residual_um') or 0.0:.3g} µm",
        ]
        for mode in p.modes:
            params = ", ".join(f"{x['parameter']} {x['weight']:+.3f}" for x in mode["parameters"])
            lines += [
                f"- mode ({mode['kind']}), size {mode['size_deg']}°: {params}; platform shift "
                f"≤ {mode['max_platform_shift_um']:.3g} µm, rotation ≤ "
                f"{mode['max_platform_rotation_urad']:.3g} µrad; measurements "
                f"{mode['measurement_rms_um']:.3g} µm RMS, "
                f"{mode['after_plane_fit_rms_um']:.3g} µm RMS left after a plane-model fit; "
                f"nonlinear closure residual {mode['nonlinear_closure_residual_um']:.3g} µm",
            ]
            if "character" in mode:
                lines += _character_lines(mode["character"])
    text = "\n".join(lines) + "\n"
    if study.compliance is not None:
        from analysis.error_studies.compliance_study import compliance_markdown

        text += "\n" + compliance_markdown(study.compliance)
    if study.misspecification is not None:
        from analysis.error_studies.misspecification import misspecification_markdown

        text += "\n" + misspecification_markdown(study.misspecification)
    return text


def write_error_study(study: ErrorStudy, directory: str | Path, force: bool = False) -> list[Path]:
    """Write errors.json and report.md into `directory`, all or nothing."""
    from cpm_model.core.guarded_files import json_text, write_files

    texts = {
        "errors.json": json_text(study.record(), "errors.json"),
        "report.md": error_study_markdown(study),
    }
    return write_files(directory, texts, force=force)


def first_order_binding_mm(
    geometry: FullGeometry, model: ErrorModel, direction: ArrayLike, d_rows: ArrayLike
) -> float:
    """Largest first-order closure mismatch [mm] over poses d_rows of the error
    `direction` (parameter units rad/mm): ‖(I − J_q J_q⁺) J_e e‖ (0 ⇔ compatible)."""
    from cpm_model.joint_errors.chain import ErrorChain

    chain = ErrorChain(geometry, model)
    ones = np.ones(len(model))
    bind, *_ = _linearise(chain, np.asarray(d_rows, dtype=float), ones)
    return float(np.max(np.linalg.norm(bind @ np.asarray(direction, dtype=float), axis=1)))
