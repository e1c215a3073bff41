"""Compliant equilibrium of the error chain: bending of the revolute joints and links.

Binding errors (those the rigid chain cannot assemble with) are taken up by small
elastic rotations. Every revolute joint J gets two bending DOF θ_J = (θ_x, θ_y) [rad]
about its home b_x, b_y (`cpm_model.kinematics.joint_frames`), through the point on its axis,
fixed in the link after the bearing (`ErrorChain.limb_ends_expr`). At readings d the
equilibrium minimises the elastic energy

    E = ½ Σ_J θ_Jᵀ K_J θ_J   [J]

over the nine passive angles and the eighteen θ, subject to the exact closure of both
loops (12 equations), by Newton steps on the KKT conditions (CasADi derivatives,
exact Hessian). The moment carried through joint J is τ_J = K_J θ_J [N·m].
`CompliantErrorChain.solve` is that reference solver; `CompliantErrorChain.equilibria`
runs the compiled equilibrium (`CompliantErrorChain.equilibrium_function`: the whole
fixed-step loop as generated C, the same equilibrium to 1e-9 mm) and falls back to
`solve` for a pose it leaves unsettled.

Stiffness K_J [2 x 2, N·m/rad, basis (b_x, b_y)] per joint, the optional guide and
actuator DOF, and the ``[stiffness]`` table: `cpm_model.machines.stiffness`. Loads (the
weights of the bodies and the payload, `cpm_model.machines.loads`) add their potential
energy V to E when given.

Stress-free pose: readings d_sf [mm] at which the chain is assembled without stress.
There the rigid least-squares assembly (`ErrorChain.assemble`) leaves a closure
misfit, which the welds absorb: the weld of limb k (k = 2, 3) is the relative
placement of its end in the platform frame F_1 at d_sf, (w_p [mm], w_r [rad]), and
the closure at any d is [R_1ᵀ(p_k − p_1) − w_p; L · vee(skew(R(w_r)ᵀ R_1ᵀ R_k))] = 0
(L = `ROTATION_SCALE_MM`). With d_sf = 0 and only axis errors (joint points exact at
home) the welds are exact (w = 0).

`CompliantErrorChain.response` is the first-order response at e = 0,
G(d) = ∂P/∂e [mm per unit of e: rad or mm], from the closure Jacobians: the KKT
system [[H, Aᵀ], [A, 0]] with H = diag(0, K), A = ∂c/∂(q, θ), and the closure
perturbation C_e(d) − Π⊥(d_sf) C_e(d_sf) (Π⊥ the projector off the rigid
assembly's range at d_sf, which the welds absorb).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.validation import frozen_vector, read_only
from cpm_model.joint_errors.chain import _LM_DAMPING as _RIGID_DAMPING
from cpm_model.joint_errors.chain import _MAX_STEP_RAD as _RIGID_MAX_STEP_RAD
from cpm_model.joint_errors.chain import (
    GEOMETRY_SIZE,
    ROTATION_SCALE_MM,
    ErrorChain,
    _symbolic_geometry,
    bind,
    content_key,
)
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.machines.stiffness import ChainStiffness

__all__ = ["CompliantErrorChain", "CompliantResponse", "CompliantSolution", "compliant_chain"]

_NEWTON_ITERATIONS = 30
_CLOSURE_TOL_MM = 1e-9
_MAX_WELD_RAD = 0.05
_RIGID_STEPS = 6
"""Damped Gauss–Newton steps of the rigid start in the compiled equilibrium."""
_KKT_STEPS = 12
"""Quasi-Newton KKT steps of the compiled equilibrium (linear rate ≈ 1e-3 to 1e-2)."""
_SETTLED_STEP = 1e-12
"""A compiled equilibrium is settled when its last step is below this [rad or mm]."""
_SKIP_STEP = 1e-13
_RIGID_SKIP_RAD = 1e-8
"""The rigid start stops after a step below this [rad] (the KKT steps polish it)."""
"""A step of the compiled equilibrium is skipped once the previous one was below this."""
_COMPILE_FLAGS = ("-O1", "-fPIC", "-shared")
_COMPILE_AFTER_POSES = 20000
"""`equilibria` builds the C library once a chain has solved this many poses."""


def _stiffness_sparsity(n_el: int) -> ca.Sparsity:
    """Pattern of K [n_el x n_el]: the nine 2 x 2 joint blocks, then a diagonal."""
    blocks = [ca.Sparsity.dense(2, 2)] * 9 + [ca.Sparsity.diag(n_el - 18)]
    return ca.diagcat(*blocks)


class _Parametric:
    """The functions shared by every compliant chain of one error model, chain
    settings, guide slots and loads (`CompliantErrorChain._parametric_functions`),
    the equilibrium's C library and the poses solved on them."""

    def __init__(self, functions: dict):
        self.functions = functions
        self.poses_solved = 0
        self._symbolic = self._library = None
        self._checked = False

    def library(self, chain, build: bool):
        """The compiled equilibrium (inputs + geometry, stiffness, k_ref), or None:
        looked up in the cache once, built when `build`."""
        if self._library is None and (build or not self._checked):
            from cpm_model.core.compiled_c import compile_function

            self._checked = True
            if self._symbolic is None:
                self._symbolic = chain._equilibrium_symbolic(parametric=True)
            fun = self._symbolic
            stem = f"cpm_compliant_equilibrium_{chain.chain.n_errors}_{chain._n_x}"
            library = compile_function([fun], stem, _COMPILE_FLAGS, build=build)
            self._library = None if library is None else library[fun.name()]
        return self._library


_PARAMETRIC: dict = {}
"""`_Parametric` per content key (error model, chain settings, guide slots, loads)."""


# ------------------------------------------------------------------ equilibrium
@dataclass(frozen=True)
class CompliantSolution:
    """Compliant equilibrium at readings d_mm [3] (base frame).

    platform_position_mm [3]; displacement_mm [3]: minus the error-free chain's
    platform (the plane model of the geometry); platform_rotation_rad [3]: rotation
    vector of the platform, base frame; q [9] passive angles; bending_rad [9 x 2]
    and joint_moment_Nm [9 x 2] = K_J θ_J (`stiffness.REVOLUTE_JOINTS`, basis b_x, b_y);
    energy_J; closure_mm: largest closure row left; iterations of Newton;
    actuator_force_N [3] along each prismatic axis and guide_moment_Nm [3 x 3] of each
    carriage about its b_x, b_y, axis (zero where the guides are rigid).
    """

    d_mm: np.ndarray
    platform_position_mm: np.ndarray
    displacement_mm: np.ndarray
    platform_rotation_rad: np.ndarray
    q: np.ndarray
    bending_rad: np.ndarray
    joint_moment_Nm: np.ndarray
    energy_J: float
    closure_mm: float
    iterations: int
    actuator_force_N: np.ndarray
    guide_moment_Nm: np.ndarray

    @property
    def max_joint_moment_Nm(self) -> float:
        """Largest |τ_J| over the nine joints [N·m]."""
        return float(np.max(np.linalg.norm(self.joint_moment_Nm, axis=1)))


@dataclass(frozen=True)
class CompliantResponse:
    """First-order response at e = 0 and readings d_mm [3], per unit of each error
    parameter (rad or mm): position_mm [3 x m] = ∂P/∂e (base frame), rotation_rad
    [3 x m] (platform rotation vector, base frame), joint_moment_Nm [9 x 2 x m]."""

    d_mm: np.ndarray
    position_mm: np.ndarray
    rotation_rad: np.ndarray
    joint_moment_Nm: np.ndarray


def _skippable(name, inputs, outputs, below: float) -> ca.Function:
    """(x, size, *data) → (x', size') of `outputs`, or (x, −1) without evaluating them
    when size ≤ below (CasADi conditional: only the branch taken runs)."""
    x, size, *data = inputs
    run = ca.Function(f"{name}_run", inputs, outputs)
    skip = ca.Function(f"{name}_skip", inputs, [x, ca.MX(-1.0)])
    switch = ca.Function.if_else(f"{name}_switch", skip, run)
    syms = [ca.MX.sym(f"in{k}", v.sparsity()) for k, v in enumerate(inputs)]
    return ca.Function(name, syms, switch(syms[1] <= below, *syms))


@lru_cache(maxsize=8)
def _null_space_solve(n_el: int) -> ca.Function:
    """(A [12 x (9 + n_el)], K [n_el x n_el] of `_stiffness_sparsity`, g [9 + n_el],
    c [12]) → (Δx, Δλ) solving [[H, Aᵀ], [A, 0]] [Δx; Δλ] = −[g; c], H = diag(0, K),
    through the passive angles' null space (SX, built once per size): A_q = Q [R; 0]
    (Householder), Q = [Q1, Q2]; A_qᵀΔλ = −g_q gives Δλ = −Q1 R⁻ᵀ g_q + Q2 μ; the
    bending rows Δy = K⁻¹(r − Bᵀμ) with B = Q2ᵀ A_y, r = −g_y + A_yᵀ Q1 R⁻ᵀ g_q; the
    closure's Q2 rows (B K⁻¹ Bᵀ) μ = B K⁻¹ r + Q2ᵀ c [3 x 3]; its Q1 rows
    Δq = −R⁻¹ Q1ᵀ (c + A_y Δy). K block diagonal makes this about a third of the
    operations of a Schur complement of the augmented H + ρAᵀA [n x n]."""
    sparsity = _stiffness_sparsity(n_el)
    a, k = ca.SX.sym("A", 12, 9 + n_el), ca.SX.sym("K", sparsity)
    g, c = ca.SX.sym("g", 9 + n_el), ca.SX.sym("c", 12)
    a_q, a_y = a[:, :9], a[:, 9:]
    reflectors, low = _householder(a_q)  # low: Rᵀ

    def q_t(b):  # Qᵀ b
        for k_, (v, beta) in enumerate(reflectors):
            head, tail = b[:k_], b[k_:]
            b = ca.vertcat(head, tail - beta * ca.dot(v, tail) * v)
        return b

    def q_(b):  # Q b
        for k_ in reversed(range(len(reflectors))):
            v, beta = reflectors[k_]
            head, tail = b[:k_], b[k_:]
            b = ca.vertcat(head, tail - beta * ca.dot(v, tail) * v)
        return b

    def k_inv(b):  # K⁻¹ b, b [n_el x j]
        rows = []
        for j in range(9):
            a11, a12 = k[2 * j, 2 * j], k[2 * j, 2 * j + 1]
            a21, a22 = k[2 * j + 1, 2 * j], k[2 * j + 1, 2 * j + 1]
            det = a11 * a22 - a12 * a21
            b1, b2 = b[2 * j, :], b[2 * j + 1, :]
            rows += [(a22 * b1 - a12 * b2) / det, (a11 * b2 - a21 * b1) / det]
        rows += [b[i, :] / k[i, i] for i in range(18, n_el)]
        return ca.vertcat(*rows)

    u = _lower_solve(low, -g[:9])  # R⁻ᵀ (−g_q)
    eye = ca.SX.eye(12)
    q2 = ca.horzcat(*[q_(eye[:, j]) for j in range(9, 12)])  # [12 x 3]
    lam0 = q_(ca.vertcat(u, ca.SX.zeros(3)))
    b = ca.mtimes(q2.T, a_y)  # [3 x n_el]
    r = -g[9:] - ca.mtimes(a_y.T, lam0)
    k_inv_bt, k_inv_r = k_inv(b.T), k_inv(r)
    s_chol = _cholesky(ca.mtimes(b, k_inv_bt))
    mu = _upper_solve(s_chol, _lower_solve(s_chol, ca.mtimes(b, k_inv_r) + ca.mtimes(q2.T, c)))
    d_y = k_inv_r - ca.mtimes(k_inv_bt, mu)
    t = q_t(c + ca.mtimes(a_y, d_y))[:9]
    d_q = -_upper_solve(low, t)  # R⁻¹ t
    d_lam = lam0 + ca.mtimes(q2, mu)
    return ca.Function(f"null_space_solve_{n_el}", [a, k, g, c], [ca.vertcat(d_q, d_y), d_lam])


def _rigid_step_function(residual: ca.Function) -> ca.Function:
    """(q [9], d_mm, e, *rest of residual's inputs) → (q − s Δ, s max |Δ|): one damped
    Gauss–Newton step on the rigid closure (r, ∂r/∂q) = residual(q, d_mm, e, ...),
    Δ = (J_qᵀJ_q + μI)⁻¹ J_qᵀ r by Cholesky, μ = 1e-12 + 1e-6 |r|² and the step cap
    s = min(1, 0.2 rad / max |Δ|) of `ErrorChain.solve` (SX)."""
    syms = [ca.SX.sym(residual.name_in(i), residual.sparsity_in(i)) for i in range(residual.n_in())]
    r, jq = residual(*syms)
    mu = _RIGID_DAMPING + 1e-6 * ca.sumsqr(r)
    low = _cholesky(ca.mtimes(jq.T, jq) + mu * ca.SX.eye(9))
    step = _upper_solve(low, _lower_solve(low, ca.mtimes(jq.T, r)))
    biggest = ca.mmax(ca.fabs(step))
    scale = ca.fmin(1.0, _RIGID_MAX_STEP_RAD / ca.fmax(biggest, 1e-300))
    return ca.Function("rigid_gn_step", syms, [syms[0] - scale * step, biggest * scale])


def _householder(a):
    """Householder QR of an SX matrix a [m x n] (m > n, full column rank): the
    reflectors [(v_k [m − k], β_k)] of Q = H_0 ⋯ H_{n−1}, H_k = I − β_k v_k v_kᵀ on
    rows k.., and the factor as `_cholesky`'s lower triangle of Rᵀ (low[i][j] = R[j][i])."""
    m, n = a.shape
    cols = [a[:, j] for j in range(n)]
    reflectors = []
    for k in range(n):
        x = cols[k][k:]
        alpha = -ca.if_else(x[0] >= 0, 1.0, -1.0) * ca.norm_2(x)
        v = ca.vertcat(x[0] - alpha, x[1:])
        beta = 2.0 / ca.dot(v, v)
        cols[k] = ca.vertcat(cols[k][:k], alpha, ca.SX.zeros(m - k - 1))
        for j in range(k + 1, n):
            tail = cols[j][k:]
            cols[j] = ca.vertcat(cols[j][:k], tail - beta * ca.dot(v, tail) * v)
        reflectors.append((v, beta))
    low = [[cols[j][i] if i <= j else ca.SX(0) for i in range(n)] for j in range(n)]
    return reflectors, low


def _cholesky(m):
    """Lower Cholesky factor [n x n] of a symmetric positive definite SX matrix m."""
    n = m.shape[0]
    low = [[ca.SX(0)] * n for _ in range(n)]
    for j in range(n):
        diag = m[j, j] - sum((low[j][k] * low[j][k] for k in range(j)), ca.SX(0))
        low[j][j] = ca.sqrt(diag)
        for i in range(j + 1, n):
            off = m[i, j] - sum((low[i][k] * low[j][k] for k in range(j)), ca.SX(0))
            low[i][j] = off / low[j][j]
    return low


def _lower_solve(low, b):
    """L⁻¹ b for the factor `low` of `_cholesky` and b [n x k] (SX)."""
    n = len(low)
    rows = []
    for i in range(n):
        acc = b[i, :]
        for k in range(i):
            acc = acc - low[i][k] * rows[k]
        rows.append(acc / low[i][i])
    return ca.vertcat(*rows)


def _upper_solve(low, b):
    """L⁻ᵀ b for the factor `low` of `_cholesky` and b [n x k] (SX)."""
    n = len(low)
    rows = [None] * n
    for i in reversed(range(n)):
        acc = b[i, :]
        for k in range(i + 1, n):
            acc = acc - low[k][i] * rows[k]
        rows[i] = acc / low[i][i]
    return ca.vertcat(*rows)


def _rotvec_matrix(w):
    """R(w) [3 x 3] of a small rotation vector w (series to θ⁴, |w| ≤ 0.05 rad)."""
    k = ca.skew(w)
    t2 = ca.dot(w, w)
    a = 1 - t2 / 6 + t2**2 / 120
    b = 0.5 - t2 / 24 + t2**2 / 720
    return ca.SX.eye(3) + a * k + b * ca.mtimes(k, k)


def _vee_skew(r):
    return 0.5 * ca.vertcat(r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1])


def _log_rotation(r: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(r).as_rotvec()


def _small_log_rotations(r: np.ndarray) -> np.ndarray:
    """Rotation vectors [n x 3] of the rotation matrices r [n x 3 x 3], each of angle <
    60°: v = vee(r − rᵀ)/2 = sin φ · n, φ = arcsin |v| (exact, no cancellation at
    small angles); larger angles through `_log_rotation`."""
    v = 0.5 * np.stack(
        [r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]], axis=1
    )
    s = np.sqrt(np.einsum("ni,ni->n", v, v))
    trace = r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2]
    out = np.empty_like(v)
    for k in range(len(r)):
        sk = float(s[k])
        if trace[k] < 2.0 or not math.isfinite(sk):
            out[k] = _log_rotation(r[k])
        else:
            out[k] = v[k] if sk == 0.0 else v[k] * (math.asin(sk) / sk)
    return out


def _bound_function(name: str) -> property:
    """A read-only attribute: the shared function `name` with the chain's numbers
    (`CompliantErrorChain._function`)."""
    return property(lambda self: self._function(name))


class CompliantErrorChain:
    """Compliant equilibria of `chain` with `stiffness` (module docstring)."""

    def __init__(self, chain: ErrorChain, stiffness: ChainStiffness, loads=None):
        from cpm_model.machines.loads import MachineLoads

        if loads is not None and not isinstance(loads, MachineLoads):
            raise InputError(f"loads: expected MachineLoads or None, got {type(loads).__name__}")
        self.loads = loads
        if not isinstance(chain, ErrorChain):
            raise InputError(f"chain: expected an ErrorChain, got {type(chain).__name__}")
        if not isinstance(stiffness, ChainStiffness):
            raise InputError(
                f"stiffness: expected a ChainStiffness, got {type(stiffness).__name__}"
            )
        self.chain = chain
        self.stiffness = stiffness
        k = stiffness.joint_matrices(chain.geometry)
        self.joint_stiffness_Nm_per_rad = read_only(k)
        self._k_ref = float(np.mean(np.trace(k, axis1=1, axis2=2)) / 2.0)
        # elastic DOF y = [θ (18), guide DOF (axial δ [mm] x3 if declared, carriage
        # rotations [rad] x9 if declared)]; energy ½ yᵀ K y [J]
        self._guide_slots = stiffness.guide_slots()
        n_el = 18 + len(self._guide_slots)
        self._k_matrix = np.zeros((n_el, n_el))
        for j in range(9):
            self._k_matrix[2 * j : 2 * j + 2, 2 * j : 2 * j + 2] = k[j]
        for n, (_, value) in enumerate(self._guide_slots):
            self._k_matrix[18 + n, 18 + n] = value
        self._n_x = 9 + n_el
        from cpm_model.kinematics.plane_model import PlaneModel

        self._plane = PlaneModel(chain.geometry.plane_params())
        sparsity = _stiffness_sparsity(n_el)
        self._stiffness_values = read_only(
            np.asarray(ca.project(ca.DM(self._k_matrix / self._k_ref), sparsity).nonzeros())
        )
        slots = tuple(slot for slot, _ in self._guide_slots)
        key = content_key(chain.parametric_key, slots, loads)
        shared = _PARAMETRIC.get(key)
        if shared is None:
            shared = _PARAMETRIC[key] = _Parametric(self._parametric_functions(sparsity))
        self._shared = shared
        g, k, k_ref = chain.geometry_values, self._stiffness_values, self._k_ref
        self._parameters = (g, k, np.array([k_ref]))
        self._bound: dict[str, ca.Function] = {}
        self._runs: dict = {}  # the equilibrium's BufferedFunction per function
        self._symbolic = None  # the equilibrium in the virtual machine, built on demand

    _BINDINGS = {  # shared function → how many of (geometry, stiffness, k_ref) it takes
        "compliant_kkt": 3,
        "compliant_platform": 1,
        "compliant_closure": 1,
        "weight_potential": 1,
        "weld_placements": 1,
        "compliant_linear": 1,
    }

    def _function(self, name: str) -> ca.Function:
        """The shared function `name` with this chain's numbers (bound on first use)."""
        fun = self._bound.get(name)
        if fun is None:
            if name == "weight_potential_gradient":
                values = (self._parameters[0], self._parameters[2])
            else:
                values = self._parameters[: self._BINDINGS[name]]
            fun = self._bound[name] = bind(self._shared.functions[name], *values)
        return fun

    _kkt = _bound_function("compliant_kkt")
    _out = _bound_function("compliant_platform")
    _closure = _bound_function("compliant_closure")
    _potential = _bound_function("weight_potential")
    _potential_gradient = _bound_function("weight_potential_gradient")
    _rel = _bound_function("weld_placements")
    _lin = _bound_function("compliant_linear")

    def _parametric_functions(self, sparsity) -> dict[str, ca.Function]:
        """The chain's compliant functions with the geometry g [GEOMETRY_SIZE]
        (`error_chain.geometry_vector`), the scaled stiffness K / k_ref (nonzeros of
        `_stiffness_sparsity`) and k_ref as inputs: built once per error model, chain
        settings, guide slots and loads (`_PARAMETRIC`), bound to each chain's numbers."""
        chain = self.chain
        m = chain.n_errors
        n_el = self._n_x - 9
        geometry = ca.SX.sym("geometry", GEOMETRY_SIZE)
        geo = _symbolic_geometry(geometry)
        k_scaled, k_ref = ca.SX.sym("stiffness", sparsity), ca.SX.sym("k_ref")
        q, y, lam = ca.SX.sym("q", 9), ca.SX.sym("y", n_el), ca.SX.sym("lambda", 12)
        d, e, w = ca.SX.sym("d_mm", 3), ca.SX.sym("e", m), ca.SX.sym("weld", 12)
        x = ca.vertcat(q, y)
        guide = None
        if self._guide_slots:
            entries = [ca.SX(0)] * 12
            for n, (slot, _) in enumerate(self._guide_slots):
                entries[slot] = y[18 + n]
            guide = ca.vertcat(*entries)

        def closure(bending, guides, welds):
            ends = chain._limbs(q, d, e, bending, guides, geo=geo)
            r1, p1 = ends[0]
            rows, rel = [], []
            for n, (rk, pk) in enumerate(ends[1:]):
                p_rel = ca.mtimes(r1.T, pk - p1)
                r_rel = ca.mtimes(r1.T, rk)
                rel += [p_rel, ca.reshape(r_rel, 9, 1)]
                wp, wr = welds[6 * n : 6 * n + 3], welds[6 * n + 3 : 6 * n + 6]
                rot = ca.mtimes(_rotvec_matrix(wr).T, r_rel)
                rows += [p_rel - wp, ROTATION_SCALE_MM * _vee_skew(rot)]
            return ca.vertcat(*rows), ca.vertcat(*rel), ends[0]

        c, _, (r1, p1) = closure(y[:18], guide, w)
        energy = 0.5 * ca.dot(y, ca.mtimes(k_scaled, y))
        if self.loads is not None:  # the weights' potential [J], scaled as the energy
            motions: dict = {}
            chain._limbs(q, d, e, y[:18], guide, bodies=motions, geo=geo)
            motions["platform"] = motions["limb1_link3"]
            potential = self.loads.potential_J(motions)
            energy = energy + potential / k_ref
        else:
            potential = ca.SX(0)
        grad_potential = ca.gradient(potential / k_ref, x)
        out = {
            "weight_potential": ca.Function("weight_potential", [x, d, e, geometry], [potential]),
            "weight_potential_gradient": ca.Function(
                "weight_potential_gradient", [x, d, e, geometry, k_ref], [grad_potential]
            ),
        }
        lagrangian = energy + ca.dot(lam, c)
        f = ca.vertcat(ca.gradient(lagrangian, x), c)
        z = ca.vertcat(x, lam)
        out["compliant_kkt"] = ca.Function(
            "compliant_kkt", [z, d, e, w, geometry, k_scaled, k_ref], [f, ca.jacobian(f, z)]
        )
        out["compliant_platform"] = ca.Function(
            "compliant_platform", [x, d, e, geometry], [p1, ca.reshape(r1, 9, 1)]
        )
        out["compliant_closure"] = ca.Function(
            "compliant_closure", [x, d, e, w, geometry], [c, p1, ca.reshape(r1, 9, 1)]
        )
        _, rel, _ = closure(ca.DM.zeros(18), None, w)
        out["weld_placements"] = ca.Function("weld_placements", [q, d, e, geometry], [rel])
        rot = _vee_skew(r1)  # rotation vector to first order at R_1 = I
        out["compliant_linear"] = ca.Function(
            "compliant_linear",
            [x, d, e, w, geometry],
            [ca.jacobian(c, x), ca.jacobian(c, e), ca.jacobian(p1, x), ca.jacobian(p1, e)]
            + [ca.jacobian(rot, x), ca.jacobian(rot, e)],
        )
        out["compliant_kkt_step"] = self._kkt_step_function(
            x, lam, d, e, w, c, grad_potential, (geometry, k_scaled, k_ref)
        )
        return out

    def _kkt_step_function(self, x, lam, d, e, w, c, grad_potential, parameters) -> ca.Function:
        """One quasi-Newton step on the KKT conditions (SX, `_null_space_solve`):
        (z, d, e, weld, geometry, stiffness, k_ref) → (z + Δz, max |Δx|);
        `equilibrium_function`."""
        nx = self._n_x
        a = ca.densify(ca.jacobian(c, x))
        k_scaled = parameters[1]  # H = diag(0, K) scaled
        grad = ca.vertcat(ca.SX.zeros(9), ca.mtimes(k_scaled, x[9:])) + grad_potential
        grad = grad + ca.mtimes(a.T, lam)
        # the exact KKT step of H (A_q has full column rank), through the null space
        # of A_qᵀ: `_null_space_solve`
        d_x, d_lam = _null_space_solve(nx - 9)(a, k_scaled, grad, c)
        z = ca.vertcat(x, lam)
        step = ca.vertcat(d_x, d_lam)
        return ca.Function(
            "compliant_kkt_step", [z, d, e, w, *parameters], [z + step, ca.mmax(ca.fabs(d_x))]
        )

    def _guide_loads(self, g) -> tuple[np.ndarray, np.ndarray]:
        """(actuator force [3, N], carriage moments [3 x 3, N·m] about b_x, b_y, axis)."""
        force, moment = np.zeros(3), np.zeros((3, 3))
        for n, (slot, value) in enumerate(self._guide_slots):
            limb, k = divmod(slot, 4)
            if k == 0:
                force[limb] = value * g[n] * 1e3  # k [N/µm] · δ [µm]
            else:
                moment[limb, k - 1] = value * g[n]
        return force, moment

    # ------------------------------------------------------------ stress-free welds
    def weld_offsets(self, e=None, stress_free_mm=None) -> np.ndarray:
        """Weld placements [12]: (w_p [mm], w_r [rad]) of limbs 2, 3 in F_1 at the
        rigid least-squares assembly at the stress-free readings (default: the
        stiffness's stress_free_mm) with errors e."""
        e = self.chain._e(e)
        d_sf = self._stress_free(stress_free_mm)
        q = self.chain.assemble(d_sf, e).q
        rel = np.asarray(self._rel(q, d_sf, e)).ravel()
        out = []
        for n in range(2):
            block = rel[12 * n : 12 * n + 12]
            wr = _log_rotation(block[3:].reshape(3, 3, order="F"))
            if np.linalg.norm(wr) > _MAX_WELD_RAD:
                raise InputError(
                    f"stress-free assembly at d_mm = {d_sf.tolist()}: weld rotation "
                    f"{np.linalg.norm(wr):.3g} rad exceeds {_MAX_WELD_RAD} (small-error model)"
                )
            out += [block[:3], wr]
        return np.concatenate(out)

    def _stress_free(self, stress_free_mm) -> np.ndarray:
        if stress_free_mm is None:
            return np.array(self.stiffness.stress_free_mm)
        return np.array(frozen_vector(stress_free_mm, 3, "stress_free_mm"))

    # ------------------------------------------------------------ nonlinear solve
    def _rigid_q(self, d, e, q_init) -> np.ndarray:
        if q_init is None:
            return self.chain.assemble(d, e).q
        return self.chain.solve(d, e, q_init).q

    def solve(
        self, d_mm, e=None, stress_free_mm=None, *, welds=None, q_init=None
    ) -> CompliantSolution:
        """Equilibrium at readings d_mm [3] with errors e; stress-free readings
        stress_free_mm (default: the stiffness's); `welds` [12] from `weld_offsets`
        skips recomputing them; q_init [9] warm-starts the rigid assembly that starts
        Newton (default: from home). Raises ConvergenceError if Newton does not settle."""
        e = self.chain._e(e)
        d = np.array(frozen_vector(d_mm, 3, "d_mm"))
        w = self.weld_offsets(e, stress_free_mm) if welds is None else np.asarray(welds, float)
        q0 = self._rigid_q(d, e, q_init)
        nx = self._n_x
        z = np.concatenate([q0, np.zeros(nx - 9), np.zeros(12)])
        iterations = 0
        for iterations in range(1, _NEWTON_ITERATIONS + 1):  # noqa: B007 (count reported)
            f, jac = (np.asarray(v) for v in self._kkt(z, d, e, w))
            step = np.linalg.solve(jac, -f.ravel())
            z = z + step
            if np.max(np.abs(step[:nx])) < 1e-15:
                break
        f, _ = self._kkt(z, d, e, w)
        closure = float(np.max(np.abs(np.asarray(f).ravel()[nx:])))
        if not closure <= _CLOSURE_TOL_MM:
            raise ConvergenceError(
                f"compliant equilibrium: closure {closure:.3g} mm left at d_mm = {d.tolist()}"
            )
        x = z[:nx]
        p, r = (np.asarray(v).ravel() for v in self._out(x, d, e))
        return self._solution(
            d, x, p, _log_rotation(r.reshape(3, 3, order="F")), closure, iterations
        )

    def _solution(self, d, x, p, rotation, closure, iterations, plane_mm=None):
        """CompliantSolution at d of x, p, rotation (plane_mm: the plane model's P at
        d, when computed already)."""
        plane_mm = self._plane.forward(d) if plane_mm is None else plane_mm
        theta = x[9:27].reshape(9, 2)
        moment = np.einsum("jab,jb->ja", self.joint_stiffness_Nm_per_rad, theta)
        guide = self._guide_loads(x[27:])
        return CompliantSolution(
            d_mm=read_only(d),
            platform_position_mm=read_only(p),
            displacement_mm=read_only(p - plane_mm),
            platform_rotation_rad=read_only(rotation),
            q=read_only(x[:9]),
            bending_rad=read_only(theta),
            joint_moment_Nm=read_only(moment),
            energy_J=float(0.5 * x[9:] @ self._k_matrix @ x[9:]),
            actuator_force_N=read_only(guide[0]),
            guide_moment_Nm=read_only(guide[1]),
            closure_mm=closure,
            iterations=int(iterations),
        )

    def equilibria(
        self, d_rows_mm, e=None, stress_free_mm=None, *, compiled=None, welds=None
    ) -> list[CompliantSolution]:
        """`solve` at every row of d_rows_mm [n x 3], welds computed once (or given:
        `welds` [12] from `weld_offsets`), each start warm-started from the previous
        pose's answer.

        compiled: None (default) runs the steps of `equilibrium_function` as C when
        its library is in the cache or once this chain has solved `_COMPILE_AFTER_POSES`
        poses (a build takes 5–30 s, the C steps save ≈ 0.5 ms a pose), else the same
        steps in CasADi's virtual machine; True requires the C library (built now);
        False always `solve` (the reference). A pose these steps leave unsettled (last
        step above 1e-12 or closure above 1e-9 mm) is solved again by `solve`, which
        raises ConvergenceError as it does alone. On the compiled path `iterations`
        counts the quasi-Newton steps taken (they stop after a step below 1e-13).
        """
        if compiled is not None and not isinstance(compiled, bool):
            raise InputError(f"compiled: expected None, True or False, got {compiled!r}")
        e = self.chain._e(e)
        w = self.weld_offsets(e, stress_free_mm) if welds is None else np.asarray(welds, float)
        n_rows = len(np.atleast_2d(d_rows_mm))
        runner = None
        if compiled is True:
            runner = self._runner(True)
            if runner is None:
                raise InputError(
                    "compiled=True: no working C compiler (tried $CC, then cc); install "
                    "one or pass compiled=None to fall back to the virtual machine"
                )
        elif compiled is None:
            self._shared.poses_solved += n_rows
            build = self._shared.poses_solved >= _COMPILE_AFTER_POSES
            runner = self._runner(True, build=build) or self._runner(False)
        rows = [np.array(frozen_vector(d, 3, "d_mm")) for d in np.atleast_2d(d_rows_mm)]
        out, q = [], None
        if runner is None:
            for d in rows:
                out.append(self.solve(d, e, welds=w, q_init=q))
                q = out[-1].q
            return out
        from cpm_model.core.compiled_c import BufferedFunction

        fun, extra = runner
        run = self._runs.get(id(fun))
        if run is None or run.fun is not fun:  # one buffer per function, kept
            run = self._runs[id(fun)] = BufferedFunction(fun)
        n_rows, nx = len(rows), self._n_x
        x, p, r = np.empty((n_rows, nx)), np.empty((n_rows, 3)), np.empty((n_rows, 9))
        closure, iterations = np.empty(n_rows), np.zeros(n_rows, dtype=int)
        unsettled: dict[int, CompliantSolution] = {}  # solved by `solve` instead
        for n, d in enumerate(rows):
            if q is None:  # from home along the straight path, as `ErrorChain.assemble`
                q = np.zeros(9)
                for t in np.linspace(0.0, 1.0, 9)[1:-1]:
                    q = run(q, t * d, e, w, 0.0, *extra)[0][:9]
            z, steps, gap, p[n], r[n] = run(q, d, e, w, 1.0, *extra)
            taken = steps[steps >= 0.0]
            # settled: last step ≤ _SETTLED_STEP and closure ≤ 1e-9 mm
            if taken.size and taken[-1] <= _SETTLED_STEP and gap[0] <= _CLOSURE_TOL_MM:
                if np.isfinite(z).all():
                    x[n], closure[n], iterations[n] = z[:nx], gap[0], taken.size
                    q = z[:9]
                    continue
            unsettled[n] = self.solve(d, e, welds=w, q_init=q)
            q = unsettled[n].q
        return self._solutions(rows, x, p, r, closure, iterations, unsettled)

    def _solutions(self, rows, x, p, r, closure, iterations, unsettled) -> list:
        """The CompliantSolution of every row from the stacked outputs of the compiled
        steps (x [n x n_x], p [n x 3], r [n x 9] column-major rotations, closure [n],
        iterations [n]), all rows at once; `unsettled` {row: solution} replace theirs.
        The solutions' arrays are read-only views of the stacked ones."""
        n = len(rows)
        d = np.reshape(rows, (n, 3))
        displacement = p - self._plane.forward(d)
        theta = x[:, 9:27].reshape(n, 9, 2)
        moment = np.einsum("jab,njb->nja", self.joint_stiffness_Nm_per_rad, theta)
        energy = [float(0.5 * y @ self._k_matrix @ y) for y in x[:, 9:]]
        force, guide_moment = np.zeros((n, 3)), np.zeros((n, 3, 3))
        for k, (slot, value) in enumerate(self._guide_slots):
            limb, axis = divmod(slot, 4)
            if axis == 0:
                force[:, limb] = value * x[:, 27 + k] * 1e3  # k [N/µm] · δ [µm]
            else:
                guide_moment[:, limb, axis - 1] = value * x[:, 27 + k]
        rotation = _small_log_rotations(r.reshape(n, 3, 3).transpose(0, 2, 1))
        for arr in (d, x, p, displacement, moment, force, guide_moment, rotation):
            arr.setflags(write=False)
        return [
            unsettled[k]
            if k in unsettled
            else CompliantSolution(
                d_mm=d[k],
                platform_position_mm=p[k],
                displacement_mm=displacement[k],
                platform_rotation_rad=rotation[k],
                q=x[k, :9],
                bending_rad=theta[k],
                joint_moment_Nm=moment[k],
                energy_J=energy[k],
                actuator_force_N=force[k],
                guide_moment_Nm=guide_moment[k],
                closure_mm=float(closure[k]),
                iterations=int(iterations[k]),
            )
            for k in range(n)
        ]

    def _runner(self, compiled: bool, *, build: bool = True):
        """(function, trailing inputs) of the equilibrium: compiled, the shared library
        of `_Parametric.library` with this chain's (geometry, stiffness, k_ref), or None
        without one; else this chain's function in CasADi's virtual machine, no
        trailing inputs."""
        if not compiled:
            if self._symbolic is None:
                self._symbolic = self._equilibrium_symbolic(parametric=False)
            return self._symbolic, ()
        library = self._shared.library(self, build)
        return None if library is None else (library, self._parameters)

    def equilibrium_function(self, compiled: bool = True, *, build: bool = True):
        """The compliant equilibrium as one CasADi function:
        (q0 [9], d_mm [3], e [m], weld [12], newton [1]: 0 skips every KKT step) →
        (z [n_x + 12] = passive angles, elastic DOF, scaled multipliers; step_max [K]
        per quasi-Newton step, −1 where skipped; closure_mm [1]; platform_position_mm
        [3]; platform rotation [9, column-major], base frame).

        From the warm start q0, `_RIGID_STEPS` damped Gauss–Newton steps assemble the
        rigid chain (Levenberg–Marquardt damping and step cap of `ErrorChain.solve`),
        then up to `_KKT_STEPS` Newton steps on the KKT conditions of `solve` start
        from zero bending and multipliers, with the Hessian of the Lagrangian replaced
        by that of the energy, diag(0, K): the residual is exact, so the fixed point is
        `solve`'s equilibrium; the rate is linear (≈ |λ ∇²c| / K, measured 1e-3 to
        1e-2 a step for 0.1–1° twists). Each step is skipped once the previous one was
        below 1e-13 (rigid: 1e-8 rad), and the step solves the KKT system in the null
        space of A_qᵀ (`_null_space_solve`: Householder QR of A_q, K's 2 x 2 blocks
        inverted, a 3 x 3 Cholesky). compiled: generated C
        of one library for every chain of this error model, chain settings, guide
        slots and loads, the geometry and stiffness its inputs
        (`cpm_model.core.compiled_c.compile_function`, cached; with build False only a library
        already in the cache), here with this chain's numbers fixed; None when there is
        none. False: this chain's function in CasADi's virtual machine.
        """
        if not compiled:
            return self._runner(False)[0]
        runner = self._runner(True, build=build)
        if runner is None:
            return None
        fun, extra = runner
        n_free = fun.n_in() - len(extra)
        syms = [ca.MX.sym(fun.name_in(i), fun.sparsity_in(i)) for i in range(n_free)]
        fixed = [
            ca.DM(fun.sparsity_in(n_free + i), ca.DM(np.asarray(v, dtype=float)))
            for i, v in enumerate(extra)
        ]
        names_out = [fun.name_out(i) for i in range(fun.n_out())]
        return ca.Function(
            fun.name(),
            syms,
            fun.call([*syms, *fixed]),
            [fun.name_in(i) for i in range(n_free)],
            names_out,
        )

    def _equilibrium_symbolic(self, parametric: bool) -> ca.Function:
        """The equilibrium (`equilibrium_function`) as an MX function: parametric, of
        the shared functions with (geometry, stiffness, k_ref) as its last inputs
        (the library's source); else of this chain's bound functions."""
        nx, m = self._n_x, self.chain.n_errors
        q0, d = ca.MX.sym("q0", 9), ca.MX.sym("d_mm", 3)
        e, w = ca.MX.sym("e", m), ca.MX.sym("weld", 12)
        shared = self._shared.functions
        if parametric:
            step_fun = shared["compliant_kkt_step"]
            extras = [
                ca.MX.sym("geometry", GEOMETRY_SIZE),
                ca.MX.sym("stiffness", step_fun.sparsity_in(5)),
                ca.MX.sym("k_ref"),
            ]
            g = extras[0]

            rigid_fun = _rigid_step_function(self.chain.parametric["closure"])

            def rigid_step(q, d, e):
                return rigid_fun(q, d, e, g)

            def kkt_step(z, d, e, w):
                return step_fun(z, d, e, w, *extras)

            def closure(x, d, e, w):
                return shared["compliant_closure"](x, d, e, w, g)

        else:
            extras = []
            rigid_step = _rigid_step_function(self.chain._residual)
            kkt_step = bind(shared["compliant_kkt_step"], *self._parameters)
            closure = self._closure
        data = [d, e, w, *extras]
        # one rigid step and one KKT step, each skipped (identity) once the previous
        # step was below _SKIP_STEP: a conditional, only the branch taken runs
        q, size = ca.MX.sym("q", 9), ca.MX.sym("size")
        rigid = _skippable("rigid_step", [q, size, *data], rigid_step(q, d, e), _RIGID_SKIP_RAD)
        z = ca.MX.sym("z", nx + 12)
        newton = _skippable("kkt_step", [z, size, *data], kkt_step(z, d, e, w), _SKIP_STEP)

        q, size = q0, ca.MX(1.0)
        for _ in range(_RIGID_STEPS):
            q, size = rigid(q, size, *data)
        newton_on = ca.MX.sym("newton")  # 0: the rigid start only (every KKT step skipped)
        z, steps = ca.vertcat(q, ca.MX.zeros(nx - 9 + 12)), []
        size = ca.if_else(newton_on > 0, 1.0, -1.0)
        for _ in range(_KKT_STEPS):
            z, size = newton(z, size, *data)
            steps.append(size)
        c, p, r = closure(z[:nx], d, e, w)
        names = ["q0", "d_mm", "e", "weld", "newton"]
        return ca.Function(
            "compliant_equilibrium",
            [q0, d, e, w, newton_on, *extras],
            [z, ca.vertcat(*steps), ca.mmax(ca.fabs(c)), p, r],
            names + ["geometry", "stiffness", "k_ref"][: len(extras)],
            ["z", "step_max", "closure_mm", "platform_position_mm", "platform_rotation"],
        )

    # ------------------------------------------------------------ first order
    def response(self, d_mm, stress_free_mm=None) -> CompliantResponse:
        """First-order response at e = 0 (module docstring), readings d_mm [3]."""
        return self.responses(np.reshape(d_mm, (1, 3)), stress_free_mm)[0]

    def _stress_free_misfit(self, stress_free_mm) -> np.ndarray:
        """The part of the stress-free pose's closure misfit the rigid joints cannot
        take up (what the welds absorb), the same for every reading."""
        d_sf = self._stress_free(stress_free_mm)
        e0, w0 = np.zeros(self.chain.n_errors), np.zeros(12)
        x_sf = np.concatenate([self.chain.assemble(d_sf, e0).q, np.zeros(self._n_x - 9)])
        a_sf, c_sf, *_ = (np.asarray(v) for v in self._lin(x_sf, d_sf, e0, w0))
        a_q = a_sf[:, :9]
        return c_sf - a_q @ np.linalg.lstsq(a_q, c_sf, rcond=None)[0]

    def _rigid_path(self, d_rows_mm):
        """(reading [3], rigid assembly q) along the rows of d_rows_mm [n x 3], each
        assembly warm-started from the previous one."""
        q, e0 = None, np.zeros(self.chain.n_errors)
        for d in np.atleast_2d(np.asarray(d_rows_mm, dtype=float)):
            q = self._rigid_q(np.array(frozen_vector(d, 3, "d_mm")), e0, q)
            yield d, q

    def responses(self, d_rows_mm, stress_free_mm=None) -> list[CompliantResponse]:
        """`response` at every row of d_rows_mm [n x 3] (stress-free term computed once,
        rigid assemblies warm-started from the previous pose)."""
        unabsorbed = self._stress_free_misfit(stress_free_mm)
        return [
            self._response_at(d, q, c_sf_unabsorbed=unabsorbed)
            for d, q in self._rigid_path(d_rows_mm)
        ]

    def split_responses(
        self, d_rows_mm, stress_free_mm=None
    ) -> list[tuple[CompliantResponse, CompliantResponse]]:
        """`responses` split for errors that change with the reading: at each row of
        d_rows_mm [n x 3], (the response to the error present at d, the response to
        the error present at the stress-free pose, which the welds absorb). For
        errors e(d), δP(d) = first.position_mm @ e(d) + second.position_mm @ e(d_sf);
        for a constant e the sum is `responses`."""
        unabsorbed = self._stress_free_misfit(stress_free_mm)
        out = []
        for d, q in self._rigid_path(d_rows_mm):
            at_d = self._response_at(d, q, c_sf_unabsorbed=np.zeros_like(unabsorbed))
            full = self._response_at(d, q, c_sf_unabsorbed=unabsorbed)
            at_sf = CompliantResponse(
                d_mm=at_d.d_mm,
                position_mm=read_only(full.position_mm - at_d.position_mm),
                rotation_rad=read_only(full.rotation_rad - at_d.rotation_rad),
                joint_moment_Nm=read_only(full.joint_moment_Nm - at_d.joint_moment_Nm),
            )
            out.append((at_d, at_sf))
        return out

    def _first_order(self, d_rows_mm, columns):
        """At every row of d_rows_mm, (p_x δx, w_x δx) for the KKT solves
        [[H, Aᵀ], [A, 0]] [δx; λ] = [b; 0] at the rigid assembly (e = 0), b the columns
        of columns(x0, d, p_x, w_x) [n_x x k] (scaled energy units)."""
        e0, w0 = np.zeros(self.chain.n_errors), np.zeros(12)
        nx = self._n_x
        out = []
        for d, q in self._rigid_path(d_rows_mm):
            x0 = np.concatenate([q, np.zeros(nx - 9)])
            a, _, p_x, _, w_x, _ = (np.asarray(v) for v in self._lin(x0, d, e0, w0))
            b = np.asarray(columns(x0, d, p_x, w_x), dtype=float).reshape(nx, -1)
            kkt = np.zeros((nx + 12, nx + 12))
            kkt[9:nx, 9:nx] = self._k_matrix / self._k_ref
            kkt[:nx, nx:] = a.T
            kkt[nx:, :nx] = a
            rhs = np.vstack([b, np.zeros((12, b.shape[1]))])
            dx = np.linalg.solve(kkt, rhs)[:nx]
            out.append((p_x @ dx, w_x @ dx))
        return out

    def weight_responses(self, d_rows_mm) -> list[tuple[np.ndarray, np.ndarray]]:
        """First-order deflection under the chain's loads at e = 0: at every row of
        d_rows_mm [n x 3], (position [3, mm], rotation vector [3, rad]) of the platform,
        base frame, from one KKT solve [[H, Aᵀ], [A, 0]] [δx; λ] = [−∇V; 0] at the
        rigid assembly (H = diag(0, K), V the weights' potential). Linear in the loads:
        the terms of second order (|δ| times the rotations, ~1e-3 relative) are left
        out; `equilibria` solves the full equilibrium."""
        if self.loads is None:
            raise InputError("weight_responses: the chain has no loads (pass loads=)")
        e0 = np.zeros(self.chain.n_errors)

        def gradient(x0, d, p_x, w_x):
            return -np.asarray(self._potential_gradient(x0, d, e0)).ravel()

        return [(p[:, 0], w[:, 0]) for p, w in self._first_order(d_rows_mm, gradient)]

    def platform_compliance(self, d_rows_mm, *, with_weight: bool = False) -> list:
        """First-order compliance of the platform at e = 0 and every row of d_rows_mm
        [n x 3]: C [6 x 6] with [δp [mm]; δω [rad]] = C [F [N]; M [N·m]] for a force F
        at the platform point P and a moment M (all base frame), the readings held
        (actuators and guides as the stiffness declares). with_weight: (C, the
        `weight_responses` position [3, mm]) at every row, from the same solves."""
        e0 = np.zeros(self.chain.n_errors)

        def wrench(x0, d, p_x, w_x):  # −∇V of V = −(1e-3 F·p + M·ω) [J], scaled
            cols = np.hstack([1e-3 * p_x.T, w_x.T]) / self._k_ref
            if not with_weight:
                return cols
            grad = np.asarray(self._potential_gradient(x0, d, e0)).reshape(-1, 1)
            return np.hstack([cols, -grad])

        out = []
        for p, w in self._first_order(d_rows_mm, wrench):
            c = np.vstack([p[:, :6], w[:, :6]])
            out.append((c, p[:, 6]) if with_weight else c)
        return out

    def _response_at(self, d, q, c_sf_unabsorbed) -> CompliantResponse:
        e0, w0 = np.zeros(self.chain.n_errors), np.zeros(12)
        nx = self._n_x
        x0 = np.concatenate([q, np.zeros(nx - 9)])
        a, c_e, p_x, p_e, w_x, w_e = (np.asarray(v) for v in self._lin(x0, d, e0, w0))
        rhs = c_e - c_sf_unabsorbed
        kkt = np.zeros((nx + 12, nx + 12))
        kkt[9:nx, 9:nx] = self._k_matrix / self._k_ref
        kkt[:nx, nx:] = a.T
        kkt[nx:, :nx] = a
        dx = np.linalg.solve(kkt, np.vstack([np.zeros((nx, rhs.shape[1])), -rhs]))[:nx]
        moment = (self._k_matrix[:18, :18] @ dx[9:27]).reshape(9, 2, -1)
        return CompliantResponse(
            d_mm=read_only(d),
            position_mm=read_only(p_x @ dx + p_e),
            rotation_rad=read_only(w_x @ dx + w_e),
            joint_moment_Nm=read_only(moment),
        )


_CHAIN_CACHE: dict = {}
_CHAIN_CACHE_SIZE = 16
"""Compliant chains kept by `compliant_chain` (each holds its CasADi functions)."""


def compliant_chain(geometry: FullGeometry, model, stiffness: ChainStiffness, loads=None):
    """`CompliantErrorChain` of `ErrorChain(geometry, model)` with `stiffness` and `loads`,
    built once per distinct content (building one takes about 0.5 s; the studies ask
    for the same chain many times): a small cache keyed on the SHA-256 of the pickled
    inputs, the oldest dropped beyond `_CHAIN_CACHE_SIZE`."""
    import hashlib
    import pickle

    key = hashlib.sha256(pickle.dumps((geometry, model, stiffness, loads))).hexdigest()
    chain = _CHAIN_CACHE.pop(key, None)
    if chain is None:
        chain = CompliantErrorChain(ErrorChain(geometry, model), stiffness, loads)
    _CHAIN_CACHE[key] = chain  # most recent last
    while len(_CHAIN_CACHE) > _CHAIN_CACHE_SIZE:
        _CHAIN_CACHE.pop(next(iter(_CHAIN_CACHE)))
    return chain
