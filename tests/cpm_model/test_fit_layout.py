"""The fit-vector layout against the paper's definitions, written out independently.

Ground truth: eq. 14 orders β′ = [γ1, γ2, θz, γ3, θx, θy]; section 4.2 gives the
normals u12 = [1, 0, 0], u22 = [−sin θz, cos θz, 0], u32 = [cos θx sin θy, −sin θx,
cos θx cos θy]; the plane model is u_i2ᵀ p = (d_i + d̄0_i) cos γ_i (eq. 5, n_i = 0);
eq. 15 the bar length ‖p − (q̄ + δq)‖ − δl. The fit variables are s_i = 1 − cos γ_i.
"""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from calibration.ballbar_fits.problem import build_ballbar_problem
from cpm_model.kinematics.eta_slots import (
    BETA_NAMES,
    DL_SLOT,
    DQ_SLOTS,
    ETA_NAMES,
    GAMMA_SLOTS,
    THETA_SLOTS,
    beta_from_params,
    beta_items,
    eta_from_params,
    gamma_from_s,
    s_from_gamma,
)
from cpm_model.kinematics.fit_layout import (
    FIT_LAYOUT,
    AxisParameterisation,
    FitLayout,
    params_from_beta,
    params_from_eta,
)
from cpm_model.kinematics.params import ReducedParams
from cpm_model.kinematics.reduced_model import (
    ReducedModel,
    bar_length_expr,
    forward_expr,
    inverse_expr,
)
from cpm_model.machines.builtin import BALL_CENTER_MM, D0_MM, STROKES_MM


def _paper_parts(rng):
    """Independent named values: γ1..3, θx, θy, θz [rad], δq [mm], δl [mm]."""
    g1, g2, g3 = rng.uniform(-1, 1, 3) * np.radians(0.5)
    tx, ty, tz = rng.uniform(-1, 1, 3) * np.radians(0.5)
    dq = rng.uniform(-2, 2, 3)
    dl = float(rng.uniform(-0.1, 0.1))
    return g1, g2, g3, tx, ty, tz, dq, dl


def _paper_normals(tx, ty, tz) -> np.ndarray:
    return np.array(
        [
            [1.0, 0.0, 0.0],
            [-np.sin(tz), np.cos(tz), 0.0],
            [np.cos(tx) * np.sin(ty), -np.sin(tx), np.cos(tx) * np.cos(ty)],
        ]
    )


def _paper_forward(gamma, tx, ty, tz, d):
    """p [n x 3] of the planes u_i2ᵀ p = (d_i + d̄0_i) cos γ_i, solved per pose."""
    rhs = (np.asarray(d) + np.asarray(D0_MM)) * np.cos(gamma)
    return np.linalg.solve(_paper_normals(tx, ty, tz), rhs.T).T


def _readings(rng, n):
    return rng.uniform(0.0, 1.0, (n, 3)) * np.array(STROKES_MM)


def test_slots_partition_eta_and_name_the_papers_parameters():
    slots = sorted((*GAMMA_SLOTS, *THETA_SLOTS, *DQ_SLOTS, DL_SLOT))
    assert slots == list(range(len(ETA_NAMES)))
    assert [ETA_NAMES[k] for k in GAMMA_SLOTS] == ["gamma1", "gamma2", "gamma3"]
    assert [ETA_NAMES[k] for k in THETA_SLOTS] == ["theta_x", "theta_y", "theta_z"]
    assert [ETA_NAMES[k] for k in DQ_SLOTS] == ["dq_x", "dq_y", "dq_z"]
    assert ETA_NAMES[DL_SLOT] == "dl"
    assert BETA_NAMES == ETA_NAMES[:6]


def test_beta_is_eq14_order(rng):
    g1, g2, g3, tx, ty, tz, dq, dl = _paper_parts(rng)
    prm = ReducedParams(
        gamma_rad=(g1, g2, g3), theta_rad=(tx, ty, tz), d0_mm=D0_MM, dq_mm=dq, dl_mm=dl
    )
    paper_beta = [g1, g2, tz, g3, tx, ty]
    np.testing.assert_array_equal(beta_from_params(prm), paper_beta)
    np.testing.assert_array_equal(eta_from_params(prm), [*paper_beta, *dq, dl])
    assert beta_items("abc", "xyz") == ["a", "b", "z", "c", "x", "y"]
    back = params_from_eta([*paper_beta, *dq, dl], D0_MM)
    np.testing.assert_array_equal(back.gamma_rad, (g1, g2, g3))
    np.testing.assert_array_equal(back.theta_rad, (tx, ty, tz))
    np.testing.assert_array_equal(back.dq_mm, dq)
    assert back.dl_mm == dl


def test_reduced_model_from_the_layouts_beta_is_the_papers(rng):
    g1, g2, g3, tx, ty, tz, dq, dl = _paper_parts(rng)
    beta = np.array([g1, g2, tz, g3, tx, ty])  # eq. 14
    prm = params_from_beta(beta, D0_MM, dq, dl)
    np.testing.assert_allclose(prm.normals, _paper_normals(tx, ty, tz), rtol=0, atol=1e-15)
    d = _readings(rng, 20)
    p_ref = _paper_forward((g1, g2, g3), tx, ty, tz, d)
    model = ReducedModel(prm)
    np.testing.assert_allclose(model.forward(d), p_ref, rtol=0, atol=1e-10)
    sym_d = ca.SX.sym("d", 3)
    sym_p = ca.SX.sym("p", 3)
    fk = ca.Function("fk", [sym_d], [forward_expr(ca.DM(beta), ca.DM(D0_MM), sym_d)])
    ik = ca.Function("ik", [sym_p], [inverse_expr(ca.DM(beta), ca.DM(D0_MM), sym_p)])
    for di, pi in zip(d, p_ref, strict=True):
        np.testing.assert_allclose(np.array(fk(di)).ravel(), pi, rtol=0, atol=1e-10)
        # eq. 7 written out: d_i = u_i2ᵀ p / cos γ_i − d̄0_i
        d_ref = _paper_normals(tx, ty, tz) @ pi / np.cos([g1, g2, g3]) - np.array(D0_MM)
        np.testing.assert_allclose(np.array(ik(pi)).ravel(), d_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(d_ref, di, rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.array(model.inverse_fun()(p_ref.T)).T, d, rtol=0, atol=1e-9)


def test_bar_length_expr_reads_eta_in_the_papers_order(rng):
    g1, g2, g3, tx, ty, tz, dq, dl = _paper_parts(rng)
    eta = np.array([g1, g2, tz, g3, tx, ty, *dq, dl])
    q = np.array(BALL_CENTER_MM)
    d = _readings(rng, 10)
    ref = np.linalg.norm(_paper_forward((g1, g2, g3), tx, ty, tz, d) - (q + dq), axis=1) - dl
    sym_d = ca.SX.sym("d", 3)
    fun = ca.Function("l", [sym_d], [bar_length_expr(ca.DM(eta), ca.DM(D0_MM), ca.DM(q), sym_d)])
    got = np.array([float(fun(di)) for di in d])
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-10)


def test_gamma_s_conversions_match_the_definition(rng):
    s = np.concatenate([[0.0, 1e-16, 1e-12], rng.uniform(0, 0.5, 50)])
    gamma = gamma_from_s(s)
    assert np.all(gamma >= 0)
    np.testing.assert_allclose(np.cos(gamma), 1.0 - s, rtol=0, atol=1e-15)
    # small s: γ = √(2s) (1 + s/12 + O(s²)), no cancellation in the conversion
    tiny = np.array([1e-14, 1e-10, 1e-8])
    np.testing.assert_allclose(gamma_from_s(tiny), np.sqrt(2 * tiny) * (1 + tiny / 12), rtol=1e-15)
    np.testing.assert_array_equal(gamma_from_s([-1e-9, -0.2]), [0.0, 0.0])
    g = rng.uniform(-1, 1, 50) * np.radians(60)
    np.testing.assert_allclose(s_from_gamma(g), 1.0 - np.cos(g), rtol=1e-12, atol=1e-16)
    np.testing.assert_allclose(gamma_from_s(s_from_gamma(g)), np.abs(g), rtol=1e-12)
    sym = ca.SX.sym("v")
    cas_gamma = ca.Function("g", [sym], [gamma_from_s(sym)])
    cas_s = ca.Function("s", [sym], [s_from_gamma(sym)])
    np.testing.assert_allclose([float(cas_gamma(v)) for v in s], gamma, rtol=1e-14, atol=0)
    np.testing.assert_allclose([float(cas_s(v)) for v in g], s_from_gamma(g), rtol=1e-14, atol=0)
    assert float(cas_gamma(-0.1)) == 0.0


def test_fit_vector_of_params_is_s_in_the_gamma_slots(rng):
    g1, g2, g3, tx, ty, tz, dq, dl = _paper_parts(rng)
    prm = ReducedParams(
        gamma_rad=(g1, g2, g3), theta_rad=(tx, ty, tz), d0_mm=D0_MM, dq_mm=dq, dl_mm=dl
    )
    s1, s2, s3 = 1.0 - np.cos([g1, g2, g3])
    expected = [s1, s2, tz, s3, tx, ty, *dq, dl]
    np.testing.assert_allclose(FIT_LAYOUT.from_params(prm, True), expected, rtol=1e-9, atol=0)
    np.testing.assert_allclose(FIT_LAYOUT.from_params(prm), expected[:9], rtol=1e-9, atol=0)
    assert FIT_LAYOUT.names() == (
        "s1", "s2", "theta_z", "s3", "theta_x", "theta_y", "dq_x", "dq_y", "dq_z", "dl"
    )  # fmt: skip
    assert FIT_LAYOUT.size(False) == 9 and FIT_LAYOUT.names(False) == FIT_LAYOUT.names()[:9]
    assert FIT_LAYOUT.units()[0] == "1" and FIT_LAYOUT.units()[2] == "rad"


def test_params_of_fit_vector_round_trip(rng):
    s = rng.uniform(0, 1e-4, 3)
    theta = rng.uniform(-1e-3, 1e-3, 3)
    dq = rng.uniform(-2, 2, 3)
    x = np.array([s[0], s[1], theta[2], s[2], theta[0], theta[1], *dq, 0.05])
    prm = FIT_LAYOUT.to_params(x, D0_MM)
    np.testing.assert_allclose(np.cos(prm.gamma_rad), 1.0 - s, rtol=0, atol=1e-16)
    assert np.all(prm.gamma_rad >= 0)
    np.testing.assert_array_equal(prm.theta_rad, theta)
    np.testing.assert_array_equal(prm.dq_mm, dq)
    assert prm.dl_mm == 0.05
    assert FIT_LAYOUT.to_params(x[:9], D0_MM).dl_mm == 0.0
    np.testing.assert_allclose(FIT_LAYOUT.from_params(prm, True), x, rtol=1e-12, atol=1e-20)
    stacked = np.vstack([x, 2 * x])
    np.testing.assert_allclose(FIT_LAYOUT.gamma_rad(stacked)[1], gamma_from_s(2 * s), rtol=1e-15)
    clipped = FIT_LAYOUT.to_params(np.where(np.arange(10) == 0, -1e-9, x), D0_MM)
    assert clipped.gamma_rad[0] == 0.0


def test_ballbar_residual_in_fit_variables_is_eq15(rng):
    """The problem's residual at x = layout(truth) equals the reduced model's bar length."""
    g1, g2, g3, tx, ty, tz, dq, dl = _paper_parts(rng)
    prm = ReducedParams(
        gamma_rad=(g1, g2, g3), theta_rad=(tx, ty, tz), d0_mm=D0_MM, dq_mm=dq, dl_mm=dl
    )
    d = _readings(rng, 12)
    q = np.array(BALL_CENTER_MM)
    lengths = rng.uniform(100, 150, 12)
    ref = np.linalg.norm(_paper_forward((g1, g2, g3), tx, ty, tz, d) - (q + dq), axis=1)
    for flo in (False, True):
        problem = build_ballbar_problem(12, flo)
        x = FIT_LAYOUT.from_params(prm, flo)
        h = np.array(problem.residual(x, d.T, lengths, q, np.array(D0_MM))).ravel()
        np.testing.assert_allclose(h, ref - (lengths + (dl if flo else 0.0)), rtol=0, atol=1e-10)


def test_casadi_accessors_match_numpy(rng):
    x_num = rng.uniform(-1e-3, 1e-3, 10)
    x = ca.SX.sym("x", 10)
    parts = [
        FIT_LAYOUT.factors(x),
        FIT_LAYOUT.theta_rad(x),
        FIT_LAYOUT.dq_mm(x),
        FIT_LAYOUT.dl_mm(x),
    ]
    fun = ca.Function("parts", [x], parts)
    got = [np.array(v).ravel() for v in fun(x_num)]
    np.testing.assert_array_equal(got[0], 1.0 - x_num[[0, 1, 3]])
    np.testing.assert_array_equal(got[1], x_num[[4, 5, 2]])
    np.testing.assert_array_equal(got[2], x_num[6:9])
    assert float(got[3][0]) == x_num[9]


class _CosineAxes(AxisParameterisation):
    """A second parameterisation for the test: the fit variable is c_i = cos γ_i itself."""

    def factor(self, v):
        return v

    def from_params(self, params) -> np.ndarray:
        return np.cos(params.gamma_rad)

    def params_fields(self, v) -> dict:
        return {"gamma_rad": np.arccos(np.clip(v, None, 1.0))}

    def gamma_rad(self, v):
        return np.arccos(np.clip(v, None, 1.0))


_COSINE_AXES = _CosineAxes(
    symbol="c", unit="1", definition="c_i = cos(gamma_i) [1]", typical=1e-5, lower=0.5, upper=1.0
)


def test_a_second_axis_parameterisation_is_a_variant(rng):
    """Another per-axis variable plugs in without changing the layout's callers."""
    layout = FitLayout(axes=_COSINE_AXES)
    g1, g2, g3, tx, ty, tz, dq, dl = _paper_parts(rng)
    prm = ReducedParams(
        gamma_rad=(g1, g2, g3), theta_rad=(tx, ty, tz), d0_mm=D0_MM, dq_mm=dq, dl_mm=dl
    )
    x_c = layout.from_params(prm, True)
    x_s = FIT_LAYOUT.from_params(prm, True)
    assert layout.names()[:4] == ("c1", "c2", "theta_z", "c3")
    np.testing.assert_allclose(layout.factors(x_c), FIT_LAYOUT.factors(x_s), rtol=0, atol=1e-15)
    np.testing.assert_array_equal(layout.theta_rad(x_c), (tx, ty, tz))
    back = layout.to_params(x_c, D0_MM)
    np.testing.assert_allclose(back.gamma_rad, np.abs([g1, g2, g3]), rtol=1e-6)
    np.testing.assert_array_equal(layout.typical()[list(GAMMA_SLOTS)], 1e-5)
    assert layout.definition.startswith("c_i = cos(gamma_i)")


@pytest.mark.parametrize("bad", [np.zeros(5), np.zeros(7)])
def test_params_from_beta_checks_the_length(bad):
    from cpm_model.core.exceptions import InputError

    with pytest.raises(InputError, match="beta_rad"):
        params_from_beta(bad, D0_MM)
