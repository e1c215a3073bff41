"""The parallelism study of the revolute axes (twist and in-plane tilt) on the error-model
framework: rigid binding, compliant error, ball-bar observability.

The error model is a file of `cpm_model.joint_errors.model` (default `DEFAULT_MODEL_PATH`,
error_models/twist.toml: twist and tilt of the M and B axes relative to the previous
axis, ``axis_reference = "previous"``, with its ``[stiffness]`` table). Two patterns
are swept up to T deg: every ``twist`` parameter equal (the six twists τ_ij = T; tilts
zero) and every ``tilt`` parameter equal. Readings on a grid of the machine's
stroke box, positions in the base frame [mm]. Everything runs on one `MachineSpec`: its
geometry, strokes, ball-bar set-up (pivot, bar lengths, poses, accuracy) and material
(for a ``[stiffness.links] from_machine`` table).

- Rigid: the least-squares assembly of `ErrorChain` with the closure compared at the
  limb ends and rotations weighted by `LENGTH_SCALE_MM` (the metric of
  `closed_loop.ClosedLoopSolver`); its residual √(Σ‖v‖² + L²‖ω‖²) [mm]. Checked against
  Pinocchio's closed loop on a URDF generated with the actual axes
  (`urdf_gen.generate_urdf(joint_axes=...)`) every `_PIN_CHECK_EVERY` grid points.
- Compliant: `error_compliance.CompliantErrorChain` (bending of the joints and, when
  declared, of the links, guides and actuators); |ΔP| from the error-free plane model,
  joint moments, platform rotation. Headline sweep under the bearings-only stiffness
  (every bending DOF the bearing value) and stress-free at d = 0; sensitivity to the
  file's declared stiffness (``bearings_and_links``: links, and guides and actuators if
  declared) and to the stress-free pose (corner d = 0, box centre, far corner).
- Observability (first order, at the simulated truth: the paper's β′ and δq on the
  machine's d̄0): bar lengths of the machine's ball-bar pattern; the fit's own
  Jacobian ∂h/∂x (x = [s1, s2, θz, s3, θx, θy, δq], `fit_layout.FIT_LAYOUT`,
  s_i = 1 − cos γ_i, regular at γ = 0) and the parameters' columns n̂ᵀ G(d),
  G = ∂P/∂e the compliant first-order response; the part of the parameter columns
  outside range(∂h/∂x) is what a standard fit leaves in the bars.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from cpm_model.joint_errors.model import example_error_model_path

__all__ = [
    "DEFAULT_MODEL_PATH",
    "LENGTH_SCALE_MM",
    "MAX_ANGLE_DEG",
    "PAPER_RESIDUAL_UM",
    "PATTERNS",
    "ParallelismStudy",
    "bar_jacobian_mm",
    "machine_summary",
    "observability",
    "pattern_vector",
    "run_parallelism_study",
    "workspace_grid_mm",
]

DEFAULT_MODEL_PATH = example_error_model_path("twist")
"""The study's error-model file (twist and tilt of M and B, relative to the previous axis)."""

LENGTH_SCALE_MM = 1000.0
"""Characteristic length L weighting closure rotation against translation [mm/rad]."""

PAPER_RESIDUAL_UM = 128.0
"""Max kinematic error the paper reports after calibration [µm] (section 6)."""

PATTERNS = ("twist", "tilt")
"""Swept patterns: every parameter of that name equal, the others zero."""

MAX_ANGLE_DEG = 1.0
"""Largest accepted sweep angle [deg] (small-error model)."""

_SWEEP_FRACTIONS = (0.2, 0.4, 0.6, 0.8, 1.0)
_PIN_CHECK_EVERY = 4
_PIN_ROUNDS = 8
_PIN_ROUND_STEPS = 25
_PLAUSIBLE_DQ_MM = 0.05
_STRESS_FREE_DEG = 0.01


@dataclass(frozen=True)
class ParallelismStudy:
    """Everything `cpm twist-study` reports (JSON-ready dict in `summary`), plus the
    arrays of the figures (twist pattern; tilt sweep in `tilt_*`)."""

    summary: dict
    grid_d_mm: np.ndarray
    rigid_map_mm: np.ndarray  # [n_grid] at the largest twist
    compliant_map_mm: np.ndarray  # [n_grid] at the largest twist
    sweep_twist_deg: np.ndarray
    sweep_rigid_mm: np.ndarray
    sweep_position_mm: np.ndarray
    sweep_torque_Nm: np.ndarray
    twist_singular_values_um: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tilt_rigid_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tilt_position_mm: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tilt_torque_Nm: np.ndarray = field(default_factory=lambda: np.zeros(0))


def workspace_grid_mm(n_xy: int, n_z: int, strokes_mm) -> np.ndarray:
    """Readings on a regular grid of the stroke box [0, strokes_mm]: [n_xy² n_z x 3] [mm]."""
    axes = [np.linspace(0.0, s, n) for s, n in zip(strokes_mm, (n_xy, n_xy, n_z), strict=True)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.column_stack([m.reshape(-1) for m in mesh])


def pattern_vector(model, name: str, value_rad: float) -> np.ndarray:
    """e [m] of `model` with every parameter called `name` (twist, tilt) = value_rad."""
    from cpm_model.core.exceptions import InputError

    mask = np.array([p.name == name for p in model.parameters])
    if not mask.any():
        raise InputError(f"error model {model.name!r}: no {name} parameter to sweep")
    return np.where(mask, float(value_rad), 0.0)


def _check(max_deg, bearing) -> tuple[float, float | None]:
    from cpm_model.core.exceptions import InputError

    t = float(max_deg)
    if not np.isfinite(t) or t <= 0 or t > MAX_ANGLE_DEG:
        raise InputError(f"--max-twist-deg: expected 0 < T <= {MAX_ANGLE_DEG:g} deg, got {t}")
    if bearing is None:
        return t, None
    k = float(bearing)
    if not np.isfinite(k) or k <= 0:
        raise InputError(f"--stiffness: expected a stiffness > 0 N·m/rad, got {k}")
    return t, k


# ---------------------------------------------------------------- rigid
class _Rigid:
    """Least-squares assemblies of the chain over the grid, with the Pinocchio check."""

    def __init__(self, geometry, model, grid, strokes_mm):
        from cpm_model.joint_errors.chain import ErrorChain

        self.geometry, self.grid, self.strokes_mm = geometry, grid, strokes_mm
        self.chain = ErrorChain(
            geometry, model, rotation_scale_mm=LENGTH_SCALE_MM, closure_points="limb_ends"
        )
        self.q_home = [self.chain.assemble(d).q for d in grid]

    def _pinocchio(self, e):
        from cpm_model.descriptions.closed_loop import ClosedLoopSolver
        from cpm_model.descriptions.generation import generate_loop_yaml, generate_urdf
        from cpm_model.descriptions.loading import parse_closed_loop_model

        urdf = generate_urdf(self.geometry, self.strokes_mm, joint_axes=self.chain.joint_axes(e))
        loop = parse_closed_loop_model(urdf, generate_loop_yaml(self.geometry))
        return ClosedLoopSolver(loop)

    def sweep_point(self, e, check_every: int) -> tuple[np.ndarray, float]:
        """(residual [n_grid] mm, max |CasADi − Pinocchio| residual [mm])."""
        solver = self._pinocchio(e)
        res, agree = [], 0.0
        for j, d in enumerate(self.grid):
            sol = self.chain.solve(d, e, q_init=self.q_home[j])
            res.append(sol.residual_mm)
            if j % check_every == 0:
                agree = max(agree, abs(sol.residual_mm - _pinocchio_residual_mm(solver, d)))
        return np.array(res), agree


def _pinocchio_residual_mm(solver, d) -> float:
    """‖closure error‖ [mm] of Pinocchio's least-squares assembly at readings d: up to
    `_PIN_ROUNDS` rounds of `_PIN_ROUND_STEPS` Levenberg–Marquardt steps from home,
    each round from the last one's q (the same iterates as one run of all the
    steps), stopped once the chain closes or a round leaves the residual as it was
    (a binding chain never closes: its residual settles in ~20 steps)."""
    q, last = None, np.inf
    for _ in range(_PIN_ROUNDS):
        sol = solver.solve(d, q, check=False, max_iterations=_PIN_ROUND_STEPS)
        q = sol.q
        residual = 1e3 * float(np.linalg.norm(solver.closure_error(q)))
        if sol.converged or abs(residual - last) <= 1e-12 * max(residual, 1e-3):
            break
        last = residual
    return residual


# ---------------------------------------------------------------- compliant
def _compliant_point(compliant, e, grid, stress_free_mm=None):
    """(|ΔP| [n] mm, max joint moment [n] N·m, platform rotation [n] rad, ΔP [n x 3] mm);
    ΔP from the error-free plane model."""
    sols = compliant.equilibria(grid, e, stress_free_mm)
    disp = np.array([s.displacement_mm for s in sols])
    torque = np.array([s.max_joint_moment_Nm for s in sols])
    rot = np.array([np.linalg.norm(s.platform_rotation_rad) for s in sols])
    return np.linalg.norm(disp, axis=1), torque, rot, disp


def _sweep_row(t, res, agree, pos, torque, rot) -> dict:
    return {
        "twist_deg": float(t),
        "rigid_closure_residual_mm": float(res.max()),
        "rigid_closure_residual_mean_mm": float(res.mean()),
        "compliant_max_position_error_mm": float(pos.max()),
        "max_joint_torque_Nm": float(torque.max()),
        "max_platform_rotation_deg": float(np.degrees(rot.max())),
        "pinocchio_casadi_max_difference_mm": float(agree),
    }


def _per_step(values, rows, key) -> float:
    return float(np.polyfit(values, [r[key] for r in rows], 1)[0] * 0.01)


# ---------------------------------------------------------------- observability
def bar_jacobian_mm(d_mm, truth, center_mm) -> np.ndarray:
    """∂h/∂x [n x 9] [mm per fit unit] of the standard ball-bar fit at the x of the
    reduced parameters `truth` (`FIT_LAYOUT`: s_i = 1 − cos γ_i, θ [rad], δq [mm]),
    readings d_mm [n x 3], nominal fixed-ball centre center_mm (reduced frame) [mm]."""
    from calibration.ballbar_fits.problem import build_ballbar_problem
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT
    from cpm_model.kinematics.reduced_model import ReducedModel

    centre = np.asarray(center_mm, dtype=float)
    d = np.asarray(d_mm, dtype=float)
    x = FIT_LAYOUT.from_params(truth, fit_length_offset=False)
    lengths = ReducedModel(truth).bar_length(d, centre)
    _, jac = build_ballbar_problem(len(d)).jacobian(x, d.T, lengths, centre, truth.d0_mm)
    return np.asarray(jac)


def _gamma_jacobian_mm(d_mm, truth, center_mm) -> np.ndarray:
    """∂l/∂[β′ (rad), δq (mm)] [n x 9] of the reduced model at `truth`, with γ itself as
    the variable (its columns vanish at γ = 0: not the fit's own variables)."""
    import casadi as ca

    from cpm_model.kinematics.eta_slots import BETA_SLOTS, DQ_SLOTS, ETA_NAMES, eta_from_params
    from cpm_model.kinematics.reduced_model import bar_length_expr

    eta = ca.SX.sym("eta", len(ETA_NAMES))
    d = ca.SX.sym("d", 3)
    lexpr = bar_length_expr(eta, ca.DM(truth.d0_mm), ca.DM(np.asarray(center_mm, float)), d)
    fun = ca.Function("l", [eta, d], [ca.jacobian(lexpr, eta)[:, [*BETA_SLOTS, *DQ_SLOTS]]])
    e0 = eta_from_params(truth)
    return np.vstack([np.asarray(fun(e0, di)).reshape(1, -1) for di in d_mm])


def observability(j_fit, j_par, scale_rad: float, noise_um: float) -> dict:
    """What a standard fit with Jacobian j_fit [n x 9] leaves of parameter columns
    j_par [n x m] [mm/rad], parameters scaled to scale_rad: singular values after
    projecting out range(j_fit) [µm], the residual left at the box vertices |e_k| ≤
    scale (m ≤ 12) and at the uniform pattern, and the absorbed share."""
    u, s, _ = np.linalg.svd(j_fit, full_matrices=False)
    basis = u[:, s > 1e-9 * s.max()]
    perp = j_par - basis @ (basis.T @ j_par)
    sv_perp = np.linalg.svd(perp * scale_rad, compute_uv=False) * 1e3
    m = j_par.shape[1]
    vertices = _signs(m) * scale_rad
    raw = np.abs(j_par @ vertices).max(axis=0)
    left = perp @ vertices
    share = np.linalg.norm(left, axis=0) / np.maximum(
        np.linalg.norm(j_par @ vertices, axis=0), 1e-300
    )
    col_scale = np.concatenate([np.full(6, scale_rad), np.full(3, _PLAUSIBLE_DQ_MM)])
    sv_ext = np.linalg.svd(np.hstack([j_fit * col_scale, j_par * scale_rad]), compute_uv=False)
    return {
        "fit_rank": int(basis.shape[1]),
        "extended_singular_values_um": (sv_ext * 1e3).tolist(),
        "singular_values_after_fit_um": sv_perp.tolist(),
        "observable_combinations": int(np.sum(sv_perp > noise_um)),
        "bar_signal_max_um": float(raw.max() * 1e3),
        "bar_residual_after_fit_max_um": float(np.abs(left).max() * 1e3),
        "uniform_bar_residual_after_fit_max_um": float(
            np.abs(perp @ np.full(m, scale_rad)).max() * 1e3
        ),
        "unabsorbed_share_min": float(share.min()),
        "unabsorbed_share_max": float(share.max()),
    }


def _observability_section(
    machine, geometry, model, compliant, plausible_deg, d
) -> tuple[dict, np.ndarray]:
    from analysis.error_studies.parallelism_fit import paper_truth
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT
    from cpm_model.kinematics.plane_model import PlaneModel

    truth = paper_truth(machine)
    noise_um = machine.ballbar.accuracy_um
    centre = np.asarray(machine.ballbar.pivot_mm, dtype=float)
    p = PlaneModel(geometry.plane_params()).forward(d)
    n_hat = (p - centre) / np.linalg.norm(p - centre, axis=1, keepdims=True)
    g = np.array([r.position_mm for r in compliant.responses(d)])  # [n x 3 x m]
    j_all = np.einsum("ni,nim->nm", n_hat, g)
    j_fit = bar_jacobian_mm(d, truth, centre)
    scale = np.radians(plausible_deg)
    names = np.array([p.name for p in model.parameters])
    twist = observability(j_fit, j_all[:, names == "twist"], scale, noise_um)
    tilt = observability(j_fit, j_all[:, names == "tilt"], scale, noise_um)
    # for comparison: β′ with γ itself (columns ≈ 0 at γ ≈ 0) instead of the fit's s
    gamma_cols = observability(
        _gamma_jacobian_mm(d, truth, centre), j_all[:, names == "twist"], scale, noise_um
    )
    dp = np.einsum("nim,mv->niv", g[:, :, names == "twist"], _signs(int(sum(names == "twist"))))
    section = {
        "plausible_twist_deg": plausible_deg,
        "poses": int(len(d)),
        "noise_um": noise_um,
        "fit_variables": list(FIT_LAYOUT.names(False)),
        "fit_definition": FIT_LAYOUT.definition,
        "extended_singular_values_um": twist["extended_singular_values_um"],
        "twist_singular_values_after_fit_um": twist["singular_values_after_fit_um"],
        "observable_twist_combinations": twist["observable_combinations"],
        "bar_signal_max_um": twist["bar_signal_max_um"],
        "bar_residual_after_fit_max_um": twist["bar_residual_after_fit_max_um"],
        "uniform_bar_residual_after_fit_max_um": twist["uniform_bar_residual_after_fit_max_um"],
        "unabsorbed_share_min": twist["unabsorbed_share_min"],
        "unabsorbed_share_max": twist["unabsorbed_share_max"],
        "pattern_position_change_max_um": float(np.linalg.norm(dp * scale, axis=1).max() * 1e3),
        "tilt": tilt,
        "gamma_columns_for_comparison": {
            "fit_rank": gamma_cols["fit_rank"],
            "twist_singular_values_after_fit_um": gamma_cols["singular_values_after_fit_um"],
            "bar_residual_after_fit_max_um": gamma_cols["bar_residual_after_fit_max_um"],
        },
    }
    return section, np.array(twist["singular_values_after_fit_um"])


def _signs(m: int) -> np.ndarray:
    """[m x 2^m] every sign pattern of m parameters."""
    return (np.array([[(v >> b) & 1 for b in range(m)] for v in range(2**m)]) * 2.0 - 1.0).T


# ---------------------------------------------------------------- run
def _stress_free_poses(strokes_mm) -> dict[str, np.ndarray]:
    strokes = np.asarray(strokes_mm, dtype=float)
    return {"corner_d0": np.zeros(3), "box_centre": strokes / 2.0, "far_corner": strokes}


def _study_pattern(machine) -> np.ndarray:
    """Readings [n x 3] of the machine's ball-bar pattern; InputError naming the
    machine file's keys when it leaves the strokes."""
    from calibration.campaigns.simulation import ballbar_pattern
    from cpm_model.core.exceptions import InputError

    try:
        return ballbar_pattern(machine).d_mm
    except InputError as exc:
        raise InputError(
            f"{machine.source}: [ballbar] pivot_mm, lengths_mm: the study's ball-bar campaign "
            f"must stay inside the strokes_mm: {exc}"
        ) from None


def machine_summary(machine) -> dict:
    """The machine a study ran on: name, fingerprint, source, strokes, d̄0, pivot,
    instrument accuracy (base frame), JSON-ready."""
    bb = machine.ballbar
    return {
        **machine.record(),
        "source": machine.source,
        "strokes_mm": list(machine.strokes_mm),
        "d0_mm": list(machine.d0_mm),
        "ballbar_pivot_mm": list(bb.pivot_mm),
        "ballbar_lengths_mm": list(bb.lengths_mm),
        "ballbar_poses": bb.poses,
        "ballbar_accuracy_um": bb.accuracy_um,
        "frame": "base",
    }


def run_parallelism_study(
    machine,
    max_twist_deg: float = 0.05,
    bearing_Nm_per_rad: float | None = None,
    quick: bool = False,
    model_path=DEFAULT_MODEL_PATH,
    calibration: bool = True,
) -> ParallelismStudy:
    """Run the study (module docstring) on `machine` (a `MachineSpec`: geometry,
    strokes, ball-bar set-up and accuracy, material); `bearing_Nm_per_rad` overrides
    the file's bearing stiffness; `quick` uses a coarser grid and one calibration
    campaign size (the machine's ``[ballbar] poses``; else also three times as many)."""
    from analysis.error_studies.parallelism_fit import bearings_only
    from cpm_model.core.exceptions import InputError
    from cpm_model.joint_errors.compliance import compliant_chain
    from cpm_model.joint_errors.model import load_error_model
    from cpm_model.machines.machine_file import MachineSpec
    from cpm_model.machines.stiffness import study_stiffness

    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    t_max, k_override = _check(max_twist_deg, bearing_Nm_per_rad)
    start = time.perf_counter()
    model = load_error_model(model_path)
    stiffness, _ = study_stiffness(model_path, machine)
    if stiffness is None:
        raise InputError(
            f"{model_path}: the study needs a [stiffness] table (in the error-model file or "
            f"the machine file {machine.source})"
        )
    if k_override is not None:
        stiffness = stiffness.with_values(bearing_Nm_per_rad=k_override)
    pattern_d = _study_pattern(machine)
    bearings = bearings_only(stiffness)
    geometry = machine.geometry()
    strokes = machine.strokes_mm
    grid = workspace_grid_mm(3, 3, strokes) if quick else workspace_grid_mm(5, 4, strokes)
    rigid = _Rigid(geometry, model, grid, strokes)
    compliant = compliant_chain(geometry, model, bearings)
    with_links = compliant_chain(geometry, model, stiffness.with_values(stress_free_mm=np.zeros(3)))

    zero = np.zeros(len(model))
    res0, agree0 = rigid.sweep_point(zero, 1)
    pos0, tq0, _, _ = _compliant_point(compliant, zero, grid)
    values = t_max * np.array(_SWEEP_FRACTIONS)
    sweeps, maps, arrays = {}, None, {}
    for name in PATTERNS:
        rows, rig, pos, tq = [], [], [], []
        for t in values:
            e = pattern_vector(model, name, np.radians(t))
            r, agree = rigid.sweep_point(e, _PIN_CHECK_EVERY)
            p, tau, rot, _ = _compliant_point(compliant, e, grid)
            rows.append(_sweep_row(t, r, agree, p, tau, rot))
            rig.append(r.max()), pos.append(p.max()), tq.append(tau.max())
            if name == "twist":
                maps = (r, p)
        sweeps[name] = rows
        arrays[name] = (np.array(rig), np.array(pos), np.array(tq))

    def per_0_01(rows, pos):
        return {
            "rigid_closure_residual_mm": _per_step(values, rows, "rigid_closure_residual_mm"),
            "compliant_max_position_error_mm": _per_step(
                values, rows, "compliant_max_position_error_mm"
            ),
            "max_joint_torque_Nm": _per_step(values, rows, "max_joint_torque_Nm"),
            "linearity_max_relative_deviation": float(
                np.max(np.abs(pos / values / (pos[-1] / values[-1]) - 1.0))
            ),
        }

    # sensitivity at 0.01 deg: link stiffness, stress-free pose (twist and tilt)
    step = np.radians(_STRESS_FREE_DEG)
    sensitivity = {"angle_deg": _STRESS_FREE_DEG, "stiffness": {}, "stress_free_pose": {}}
    for name in PATTERNS:
        e = pattern_vector(model, name, step)
        cases = {}
        for label, chain in (("bearings_only", compliant), ("bearings_and_links", with_links)):
            p, tau, rot, _ = _compliant_point(chain, e, grid)
            cases[label] = {
                "compliant_max_position_error_mm": float(p.max()),
                "max_joint_torque_Nm": float(tau.max()),
                "max_platform_rotation_deg": float(np.degrees(rot.max())),
            }
        sensitivity["stiffness"][name] = cases
        poses = {}
        for label, d_sf in _stress_free_poses(strokes).items():
            p, tau, rot, disp = _compliant_point(compliant, e, grid, d_sf)
            at_sf = compliant.solve(d_sf, e, d_sf).displacement_mm
            poses[label] = {
                "stress_free_mm": d_sf.tolist(),
                "compliant_max_position_error_mm": float(p.max()),
                "platform_offset_at_stress_free_mm": float(np.linalg.norm(at_sf)),
                "max_position_change_from_stress_free_mm": float(
                    np.linalg.norm(disp - at_sf, axis=1).max()
                ),
                "max_joint_torque_Nm": float(tau.max()),
                "max_platform_rotation_deg": float(np.degrees(rot.max())),
            }
        sensitivity["stress_free_pose"][name] = poses

    obs, sv = _observability_section(machine, geometry, model, compliant, t_max, pattern_d)
    twist_rows = sweeps["twist"]
    summary = {
        "machine": machine_summary(machine),
        "max_twist_deg": t_max,
        "stiffness_Nm_per_rad": bearings.bearing_Nm_per_rad,
        "stiffness": {
            "bearings_only": bearings.summary(geometry),
            "bearings_and_links": stiffness.summary(geometry),
        },
        "error_model": {
            "file": str(model_path),
            "name": model.name,
            "axis_reference": model.axis_reference,
            "parameters": list(model.labels),
        },
        "twist_pattern": "all six twists equal (A-M about link A->M, M-B about link M->B)",
        "tilt_pattern": "all six in-plane tilts equal (M relative to A, B relative to M)",
        "length_scale_mm": LENGTH_SCALE_MM,
        "grid_points": int(len(grid)),
        "zero_twist": {
            "max_position_error_mm": float(pos0.max()),
            "rigid_closure_residual_mm": float(res0.max()),
            "max_joint_torque_Nm": float(tq0.max()),
            "pinocchio_casadi_max_difference_mm": float(agree0),
        },
        "sweep": twist_rows,
        "per_0_01_deg": per_0_01(twist_rows, arrays["twist"][1]),
        "tilt": {
            "sweep": sweeps["tilt"],
            "per_0_01_deg": per_0_01(sweeps["tilt"], arrays["tilt"][1]),
        },
        "sensitivity": sensitivity,
        "observability": obs,
        "paper_residual_um": PAPER_RESIDUAL_UM,
    }
    if calibration:
        from analysis.error_studies.parallelism_fit import run_twist_calibration_study

        poses = machine.ballbar.poses
        summary["calibration_with_twist"] = run_twist_calibration_study(
            machine, t_max, model, stiffness, pose_counts=(poses,) if quick else None
        )
    summary["elapsed_s"] = round(time.perf_counter() - start, 2)
    return ParallelismStudy(
        summary=summary,
        grid_d_mm=grid,
        rigid_map_mm=maps[0],
        compliant_map_mm=maps[1],
        sweep_twist_deg=values,
        sweep_rigid_mm=arrays["twist"][0],
        sweep_position_mm=arrays["twist"][1],
        sweep_torque_Nm=arrays["twist"][2],
        twist_singular_values_um=sv,
        tilt_rigid_mm=arrays["tilt"][0],
        tilt_position_mm=arrays["tilt"][1],
        tilt_torque_Nm=arrays["tilt"][2],
    )
