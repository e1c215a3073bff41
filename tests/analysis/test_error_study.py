"""The error-model study against analytic ranks and the paper's plane-model counts."""

from __future__ import annotations

import json

import numpy as np
import pytest

from analysis.error_studies.rigid_study import run_error_study
from cpm_cli.main import main
from cpm_model.joint_errors.model import error_model
from cpm_model.machines.machine_file import default_machine

RAILS = 'name = "rails"\n[[errors]]\njoints = "limb*_P"\nparams = ["axis", "offset"]\n'


@pytest.mark.slow
def test_rail_errors_by_hand(tmp_path, capsys):
    """Rail errors only (u1 directions, δd0) are all compatible (the tilted-rail chain
    is a plane model); the plane sees u1 only through cos γ, flat at γ = 0: platform
    rank 3 (δd0) at the design, 3 + 3 off it; lengths lose δd0 to the ball centre δq."""
    path = tmp_path / "rails.toml"
    path.write_text(RAILS)
    code = main(
        ["errors", "study", "--errors", str(path), "--grid", "2", "--json"]
        + ["--out", str(tmp_path / "out")]
    )
    assert code == 0
    record = json.loads(capsys.readouterr().out)
    design, tilted = record["points"]
    assert design["compatible_dimension"] == tilted["compatible_dimension"] == 9
    assert (design["compatible_platform_rank"], tilted["compatible_platform_rank"]) == (3, 6)
    assert (design["identifiable_rank"], tilted["identifiable_rank"]) == (3, 6)
    assert record["compatible_platform_rank"] == 6 and record["identifiable_rank"] == 6
    assert design["plane_missing_rank"] == tilted["plane_missing_rank"] == 0
    assert (tmp_path / "out" / "report.md").read_text().startswith("# Error-model study")


@pytest.mark.slow
def test_full_per_joint_set_gives_the_plane_model_counts():
    """Paper: the compatible platform-moving errors are the plane model's 12, and lengths
    identify 9 = 6 + 3 of them with the ball centre; the plane model's own Jacobian
    (a second implementation) gives the same counts off the γ = 0 saddle."""
    study = run_error_study(default_machine(), error_model("all"), "ballbar", grid=2)
    design, tilted = study.points
    assert tilted.compatible_platform_rank == tilted.plane_rank == 12
    assert tilted.identifiable_rank == tilted.plane_identifiable_rank == 9
    assert tilted.plane_missing_rank == 0
    # at γ = 0 the γ directions are flat (plane rank 9) and one extra first-order
    # compatible mode rotates the platform with the readings
    assert design.plane_rank == 9
    assert design.compatible_platform_rank == 10 and design.plane_missing_rank == 1
    mode = design.modes[0]
    assert mode["max_platform_rotation_urad"] > 10.0
    assert mode["nonlinear_closure_residual_um"] < 1e-3 * mode["max_platform_shift_um"]
    assert np.isfinite(study.record()["points"][0]["platform_singular_values"]).all()
    # and it is the equal-twist mode (tests/analysis/test_error_mode.py: its analytic
    # law ω = κ (p − p_home) on a constructed mode)
    character = mode["character"]
    assert all(character["laws"].values()), character["laws"]
    assert character["reading"].startswith("Equal twist per unit link length")
    assert 0.0 < character["outside_plane_share"] < 1.0
    assert not any("character" in m for m in tilted.modes)


def test_mode_sign_and_equal_weights_follow_the_convention():
    """Largest entry positive, entries equal to 9 digits ranked by index, whatever
    their last bits (a singular vector's sign and the order of a symmetric design's
    equal weights)."""
    from analysis.error_studies.rigid_study import _combination, _oriented

    labels = ["a", "b", "c", "d"]
    for tail in (-1e-15, 0.0, 1e-15):
        v = np.array([0.3, -0.5, 0.5 + tail, 0.1])
        np.testing.assert_array_equal(_oriented(v), -v)  # entry b (first of b, c) > 0
        np.testing.assert_array_equal(_oriented(-v), -v)
        assert [row["parameter"] for row in _combination(v, labels)] == ["b", "c", "a", "d"]
