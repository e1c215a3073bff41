"""Position calibration in a laser tracker's own frame, against simulated machines.

Ground truth: campaigns simulated from known parameters and expressed in a frame
rotated by several degrees and shifted by hundreds of millimetres (the rotation built
here by Rodrigues' formula, not by the library); the base-frame fit of the same
campaign (the per-limb SVD of eq. 10-11, a second implementation of the same model
family); finite differences; and the gauge theory (the rigid motions of the base
frame are the only free directions).
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from calibration.campaigns.measurements import PositionMeasurements, write_position_csv
from calibration.campaigns.simulation import simulate_position
from calibration.position_fits.fit import fit_position
from calibration.position_fits.tracker import (
    Registration,
    fit_tracker_position,
    tracker_gauge,
    tracker_jacobian,
    tracker_residuals,
)
from calibration.reports.tracker_report import tracker_report
from calibration.statistics.identifiability import linearised_statistics
from cpm_cli.main import main
from cpm_model.kinematics.params import PlaneParams, ReducedParams
from cpm_model.kinematics.plane_to_reduced import reduce_plane
from cpm_model.machines.param_files import load_params
from tests.calibration.test_measurements import POSITION_CASES
from tests.helpers import BUILTIN, random_plane
from tests.refusals import one_error_line

AXIS_ANGLE_DEG = np.array([4.0, -3.0, 7.0])  # 8.6 deg about (0.46, -0.35, 0.81)
SHIFT_MM = np.array([400.0, -300.0, 800.0])
NOISE_UM = 10.0


def _rodrigues(rotation_vector_deg) -> np.ndarray:
    w = np.radians(np.asarray(rotation_vector_deg, dtype=float))
    angle = np.linalg.norm(w)
    k = w / angle
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * K @ K


def _in_tracker(meas: PositionMeasurements, rotation, shift_mm) -> PositionMeasurements:
    """The points q = Rᵀ (p − t): the tracker frame with p = R q + t."""
    q = (meas.p_mm - shift_mm) @ rotation
    return PositionMeasurements(d_mm=meas.d_mm, p_mm=q)


def _truth() -> ReducedParams:
    """Incident angles clearly above the noise (the plane fit then needs no clamp)."""
    return ReducedParams(
        gamma_rad=np.radians([0.8, 0.6, 1.0]),
        theta_rad=np.radians([-0.061, 0.133, 0.113]),
        d0_mm=BUILTIN.d0_mm,
    )


def _campaign(seed: int = 3, n: int = 60):
    truth = _truth()
    base = simulate_position(truth, BUILTIN, n=n, noise_um=NOISE_UM, seed=seed)
    return truth, base, _in_tracker(base, _rodrigues(AXIS_ANGLE_DEG), SHIFT_MM)


def test_registration_is_rodrigues_and_round_trips():
    reg = Registration.from_rotation_vector(AXIS_ANGLE_DEG, SHIFT_MM)
    assert np.max(np.abs(reg.rotation - _rodrigues(AXIS_ANGLE_DEG))) < 1e-14
    assert np.allclose(reg.rotation_vector_deg, AXIS_ANGLE_DEG, atol=1e-12)
    q = np.random.default_rng(0).uniform(-500.0, 500.0, (5, 3))
    assert np.allclose(reg.to_tracker(reg.to_reduced(q)), q, atol=1e-12)
    assert np.allclose(reg.to_reduced(q), q @ reg.rotation.T + SHIFT_MM, atol=1e-12)


def test_jacobian_matches_central_differences():
    _, _, meas = _campaign(n=12)
    fit = fit_tracker_position(meas, BUILTIN.d0_mm)
    x, reg = np.array(fit.x), fit.registration
    J = tracker_jacobian(x, reg, meas, BUILTIN.d0_mm)
    for k in range(12):
        h = 1e-3 if 6 <= k < 9 else 1e-6
        step = np.zeros(12)
        step[k] = h
        plus = tracker_residuals(x + step, reg, meas, BUILTIN.d0_mm).reshape(-1)
        minus = tracker_residuals(x - step, reg, meas, BUILTIN.d0_mm).reshape(-1)
        fd = (plus - minus) / (2 * h)
        assert np.max(np.abs(J[:, k] - fd)) < 1e-7 * np.max(np.abs(J[:, k])), fit.names[k]


def test_rotated_shifted_frame_gives_the_base_frame_kinematics_and_the_registration():
    truth, base, meas = _campaign()
    fit = fit_tracker_position(meas, BUILTIN.d0_mm)
    report = tracker_report(fit)
    sd = np.array(report["fit_variables"]["sigma"])
    # the base-frame fit of the same campaign, reduced: the same kinematics within 1 sigma
    # (same model family, a different objective: the estimates differ far below sigma)
    ref = fit_position(base, BUILTIN.d0_mm)
    assert not any(limb.gamma_at_zero for limb in ref.limbs)
    reduced, _ = reduce_plane(ref.params)
    c_ref = np.array([limb.cos_gamma for limb in ref.limbs])
    assert np.all(np.abs(fit.factors - c_ref) < 0.1 * sd[:3])
    assert np.all(np.abs(fit.params.theta_rad - reduced.theta_rad) < 0.1 * sd[3:6])
    # the truth within 4 sigma: kinematics and registration (the truth's frame is reduced)
    assert np.all(np.abs(fit.factors - np.cos(truth.gamma_rad)) < 4 * sd[:3])
    assert np.all(np.abs(fit.params.theta_rad - truth.theta_rad) < 4 * sd[3:6])
    reg = report["registration"]
    assert np.all(np.abs(fit.registration.translation_mm - SHIFT_MM) < 4 * sd[6:9])
    err_deg = np.array(reg["rotation_vector_deg"]) - AXIS_ANGLE_DEG
    assert np.all(np.abs(err_deg) < 4 * np.array(reg["sigma_rotation_vector_deg"]))
    assert np.max(np.abs(fit.registration.rotation - _rodrigues(AXIS_ANGLE_DEG))) < 1e-4
    # residuals in the tracker frame: 3-D RMS of isotropic noise is sqrt(3) sigma
    assert abs(fit.rms_um / (np.sqrt(3) * NOISE_UM) - 1.0) < 0.2
    assert report["frame"] == "reduced" and report["measurement_frame"] == "tracker"
    assert report["gauge"]["rank"] == 12 and report["gauge"]["n_variables"] == 18
    cv = report["cross_validation"]
    assert cv["ratio"] < 1.3 * cv["expected_ratio_white_noise"]
    corr = np.array(report["correlation"]["matrix"])
    assert corr.shape == (12, 12) and np.allclose(corr, corr.T)


def test_the_free_frame_costs_gamma_and_theta_nothing():
    """The base-frame plane fit and the free-frame fit are two parameterisations of one
    model family: sigma of s_i and of theta (the base fit's covariance propagated
    through reduce_plane by central differences) agree."""
    _, base, meas = _campaign()
    fit = fit_tracker_position(meas, BUILTIN.d0_mm)
    sd = np.array(tracker_report(fit)["fit_variables"]["sigma"])
    ref = fit_position(base, BUILTIN.d0_mm)
    residuals = np.asarray(ref.plane_residuals_mm).T.reshape(-1)
    cov = linearised_statistics(ref.jacobian, residuals, ref.names).covariance

    def theta_of(x):
        tilted = ref.params.normals + np.einsum("i,ijk->ik", x[0::4], ref.tangents[:, :1])
        tilted += np.einsum("i,ijk->ik", x[1::4], ref.tangents[:, 1:])
        normals = tilted / np.linalg.norm(tilted, axis=1)[:, None]
        plane = PlaneParams(normals, ref.params.gamma_rad, ref.params.n_mm, ref.params.d0_mm)
        return reduce_plane(plane)[0].theta_rad

    A = np.zeros((3, 12))
    for k in range(12):
        step = np.zeros(12)
        step[k] = 1e-7
        A[:, k] = (theta_of(step) - theta_of(-step)) / 2e-7
    sigma_theta = np.sqrt(np.diag(A @ cov @ A.T))
    assert np.allclose(sd[3:6], sigma_theta, rtol=0.01)
    assert np.allclose(sd[:3], np.sqrt(np.diag(cov))[2::4], rtol=0.01)


def test_plane_truth_registration_is_to_its_reduced_frame():
    """n_i and tilted normals in the base frame: the fit returns the machine's reduced
    frame and the registration composed of the tracker's placement and that frame."""
    truth = random_plane(np.random.default_rng(5), angle_deg=0.5, n_mm=3.0)
    base = simulate_position(truth, BUILTIN, n=20, noise_um=0.0, seed=2)
    rotation = _rodrigues([-6.0, 2.0, 5.0])
    shift = np.array([-250.0, 600.0, 300.0])
    fit = fit_tracker_position(_in_tracker(base, rotation, shift), truth.d0_mm)
    reduced, frame = reduce_plane(truth)
    # p_red = F (p_base − o) = F (R q + t − o)
    assert np.max(np.abs(fit.registration.rotation - frame.rotation @ rotation)) < 1e-10
    expected_t = frame.rotation @ (shift - frame.origin_base_mm)
    assert np.max(np.abs(fit.registration.translation_mm - expected_t)) < 1e-7
    assert np.max(np.abs(fit.params.theta_rad - reduced.theta_rad)) < 1e-10
    assert np.max(np.abs(fit.factors - np.cos(truth.gamma_rad))) < 1e-11
    assert fit.rms_um < 1e-6


def test_the_free_directions_are_the_rigid_motions_of_the_base_frame():
    _, _, meas = _campaign(n=20)
    gauge = tracker_gauge(fit_tracker_position(meas, BUILTIN.d0_mm))
    assert gauge.rank == 12  # 18 variables − 6 rigid motions
    assert gauge.singular_values[11] > 1e6 * gauge.singular_values[12]
    share = dict(zip(gauge.names, gauge.null_share, strict=True))
    # the factors c_i do not change under a change of frame; offsets and frame do
    assert all(share[f"s{i}"] < 1e-8 for i in (1, 2, 3))
    for name in ("n1", "n2", "n3", "reg_t_x", "reg_t_y", "reg_t_z", "reg_rot_x", "reg_rot_z"):
        assert share[name] > 0.05, name


def test_cli_calibrates_a_tracker_campaign(tmp_path, capsys):
    truth, _, meas = _campaign(n=30)
    path, out = tmp_path / "tracker.csv", tmp_path / "fit.json"
    write_position_csv(meas, path, frame="tracker")
    assert main(["calibrate", "position", str(path), "--frame", "tracker", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "registration translation [mm]" in text and "rank 12 of 18" in text
    params = load_params(out, machine=BUILTIN)
    assert isinstance(params, ReducedParams)
    report = json.loads(out.read_text())["report"]
    sd = report["fit_variables"]["sigma"]
    assert np.all(np.abs(params.theta_rad - truth.theta_rad) < 4 * np.array(sd[3:6]))
    t = np.array(report["registration"]["translation_mm"])
    assert np.all(np.abs(t - SHIFT_MM) < 4 * np.array(sd[6:9]))


@pytest.mark.slow
def test_linearised_sigma_matches_the_spread_over_noise_draws():
    """300 campaigns (same readings, new noise): the spread of s, theta, t and of the
    rotation vector log3(R) is the reported linearised sigma within 15 % (the sample
    standard deviation of 300 draws scatters by 4 %)."""
    base = simulate_position(_truth(), BUILTIN, n=40, noise_um=0.0, seed=0)
    rotation = _rodrigues(AXIS_ANGLE_DEG)
    rng = np.random.default_rng(11)
    values, sigmas = [], []
    for _ in range(300):
        noisy = base.p_mm + rng.normal(0.0, NOISE_UM * 1e-3, base.p_mm.shape)
        meas = _in_tracker(PositionMeasurements(d_mm=base.d_mm, p_mm=noisy), rotation, SHIFT_MM)
        fit = fit_tracker_position(meas, BUILTIN.d0_mm)
        report = tracker_report(fit)
        values.append(np.concatenate([fit.x[:9], fit.registration.rotation_vector_deg]))
        reg_sigma = report["registration"]["sigma_rotation_vector_deg"]
        sigmas.append(report["fit_variables"]["sigma"][:9] + reg_sigma)
    ratio = np.std(np.array(values), axis=0, ddof=1) / np.mean(np.array(sigmas), axis=0)
    assert np.all(np.abs(ratio - 1.0) < 0.15), ratio


@pytest.mark.parametrize("content, fragment", POSITION_CASES)
def test_cli_tracker_refuses_bad_files_with_one_line(tmp_path, capsys, content, fragment):
    bad, out = tmp_path / "bad.csv", tmp_path / "fit.json"
    bad.write_text(content)
    argv = ["calibrate", "position", str(bad), "--frame", "tracker", "--out", str(out)]
    assert main(argv) == 2
    one_error_line(capsys, str(bad), fragment)
    assert not out.exists()
