"""Ball-bar planning: predicted σ vs Monte Carlo, the D target, strokes, determinism, CLI."""

from __future__ import annotations

import itertools
import json
from functools import partial

import numpy as np
import pytest

from analysis.circle_tests.metrics import xy_circle_error_um
from calibration.campaigns.measurements import read_position_csv
from calibration.plans.comparison import compare_monte_carlo
from calibration.plans.optimal_design import (
    d_optimal_bound,
    design_stats,
    exchange,
    parameter_scale,
    pose_jacobian,
)
from calibration.plans.planning import PlanSpec, candidate_poses, plan_ballbar
from cpm_cli.main import main
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.params import ReducedParams
from cpm_model.machines.builtin import D0_MM, STROKES_MM, default_truth
from tests.helpers import BUILTIN
from tests.refusals import one_error_line


@pytest.fixture(scope="module")
def d_plan():
    return plan_ballbar(PlanSpec(machine=BUILTIN), truth=default_truth())


# Relative standard error of a sample std at N runs is ≈ 1/√(2(N − 1)) for the
# near-Gaussian refits (each a linear combination of 32 uniform noises): 2.2 % at
# N = 1000, so 10 % is ≈ 4.5 standard errors for each of the 18 comparisons.
N_RUNS = 1000
TOL = 0.10


@pytest.mark.slow
def test_predicted_sigma_agrees_with_monte_carlo(d_plan):
    mc = compare_monte_carlo(d_plan, N_RUNS, seed=1)
    for spread in (mc.plan, mc.reference):
        ratio = spread.std_free / spread.sigma_predicted
        assert np.all(np.abs(ratio - 1) < TOL), ratio
    # the predicted improvement shows in the simulated calibrations
    simulated = np.exp(np.mean(np.log(mc.reference.std_free / mc.plan.std_free)))
    predicted = np.exp(np.mean(np.log(mc.reference.sigma_predicted / mc.plan.sigma_predicted)))
    assert simulated > 1.0 and abs(np.log(simulated / predicted)) < TOL, (simulated, predicted)


def test_plan_lies_between_the_paper_pattern_and_the_d_bound(d_plan):
    """The exchange starts from the paper-style pattern and only accepts improvements;
    the approximate-design D-optimum bounds every n-pose design on the candidates."""
    assert d_plan.reference_stats.D <= d_plan.stats.D <= d_plan.d_bound
    assert d_plan.stats.improvement_over(d_plan.reference_stats)["D"] >= 1.0
    assert d_plan.d_efficiency <= 1.0


def _objective(rows, criterion):
    m = rows.T @ rows
    if criterion == "D":
        return np.linalg.slogdet(m)[1]
    if criterion == "A":
        return -np.trace(np.linalg.inv(m))
    return np.linalg.eigvalsh(m)[0]


def _scaled_rows(x_lin, spec: PlanSpec) -> np.ndarray:
    """Jacobian rows of the spec's candidates at x_lin, in scaled units."""
    cand = candidate_poses(spec, D0_MM)
    rows = pose_jacobian(x_lin, cand.d_mm, spec.center_mm, D0_MM)
    return rows / parameter_scale(9, spec.scale_length_mm)


@pytest.fixture(scope="module")
def small_candidate_sets(d_plan):
    """Rows of 13 random candidates each (scaled units), for 10-pose designs."""
    rows = _scaled_rows(d_plan.x_lin, PlanSpec(candidates_per_sphere=100, machine=BUILTIN))
    rng = np.random.default_rng(0)
    return [rows[rng.choice(len(rows), 13, replace=False)] for _ in range(3)]


@pytest.mark.parametrize("criterion", ["D", "A", "E"])
def test_exchange_finds_the_enumerated_optimum(small_candidate_sets, criterion):
    n = 10
    for rows in small_candidate_sets:
        values = [
            _objective(rows[list(s)], criterion)
            for s in itertools.combinations(range(len(rows)), n)
        ]
        chosen = rows[np.array(exchange(rows, n, criterion, seed=0).indices)]
        assert _objective(chosen, criterion) == pytest.approx(max(values), rel=1e-9)
        if criterion == "D":  # the bound is above every design, the optimum included
            bound, _ = d_optimal_bound(rows)
            assert np.exp(max(values) / 9) / n <= bound * (1 + 1e-12)


def test_full_sphere_candidates_plan_at_least_as_well_as_the_upper_half():
    """The full-sphere candidates include the upper-hemisphere ones (the same lattice)."""
    upper = plan_ballbar(
        PlanSpec(candidates_per_sphere=200, machine=BUILTIN), truth=default_truth()
    )
    full = plan_ballbar(
        PlanSpec(hemisphere="full", candidates_per_sphere=200, machine=BUILTIN),
        truth=default_truth(),
    )
    assert full.n_candidates > upper.n_candidates
    assert upper.stats.D <= full.stats.D <= full.d_bound
    assert np.any(full.poses.p_mm[:, 2] < full.spec.center_mm[2])


@pytest.mark.parametrize("hemisphere", ["upper", "full"])
def test_planned_poses_inside_the_strokes_with_the_margin(hemisphere):
    spec = PlanSpec(
        hemisphere=hemisphere, margin_mm=5.0, candidates_per_sphere=300, machine=BUILTIN
    )
    plan = plan_ballbar(spec, truth=default_truth())
    d = plan.poses.d_mm
    assert np.all(d >= 5.0 - 1e-9) and np.all(d <= np.array(STROKES_MM) - 5.0 + 1e-9)
    np.testing.assert_allclose(plan.poses.p_mm, d + np.array(D0_MM))
    radius = np.linalg.norm(plan.poses.p_mm - spec.center_mm, axis=1)
    assert np.all(np.min(np.abs(radius[:, None] - np.array(spec.radii_mm)), axis=1) < 1e-9)
    assert len({tuple(p) for p in np.round(d, 9)}) == spec.n  # no replicated pose
    if hemisphere == "upper":
        assert np.all(plan.poses.p_mm[:, 2] >= spec.center_mm[2] - 1e-9)


def test_deterministic_for_a_seed():
    spec = PlanSpec(criterion="A", candidates_per_sphere=200, seed=7, machine=BUILTIN)
    a, b = plan_ballbar(spec, truth=default_truth()), plan_ballbar(spec, truth=default_truth())
    np.testing.assert_array_equal(a.poses.d_mm, b.poses.d_mm)
    assert a.exchange.history == b.exchange.history


@pytest.mark.parametrize("criterion", ["D", "A", "E"])
def test_exchange_never_decreases_the_criterion(d_plan, criterion):
    spec = PlanSpec(
        candidates_per_sphere=150, machine=BUILTIN
    )  # 150 rows for 32 poses: ~30 exchange steps
    rows = _scaled_rows(d_plan.x_lin, spec)
    result = exchange(rows, spec.n, criterion, starts=2, seed=3)
    assert np.all(np.diff(result.history) > 0) and len(result.history) > 1
    # the history is the criterion recomputed from the chosen rows
    chosen = rows[np.array(result.indices)]
    stats = design_stats(chosen, 1.0, 1.0)
    end = {"D": 9 * np.log(stats.D), "A": -stats.A, "E": -1.0 / stats.E}[criterion]
    assert end == pytest.approx(result.history[-1], rel=1e-9)


def test_plan_barely_depends_on_the_linearisation_point(d_plan):
    nominal = ReducedParams(gamma_rad=(0, 0, 0), theta_rad=(0, 0, 0), d0_mm=D0_MM)
    other = plan_ballbar(PlanSpec(machine=BUILTIN), nominal)
    J = pose_jacobian(d_plan.x_lin, other.poses.d_mm, d_plan.spec.center_mm, D0_MM)
    stats = design_stats(J, d_plan.spec.noise_sigma_mm, d_plan.spec.scale_length_mm)
    assert stats.D / d_plan.stats.D > 0.995


def test_circle_error_is_smaller_after_the_planned_calibration(d_plan):
    mc = compare_monte_carlo(
        d_plan, 60, seed=2, circle_error=partial(xy_circle_error_um, machine=BUILTIN)
    )
    assert mc.plan.circle_error_um.shape == (60,)
    assert mc.plan.circle_error_um.mean() < mc.reference.circle_error_um.mean()


def test_cli_end_to_end(tmp_path, capsys):
    out = tmp_path / "poses.csv"
    argv = ["plan", "ballbar", "--out", str(out), "--candidates", "200"]
    # 10 runs: the CLI passes the count on and reports it; the comparison's statistics
    # are test_circle_error_is_smaller_after_the_planned_calibration's (60 runs)
    assert main([*argv, "--compare-monte-carlo", "10", "--figures"]) == 0
    assert "vs paper-style" in capsys.readouterr().out
    lines = out.read_text().splitlines()
    assert lines[0].startswith("# frame: base")  # nominal base-frame points
    assert lines[1] == "d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm" and len(lines) == 34
    assert (
        read_position_csv(out, machine=BUILTIN).n_poses == 32
    )  # the position reader skips the comment
    report = json.loads((tmp_path / "poses.json").read_text())
    assert len(report["parameters"]) == 9 and report["improvement"]["D"] >= 1.0
    assert report["monte_carlo"]["n_runs"] == 10
    assert (tmp_path / "poses_poses.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "poses_sigma.png").exists()
    assert main(argv) == 2  # exists, no --force
    assert "exists" in capsys.readouterr().err


@pytest.mark.parametrize(
    "extra, fragment",
    [
        (["--radii", "-100,150"], "radii"),
        (["--n", "8"], "at least 10"),
        (["--criterion", "G"], "criterion"),
        (["--center", "1,2"], "center"),
        (["--center", "a,b,c"], "center"),
        (["--hemisphere", "lower"], "hemisphere"),
        (["--noise-um", "0"], "--noise-um"),
    ],
)
def test_cli_bad_input_exits_2_one_line_nothing_written(tmp_path, capsys, extra, fragment):
    out = tmp_path / "poses.csv"
    assert main(["plan", "ballbar", "--out", str(out), *extra]) == 2
    one_error_line(capsys, fragment)
    assert list(tmp_path.iterdir()) == []


def test_spec_rejects_bad_values():
    with pytest.raises(InputError, match="radii"):
        PlanSpec(radii_mm=(100.0, 100.0), machine=BUILTIN)
    with pytest.raises(InputError, match="only"):
        plan_ballbar(PlanSpec(margin_mm=140.0, machine=BUILTIN), truth=default_truth())
