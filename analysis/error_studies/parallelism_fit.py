"""Ball-bar calibration with twist angles on the error-model framework.

Model (first order in the fitted parameters τ [rad] of an error model, default its
``twist`` parameters, chain order):

    p(d; x, τ) = p_reduced(d; x) + G(d) τ,   h_j = ‖p(d_j; x, τ) − (q̄ + δq)‖ − l_j

with x = [s1, s2, θz, s3, θx, θy, δq (3)] the fit vector of
:mod:`calibration.ballbar_fits.problem` and G(d) = ∂P/∂τ [3 x m] [mm/rad] per pose, the
first-order response of the compliant error chain
(`error_compliance.CompliantErrorChain.response`) of a geometry (`twist_response`).
τ = 0 gives the standard residual exactly. With bearings-only stiffness G does not
depend on the bearing value (the constrained minimiser does not change when every
stiffness is scaled); the links' beam stiffness changes the ratios, and G with it.

Not all of τ is seen by the bars: after the fit of x absorbs what it can, the
twist information is the Schur complement S = J_τᵀ (I − P_x) J_τ. Its
eigenvectors v_k (unit, in τ space) are the twist *combinations* c_k = v_kᵀ τ,
estimated independently of each other with σ_k = σ_noise / √λ_k
(`twist_combinations`). The extended fit (`fit_ballbar_twist`) frees only the
combinations with σ_k ≤ `max_sigma_deg` (the rest held at 0) and reports τ̂ as
Σ ĉ_k v_k, i.e. the part of τ in the observable subspace.

Ground truth (`TwistTruth`, `twist_truth(machine)`): a full 3-PRRR geometry with the
machine's link lengths, carriages and attachments whose plane model reduces exactly to
the paper's identified β′ and δq on the machine's d̄0 (`paper_truth`), with errors e of
the whole error model (twists, and tilts where a case puts them), solved with the
*nonlinear* compliant equilibrium; its bar lengths are ‖P_base − c_base‖ with the
actual fixed-ball centre c_base = the reduced-frame q̄ + δq mapped to base, q̄ the
machine's ``[ballbar] pivot_mm``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from calibration import gauss_newton_campaign
from calibration.ballbar_fits.fit import fit_ballbar
from calibration.ballbar_fits.problem import position_expr
from calibration.campaigns.measurements import BallbarMeasurements
from calibration.campaigns.simulation import ballbar_pattern
from calibration.statistics.identifiability import schur_combinations
from cpm_model.core.exceptions import InputError
from cpm_model.core.validation import (
    frozen_rows,
    frozen_vector,
    noise_level_um,
    positive_int,
    read_only,
)
from cpm_model.joint_errors.compliance import compliant_chain
from cpm_model.joint_errors.model import ErrorModel
from cpm_model.kinematics import plane_model as plane
from cpm_model.kinematics.eta_slots import DQ_SLOTS, THETA_SLOTS
from cpm_model.kinematics.fit_layout import FIT_LAYOUT
from cpm_model.kinematics.geometry import FullGeometry, assemble, rotate_about
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.plane_to_reduced import reduce_plane
from cpm_model.machines.builtin import default_truth
from cpm_model.machines.machine_file import MachineSpec
from cpm_model.machines.stiffness import ChainStiffness

__all__ = [
    "DEFAULT_MAX_SIGMA_DEG",
    "RATIO_STIFFNESS_FACTORS",
    "TILT_PATTERN",
    "TRUTH_TEXT",
    "TWIST_PATTERN",
    "TwistBallbarFit",
    "TwistCombinations",
    "TwistResponse",
    "TwistTruth",
    "bearings_only",
    "calibrate_ballbar_twist",
    "error_vector",
    "extended_residual",
    "fit_ballbar_twist",
    "geometry_from_reduced",
    "paper_truth",
    "ratio_stiffness",
    "run_twist_calibration_study",
    "true_fit_vector",
    "twist_combinations",
    "twist_response",
    "twist_truth",
    "uniform_noise_sigma_um",
]

DEFAULT_MAX_SIGMA_DEG = 0.005
"""A twist combination is fitted when its σ is at most this [deg] (1/10 of 0.05°)."""

_N_X = FIT_LAYOUT.size(False)


def uniform_noise_sigma_um(half_width_um: float) -> float:
    """σ of noise uniform in ±half_width_um [µm] (e.g. a ball bar's accuracy):
    half_width / √3."""
    return float(half_width_um) / np.sqrt(3.0)


def _check_machine(machine) -> MachineSpec:
    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    return machine


def bearings_only(stiffness: ChainStiffness) -> ChainStiffness:
    """`stiffness` with the bearings only (no link, guide or actuator compliance: every
    bending DOF the bearing value), stress-free at d = 0."""
    return stiffness.with_values(
        material=None,
        section=None,
        guide_Nm_per_rad=None,
        actuator_N_per_um=None,
        bearing_factors=(),
        stress_free_mm=np.zeros(3),
    )


def _columns(model: ErrorModel, name: str) -> np.ndarray:
    cols = np.array([k for k, p in enumerate(model.parameters) if p.name == name], dtype=int)
    if cols.size == 0:
        raise InputError(f"error model {model.name!r}: no {name} parameter to fit")
    return cols


def error_vector(model: ErrorModel, **values_rad) -> np.ndarray:
    """e [m] of `model` from per-name vectors in chain order, e.g. twist=[6], tilt=[6]."""
    e = np.zeros(len(model))
    for name, vals in values_rad.items():
        cols = _columns(model, name)
        e[cols] = frozen_vector(vals, cols.size, name)
    return e


@dataclass(frozen=True)
class TwistResponse:
    """G = ∂P_base/∂τ of a campaign.

    d_mm: [n x 3] readings; g_mm_per_rad: [n x 3 x m] (τ: the fitted parameters,
    chain order); labels: [m] their ``joint.name``.
    """

    d_mm: np.ndarray
    g_mm_per_rad: np.ndarray
    labels: tuple[str, ...]

    @property
    def n_twists(self) -> int:
        """Number m of fitted parameters."""
        return int(self.g_mm_per_rad.shape[2])

    def displacement_mm(self, twist_rad) -> np.ndarray:
        """First-order platform displacement G τ [n x 3] [mm]."""
        return self.g_mm_per_rad @ frozen_vector(twist_rad, self.n_twists, "twist_rad")


def twist_response(
    geometry: FullGeometry,
    d_mm,
    model: ErrorModel,
    stiffness: ChainStiffness,
    name: str = "twist",
    stress_free_mm=None,
) -> TwistResponse:
    """G(d) of the parameters of `model` called `name`: the first-order response of the
    compliant error chain of `geometry` (`CompliantErrorChain.response`)."""
    if not isinstance(geometry, FullGeometry):
        raise InputError(f"geometry: expected a FullGeometry, got {type(geometry).__name__}")
    d = frozen_rows(d_mm, "d_mm")
    cols = _columns(model, name)
    compliant = compliant_chain(geometry, model, stiffness)
    g = np.array([r.position_mm[:, cols] for r in compliant.responses(d, stress_free_mm)])
    labels = tuple(model.labels[k] for k in cols)
    return TwistResponse(d_mm=read_only(d), g_mm_per_rad=read_only(g), labels=labels)


@dataclass(frozen=True)
class TwistTruth:
    """A simulated actual machine: full geometry reducing to `reduced`, plus errors.

    machine: the machine it is built on (link lengths, carriages, attachments,
    strokes, ball bar); geometry: home geometry (base frame = reduced-frame
    orientation here); reduced: its reduced parameters (`paper_truth`) with δq;
    ball_center_base_mm: actual fixed-ball centre in the base frame [mm];
    ball_nominal_mm: the q̄ the calibration uses, the machine's pivot [mm].
    """

    machine: MachineSpec
    geometry: FullGeometry
    reduced: ReducedParams
    ball_center_base_mm: np.ndarray
    ball_nominal_mm: np.ndarray

    def positions_mm(self, d_mm, model, e, stiffness, stress_free_mm=None) -> np.ndarray:
        """Platform points P [n x 3] of the compliant machine with errors e [mm]."""
        d = frozen_rows(d_mm, "d_mm")
        e = frozen_vector(e, len(model), "e")
        if not np.any(e):
            return plane.PlaneModel(self.geometry.plane_params()).forward(d)
        compliant = compliant_chain(self.geometry, model, stiffness)
        sols = compliant.equilibria(d, e, stress_free_mm)
        return np.array([s.platform_position_mm for s in sols])

    def bar_lengths_mm(self, d_mm, model, e, stiffness, stress_free_mm=None) -> np.ndarray:
        """Noise-free bar lengths [n] of the FULL compliant machine [mm]."""
        p = self.positions_mm(d_mm, model, e, stiffness, stress_free_mm)
        return np.linalg.norm(p - self.ball_center_base_mm, axis=1)

    def simulate(
        self,
        d_mm,
        model,
        e,
        stiffness,
        noise_um: float | None = None,
        seed: int | None = 0,
        stress_free_mm=None,
    ) -> BallbarMeasurements:
        """A campaign: true lengths plus noise uniform in ±noise_um [µm] (None: the
        machine's ``[ballbar] accuracy_um``)."""
        noise = noise_level_um(self.machine.ballbar.accuracy_um if noise_um is None else noise_um)
        d = frozen_rows(d_mm, "d_mm")
        length = self.bar_lengths_mm(d, model, e, stiffness, stress_free_mm)
        rng = np.random.default_rng(seed)
        length = length + rng.uniform(-noise, noise, length.shape) * 1e-3
        return BallbarMeasurements(d_mm=d, length_mm=length)


def paper_truth(machine: MachineSpec) -> ReducedParams:
    """The simulated truth of the twist studies: the paper's identified β′ and δq
    (`cpm_model.machines.builtin.default_truth`) on the machine's d̄0."""
    return replace(default_truth(), d0_mm=_check_machine(machine).d0_mm)


def geometry_from_reduced(params: ReducedParams, machine: MachineSpec) -> FullGeometry:
    """A full geometry whose plane model reduces exactly to `params` (β′; base axes =
    reduced axes, δq ignored).

    Revolute axes u_i2 are the reduced-frame normals, the prismatic axes are tilted
    from them by γ_i; rail points, link lengths, carriages and attachments are the
    machine's (`MachineSpec.designs`), d̄0 is params.d0_mm.
    """
    if not isinstance(params, ReducedParams):
        raise InputError(f"params: expected ReducedParams, got {type(params).__name__}")
    normals = params.normals
    designs = []
    for i, ds in enumerate(_check_machine(machine).designs()):
        u2 = normals[i]
        perp = np.cross(u2, np.eye(3)[(i + 1) % 3])
        perp /= np.linalg.norm(perp)
        u1 = rotate_about(u2, perp, float(params.gamma_rad[i]))
        designs.append(
            replace(ds, prismatic_axis=u1, revolute_axis=u2, d0_mm=float(params.d0_mm[i]))
        )
    return assemble(designs)


def twist_truth(machine: MachineSpec) -> TwistTruth:
    """`paper_truth(machine)` as a full geometry of the machine (`geometry_from_reduced`),
    the fixed ball at the machine's pivot q̄ + δq (reduced frame)."""
    truth = paper_truth(machine)
    geometry = geometry_from_reduced(truth, machine)
    plane_params = geometry.plane_params()
    _, frame = reduce_plane(plane_params)
    nominal = np.array(machine.ballbar.pivot_mm, dtype=float)
    centre = frame.to_base(nominal + np.asarray(truth.dq_mm))
    reduced, _ = reduce_plane(plane_params, centre, nominal)
    return TwistTruth(
        machine=machine,
        geometry=geometry,
        reduced=reduced,
        ball_center_base_mm=read_only(centre),
        ball_nominal_mm=read_only(nominal),
    )


def _residual_expr(x, tau, d, length, g_cols, centre, d0):
    """h [m]: the residual of `calibration.ballbar_fits.problem` plus G τ (same p)."""
    out = []
    k = tau.shape[0]
    for j in range(d.shape[1]):
        p = position_expr(x, d[:, j], d0)
        p = p + ca.mtimes(g_cols[:, k * j : k * (j + 1)], tau)
        out.append(ca.norm_2(p - (centre + FIT_LAYOUT.dq_mm(x))) - length[j])
    return ca.vertcat(*out)


_FUNCTIONS: dict[tuple[int, int], ca.Function] = {}


def _functions(m: int, k: int) -> ca.Function:
    """(x[9], τ[k], d[3 x m], l[m], G[3 x km], q̄, d̄0) → (h[m], ∂h/∂[x, τ] [m x (9+k)])."""
    if (m, k) not in _FUNCTIONS:
        x = ca.SX.sym("x", _N_X)
        tau = ca.SX.sym("tau", k)
        d = ca.SX.sym("d_mm", 3, m)
        length = ca.SX.sym("length_mm", m)
        g_cols = ca.SX.sym("g", 3, k * m)
        centre = ca.SX.sym("center_mm", 3)
        d0 = ca.SX.sym("d0_mm", 3)
        h = _residual_expr(x, tau, d, length, g_cols, centre, d0)
        _FUNCTIONS[(m, k)] = ca.Function(
            "ballbar_twist",
            [x, tau, d, length, g_cols, centre, d0],
            [h, ca.jacobian(h, ca.vertcat(x, tau))],
        )
    return _FUNCTIONS[(m, k)]


def _g_cols(response: TwistResponse) -> np.ndarray:
    return np.asarray(response.g_mm_per_rad).transpose(1, 0, 2).reshape(3, -1)


def _check_campaign(meas: BallbarMeasurements, response: TwistResponse) -> None:
    if not isinstance(meas, BallbarMeasurements):
        raise InputError(f"expected BallbarMeasurements, got {type(meas).__name__}")
    if not isinstance(response, TwistResponse):
        raise InputError(f"response: expected a TwistResponse, got {type(response).__name__}")
    if response.d_mm.shape != meas.d_mm.shape or not np.allclose(
        response.d_mm, meas.d_mm, rtol=0, atol=1e-9
    ):
        raise InputError("response: G was computed at other readings than the campaign's")


def extended_residual(
    x,
    twist_rad,
    meas: BallbarMeasurements,
    response: TwistResponse,
    center_mm,
    d0_mm,
) -> tuple[np.ndarray, np.ndarray]:
    """h [n] [mm] and ∂h/∂[x (9), τ (m)] [n x (9 + m)] of the twist-extended model;
    center_mm: nominal fixed-ball centre q̄ (reduced frame) [mm], d0_mm: d̄0 [mm]."""
    _check_campaign(meas, response)
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (_N_X,):
        raise InputError(f"x: expected the 9 fit variables, got {x.size}")
    k = response.n_twists
    fun = _functions(meas.n_poses, k)
    h, jac = fun(
        x,
        frozen_vector(twist_rad, k, "twist_rad"),
        meas.d_mm.T,
        meas.length_mm,
        _g_cols(response),
        np.ravel(center_mm),
        np.ravel(d0_mm),
    )
    return np.array(h).reshape(-1), np.array(jac)


@dataclass(frozen=True)
class TwistCombinations:
    """Eigen-decomposition of the twist information left after fitting x.

    vectors: [m x m] columns v_k (unit, τ space), strongest first;
    sigma_deg: [m] σ of c_k = v_kᵀ τ [deg] at noise σ `noise_sigma_um`.
    """

    vectors: np.ndarray
    sigma_deg: np.ndarray
    noise_sigma_um: float

    def observable(self, max_sigma_deg: float = DEFAULT_MAX_SIGMA_DEG) -> np.ndarray:
        """Boolean [m]: the combinations with σ_k ≤ max_sigma_deg."""
        return self.sigma_deg <= float(max_sigma_deg)


def twist_combinations(jacobian, noise_sigma_um: float, free_x=None) -> TwistCombinations:
    """Combinations of τ from J = ∂h/∂[x (9), τ (m)] [n x (9 + m)] (h in mm, τ in rad).

    noise_sigma_um: σ of the bar-length noise [µm] (`uniform_noise_sigma_um` of the
    instrument's accuracy); free_x: [9] bool, the x columns that are free (default
    all; an s_i held at its bound 0 is not).
    """
    jac = np.asarray(jacobian, dtype=float)
    if jac.ndim != 2 or jac.shape[1] <= _N_X:
        raise InputError(f"jacobian: expected [n x (9 + m)], got shape {jac.shape}")
    free = np.ones(_N_X, bool) if free_x is None else np.asarray(free_x, bool)
    sigma_um = float(noise_sigma_um)
    if not np.isfinite(sigma_um) or sigma_um <= 0:
        raise InputError(f"noise_sigma_um: expected a noise sigma > 0 um, got {sigma_um}")
    lam, vec = schur_combinations(jac[:, :_N_X][:, free], jac[:, _N_X:])
    sigma_deg = np.degrees(sigma_um * 1e-3 / np.sqrt(lam))
    return TwistCombinations(
        vectors=read_only(vec), sigma_deg=read_only(sigma_deg), noise_sigma_um=sigma_um
    )


@dataclass(frozen=True)
class TwistBallbarFit:
    """Result of the twist-extended ball-bar fit.

    x: [9] fit variables (as `BallbarFit.x`); params: the reduced parameters;
    twist_rad: [m] fitted τ = V_obs ĉ (observable part only, chain order);
    combinations: the decomposition used; fitted: [m] bool, which c_k were free;
    coefficient_rad / coefficient_sigma_rad: [m] ĉ_k (0 if not fitted) and σ_k;
    twist_sigma_rad: [m] σ of τ̂ (from the fitted combinations);
    residuals_mm: [n]; standard_rms_um: RMS of the 9-parameter fit [µm];
    iterations: Gauss–Newton steps.
    """

    x: np.ndarray
    params: ReducedParams
    twist_rad: np.ndarray
    combinations: TwistCombinations
    fitted: np.ndarray
    coefficient_rad: np.ndarray
    coefficient_sigma_rad: np.ndarray
    twist_sigma_rad: np.ndarray
    residuals_mm: np.ndarray
    standard_rms_um: float
    iterations: int

    @property
    def rms_um(self) -> float:
        """RMS of the residuals [µm]."""
        return float(np.sqrt(np.mean(self.residuals_mm**2)) * 1e3)

    def project(self, twist_rad) -> np.ndarray:
        """Coefficients v_kᵀ τ [m] [rad] of any τ (e.g. the truth) in this fit's basis."""
        vectors = self.combinations.vectors
        return vectors.T @ frozen_vector(twist_rad, vectors.shape[0], "twist_rad")


def fit_ballbar_twist(
    meas: BallbarMeasurements,
    response: TwistResponse,
    center_mm,
    d0_mm,
    noise_sigma_um: float,
    max_sigma_deg: float = DEFAULT_MAX_SIGMA_DEG,
    max_iter: int = 30,
) -> TwistBallbarFit:
    """Fit [x (9), the observable twist combinations] from the standard fit (GN, s_i ≥ 0).

    center_mm: nominal fixed-ball centre q̄ (reduced frame) [mm]; d0_mm: d̄0 [mm];
    noise_sigma_um: σ of the bar-length noise [µm]. The combinations are those of
    `twist_combinations` at the standard fit; the fitted ones (σ_k ≤ max_sigma_deg)
    are the coefficients of a Gauss–Newton fit of [x, c_obs] with τ = V_obs c_obs;
    the bounded steps keep s_i ≥ 0.
    """
    _check_campaign(meas, response)
    standard = fit_ballbar(meas, center_mm=center_mm, d0_mm=d0_mm)
    centre, d0 = np.ravel(center_mm).astype(float), np.ravel(d0_mm).astype(float)
    k = response.n_twists
    _, jac0 = extended_residual(standard.x, np.zeros(k), meas, response, centre, d0)
    combos = twist_combinations(jac0, noise_sigma_um, ~_at_bound(standard))
    fitted = combos.observable(max_sigma_deg)
    n_obs = int(fitted.sum())
    if meas.n_poses <= _N_X + n_obs:
        raise InputError(f"{meas.n_poses} poses for {_N_X + n_obs} parameters: too few")
    basis = combos.vectors[:, fitted]  # [m x r]
    fun = _functions(meas.n_poses, k)
    g_cols = _g_cols(response)

    def jac_fun(z, d_t, lengths, c_mm, d0v):
        z = np.asarray(z, dtype=float).reshape(-1)
        h, jac = fun(z[:_N_X], basis @ z[_N_X:], d_t, lengths, g_cols, c_mm, d0v)
        jac = np.array(jac)
        return np.array(h), np.hstack([jac[:, :_N_X], jac[:, _N_X:] @ basis])

    z0 = np.concatenate([standard.x, np.zeros(n_obs)])
    z, active, steps = gauss_newton_campaign(jac_fun, z0, meas, centre, d0, max_iter)
    h, jz = jac_fun(z, meas.d_mm.T, meas.length_mm, centre, d0)
    free = np.ones(z.size, bool)
    slots = FIT_LAYOUT.axis_slots
    free[slots] = ~active[slots]
    sigma = combos.noise_sigma_um * 1e-3
    cov = np.zeros((z.size, z.size))
    cov[np.ix_(free, free)] = sigma**2 * np.linalg.inv(jz[:, free].T @ jz[:, free])
    coef = np.zeros(k)
    coef[fitted] = z[_N_X:]
    coef_sigma = np.full(k, np.nan)
    coef_sigma[fitted] = np.sqrt(np.diag(cov)[_N_X:])
    coef_sigma[~fitted] = np.radians(combos.sigma_deg[~fitted])
    cov_tau = basis @ cov[_N_X:, _N_X:] @ basis.T
    x = z[:_N_X]
    params = FIT_LAYOUT.to_params(x, d0)
    return TwistBallbarFit(
        x=read_only(x),
        params=params,
        twist_rad=read_only(basis @ z[_N_X:]),
        combinations=combos,
        fitted=fitted.copy(),
        coefficient_rad=read_only(coef),
        coefficient_sigma_rad=read_only(coef_sigma),
        twist_sigma_rad=read_only(np.sqrt(np.clip(np.diag(cov_tau), 0, None))),
        residuals_mm=read_only(h.reshape(-1)),
        standard_rms_um=standard.rms_um,
        iterations=int(steps),
    )


def _at_bound(fit) -> np.ndarray:
    """[9] bool: the s_i held at 0 by the standard fit."""
    mask = np.zeros(_N_X, bool)
    mask[FIT_LAYOUT.axis_slots] = np.asarray(fit.gamma_at_zero, bool)
    return mask


def true_fit_vector(truth: TwistTruth) -> np.ndarray:
    """The fit vector x [9] of the truth's reduced parameters."""
    return FIT_LAYOUT.from_params(truth.reduced, fit_length_offset=False)


def calibrate_ballbar_twist(
    meas: BallbarMeasurements,
    model: ErrorModel,
    stiffness: ChainStiffness,
    machine: MachineSpec,
    passes: int = 2,
    max_sigma_deg: float = DEFAULT_MAX_SIGMA_DEG,
    name: str = "twist",
) -> tuple[TwistBallbarFit, TwistResponse]:
    """The whole campaign of `machine` (q̄ its ``[ballbar] pivot_mm``, noise its
    ``accuracy_um``, d̄0 and the link geometry its own): G of the parameters of `model`
    called `name` at the geometry of the standard fit, extended fit, and (passes = 2)
    G again at the geometry of the extended fit and a refit.

    Returns the last fit and the G it used.
    """
    passes = positive_int(passes, "passes")
    machine = _check_machine(machine)
    centre = np.array(machine.ballbar.pivot_mm, dtype=float)
    d0 = np.array(machine.d0_mm, dtype=float)
    sigma_um = uniform_noise_sigma_um(machine.ballbar.accuracy_um)
    params = fit_ballbar(meas, center_mm=centre, d0_mm=d0).params
    fit = response = None
    for _ in range(passes):
        geometry = geometry_from_reduced(params, machine)
        response = twist_response(geometry, meas.d_mm, model, stiffness, name)
        fit = fit_ballbar_twist(meas, response, centre, d0, sigma_um, max_sigma_deg)
        params = fit.params
    return fit, response


TWIST_PATTERN = (0.6, -1.0, 0.8, 0.4, -0.6, 1.0)
"""True twists of the study, as fractions of the largest twist (chain order: limb1_M,
limb1_B, limb2_M, ...)."""

TILT_PATTERN = (-0.4, 0.8, 1.0, -0.6, 0.2, -1.0)
"""In-plane tilts of the mis-specified case (fractions of `_TILT_DEG`, chain order)."""

_TILT_DEG = 0.01

TRUTH_TEXT = (
    "the paper's identified beta' and dq on the machine's d0, as a full chain with the "
    "machine's rail points, link lengths, carriages and attachments (base axes = reduced "
    "axes); fixed ball at the machine's pivot + dq"
)
"""How the simulated truth is made (stated in twist.json and the report)."""

RATIO_STIFFNESS_FACTORS = {"A": 4.0, "M": 1.0, "B": 1.0}
"""Stiffness-ratio case of the study: the carriage joints A 4× stiffer than M and B."""


def ratio_stiffness(stiffness: ChainStiffness) -> ChainStiffness:
    """The bearings-only stiffness of `stiffness` with the bearing factors
    `RATIO_STIFFNESS_FACTORS` (joint letter → factor)."""
    factors = tuple((f"limb*_{j}", f) for j, f in RATIO_STIFFNESS_FACTORS.items() if f != 1.0)
    return bearings_only(stiffness).with_values(bearing_factors=factors)


def _deg(a) -> list:
    return np.degrees(np.asarray(a, dtype=float)).tolist()


@dataclass(frozen=True)
class _Case:
    """One simulated campaign: the truth's errors, stiffness and stress-free pose, and
    the fit's stiffness."""

    e_true: np.ndarray
    truth_stiffness: ChainStiffness
    fit_stiffness: ChainStiffness
    truth_stress_free_mm: np.ndarray | None = None


def _campaign(truth: TwistTruth, model, n_poses, tau, case: _Case, seed) -> dict:
    start = time.perf_counter()
    machine = truth.machine
    d = ballbar_pattern(machine, n=n_poses).d_mm
    meas = truth.simulate(
        d,
        model,
        case.e_true,
        case.truth_stiffness,
        seed=seed,
        stress_free_mm=case.truth_stress_free_mm,
    )
    fit, response = calibrate_ballbar_twist(meas, model, case.fit_stiffness, machine)
    exact = BallbarMeasurements(
        d,
        truth.bar_lengths_mm(
            d, model, case.e_true, case.truth_stiffness, case.truth_stress_free_mm
        ),
    )
    h_lin, _ = extended_residual(
        true_fit_vector(truth), tau, exact, response, truth.ball_nominal_mm, machine.d0_mm
    )
    true_c = fit.project(tau)
    z_c = (fit.coefficient_rad - true_c) / fit.coefficient_sigma_rad
    z_t = (fit.twist_rad - tau) / fit.twist_sigma_rad
    dx = fit.x - true_fit_vector(truth)
    return {
        "poses": int(n_poses),
        "seed": seed,
        "readings_min_mm": d.min(axis=0).tolist(),
        "readings_max_mm": d.max(axis=0).tolist(),
        "standard_rms_um": fit.standard_rms_um,
        "extended_rms_um": fit.rms_um,
        # the extended model's error at the true parameters on noiseless data:
        # linearisation, plus any mismatch between the truth and the fitted model
        "model_error_at_truth_max_um": float(np.abs(h_lin).max() * 1e3),
        "fitted_combinations": int(fit.fitted.sum()),
        "combination_sigma_deg": fit.combinations.sigma_deg.tolist(),
        "combination_true_deg": _deg(true_c),
        "combination_fitted_deg": _deg(fit.coefficient_rad),
        "combination_vectors": fit.combinations.vectors.T.tolist(),
        "twist_true_deg": _deg(tau),
        "twist_fitted_deg": _deg(fit.twist_rad),
        "twist_sigma_deg": _deg(fit.twist_sigma_rad),
        "max_abs_z_combinations": float(np.nanmax(np.abs(z_c[fit.fitted]))),
        "max_abs_z_twists": float(np.max(np.abs(z_t))),
        # fit − truth of the kinematic parameters (the truth's rigid reduced parameters)
        "kinematic_error_max_abs": {
            "theta_deg": float(np.degrees(np.abs(dx[list(THETA_SLOTS)]).max())),
            "dq_um": float(np.abs(dx[list(DQ_SLOTS)]).max() * 1e3),
        },
        "elapsed_s": round(time.perf_counter() - start, 2),
    }


def run_twist_calibration_study(
    machine: MachineSpec,
    max_twist_deg: float,
    model: ErrorModel,
    stiffness: ChainStiffness,
    pose_counts: tuple[int, ...] | None = None,
    seed: int = 1,
) -> dict:
    """The `calibration_with_twist` section of twist.json (JSON-ready dict).

    Truth: `twist_truth(machine)` with the twists of `model` = TWIST_PATTERN ×
    max_twist_deg (tilts 0), nonlinear compliant equilibrium with the bearings-only
    stiffness of `stiffness`, stress-free at d = 0, noise of the machine's ball bar;
    one campaign of the machine's ball-bar pattern per pose count (None: its
    ``[ballbar] poses`` and three times as many), fitted by `calibrate_ballbar_twist`
    with the same stiffness. Also: G at the
    nominal vs the truth geometry, the remainder of the first-order model, G under a
    uniform stiffness scale (×10), under the bearing ratio RATIO_STIFFNESS_FACTORS and
    with the declared links' beam stiffness; mis-specified campaigns (first pose count):
    truth with that ratio, truth with link compliance, truth stress-free at the
    box centre, truth with in-plane tilts (TILT_PATTERN × 0.01°), each fitted with the
    bearings-only, corner-stress-free, twist-only model.
    """
    start = time.perf_counter()
    machine = _check_machine(machine)
    poses = machine.ballbar.poses
    pose_counts = (poses, 3 * poses) if pose_counts is None else tuple(pose_counts)
    bearings = bearings_only(stiffness)
    links = stiffness.with_values(stress_free_mm=np.zeros(3))
    tau = np.radians(float(max_twist_deg) * np.array(TWIST_PATTERN))
    e_true = error_vector(model, twist=tau)
    truth = twist_truth(machine)
    d32 = ballbar_pattern(machine).d_mm
    g_truth = twist_response(truth.geometry, d32, model, bearings)
    g_nominal = twist_response(machine.geometry(), d32, model, bearings)
    scaled = bearings.with_values(bearing_Nm_per_rad=10.0 * bearings.bearing_Nm_per_rad)
    g_scaled = twist_response(truth.geometry, d32, model, scaled)
    g_links = twist_response(truth.geometry, d32, model, links)
    ratio = ratio_stiffness(stiffness)
    g_ratio = twist_response(truth.geometry, d32, model, ratio)
    p_true = truth.positions_mm(d32, model, e_true, bearings)
    p0 = plane.PlaneModel(truth.geometry.plane_params()).forward(d32)
    exact = BallbarMeasurements(d32, np.linalg.norm(p_true - truth.ball_center_base_mm, axis=1))
    x_true = true_fit_vector(truth)

    def lin_err_um(response):
        h, _ = extended_residual(x_true, tau, exact, response, truth.ball_nominal_mm, machine.d0_mm)
        return float(np.abs(h).max() * 1e3)

    base = np.linalg.norm(g_truth.displacement_mm(tau), axis=1)
    plain = _Case(e_true, bearings, bearings)
    campaigns = [_campaign(truth, model, n, tau, plain, seed) for n in pose_counts]
    centre = np.asarray(machine.strokes_mm, dtype=float) / 2.0
    tilt = error_vector(model, twist=tau, tilt=np.radians(_TILT_DEG * np.array(TILT_PATTERN)))
    misspecified = {
        "ratio_truth_uniform_fit": _Case(e_true, ratio, bearings),
        "links_truth_bearings_fit": _Case(e_true, links, bearings),
        "stress_free_centre_truth_corner_fit": _Case(e_true, bearings, bearings, centre),
        "tilt_in_truth_twist_fit": _Case(tilt, bearings, bearings),
    }
    cases = {
        label: _campaign(truth, model, pose_counts[0], tau, case, seed)
        for label, case in misspecified.items()
    }
    ratio_case = cases.pop("ratio_truth_uniform_fit")
    return {
        "method": (
            "p = p_reduced(d; x) + G(d) tau, G the first-order response of the compliant "
            "error chain (error_compliance) at the geometry of the standard fit, then of "
            "the extended fit (2 passes); Gauss-Newton on [x (9), observable twist "
            "combinations] with s_i >= 0, from the standard fit"
        ),
        "truth": TRUTH_TEXT,
        "twist_true_deg": _deg(tau),
        "twist_labels": list(g_truth.labels),
        "noise_um": machine.ballbar.accuracy_um,
        "noise_sigma_um": uniform_noise_sigma_um(machine.ballbar.accuracy_um),
        "max_sigma_deg_fitted": DEFAULT_MAX_SIGMA_DEG,
        "linearisation_error_max_um": {
            "truth_geometry": lin_err_um(g_truth),
            "nominal_geometry": lin_err_um(g_nominal),
            # the remainder p(τ) − p(0) − G τ of the nonlinear compliant equilibrium
            "second_order_term": float(
                np.abs(p_true - p0 - g_truth.displacement_mm(tau)).max() * 1e3
            ),
            "twist_displacement_max_um": float(base.max() * 1e3),
        },
        "stiffness": {
            "uniform_scale_x10_max_change_um": float(
                np.abs(g_scaled.displacement_mm(tau) - g_truth.displacement_mm(tau)).max() * 1e3
            ),
            "ratio_factors": dict(RATIO_STIFFNESS_FACTORS),
            "ratio_displacement_change_max_um": float(
                np.abs(g_ratio.displacement_mm(tau) - g_truth.displacement_mm(tau)).max() * 1e3
            ),
            "ratio_truth_uniform_fit": ratio_case,
            "links": links.summary(truth.geometry).get("links"),
            "links_displacement_change_max_um": float(
                np.abs(g_links.displacement_mm(tau) - g_truth.displacement_mm(tau)).max() * 1e3
            ),
            "links_truth_bearings_fit": cases["links_truth_bearings_fit"],
        },
        "misspecified": {
            "tilt_true_deg": _deg(np.radians(_TILT_DEG * np.array(TILT_PATTERN))),
            **cases,
        },
        "campaigns": campaigns,
        "elapsed_s": round(time.perf_counter() - start, 2),
    }
