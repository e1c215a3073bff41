"""Does a ball-bar fit hide a weight? The residual's projection on the gravity signatures.

A kinematic-only fit of a loaded machine absorbs most of the sag into its
parameters (scale, θ, δq) and leaves a small, structured residual. A load's
signature at the campaign's poses is s_j = u_jᵀ δ_j [mm], the bar-length change its
first-order deflection δ (`cpm_model.joint_errors.compliance`, nominal chain) causes, u_j
the bar's direction at the fit; only the part S⊥ of the signatures outside the span
of the fit's Jacobian J can show in the residual r. The signatures are those of
every load a machine carries, up to their sizes: the weight of its own bodies, a
force along gravity at the platform point P, and the two moments about the axes
normal to gravity (a payload anywhere on the platform is a combination of the last
three). The test regresses r on S⊥ (rank k): F = (‖Π r‖² / k) / σ̂²,
σ̂² = (rᵀr − ‖Π r‖²)/(m − p − k), Π the projector on S⊥, and flags the fit when F's
upper tail probability is below `SIGNATURE_ALPHA` (under white noise a weightless
machine is flagged in that fraction of campaigns).

The compliance is the machine's ``[stiffness]`` when declared, otherwise every
bearing at `SIGNATURE_BEARING_NM_PER_RAD` (uniform bearings: the shapes do not depend
on that value).
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits.fit import BallbarFit
from cpm_model.kinematics.reduced_model import ReducedModel
from cpm_model.machines.machine_file import MachineSpec

__all__ = [
    "GravitySignatureTest",
    "SIGNATURE_ALPHA",
    "SIGNATURE_BEARING_NM_PER_RAD",
    "SIGNATURE_MAX_POSES",
    "gravity_signature_test",
    "signature_deflections_mm",
]

SIGNATURE_ALPHA = 0.01
"""F-test tail probability below which a fit is flagged (the false-alarm rate)."""

SIGNATURE_BEARING_NM_PER_RAD = 1.0e5
"""Bearing stiffness of the signatures' shapes when the machine declares none [N·m/rad]."""

SIGNATURE_MAX_POSES = 2000
"""A larger campaign is tested on this many evenly spaced poses (the test solves the
compliant chain at every pose it uses: ~3 ms each)."""

_RANK_TOL = 1e-9


@dataclass(frozen=True)
class GravitySignatureTest:
    """F and p_value of the test (module docstring) on `poses` poses (all, or
    `SIGNATURE_MAX_POSES` evenly spaced ones), rank k of the visible signatures,
    flagged (p_value < `SIGNATURE_ALPHA`); explained_rms_um: RMS of the residual along
    the signatures (Π r); declared: the machine's own stiffness (True) or the assumed
    one (False); assumptions: the deflections' assumptions."""

    F: float
    p_value: float
    rank: int
    poses: int
    flagged: bool
    explained_rms_um: float
    declared: bool
    assumptions: str

    def to_dict(self) -> dict:
        """JSON-ready record (units in the keys)."""
        return dataclasses.asdict(self)

    def sentence(self) -> str:
        """One line for stderr and the summary."""
        verdict = "a load the fit does not model?" if self.flagged else "no sign of one"
        return (
            f"gravity signature: F = {self.F:.3g} on {self.rank} load shapes (p = "
            f"{self.p_value:.2g}); {self.explained_rms_um:.3g} um RMS of the residual lie "
            f"along them; {verdict}"
            + (" (calibrate with --gravity, [stiffness] and [payload])" if self.flagged else "")
        )


def _rms_um(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)) * 1e3) if values.size else 0.0


def signature_deflections_mm(machine: MachineSpec, d_mm: ArrayLike) -> tuple[np.ndarray, bool, str]:
    """(deflections [n x 3 x 4] mm at readings d_mm [n x 3] of the four load shapes:
    the bodies' weight, 1 N along gravity at P, 1 N·m about the two axes normal to
    gravity (base frame); declared; assumptions)."""
    from cpm_model.machines.loads import machine_loads
    from cpm_model.weight.deflection import compliant_machine

    declared = machine.stiffness_table is not None
    spec = machine
    if not declared:
        table = {
            "bearing_Nm_per_rad": SIGNATURE_BEARING_NM_PER_RAD,
            "bearing_source": "assumed uniform bearings: the signatures' shapes only",
        }
        spec = dataclasses.replace(machine, stiffness_table=json.dumps(table, sort_keys=True))
    loads = machine_loads(spec, payload_kg=0.0)
    chain = compliant_machine(spec, loads)
    d = np.atleast_2d(np.asarray(d_mm, dtype=float))
    g = np.array(spec.gravity_m_s2) / np.linalg.norm(spec.gravity_m_s2)
    normals = np.linalg.svd(g[None, :])[2][1:]  # two unit axes normal to gravity
    pairs = chain.platform_compliance(d, with_weight=True)
    comp = [c for c, _ in pairs]
    bodies = np.array([p for _, p in pairs])
    force = np.array([c[:3, :3] @ g for c in comp])
    moments = [np.array([c[:3, 3:] @ axis for c in comp]) for axis in normals]
    stack = np.stack([bodies, force, *moments], axis=-1)
    stiffness = chain.stiffness
    assumptions = (
        f"bearings {stiffness.bearing_Nm_per_rad:g} N*m/rad ({stiffness.bearing_source}), "
        f"{'links bending' if stiffness.material is not None else 'links rigid'}; "
        f"bodies {loads.total_mass_kg:.3g} kg; gravity direction "
        f"({', '.join(f'{v:.3g}' for v in g)}), base frame; nominal chain, first order"
    )
    return stack, declared, assumptions


def gravity_signature_test(
    fit: BallbarFit,
    machine: MachineSpec,
    deflections_mm: np.ndarray | None = None,
    *,
    declared: bool | None = None,
    assumptions: str = "",
) -> GravitySignatureTest:
    """The signature test of `fit` (module docstring) on `machine`; deflections_mm
    [n x 3 x k]: the load shapes' deflections at the fit's poses (default
    `signature_deflections_mm`; pass them to test many campaigns of the same poses)."""
    from scipy.stats import f as f_dist

    meas = fit.measurements
    rows = np.arange(meas.n_poses)
    if meas.n_poses > SIGNATURE_MAX_POSES:
        rows = np.unique(np.linspace(0, meas.n_poses - 1, SIGNATURE_MAX_POSES).astype(int))
    d = meas.d_mm[rows]
    if deflections_mm is None:
        deflections_mm, declared, assumptions = signature_deflections_mm(machine, d)
    elif len(deflections_mm) == meas.n_poses:
        deflections_mm = np.asarray(deflections_mm)[rows]
    p = ReducedModel(fit.params).forward(d)
    u = p - (np.asarray(fit.center_mm) + fit.params.dq_mm)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    sig = np.einsum("nk,nkc->nc", u, np.asarray(deflections_mm, dtype=float))
    jac = np.asarray(fit.jacobian, dtype=float)[rows]
    sig_perp = sig - jac @ np.linalg.lstsq(jac, sig, rcond=None)[0]
    basis, values, _ = np.linalg.svd(sig_perp, full_matrices=False)
    rank = int(np.sum(values > _RANK_TOL * max(values.max(initial=0.0), 1e-300)))
    basis = basis[:, :rank]
    r = np.asarray(fit.residuals_mm, dtype=float)[rows]
    m, n_params = jac.shape
    dof = m - n_params - rank
    along = basis @ (basis.T @ r)
    if rank == 0 or dof < 1:
        f_value, p_value = 0.0, 1.0
    else:
        rest = max(float(r @ r) - float(along @ along), 1e-300) / dof
        f_value = float(along @ along) / rank / rest
        p_value = float(f_dist.sf(f_value, rank, dof))
    return GravitySignatureTest(
        F=f_value,
        p_value=p_value,
        rank=rank,
        poses=int(rows.size),
        flagged=bool(p_value < SIGNATURE_ALPHA),
        explained_rms_um=_rms_um(along),
        declared=bool(declared),
        assumptions=assumptions,
    )
