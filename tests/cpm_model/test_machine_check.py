"""Machine check: assembly over the stroke box against independent full-chain
solutions (a numpy/scipy closure of the link vectors, Pinocchio's closed-loop
solver on the URDF and MJCF routes), exact margins against brute force and
scipy's bounded least squares, analytic figures of the default machine."""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import least_squares, lsq_linear
from scipy.spatial import ConvexHull

from cpm_model.core.exceptions import ConvergenceError, GeometryError, InputError
from cpm_model.kinematics.geometry import rotate_about
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.machine_check import (
    check_machine,
    machine_summary,
    require_assembly,
)
from cpm_model.machines.machine_file import default_machine, load_machine
from cpm_model.verification.plane_vs_closed_loop import chain_deviation_mm

from .test_machine_file import CORPUS, EXAMPLES, MACHINES


def _spec(name):
    return default_machine() if name == "default" else load_machine(MACHINES / f"{name}.toml")


def _grid(spec, n):
    axes = [np.linspace(0.0, s, n) for s in spec.strokes_mm]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _chain_closure(geometry, d, x0):
    """Solve the rigid chain at readings d with scipy: unknowns P and the two joint
    rotations of each limb about its revolute axis, from the home link vectors of
    `geometry` (the platform keeps its orientation). Returns (P, angles), residual."""

    def links(x):
        angles = x[3:].reshape(3, 2)
        for i, limb in enumerate(geometry.limbs):
            u = limb.revolute_axis
            link1 = rotate_about(limb.link1_mm, u, angles[i, 0])
            link2 = rotate_about(limb.link2_mm, u, angles[i, 0] + angles[i, 1])
            yield i, limb, u, link1, link2

    def residual(x):
        out = []
        for i, limb, _, link1, link2 in links(x):
            a_point = limb.slider_mm(d[i]) + limb.carriage_mm
            out.append(a_point + link1 + link2 - limb.attach_mm - x[:3])
        return np.concatenate(out)

    def jacobian(x):
        jac = np.zeros((9, 9))
        for i, _, u, link1, link2 in links(x):
            jac[3 * i : 3 * i + 3, :3] = -np.eye(3)
            jac[3 * i : 3 * i + 3, 3 + 2 * i] = np.cross(u, link1 + link2)
            jac[3 * i : 3 * i + 3, 4 + 2 * i] = np.cross(u, link2)
        return jac

    sol = least_squares(residual, x0, jac=jacobian, method="lm", xtol=1e-15, ftol=1e-15)
    return sol.x, float(np.max(np.abs(residual(sol.x))))


@pytest.mark.parametrize("name", ("default",) + EXAMPLES)
def test_example_machines_assemble_over_their_whole_stroke_box(name):
    report = check_machine(_spec(name))
    assert report.assembles and report.failure is None and report.grid_failures == 0
    assert all(m.stretch_margin_mm > 10.0 and m.fold_margin_mm > 10.0 for m in report.limbs)


@pytest.mark.parametrize("name", ("default",) + EXAMPLES)
def test_full_chain_closure_equals_the_plane_model(name):
    """The chain closed from the assembled link vectors (scipy, warm-started along
    a 3³ grid and random readings) lands on the plane model within 1e-9 mm, keeps each elbow on its
    side, and its elbow bends lie within the check's exact range."""
    spec = _spec(name)
    geometry = spec.geometry()
    report = check_machine(spec)
    rng = np.random.default_rng(11)
    readings = np.vstack([_grid(spec, 3), rng.uniform(0.0, spec.strokes_mm, (8, 3))])
    plane = PlaneModel(geometry.plane_params()).forward(readings)
    x = np.concatenate([geometry.home_platform_mm, np.zeros(6)])
    worst, previous = 0.0, np.zeros(3)
    for d, p_plane in zip(readings, plane, strict=True):
        for step in np.linspace(previous, d, 3)[1:]:  # continuation: stay on the branch
            x, closure_mm = _chain_closure(geometry, step, x)
        previous = d
        assert closure_mm < 1e-9
        worst = max(worst, float(np.max(np.abs(x[:3] - p_plane))))
        for i, limb in enumerate(geometry.limbs):
            u = limb.revolute_axis
            link1 = rotate_about(limb.link1_mm, u, x[3 + 2 * i])
            link2 = rotate_about(limb.link2_mm, u, x[3 + 2 * i] + x[4 + 2 * i])
            side = float(np.cross(link1, link2) @ u)
            home_side = float(np.cross(limb.link1_mm, limb.link2_mm) @ u)
            assert side * home_side > 0.0  # the elbow stays on its side
            link1, link2 = link1 - (link1 @ u) * u, link2 - (link2 @ u) * u  # in-plane
            cos_bend = link1 @ link2 / np.linalg.norm(link1) / np.linalg.norm(link2)
            bend = math.degrees(math.acos(np.clip(cos_bend, -1.0, 1.0)))
            m = report.limbs[i]
            assert m.bend_min_deg - 1e-6 <= bend <= m.bend_max_deg + 1e-6
    assert worst <= 1e-9


@pytest.mark.parametrize("name", ("default",) + EXAMPLES)
def test_pinocchio_chain_equals_the_plane_model(name):
    """Pinocchio's closed-loop solver (URDF route, warm start; MJCF route, cold start)
    on the machine's generated robot description equals the plane model ≤ 1e-9 mm."""
    from cpm_model.descriptions.closed_loop import ClosedLoopSolver
    from cpm_model.descriptions.generation import generate_mjcf

    spec = _spec(name)
    readings = _grid(spec, 3)
    assert chain_deviation_mm(spec, readings) <= 1e-9
    mjcf = ClosedLoopSolver.from_mjcf(generate_mjcf(spec.geometry(), spec.strokes_mm))
    plane = spec.platform_mm(readings)
    errors = [
        np.max(np.abs(mjcf.solve(d).platform_position_mm - p))
        for d, p in zip(readings, plane, strict=True)
    ]
    assert max(errors) <= 1e-9


@pytest.mark.parametrize("name", ("default",) + EXAMPLES)
def test_exact_reach_extremes_against_brute_force_and_scipy(name):
    spec = _spec(name)
    report = check_machine(spec)
    reach = spec.reach_mm(_grid(spec, 41))
    c = spec.elbow_vectors_mm(np.zeros(3))  # w_i(d) is affine in d: c_i + G_i d
    g = np.stack([spec.elbow_vectors_mm(e) - c for e in np.eye(3)], axis=-1)
    for i, m in enumerate(report.limbs):
        assert m.reach_max_mm == pytest.approx(reach[:, i].max(), abs=1e-9)  # corners on grid
        assert m.reach_min_mm <= reach[:, i].min() + 1e-9
        assert m.reach_min_mm >= reach[:, i].min() - 0.5  # grid step ≤ 12.5 mm
        bounded = lsq_linear(g[i], -c[i], bounds=(0.0, spec.strokes_mm), tol=1e-14)
        assert m.reach_min_mm == pytest.approx(np.linalg.norm(bounded.fun), abs=1e-6)
        assert spec.reach_mm(np.array(m.reach_min_d_mm))[i] == pytest.approx(m.reach_min_mm)
        l1, l2 = m.link_lengths_mm
        at_bend = math.sqrt(l1**2 + l2**2 + 2 * l1 * l2 * math.cos(math.radians(m.bend_min_deg)))
        assert at_bend == pytest.approx(m.reach_max_mm, rel=1e-12)


def test_default_machine_margins_are_the_analytic_ones():
    """Limb 1 (X) spans in its YZ plane (y − 105, z + 400) with y ∈ [226.8, 626.8],
    z ∈ [−680, −380]; limb 2 (Y) spans in XZ (x − 105, z + 400), x ∈ [225, 625]."""
    report = check_machine(default_machine())
    one, two, three = report.limbs
    assert one.reach_max_mm == pytest.approx(math.hypot(521.8, 280.0), abs=1e-9)
    assert one.reach_min_mm == pytest.approx(121.8, abs=1e-9)
    assert two.reach_min_mm == pytest.approx(120.0, abs=1e-9)
    assert two.reach_min_d_mm[0] == 0.0 and two.reach_min_d_mm[2] == pytest.approx(280.0)
    bend = math.degrees(math.acos((120.0**2 - 2 * 406.0**2) / (2 * 406.0**2)))
    assert two.bend_max_deg == pytest.approx(bend, abs=1e-9)
    assert report.elbow_margin is two and two.elbow_margin_deg == pytest.approx(180.0 - bend)
    assert three.reach_max_mm < 2 * 384.0
    assert report.normals_sigma_min == pytest.approx(1.0)
    assert report.workspace_volume_mm3 == pytest.approx(400.0 * 400.0 * 300.0)
    np.testing.assert_allclose(report.workspace_min_mm, (225.0, 226.8, -680.0), atol=1e-12)
    np.testing.assert_allclose(report.workspace_max_mm, (625.0, 626.8, -380.0), atol=1e-12)
    np.testing.assert_allclose(report.ballbar_pivot_d_mm, (205.0, 203.2, 150.0), atol=1e-12)
    # r = 100: the top of the hemisphere at d3 = 250 (50 mm below the stroke end);
    # r = 150 reaches d3 = 300 exactly: fits, with no margin
    np.testing.assert_allclose(report.ballbar_margins_mm, (50.0, 0.0), atol=1e-9)
    assert report.ballbar_fits


@pytest.mark.parametrize("name", EXAMPLES)
def test_workspace_and_ballbar_margins_against_brute_force(name):
    spec = _spec(name)
    report = check_machine(spec)
    corners = np.array(list(itertools.product(*[(0.0, s) for s in spec.strokes_mm])))
    model = PlaneModel(spec.geometry().plane_params())
    hull = ConvexHull(model.forward(corners))
    assert report.workspace_volume_mm3 == pytest.approx(hull.volume, rel=1e-9)
    rng = np.random.default_rng(7)
    v = rng.normal(size=(20000, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    v[:, 2] = np.abs(v[:, 2])
    v = np.vstack([v, [[0.0, 0.0, 1.0]], np.eye(3)[:2], -np.eye(3)[:2]])
    for r, margin in zip(spec.ballbar.lengths_mm, report.ballbar_margins_mm, strict=True):
        d = model.inverse(np.array(spec.ballbar.pivot_mm) + r * v)
        slack = np.minimum(d, np.array(spec.strokes_mm) - d).min()
        assert margin <= slack + 1e-9 and margin >= slack - 0.5


def test_a_machine_that_cannot_reach_a_corner_is_refused_naming_it():
    path = CORPUS / "machine_corner_unreachable.toml"
    spec = load_machine(path)  # the file is valid and assembles at home
    report = check_machine(spec)
    assert not report.assembles and report.failure_d_mm == (400.0, 400.0, 0.0)
    assert report.failure.startswith(f"{path}: limb[3]:")
    assert "corner d_mm = (400, 400, 0)" in report.failure and "\n" not in report.failure
    with pytest.raises(GeometryError) as info:
        require_assembly(spec)
    assert isinstance(info.value, InputError) and str(info.value) == report.failure
    json.dumps(report.to_json(), allow_nan=False)
    # ground truth: Pinocchio closes the chain at the corners before it, not at it
    from cpm_model.descriptions.closed_loop import ClosedLoopSolver

    solver = ClosedLoopSolver.from_geometry(spec.geometry(), spec.strokes_mm)
    q = None
    for d in np.linspace((0.0, 0.0, 0.0), (400.0, 400.0, 0.0), 9)[:-1]:
        q = solver.solve(d, q_init=q).q  # converges on the way to the corner
    solver.solve((0.0, 400.0, 300.0))
    with pytest.raises(ConvergenceError):
        solver.solve((400.0, 400.0, 0.0), q_init=q)


def test_a_fold_inside_the_box_is_found_between_the_corners():
    """Default limb 2 spans (x − 105, z + 400): its minimum 120 mm lies on the edge
    d1 = 0, d3 = 280, inside the box; every corner spans ≥ 121.66 mm. Links
    406 + 285 (|ℓ1 − ℓ2| = 121 mm) fold there but not at any corner."""
    spec = default_machine()
    limbs = list(spec.limbs)
    limbs[1] = dataclasses.replace(limbs[1], link_lengths_mm=(406.0, 285.0))
    spec = dataclasses.replace(spec, limbs=tuple(limbs), source="fold.toml")
    report = check_machine(spec)
    assert not report.assembles and report.grid_failures > 0
    assert report.failure.startswith("fold.toml: limb[2]: the chain cannot assemble inside")
    assert report.failure_d_mm[0] == 0.0 and report.failure_d_mm[2] == pytest.approx(280.0)
    assert report.limbs[1].fold_margin_mm == pytest.approx(-1.0, abs=1e-9)


def _table(text: str) -> list[str]:
    lines = text.splitlines()
    start = next(k for k, line in enumerate(lines) if line.split()[:2] == ["limb", "links"])
    return lines[start : start + 4]


def _assert_aligned(table: list[str]) -> None:
    """Every row ends where the header does, and each separator (+, .., /) of a column
    sits at the same place in every row."""
    assert len({len(line) for line in table}) == 1, table
    for sep in (" + ", " .. ", " / "):
        starts = {tuple(k for k in range(len(r)) if r.startswith(sep, k)) for r in table[1:]}
        assert len(starts) == 1, (sep, table)


@pytest.mark.parametrize("case", ["corner", "fold"])
def test_a_chain_that_cannot_assemble_is_reported_in_words_not_nan(case):
    """Where the links cannot span A→B the elbow bend does not exist: the report names
    the limb and the reading (those of `failure`) instead of printing NaN."""
    if case == "corner":
        spec = load_machine(CORPUS / "machine_corner_unreachable.toml")
        limb, d_text = 3, "(400, 400, 0)"
    else:
        spec = default_machine()
        limbs = list(spec.limbs)
        limbs[1] = dataclasses.replace(limbs[1], link_lengths_mm=(406.0, 285.0))
        spec = dataclasses.replace(spec, limbs=tuple(limbs), source="fold.toml")
        limb, d_text = 2, None
    report = check_machine(spec)
    text = report.text()
    assert "nan" not in text.lower()
    line = next(x for x in text.splitlines() if x.startswith("smallest elbow margin"))
    assert line.startswith(f"smallest elbow margin: none, limb {limb} cannot assemble at d_mm")
    if d_text is not None:
        assert f"at d_mm = {d_text}" in line and f"d_mm = {d_text}" in report.failure
    table = _table(text)
    _assert_aligned(table)
    assert table[limb].split()[0] == f"{limb}*" and "-" in table[limb].split()
    assert "cannot assemble somewhere in the stroke box" in text
    assert report.to_json()["elbow_margin_deg"] is None


def test_an_assembling_machine_prints_an_aligned_table_of_its_margins():
    spec = load_machine(MACHINES / "unequal_links.toml")
    report = check_machine(spec)
    table = _table(report.text())
    _assert_aligned(table)
    for row, m in zip(table[1:], report.limbs, strict=True):
        cells = row.split()
        assert cells[0] == str(m.limb) and float(cells[-1]) == pytest.approx(
            m.bend_max_deg, abs=5e-4
        )
        assert float(cells[-3]) == pytest.approx(m.bend_min_deg, abs=5e-4)
    assert f"smallest elbow margin: {report.elbow_margin.elbow_margin_deg:.3f} deg" in report.text()


def test_report_json_and_text():
    report = check_machine(load_machine(MACHINES / "flipped_elbow.toml"))
    obj = json.loads(json.dumps(report.to_json(), allow_nan=False))
    assert obj["frame"] == "base" and obj["assembles"] is True
    assert obj["fingerprint"] == load_machine(MACHINES / "flipped_elbow.toml").fingerprint()
    assert set(obj["workspace"]) == {"home_platform_mm", "min_mm", "max_mm", "volume_mm3"}
    assert len(obj["limbs"]) == 3 and "elbow_margin_at_d_mm" in obj["limbs"][0]
    text = report.text()
    assert "assembles over the whole stroke box" in text and "elbow margin" in text
    summary = machine_summary(load_machine(MACHINES / "flipped_elbow.toml"))
    assert "elbow -1" in summary and "frame: base" in summary


def test_grid_must_be_an_integer():
    with pytest.raises(GeometryError, match="grid"):
        check_machine(default_machine(), grid=1)


def test_flipping_an_elbow_mirrors_the_links_and_keeps_the_plane_model():
    flipped = load_machine(MACHINES / "flipped_elbow.toml")
    limbs = list(flipped.limbs)
    limbs[1] = dataclasses.replace(limbs[1], elbow=1)
    straight = dataclasses.replace(flipped, limbs=tuple(limbs))
    a, b = flipped.geometry().limbs[1], straight.geometry().limbs[1]
    assert np.linalg.norm(a.link1_mm - b.link1_mm) > 10.0  # M on the other side of A→B
    np.testing.assert_allclose(a.link1_mm + a.link2_mm, b.link1_mm + b.link2_mm, atol=1e-9)
    np.testing.assert_allclose(flipped.plane_params().n_mm, straight.plane_params().n_mm)
    assert check_machine(flipped).limbs[1] == check_machine(straight).limbs[1]


def test_machine_modules_work_without_pinocchio_and_casadi():
    """Load and check a machine file with pinocchio and casadi unimportable (the
    package __init__ is bypassed: it imports the Pinocchio solver)."""
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    code = f"""
import sys, types
for blocked in ("pinocchio", "casadi"):
    sys.modules[blocked] = None
package = types.ModuleType("cpm_model")
package.__path__ = [{str(root / "cpm_model")!r}]
sys.modules["cpm_model"] = package
from cpm_model.machines.machine_check import check_machine
from cpm_model.machines.machine_file import default_machine, load_machine
assert check_machine(load_machine({str(MACHINES / "unequal_links.toml")!r})).assembles
assert check_machine(default_machine()).assembles
print("ok")
"""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr
