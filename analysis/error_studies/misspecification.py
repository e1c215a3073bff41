"""Ball-bar calibration with a compliant per-joint error model, and its robustness.

Truth (`CompliantTruth`): a machine's plane-model truth as a full geometry
(`analysis.error_studies.parallelism_fit.twist_truth(machine)`: the paper's β′ and δq on the
machine's d̄0, with its link lengths, carriages and attachments, the fixed ball at its
pivot) plus an error vector e of an error model, solved as the compliant equilibrium of
`cpm_model.joint_errors.compliance` with a stiffness and a stress-free pose; bar lengths
‖P_base − c_base‖, optionally with noise uniform in ± the machine's ball-bar accuracy.

Extended fit (`fit_extended`): to first order in e,

    p(d; x, e) = p_reduced(d; x) + G(d) e,   h_j = ‖p(d_j) − (q̄ + δq)‖ − l_j

with x = [s1, s2, θz, s3, θx, θy, δq] (`calibration.ballbar_fits.problem`, FIT_LAYOUT) and
G = ∂P/∂e of the fit's assumed compliant model (`CompliantErrorChain.responses`) at
the geometry of the standard fit. Only the combinations of e that the bars see after
x has absorbed what it can are fitted: eigenvectors v_k of the Schur complement
J_eᵀ (I − P_x) J_e, angles scaled by `ROTATION_SCALE_MM` (so c_k is in mm), kept when
σ_k ≤ `MAX_SIGMA_MM`. Gauss–Newton (`calibration.gauss_newton_campaign`) on [x, c];
optional further passes replace G e by the nonlinear displacement at the fitted ê.

Robustness (`run_misspecification`): the same truth fitted by the model that made it
and by mis-specified ones (stress-free pose, joint-to-link stiffness ratio, in-plane
tilt present in the truth and absent from the fit); for every fitted parameter the
bias (noise-free fit − truth) in units of its σ (noise σ = accuracy/√3), and the
residual RMS [µm] with and without noise. The truth's platform tilt (rotation about
base x and y) over the stroke box is what an inclinometer would see: the bars do not.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.validation import float_triple

if TYPE_CHECKING:
    from analysis.error_studies.parallelism_fit import TwistTruth
    from calibration.ballbar_fits.fit import BallbarFit
    from calibration.campaigns.measurements import BallbarMeasurements
    from cpm_model.joint_errors.compliance import CompliantErrorChain, CompliantSolution
    from cpm_model.joint_errors.model import ErrorModel, ErrorParameter
    from cpm_model.kinematics.geometry import FullGeometry
    from cpm_model.machines.machine_file import MachineSpec
    from cpm_model.machines.stiffness import ChainStiffness

__all__ = [
    "CompliantTruth",
    "ExtendedFit",
    "FitAssumptions",
    "MAX_SIGMA_MM",
    "TRUTH_PATTERN",
    "TRUTH_SIZE_DEG",
    "fit_extended",
    "misspecification_markdown",
    "pattern_vector",
    "run_misspecification",
    "with_tilt",
    "without_tilt",
]

MAX_SIGMA_MM = 0.01 * np.pi / 180 * 400.0
"""A combination is fitted when its σ is at most this [mm-equivalent]: the truth's
size, 0.01° at ROTATION_SCALE_MM (69.8 µm); weaker ones are held at 0 and what of the
truth lies along them biases the fit."""

TRUTH_PATTERN = (0.6, -1.0, 0.8, 0.4, -0.6, 1.0)
"""Fractions of the truth's size, repeated over the error parameters in order."""

TRUTH_SIZE_DEG = 0.01
"""Largest truth angle [deg]; offsets get the same number in mm."""


def pattern_vector(model: ErrorModel, size_deg: float = TRUTH_SIZE_DEG) -> np.ndarray:
    """[m] the truth's error vector: TRUTH_PATTERN × size (rad for angles, mm)."""
    frac = np.resize(np.array(TRUTH_PATTERN), len(model))
    unit = np.array([np.radians(size_deg) if p.is_angle else size_deg for p in model.parameters])
    return frac * unit


def _model_with(model: ErrorModel, keep: Callable[[ErrorParameter], bool], name: str) -> ErrorModel:
    from cpm_model.joint_errors.model import ErrorModel

    return ErrorModel(name=name, parameters=tuple(p for p in model.parameters if keep(p)))


def without_tilt(model: ErrorModel) -> ErrorModel | None:
    """The model less its ``tilt`` parameters (None when nothing would be left)."""
    params = [p for p in model.parameters if p.name != "tilt"]
    if not params or len(params) == len(model):
        return None
    return _model_with(model, lambda p: p.name != "tilt", f"{model.name} without tilt")


def with_tilt(model: ErrorModel) -> ErrorModel | None:
    """The model plus the ``tilt`` of every revolute joint that has a ``twist``
    (None when it has them all already)."""
    from cpm_model.joint_errors.model import (
        JOINT_NAMES,
        PARAMETER_GROUPS,
        ErrorModel,
        ErrorParameter,
    )

    have = set(model.parameters)
    extra = {ErrorParameter(p.joint, "tilt") for p in model.parameters if p.name == "twist"}
    if extra <= have:
        return None
    wanted = have | extra
    ordered = []
    for joint in JOINT_NAMES:
        for names in (
            *PARAMETER_GROUPS["revolute"].values(),  # type: ignore[attr-defined]  # dicts
            *PARAMETER_GROUPS["prismatic"].values(),  # type: ignore[attr-defined]
        ):
            ordered += [
                ErrorParameter(joint, n) for n in names if ErrorParameter(joint, n) in wanted
            ]
        for n in ("rot_x", "rot_y", "rot_z", "pos_x", "pos_y", "pos_z"):
            if ErrorParameter(joint, n) in wanted:
                ordered.append(ErrorParameter(joint, n))
    return ErrorModel(name=f"{model.name} with tilt", parameters=tuple(ordered))


@dataclass(frozen=True)
class FitAssumptions:
    """What a fit (or the truth) assumes: error model, stiffness, stress-free readings."""

    label: str
    model: ErrorModel
    stiffness: ChainStiffness
    stress_free_mm: tuple[float, float, float]


@dataclass(frozen=True)
class CompliantTruth:
    """A simulated machine: `base` (a `parallelism_calibration.TwistTruth`, e.g.
    `twist_truth(machine)`: the plane-model truth as a full geometry and the ball
    centre), plus errors e [m] of `assumptions.model`, compliant
    (`cpm_model.joint_errors.compliance`)."""

    assumptions: FitAssumptions
    e: np.ndarray
    base: TwistTruth

    def solutions(self, d_rows_mm: ArrayLike) -> list[CompliantSolution]:
        """Compliant equilibria at the rows of d_rows_mm [n x 3]."""
        from cpm_model.joint_errors.compliance import compliant_chain

        a = self.assumptions
        return compliant_chain(self.base.geometry, a.model, a.stiffness).equilibria(
            d_rows_mm, self.e, a.stress_free_mm
        )

    def lengths_mm(self, d_rows_mm: ArrayLike) -> np.ndarray:
        """Noise-free bar lengths [n] [mm]."""
        p = np.array([s.platform_position_mm for s in self.solutions(d_rows_mm)])
        return np.linalg.norm(p - self.base.ball_center_base_mm, axis=1)


@dataclass(frozen=True)
class ExtendedFit:
    """Result of `fit_extended`: x [9] (FIT_LAYOUT), x_sigma [9] (nan for an s_i held
    at 0); basis [m x r] (scaled error space) of the fitted combinations, c [r] and
    c_sigma [r] [mm-equivalent]; combination_sigma_mm [m] of all; residuals_mm [n];
    standard: the plane-model fit it started from."""

    x: np.ndarray
    x_sigma: np.ndarray
    basis: np.ndarray
    c: np.ndarray
    c_sigma: np.ndarray
    combination_sigma_mm: np.ndarray
    residuals_mm: np.ndarray
    standard: BallbarFit

    @property
    def rms_um(self) -> float:
        """RMS of the residuals [µm]."""
        return float(np.sqrt(np.mean(self.residuals_mm**2)) * 1e3)


def _scale(model: ErrorModel) -> np.ndarray:
    from cpm_model.joint_errors.chain import ROTATION_SCALE_MM

    return np.array([ROTATION_SCALE_MM if p.is_angle else 1.0 for p in model.parameters])


_FUNCTIONS: dict[tuple[int, int], Any] = {}


def _function(n: int, r: int) -> Any:
    """(x [9], c [r], d [3 x n], l [n], GB [3 x r n], offset [3 x n], q̄, d̄0) →
    (h [n], ∂h/∂[x, c])."""
    import casadi as ca

    from calibration.ballbar_fits.problem import position_expr
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT

    key = (n, r)
    if key not in _FUNCTIONS:
        x = ca.SX.sym("x", FIT_LAYOUT.size(False))
        c = ca.SX.sym("c", r)
        d = ca.SX.sym("d_mm", 3, n)
        length = ca.SX.sym("length_mm", n)
        gb = ca.SX.sym("gb", 3, r * n)
        offset = ca.SX.sym("offset_mm", 3, n)
        centre, d0 = ca.SX.sym("center_mm", 3), ca.SX.sym("d0_mm", 3)
        h_rows = []
        for j in range(n):
            p = position_expr(x, d[:, j], d0) + ca.mtimes(gb[:, r * j : r * (j + 1)], c)
            p = p + offset[:, j]
            h_rows.append(ca.norm_2(p - (centre + FIT_LAYOUT.dq_mm(x))) - length[j])
        h = ca.vertcat(*h_rows)
        z = ca.vertcat(x, c)
        _FUNCTIONS[key] = ca.Function(
            "ballbar_extended",
            [x, c, d, length, gb, offset, centre, d0],
            [h, ca.jacobian(h, z)],
        )
    return _FUNCTIONS[key]


def _compliant(assumptions: FitAssumptions, geometry: FullGeometry) -> CompliantErrorChain:
    from cpm_model.joint_errors.compliance import compliant_chain

    return compliant_chain(geometry, assumptions.model, assumptions.stiffness)


def fit_extended(
    meas: BallbarMeasurements,
    assumptions: FitAssumptions,
    noise_sigma_um: float,
    center_mm: ArrayLike,
    d0_mm: ArrayLike,
    machine: MachineSpec,
    errors: bool = True,
    passes: int = 1,
) -> ExtendedFit:
    """The extended fit of a campaign `meas` under `assumptions` (module docstring);
    center_mm: nominal fixed-ball centre q̄ (reduced frame) [mm]; d0_mm: d̄0 [mm];
    machine: the `MachineSpec` whose link lengths, carriages and attachments make the
    fit's full geometry (`geometry_from_reduced`); errors=False fits x alone (the
    plane model, same σ and layout). Each pass after
    the first replaces G e by the nonlinear compliant displacement at the fitted ê
    plus G (e − ê) (same G, same combinations), removing the linearisation error."""
    from analysis.error_studies.parallelism_fit import geometry_from_reduced
    from calibration import gauss_newton_campaign
    from calibration.ballbar_fits.fit import fit_ballbar
    from calibration.statistics.identifiability import schur_combinations
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT

    n_x = FIT_LAYOUT.size(False)
    centre, d0 = np.ravel(center_mm).astype(float), np.ravel(d0_mm).astype(float)
    standard = fit_ballbar(meas, center_mm=centre, d0_mm=d0)
    compliant = _compliant(assumptions, geometry_from_reduced(standard.params, machine))
    scale = _scale(assumptions.model)
    rs = compliant.responses(meas.d_mm, assumptions.stress_free_mm)
    g = np.array([r.position_mm for r in rs]) / scale  # [n x 3 x m], mm per scaled unit
    m = g.shape[2]
    fun_all = _function(meas.n_poses, m)
    gcols = g.transpose(1, 0, 2).reshape(3, -1)
    offset = np.zeros((3, meas.n_poses))
    _, jac = fun_all(
        standard.x, np.zeros(m), meas.d_mm.T, meas.length_mm, gcols, offset, centre, d0
    )
    jac = np.array(jac)
    free_x = np.ones(n_x, bool)
    free_x[FIT_LAYOUT.axis_slots] = ~np.asarray(standard.gamma_at_zero, bool)
    lam, vec = schur_combinations(jac[:, :n_x][:, free_x], jac[:, n_x:])
    sigma = noise_sigma_um * 1e-3
    combo_sigma = sigma / np.sqrt(lam)
    keep = (combo_sigma <= MAX_SIGMA_MM) & bool(errors)
    basis = vec[:, keep]
    r = basis.shape[1]
    gb = np.einsum("nim,mr->nir", g, basis).transpose(1, 0, 2).reshape(3, -1)
    fun = _function(meas.n_poses, r)

    def jac_fun(
        z: np.ndarray, d_t: np.ndarray, lengths: np.ndarray, c_mm: np.ndarray, d0v: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        z = np.asarray(z, dtype=float).reshape(-1)
        h, jz = fun(z[:n_x], z[n_x:], d_t, lengths, gb, offset, c_mm, d0v)
        return np.array(h), np.array(jz)

    z = np.concatenate([standard.x, np.zeros(r)])
    for k in range(max(1, int(passes)) if r else 1):
        if k > 0:
            c_hat = z[n_x:]
            e_hat = basis @ c_hat / scale
            sols = compliant.equilibria(meas.d_mm, e_hat, assumptions.stress_free_mm)
            disp = np.array([s.displacement_mm for s in sols])
            linear = np.einsum(
                "nir,r->ni", gb.reshape(3, meas.n_poses, r).transpose(1, 0, 2), c_hat
            )
            offset = (disp - linear).T
        z, active, _ = gauss_newton_campaign(jac_fun, z, meas, centre, d0)
    h, jz = jac_fun(z, meas.d_mm.T, meas.length_mm, centre, d0)
    free = np.ones(z.size, bool)
    slots = FIT_LAYOUT.axis_slots
    free[slots] = ~active[slots]
    cov = np.full((z.size, z.size), np.nan)
    cov[np.ix_(free, free)] = sigma**2 * np.linalg.inv(jz[:, free].T @ jz[:, free])
    sd = np.sqrt(np.diag(cov))
    return ExtendedFit(
        x=z[:n_x],
        x_sigma=sd[:n_x],
        basis=basis,
        c=z[n_x:],
        c_sigma=sd[n_x:],
        combination_sigma_mm=combo_sigma,
        residuals_mm=np.asarray(h).ravel(),
        standard=standard,
    )


def _true_combinations(fit: ExtendedFit, truth: CompliantTruth, model: ErrorModel) -> np.ndarray:
    """Bᵀ (scaled truth e restricted to the fit model's parameters) [r]."""
    labels = truth.assumptions.model.labels
    e = np.array([truth.e[labels.index(lb)] if lb in labels else 0.0 for lb in model.labels])
    return fit.basis.T @ (e * _scale(model))


@dataclass(frozen=True)
class _Campaign:
    """A compliant truth and its ball-bar campaign, noise-free and with the noise."""

    truth: CompliantTruth
    exact: BallbarMeasurements
    noisy: BallbarMeasurements


def _campaign(
    truth: CompliantTruth, d: np.ndarray, rng: np.random.Generator, accuracy_um: float
) -> _Campaign:
    """The lengths of `truth` at readings d [n x 3] [mm], exact and with uniform
    ±accuracy_um [µm] noise drawn from rng."""
    from calibration.campaigns.measurements import BallbarMeasurements

    exact = BallbarMeasurements(d, truth.lengths_mm(d))
    noise_mm = rng.uniform(-accuracy_um, accuracy_um, len(d)) * 1e-3
    return _Campaign(truth, exact, BallbarMeasurements(d, exact.length_mm + noise_mm))


@dataclass(frozen=True)
class _FitContext:
    """What every case's fits share: the true reduced parameters x_true (fit units), the
    noise σ [µm], the nominal pivot centre and offsets d0 [mm], the machine."""

    x_true: np.ndarray
    sigma_um: float
    centre: np.ndarray
    d0: np.ndarray
    machine: MachineSpec


def _case(
    label: str,
    campaign: _Campaign,
    assumptions: FitAssumptions,
    context: _FitContext,
    errors: bool = True,
) -> dict[str, Any]:
    """One row of the study: `campaign` fitted under `assumptions` (errors=False: the
    plane model only), noise-free and noisy."""
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT

    truth, x_true = campaign.truth, context.x_true
    fit_options = (context.sigma_um, context.centre, context.d0, context.machine, errors)
    clean = fit_extended(campaign.exact, assumptions, *fit_options)
    noisy = fit_extended(campaign.noisy, assumptions, *fit_options)
    names = FIT_LAYOUT.names(False)
    bias = (clean.x - x_true) / clean.x_sigma
    c_true = _true_combinations(clean, truth, assumptions.model)
    c_bias = (clean.c - c_true) / clean.c_sigma
    return {
        "case": label,
        "fit_model": assumptions.model.name if errors else "plane model only",
        "fit_stress_free_mm": [float(v) for v in assumptions.stress_free_mm],
        "fit_stiffness": assumptions.label,
        "fitted_combinations": int(clean.basis.shape[1]),
        "standard_rms_um": float(clean.standard.rms_um),
        "rms_um": clean.rms_um,
        "noisy_rms_um": noisy.rms_um,
        "bias_sigma": {
            n: (None if np.isnan(b) else float(b)) for n, b in zip(names, bias, strict=True)
        },
        "combination_bias_sigma": [float(b) for b in c_bias],
        "max_abs_bias_sigma": float(np.nanmax(np.abs(np.concatenate([bias, c_bias])))),
        "x_fitted": [float(v) for v in clean.x],
        "x_sigma": [None if np.isnan(v) else float(v) for v in clean.x_sigma],
        "noisy_max_abs_z": float(
            np.nanmax(
                np.abs(
                    np.concatenate(
                        [
                            (noisy.x - x_true) / noisy.x_sigma,
                            (noisy.c - _true_combinations(noisy, truth, assumptions.model))
                            / noisy.c_sigma,
                        ]
                    )
                )
            )
        ),
    }


def _tilt_signature(
    truth: CompliantTruth, strokes_mm: Iterable[float], n_per_axis: int
) -> dict[str, Any]:
    from analysis.error_studies.compliance_study import compliance_poses

    sols = truth.solutions(compliance_poses(strokes_mm, n_per_axis))
    rot = np.array([s.platform_rotation_rad for s in sols]) * 1e6
    return {
        "poses": len(sols),
        "tilt_x_range_urad": float(np.ptp(rot[:, 0])),
        "tilt_y_range_urad": float(np.ptp(rot[:, 1])),
        "max_tilt_urad": float(np.linalg.norm(rot[:, :2], axis=1).max()),
        "rotation_z_range_urad": float(np.ptp(rot[:, 2])),
    }


def run_misspecification(
    machine: MachineSpec,
    model: ErrorModel,
    stiffness: ChainStiffness,
    stress_free_mm: Sequence[float] | None = None,
    n_poses: int | None = None,
    seed: int = 1,
    grid: int = 3,
) -> dict[str, Any]:
    """The mis-specification section (module docstring) as a JSON-ready dict, for the
    truth `twist_truth(machine)` with `model`'s errors at `pattern_vector`: a campaign
    of the machine's ball-bar pattern (n_poses, None: its ``[ballbar] poses``) with
    noise of its ``[ballbar] accuracy_um``; the stress-free alternative is the centre
    of its stroke box."""
    from analysis.error_studies.compliance_study import REFERENCE_LINKS
    from analysis.error_studies.parallelism_fit import TRUTH_TEXT, twist_truth
    from calibration.campaigns.simulation import ballbar_pattern
    from cpm_model.core.exceptions import InputError
    from cpm_model.kinematics.fit_layout import FIT_LAYOUT
    from cpm_model.machines.machine_file import MachineSpec
    from cpm_model.machines.stiffness import parse_stiffness

    if not isinstance(machine, MachineSpec):
        raise InputError(f"machine: expected a MachineSpec, got {type(machine).__name__}")
    accuracy = machine.ballbar.accuracy_um
    sigma_um = accuracy / np.sqrt(3.0)
    sf = float_triple(stiffness.stress_free_mm if stress_free_mm is None else stress_free_mm)
    centre_sf = float_triple(float(v) / 2.0 for v in machine.strokes_mm)
    other_sf = (0.0, 0.0, 0.0) if np.allclose(sf, centre_sf) else centre_sf
    declared = FitAssumptions("declared", model, stiffness, sf)
    base = twist_truth(machine)
    truth = CompliantTruth(declared, pattern_vector(model), base)
    x_true = FIT_LAYOUT.from_params(base.reduced, fit_length_offset=False)
    try:
        d = ballbar_pattern(machine, n=n_poses).d_mm
    except InputError as exc:
        raise InputError(
            f"{machine.source}: [ballbar] pivot_mm, lengths_mm: the mis-specification "
            f"campaign must stay inside the strokes_mm: {exc}"
        ) from None
    rng = np.random.default_rng(seed)
    main = _campaign(truth, d, rng, accuracy)
    context = _FitContext(
        x_true, sigma_um, np.array(base.ball_nominal_mm), np.array(machine.d0_mm), machine
    )

    if stiffness.material is None:
        table = {
            "bearing_Nm_per_rad": stiffness.bearing_Nm_per_rad,
            "bearing_source": stiffness.bearing_source,
            "links": REFERENCE_LINKS,
        }
        ratio = parse_stiffness(table, "reference links", machine)
        ratio_label = "reference links 40 mm square aluminium (assumed)"
    else:
        ratio = stiffness.with_values(bearing_Nm_per_rad=10.0 * stiffness.bearing_Nm_per_rad)
        ratio_label = "bearing x 10 vs links"
    cases = [
        _case("plane model only", main, declared, context, errors=False),
        _case("as the truth", main, declared, context),
        _case(
            "wrong stress-free pose",
            main,
            FitAssumptions("declared", model, stiffness, other_sf),
            context,
        ),
        _case(
            "wrong stiffness ratio",
            main,
            FitAssumptions(ratio_label, model, ratio, sf),
            context,
        ),
    ]
    tilted = with_tilt(model)
    signatures = {"truth": _tilt_signature(truth, machine.strokes_mm, grid)}
    if tilted is not None:
        e_t = pattern_vector(tilted)
        t_truth = CompliantTruth(FitAssumptions("declared", tilted, stiffness, sf), e_t, base)
        tilt_campaign = _campaign(t_truth, d, rng, accuracy)
        t_fit = FitAssumptions("declared", tilted, stiffness, sf)
        cases.append(_case("tilt in the truth and the fit", tilt_campaign, t_fit, context))
        cases.append(
            _case("tilt in the truth, absent from the fit", tilt_campaign, declared, context)
        )
        signatures["truth_with_tilt"] = _tilt_signature(t_truth, machine.strokes_mm, grid)
    else:
        less = without_tilt(model)
        if less is not None:
            cases.append(
                _case(
                    "tilt in the truth, absent from the fit",
                    main,
                    FitAssumptions("declared", less, stiffness, sf),
                    context,
                )
            )
    return {
        "truth": {
            "machine": {**machine.record(), "strokes_mm": list(machine.strokes_mm)},
            "geometry": f"machine {machine.name!r}: {TRUTH_TEXT}",
            "error_model": model.name,
            "errors": {
                p.label: float(np.degrees(v) if p.is_angle else v)
                for p, v in zip(model.parameters, truth.e, strict=True)
            },
            "errors_unit": "deg (angles), mm (offsets)",
            "stress_free_mm": list(sf),
            "stiffness": stiffness.summary(base.geometry),
        },
        "poses": int(len(d)),
        "readings_min_mm": d.min(axis=0).tolist(),
        "readings_max_mm": d.max(axis=0).tolist(),
        "noise_um": accuracy,
        "noise_sigma_um": sigma_um,
        "max_sigma_mm": MAX_SIGMA_MM,
        "parameters": list(FIT_LAYOUT.names(False)),
        "cases": cases,
        "platform_tilt": signatures,
    }


def _bias_sentences(section: dict) -> list[str]:
    """Where each case's largest bias sits: a kinematic parameter or an error combination."""
    out = [
        "Largest bias per case, in this model (nonlinear compliant fit of "
        f"`{section['truth']['error_model']}`, noise-free lengths, every parameter):"
    ]
    for c in section["cases"]:
        kin = {n: abs(b) for n, b in c["bias_sigma"].items() if b is not None}
        name = max(kin, key=lambda n: kin[n]) if kin else None
        combos = [abs(b) for b in c["combination_bias_sigma"]]
        text = f"- {c['case']}: kinematic parameters up to "
        text += f"{kin[name]:.3g} σ ({name})" if name is not None else "– (none fitted)"
        text += f", error combinations up to {max(combos):.3g} σ" if combos else ""
        out.append(text)
    return out


def misspecification_markdown(section: dict) -> str:
    """The report.md section of `run_misspecification`'s dict."""
    from cpm_model.core.markdown import markdown_table

    names = section["parameters"]
    lines = [
        "## Calibration with the extended model, and mis-specification",
        "",
        f"Truth: {section['truth']['geometry']} (strokes "
        + " × ".join(f"{v:g}" for v in section["truth"]["machine"]["strokes_mm"])
        + f" mm), errors of `{section['truth']['error_model']}` "
        f"(pattern, {section['truth']['errors_unit']}), compliant, stress-free at "
        f"{section['truth']['stress_free_mm']} mm. {section['poses']} ball-bar poses, noise "
        f"±{section['noise_um']:g} µm (σ {section['noise_sigma_um']:.3g} µm). Bias = "
        "(noise-free fit − truth) / σ; s_i held at 0 have no σ (–).",
        "",
    ]
    header = ["case", "fit model", "combos", "standard RMS [µm]", "RMS [µm]", "noisy RMS [µm]"]
    header += [*names, "combinations", "max \\|bias\\| [σ]"]
    rows = [
        [c["case"], c["fit_model"], str(c["fitted_combinations"])]
        + [f"{c[key]:.3g}" for key in ("standard_rms_um", "rms_um", "noisy_rms_um")]
        + ["–" if c["bias_sigma"][n] is None else f"{c['bias_sigma'][n]:+.2g}" for n in names]
        + [", ".join(f"{b:+.2g}" for b in c["combination_bias_sigma"])]
        + [f"{c['max_abs_bias_sigma']:.3g}"]
        for c in section["cases"]
    ]
    lines += markdown_table(header, rows)
    lines += [
        "",
        *_bias_sentences(section),
        "",
        "Platform tilt over the stroke box (an inclinometer's signal; bars miss it):",
        "",
    ]
    for name, s in section["platform_tilt"].items():
        lines.append(
            f"- {name}: tilt about x ranges {s['tilt_x_range_urad']:.3g} µrad, about y "
            f"{s['tilt_y_range_urad']:.3g} µrad, max |tilt| {s['max_tilt_urad']:.3g} µrad "
            f"({s['poses']} poses)"
        )
    return "\n".join(lines) + "\n"
