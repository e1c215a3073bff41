"""The characterisation of compatible modes against ground truth: a constructed
equal-twist mode (twist ∝ link length in every limb) and its analytic rotation law
ω = κ (p − p_home), from finite differences of the nonlinear assembly; a plane-model
motion (all axes of a limb turned together) and the plane model's range written out by
hand (u_iᵀ δp = δn_i − δu_iᵀ p at γ = 0)."""

from __future__ import annotations

import numpy as np
import pytest

from analysis.error_studies.compatible_mode import characterise_mode
from analysis.error_studies.rigid_study import compatibility_poses
from cpm_model.joint_errors.chain import ErrorChain
from cpm_model.joint_errors.model import parse_error_model
from cpm_model.machines.machine_file import default_machine

# every angle of every revolute axis, relative to the previous axis of its limb
_AXES = (
    'name = "axes"\naxis_reference = "previous"\n'
    '[[errors]]\njoints = "limb*_[AMB]"\nparams = ["twist", "tilt"]\n'
)
_STEP = 1e-3  # finite-difference scale of the error vectors below [-]


@pytest.fixture(scope="module")
def setting():
    machine = default_machine()
    chain = ErrorChain(machine.geometry(), parse_error_model(_AXES))
    poses = compatibility_poses(machine.strokes_mm, 2)
    starts = [chain.solve(d) for d in poses]  # error-free: LM from q = 0 reaches them
    assert max(s.residual_mm for s in starts) < 1e-9
    return machine, chain, poses, starts


def _vector(chain, values: dict) -> np.ndarray:
    labels = chain.model.labels
    return np.array([values.get(label, 0.0) for label in labels])


def _equal_twist(machine, kappa_rad_per_mm, per_limb=(1.0, 1.0, 1.0)) -> dict:
    """M and B twisted from the previous axis by κ × the design link lengths."""
    values = {}
    for i, (design, factor) in enumerate(zip(machine.designs(), per_limb, strict=True), 1):
        l1, l2 = design.link_lengths_mm
        values[f"limb{i}_M.twist"] = factor * kappa_rad_per_mm * l1
        values[f"limb{i}_B.twist"] = factor * kappa_rad_per_mm * l2
    return values


def _finite_differences(chain, poses, starts, e):
    """Central differences of the nonlinear assembly: platform shift [n x 3, mm] and
    rotation vector [n x 3, rad] per unit of e, and the largest closure residual."""
    shift, turn, worst = [], [], 0.0
    for d, start in zip(poses, starts, strict=True):
        plus = chain.solve(d, _STEP * e, start.q)
        minus = chain.solve(d, -_STEP * e, start.q)
        worst = max(worst, plus.residual_mm, minus.residual_mm)
        shift.append((plus.platform_position_mm - minus.platform_position_mm) / (2 * _STEP))
        relative = minus.platform_rotation.T @ plus.platform_rotation
        vee = 0.5 * np.array(
            [relative[2, 1] - relative[1, 2], relative[0, 2] - relative[2, 0]]
            + [relative[1, 0] - relative[0, 1]]
        )
        turn.append(vee / (2 * _STEP))
    return np.array(shift), np.array(turn), worst


def _plane_basis(machine, positions) -> np.ndarray:
    """Orthonormal basis of the plane model's first-order platform motions at γ = 0:
    per limb δn_i and two normal tilts t (u_iᵀ δp = δn_i − tᵀ p), through U⁻¹."""
    normals = machine.geometry().plane_params().normals
    inverse = np.linalg.inv(normals)
    columns = []
    for i, u in enumerate(normals):
        t1 = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
        t1 /= np.linalg.norm(t1)
        for row in (np.ones(len(positions)), -positions @ t1, -positions @ np.cross(u, t1)):
            columns.append((np.outer(row, inverse[:, i])).ravel())
    q, _ = np.linalg.qr(np.array(columns).T)
    return q


def test_equal_twist_per_length_turns_the_platform_by_its_displacement(setting):
    """Twist κ·ℓ on every link: the chain closes (to second order in the errors) and the
    platform rotation is ω = κ (p − p_home): K = −κ I, zero at home, exactly affine."""
    machine, chain, poses, starts = setting
    kappa = 1e-6  # rad/mm
    e = _vector(chain, _equal_twist(machine, kappa))
    shift, turn, closure = _finite_differences(chain, poses, starts, e)
    assert closure < 1e-9  # mm, at twists of ~0.4 mrad × 1e-3
    positions = np.array([s.platform_position_mm for s in starts])
    home = machine.geometry().home_platform_mm
    np.testing.assert_allclose(turn, kappa * (positions - home), atol=1e-6 * kappa * 400)
    found = characterise_mode(chain, e, shift, turn, positions, _plane_basis(machine, positions))
    assert found.gain_k_urad_per_mm == pytest.approx(-1.0, rel=1e-6)
    assert found.isotropic_residual < 1e-6 and found.rotation_fit_residual < 1e-6
    np.testing.assert_allclose(found.zero_rotation_point_mm, home, atol=1e-3)
    # the twists read back from the actual axes: κ over every link
    rates = [x.twist_per_length_urad_per_mm for x in found.links]
    np.testing.assert_allclose(rates, 1e6 * kappa, rtol=1e-5)
    assert found.relative_tilt < 1e-5
    assert found.gain_over_twist_per_length == pytest.approx(1.0, rel=1e-5)
    # out-of-plane platform motion the plane model cannot take up
    assert found.outside_plane_share > 0.05


def test_one_gain_is_needed_for_the_chain_to_close(setting):
    """Twice κ in limb 3 (rotation components y and x held by limbs 1, 2 at κ): binds."""
    machine, chain, poses, starts = setting
    e = _vector(chain, _equal_twist(machine, 1e-6, per_limb=(1.0, 1.0, 2.0)))
    *_, closure = _finite_differences(chain, poses[-2:], starts[-2:], e)
    assert closure > 1e-6  # mm, against < 1e-9 with one κ


def test_turning_all_axes_of_a_limb_is_inside_the_plane_model(setting):
    """The first axis turned (the others follow it, reference "previous"): parallel
    axes, a new normal: no platform rotation and no displacement outside the plane."""
    machine, chain, poses, starts = setting
    e = _vector(chain, {"limb1_A.twist": 2e-4, "limb2_A.tilt": -1e-4, "limb3_A.twist": 1e-4})
    shift, turn, closure = _finite_differences(chain, poses, starts, e)
    assert closure < 1e-9
    positions = np.array([s.platform_position_mm for s in starts])
    found = characterise_mode(chain, e, shift, turn, positions, _plane_basis(machine, positions))
    assert found.displacement_rms_um > 1.0
    assert found.outside_plane_share < 1e-6
    assert not found.rotates
    assert found.reading().startswith("The mode does not rotate the platform")


def test_a_single_twist_is_not_read_as_the_equal_twist_mode(setting):
    """One twisted link (binding, assembled in least squares): the laws that fail are
    named, the equal-twist reading is not given."""
    machine, chain, poses, starts = setting
    e = _vector(chain, {"limb1_M.twist": 1e-4})
    shift, turn, _ = _finite_differences(chain, poses, starts, e)
    positions = np.array([s.platform_position_mm for s in starts])
    found = characterise_mode(chain, e, shift, turn, positions, _plane_basis(machine, positions))
    laws = found.laws()
    assert not laws["equal_twist_per_length"]
    assert found.reading().startswith("Not the equal-twist mode: ")
    assert "equal twist per length" in found.reading()


def test_the_equal_twist_mode_binds_off_gamma_zero(setting):
    """At a perturbed design (γ ≈ 0.3°, the study's off-saddle point) the sliders move
    in the plane of the axis fan and the same twists no longer close the chain."""
    from analysis.error_studies.rigid_study import perturbed_geometry

    machine, _, poses, _ = setting
    chain = ErrorChain(perturbed_geometry(machine), parse_error_model(_AXES))
    e = _vector(chain, _equal_twist(machine, 1e-6))
    starts = [chain.solve(d) for d in poses[-2:]]
    *_, closure = _finite_differences(chain, poses[-2:], starts, e)
    assert closure > 1e-7  # mm, against < 1e-9 at γ = 0
