"""The symbolic ball-bar identification problem (eq. 16–17), built once per shape.

Fit variables x (the "fit units"), in the paper's β′ order (eq. 14):

    x = [s1, s2, θz, s3, θx, θy, δqx, δqy, δqz (, δl)]

with s_i = 1 − cos γ_i (dimensionless, s_i ≥ 0), θ in rad, δq and δl in mm (the
layout is ``cpm_model.kinematics.fit_layout.FIT_LAYOUT``). Why s and not γ: cos γ is even, so
∂h/∂γ_i = 0 at γ_i = 0 and the nominal start γ = 0 is a zero-gradient saddle of Σh²
(IPOPT stays at γ = 0 from there). In s the residual is smooth with a non-zero gradient at the
nominal start, the sign ambiguity of γ is removed (γ_i = arccos(1 − s_i) ≥ 0), and
"γ_i = 0" becomes the honest bound s_i ≥ 0.

The residual is eq. 16, h_j(x) = ‖p(d_j; x) − (q̄ + δq)‖ − (l_j + δl), with p the
reduced-frame intersection of the planes u_i2ᵀ p = (d_i + d̄0_i) cos γ_i
(``cpm_model.kinematics.plane_model.forward_expr`` with the normals of
``cpm_model.kinematics.reduced_model``).

The scale model (``cpm_model.kinematics.fit_layout.SCALE_LAYOUT``) has e_i = 1 − k_i cos γ_i in
the s slots, unbounded: the same residual functions, other bounds.

Everything CasADi is cached per problem shape (number of poses m, whether δl is
fitted, the layout): the measurements d [3 x m], l [m], q̄ [3] and d̄0 [3] are *parameters*,
so one IPOPT instance serves every dataset of that shape. The IPOPT instance is built
on its first call: with a C compiler its cost, gradient and exact Hessian are a compiled
per-pose map (``compiled_ipopt_solver``; the library is cached per shape and machine),
else the SX functions of ``ballbar_nlp`` (whose exact Hessian costs ~30 ms a pose to
build) run in CasADi's virtual machine.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from calibration.ballbar_fits import lsq as ballbar_lsq
from calibration.ballbar_fits.platform_point import position_expr
from cpm_model.core.exceptions import InputError
from cpm_model.kinematics.fit_layout import FIT_LAYOUT, FitLayout

__all__ = [
    "BallbarProblem",
    "FIT_NAMES",
    "IPOPT_OPTIONS",
    "SYMBOLIC_MAX_POSES",
    "X_SCALE",
    "ballbar_nlp",
    "build_ballbar_problem",
    "compiled_ipopt_solver",
    "pack_parameters",
    "position_expr",
]

FIT_NAMES = FIT_LAYOUT.names()
"""Names of the fit variables (s_i = 1 − cos γ_i; rad; mm), ``FIT_LAYOUT`` order."""

SYMBOLIC_MAX_POSES = 100
"""Largest campaign whose residual, Jacobian and IPOPT problem are expanded per pose
(building them costs ~40 ms a pose); larger campaigns are evaluated and fitted by
the vectorised ``calibration.ballbar_fits.lsq`` (cost linear in the poses, ~1 µs a pose)."""

X_SCALE = FIT_LAYOUT.typical()
"""Typical magnitudes of the fit variables: IPOPT works on z = x / X_SCALE (s = 1e-5 is
γ = 0.26°), so its variables are O(1) and its initial bound push (1 in z, see
``IPOPT_OPTIONS``) starts s at 1e-5, γ at 0.26° (in x it would be degrees)."""

_THETA_MAX_RAD = np.radians(40.0)
_UM_PER_MM = 1e3

IPOPT_OPTIONS: dict[str, Any] = {
    "print_time": False,
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.nlp_scaling_method": "none",
    "ipopt.tol": 1e-6,
    "ipopt.acceptable_tol": 1e-4,
    "ipopt.max_iter": 200,
    "ipopt.mu_strategy": "monotone",
    "ipopt.mu_init": 1e-4,
    "ipopt.bound_push": 1.0,
}
"""IPOPT settings: quiet; no automatic NLP scaling, since the problem is scaled by hand
(cost ½ Σ h² in µm², variables z = x / X_SCALE), so ``tol`` = 1e-6 is an absolute
bound on the gradient in µm² per unit of z. Its Hessian is ≈ 10³…10⁷ per unit², so
the variables are then within ~1e-12 of the optimum (checked against Gauss–Newton
polishing and scipy in the tests).

The barrier settings use that scaling too (they change the path, not the optimum; the
bounded Gauss–Newton polish in ``fit_ballbar`` lands on the same KKT point): the
Fiacco–McCormick ("monotone") barrier starting at µ = 1e-4 (the cost at the optimum
is O(1) µm²; the default µ = 0.1 is for a problem whose tolerance is O(1)) and a
bound push of 1 in z, so the s_i start at s = 1e-5 (γ = 0.26°), inside the region
where the model is smooth but far enough from s = 0 that the first steps are not
cut short by the fraction-to-the-boundary rule. On the default 32-pose campaign this
takes 11 iterations instead of 15, and each is cheaper than with the adaptive µ
(whose quality-function search adds backsolves): ≈ 2.2 ms against 3.3 ms. An exact
Hessian is kept: a Gauss–Newton one (JᵀJ) is cheaper per evaluation but needs more
iterations here, and IPOPT's own cost per iteration (≈ 0.1 ms, outside the function
evaluations) dominates."""


@dataclass(frozen=True)
class BallbarProblem:
    """CasADi functions of the ball-bar problem for m poses.

    residual: (x[p], d_mm[3 x m], length_mm[m], center_mm[3], d0_mm[3]) → h_mm[m];
    jacobian: same inputs → (h_mm[m], J[m x p]) with J = ∂h/∂x in fit units;
    solver: IPOPT on z = x / X_SCALE, cost ½ Σ (h [µm])², parameters
    ``pack_parameters(d, l, q̄, d̄0)``, bounds 0 ≤ s_i ≤ 1 − cos 60°, |θ| ≤ 40°
    (built on its first call).
    All three are built on first use; numeric residual and jacobian calls for more
    than SYMBOLIC_MAX_POSES poses go to the vectorised ``calibration.ballbar_fits.lsq``.
    """

    n_poses: int
    fit_length_offset: bool
    residual: ca.Function | _LazyFunction
    jacobian: ca.Function | _LazyFunction
    solver: ca.Function | _LazyIpopt
    lbz: np.ndarray
    ubz: np.ndarray
    layout: FitLayout = FIT_LAYOUT

    @property
    def n_params(self) -> int:
        """Number of fit variables p (9, or 10 with δl)."""
        return self.layout.size(self.fit_length_offset)

    @property
    def names(self) -> tuple[str, ...]:
        """Names of the fit variables in order."""
        return self.layout.names(self.fit_length_offset)

    @property
    def scale(self) -> np.ndarray:
        """Typical magnitudes of this problem's variables (z = x / scale)."""
        return self.layout.typical(self.fit_length_offset)


def _residual_expr(
    x: ca.SX,
    d: ca.SX,
    length: ca.SX,
    centre: ca.SX,
    d0: ca.SX,
    fit_length_offset: bool,
    layout: FitLayout,
) -> ca.SX:
    """h_mm [m] of eq. 16 (one per pose) for symbolic x (fit units) and poses d [3 x m]."""
    dq = layout.dq_mm(x)
    dl = layout.dl_mm(x) if fit_length_offset else 0
    out = []
    for j in range(d.shape[1]):
        p = position_expr(x, d[:, j], d0, layout)
        out.append(ca.norm_2(p - (centre + dq)) - (length[j] + dl))
    return ca.vertcat(*out)


def pack_parameters(
    d_mm: ArrayLike, length_mm: ArrayLike, center_mm: ArrayLike, d0_mm: ArrayLike
) -> np.ndarray:
    """The solver's parameter vector [vec(dᵀ) (3m), l (m), q̄ (3), d̄0 (3)]."""
    d = np.asarray(d_mm, dtype=float)
    return np.concatenate(
        [d.reshape(-1), np.asarray(length_mm, dtype=float), np.ravel(center_mm), np.ravel(d0_mm)]
    )


def ballbar_nlp(
    n_poses: int, fit_length_offset: bool = False, layout: FitLayout = FIT_LAYOUT
) -> dict[str, ca.SX]:
    """The NLP {x: z, p: parameters, f: ½ Σ (h [µm])²} of eq. 17 on z = x / typical."""
    m = int(n_poses)
    nx = layout.size(fit_length_offset)
    z = ca.SX.sym("z", nx)
    par = ca.SX.sym("p", 3 * m + m + 6)
    d_par = ca.reshape(par[: 3 * m], 3, m)  # vec(dᵀ) row-major → columns are poses
    h_z = _residual_expr(
        z * ca.DM(layout.typical(fit_length_offset)),
        d_par,
        par[3 * m : 4 * m],
        par[4 * m : 4 * m + 3],
        par[4 * m + 3 :],
        fit_length_offset,
        layout,
    )
    return {"x": z, "p": par, "f": 0.5 * ca.sumsqr(_UM_PER_MM * h_z)}


def build_ballbar_problem(
    n_poses: int, fit_length_offset: bool = False, layout: FitLayout = FIT_LAYOUT
) -> BallbarProblem:
    """The problem for n_poses poses in a fit layout (default: the paper's s_i ≥ 0),
    built once per (n_poses, fit_length_offset, layout)."""
    if not isinstance(layout, FitLayout):
        raise InputError(f"layout: expected a FitLayout, got {type(layout).__name__}")
    return _cached_problem(int(n_poses), bool(fit_length_offset), layout)


class _LazyIpopt:
    """The IPOPT solver of one shape, built on first use (its symbolic Hessian takes
    ~30 ms a pose to build, and most users of a problem only need its Jacobian)."""

    def __init__(self, m: int, fit_length_offset: bool, layout: FitLayout) -> None:
        self._shape = (m, fit_length_offset, layout)

    def function(self) -> ca.Function:
        """The IPOPT casadi.Function itself (built once per shape)."""
        return _ipopt_solver(*self._shape)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return _ipopt_solver(*self._shape)(*args, **kwargs)

    def stats(self) -> dict:
        """IPOPT's statistics of the last solve."""
        return _ipopt_solver(*self._shape).stats()


@lru_cache(maxsize=16)
def _ipopt_solver(m: int, fit_length_offset: bool, layout: FitLayout) -> ca.Function:
    solver = compiled_ipopt_solver(m, fit_length_offset, layout)
    if solver is not None:
        return solver
    nlp = ballbar_nlp(m, fit_length_offset, layout)
    return ca.nlpsol("ballbar_ipopt", "ipopt", nlp, IPOPT_OPTIONS)


def compiled_ipopt_solver(
    m: int, fit_length_offset: bool = False, layout: FitLayout = FIT_LAYOUT
) -> ca.Function | None:
    """IPOPT on the problem of ``ballbar_nlp`` with compiled cost, gradient and Hessian,
    or None without a working C compiler (then the solver is ``ballbar_nlp``'s, whose
    functions run in CasADi's virtual machine).

    One pose's ½ h², h ∇h and ∇h ∇hᵀ + h ∇²h (in µm, per unit of z), compiled to C
    (``cpm_model.core.compiled_c``: built once per number of fit variables, layout and
    machine, ~1 s, then loaded from the cache), are summed over the m poses by a
    ``map``; IPOPT gets them as ``grad_f`` and ``hess_lag``. The same exact Hessian,
    summed in another order: on the default 32-pose campaign the same 11 iterations
    and z within 3e-11; its evaluations, a quarter to a half of the virtual machine's
    solve, take a tenth of that time.
    """
    from cpm_model.core.compiled_c import compile_function

    nx = layout.size(fit_length_offset)
    typical = ca.DM(layout.typical(fit_length_offset))
    z, d, length = ca.SX.sym("z", nx), ca.SX.sym("d_mm", 3), ca.SX.sym("length_mm")
    centre, d0 = ca.SX.sym("center_mm", 3), ca.SX.sym("d0_mm", 3)
    h = _UM_PER_MM * _residual_expr(z * typical, d, length, centre, d0, fit_length_offset, layout)
    grad = ca.gradient(h, z)
    hess = ca.triu(ca.mtimes(grad, grad.T) + h * ca.hessian(h, z)[0])
    inputs = [z, d, length, centre, d0]
    tag = f"{nx}_{layout.axes.symbol}"
    pose = ca.Function(f"ballbar_pose_{tag}", inputs, [0.5 * h**2, h * grad, hess])
    cost = ca.Function(f"ballbar_pose_cost_{tag}", inputs, [0.5 * h**2])
    # Finite-difference derivatives only so that CasADi can build the NLP's (unused)
    # sensitivity function; IPOPT calls the supplied gradient and Hessian.
    loaded = compile_function([pose, cost], f"cpm_ballbar_pose_{tag}", options={"enable_fd": True})
    if loaded is None:
        return None
    sums = loaded[pose.name()].map("ballbar_sums", "serial", m, [0, 3, 4], [0, 1, 2])
    cost_sum = loaded[cost.name()].map("ballbar_cost", "serial", m, [0, 3, 4], [0])
    zm, par = ca.MX.sym("z", nx), ca.MX.sym("p", 4 * m + 6)
    args = (
        zm,
        ca.reshape(par[: 3 * m], 3, m),  # vec(dᵀ) row-major → columns are poses
        ca.reshape(par[3 * m : 4 * m], 1, m),
        par[4 * m : 4 * m + 3],
        par[4 * m + 3 :],
    )
    f, g, triu_hess = sums(*args)
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", 0)
    options = {
        **IPOPT_OPTIONS,
        "grad_f": ca.Function("nlp_grad_f", [zm, par], [f, g], ["x", "p"], ["f", "grad_f_x"]),
        "hess_lag": ca.Function(
            "nlp_hess_l",
            [zm, par, lam_f, lam_g],
            [lam_f * triu_hess],
            ["x", "p", "lam_f", "lam_g"],
            ["triu_hess_gamma_x_x"],
        ),
        "calc_lam_p": False,
    }
    nlp = {"x": zm, "p": par, "f": cost_sum(*args)}
    return ca.nlpsol("ballbar_ipopt", "ipopt", nlp, options)


def _numeric(value: object) -> bool:
    return not isinstance(value, (ca.SX, ca.MX))


class _LazyFunction:
    """``residual`` or ``jacobian`` of one shape: the casadi.Function is built on first
    use (~10 ms a pose); numeric calls for more than SYMBOLIC_MAX_POSES poses are
    evaluated by ``calibration.ballbar_fits.lsq`` instead (equal to ~1e-13 mm; numpy
    arrays [m x 1] and [m x p] instead of DM), so that a large campaign never builds
    per-pose expressions. Other attributes (``map``,
    ``n_in``, …) are the Function's."""

    def __init__(self, m: int, fit_length_offset: bool, layout: FitLayout, jacobian: bool) -> None:
        self._shape = (m, fit_length_offset, layout)
        self._jacobian = jacobian

    def function(self) -> ca.Function:
        """The casadi.Function itself (built once per shape)."""
        return _sx_functions(*self._shape)[1 if self._jacobian else 0]

    def __call__(self, *args: Any) -> Any:
        if self._shape[0] > SYMBOLIC_MAX_POSES and len(args) == 5 and all(map(_numeric, args)):
            x, d, length, centre, d0 = (np.asarray(a, dtype=float) for a in args)
            layout = self._shape[2]
            model = ballbar_lsq.LinearBallbarModel(x.ravel(), centre, d0, layout)
            if self._jacobian:
                h, J = model.residuals_jacobian(d.T, length.ravel())
                return h[:, None], J
            return model.residuals_mm(d.T, length.ravel())[:, None]
        return self.function()(*args)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self.function(), name)


@lru_cache(maxsize=16)
def _sx_functions(
    m: int, fit_length_offset: bool, layout: FitLayout
) -> tuple[ca.Function, ca.Function]:
    nx = layout.size(fit_length_offset)
    x = ca.SX.sym("x", nx)
    d = ca.SX.sym("d_mm", 3, m)
    length = ca.SX.sym("length_mm", m)
    centre = ca.SX.sym("center_mm", 3)
    d0 = ca.SX.sym("d0_mm", 3)
    h = _residual_expr(x, d, length, centre, d0, fit_length_offset, layout)
    inputs = [x, d, length, centre, d0]
    names = ["x", "d_mm", "length_mm", "center_mm", "d0_mm"]
    residual = ca.Function("ballbar_residual", inputs, [h], names, ["h_mm"])
    jacobian = ca.Function("ballbar_jacobian", inputs, [h, ca.jacobian(h, x)], names, ["h_mm", "J"])
    return residual, jacobian


@lru_cache(maxsize=16)
def _cached_problem(m: int, fit_length_offset: bool, layout: FitLayout) -> BallbarProblem:
    fl = bool(fit_length_offset)
    residual = _LazyFunction(m, fl, layout, jacobian=False)
    jacobian = _LazyFunction(m, fl, layout, jacobian=True)
    axes = layout.axes
    lbx = layout.vector(axes.lower, -_THETA_MAX_RAD, -np.inf, -np.inf, fit_length_offset)
    ubx = layout.vector(axes.upper, _THETA_MAX_RAD, np.inf, np.inf, fit_length_offset)
    scale = layout.typical(fit_length_offset)
    return BallbarProblem(
        n_poses=m,
        fit_length_offset=fl,
        residual=residual,
        jacobian=jacobian,
        solver=_LazyIpopt(m, fl, layout),
        lbz=lbx / scale,
        ubz=ubx / scale,
        layout=layout,
    )
