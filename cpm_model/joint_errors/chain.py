"""Symbolic (CasADi) closed 3-PRRR chain with per-joint error parameters.

Built from a `FullGeometry` directly (no robot-description text): each limb is a
product of rigid transforms in the base frame at the home configuration (d = 0,
passive angles q = 0), in the order of `error_model.JOINT_NAMES`:

    F_i(d, q, e) = E_P · Trans(u1'(d + δd0)) · E_A · Rot(a_A', c_A', q_A) · E_M · Rot(...)
                   · E_B · Rot(a_B', c_B', q_B) · (I, P_home) [· E_weld for limbs 2, 3]

E_j is joint j's placement error (rotation about its home point, then a translation,
base-frame components); a' and c' are the joint axis and the point on it after the
axis and offset errors (`error_model` module docstring). With e = 0 this is the
geometry's chain exactly (the plane model holds). The platform frame is F_1 (the
platform is part of limb 1). The closure residual [12] is, for k = 2, 3,

    [F_k(x_k) − F_1(x_k) [mm];  L · vee((R_1ᵀ R_k − R_kᵀ R_1) / 2)]   (rotation rows in F_1)

with F(x) the image of a home point x [mm] under the end motion, x_k the home platform
point P (``closure_points="platform"``, default) or the home point B_k where limb k
meets the platform (``"limb_ends"``, the closure frames of the generated URDF), and
L = `rotation_scale_mm` (default `ROTATION_SCALE_MM`) so that all rows are in mm; it
vanishes exactly when the chain is closed. With ``"limb_ends"`` and L = 1000 mm, the
least-squares assembly minimises the metric of `closed_loop.ClosedLoopSolver` (Pinocchio
log6 of the URDF's closure frames, m and rad) up to terms of relative size |ω| ≲ 1e-5.
With ``axis_reference = "previous"`` the axis errors of M and B act on the actual
previous axis (`error_model` module docstring). q: the nine passive angles [rad], order
limb1_A, limb1_M, limb1_B, limb2_A, …; e: the model's parameters [rad or mm] in its
order.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypeAlias

import casadi as ca
import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.validation import read_only
from cpm_model.joint_errors.model import ErrorModel
from cpm_model.kinematics.geometry import FullGeometry
from cpm_model.kinematics.joint_frames import JointFrame, joint_frames

# Values a CasADi function takes as an argument: an array or a flat sequence of numbers.
_Vector: TypeAlias = np.ndarray | Sequence[float]
# A CasADi expression or matrix, and what an expression builder takes: one, or numbers.
_Expr: TypeAlias = ca.SX | ca.MX | ca.DM
_In: TypeAlias = _Expr | _Vector

__all__ = [
    "CLOSURE_POINTS",
    "ChainSolution",
    "ErrorChain",
    "GEOMETRY_SIZE",
    "PathSolver",
    "ROTATION_SCALE_MM",
    "bind",
    "content_key",
    "geometry_vector",
]

ROTATION_SCALE_MM = 400.0
"""Length [mm] that turns rotation residuals [rad] and angle parameters into mm
(about one link length)."""

CLOSURE_POINTS = ("platform", "limb_ends")
"""Where the translation rows of the closure residual compare the limbs (module docstring)."""

_LM_DAMPING = 1e-12
_MAX_ITERATIONS = 100
_MAX_STEP_RAD = 0.2
_PATH_STEPS = 8


# ---------------------------------------------------------------- CasADi transforms
def _skew(k):
    return ca.vertcat(
        ca.horzcat(0, -k[2], k[1]), ca.horzcat(k[2], 0, -k[0]), ca.horzcat(-k[1], k[0], 0)
    )


def _rot(axis, angle):
    """Rotation matrix about the unit `axis` by `angle` (Rodrigues)."""
    k = _skew(axis)
    return ca.SX.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * ca.mtimes(k, k)


def _compose(a, b):
    return (ca.mtimes(a[0], b[0]), a[1] + ca.mtimes(a[0], b[1]))


def _about(rotation, point, shift):
    """Rigid motion: `rotation` about `point`, then translation `shift` (base frame)."""
    point = _dm(point)
    return (rotation, point - ca.mtimes(rotation, point) + shift)


def _vee_skew(r):
    return 0.5 * ca.vertcat(r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1])


def _dm(value):
    """A CasADi constant of a number array, or the symbol itself."""
    if isinstance(value, (ca.SX, ca.MX)):
        return value
    return ca.DM(np.asarray(value, dtype=float))


_LIMB_JOINTS = tuple(f"limb{i}_{j}" for i in (1, 2, 3) for j in "PAMB")
GEOMETRY_SIZE = 12 * len(_LIMB_JOINTS) + 18 + 3
"""Length of `geometry_vector`: point, axis, b_x, b_y of the twelve limb joints, the
two link vectors of each limb, the home platform point."""


@dataclass(frozen=True)
class _Geometry:
    """What the chain's expressions read of a geometry: joint frames, the link vectors
    [3, mm] of each limb (link1, link2) and the home platform point [3, mm]; numbers,
    or CasADi symbols (the parametric build)."""

    frames: dict
    links: tuple
    platform_mm: object


def geometry_vector(geometry: FullGeometry) -> np.ndarray:
    """The numbers of `geometry` the chain's expressions use [GEOMETRY_SIZE] (the
    parametric functions' geometry input; order of `_symbolic_geometry`)."""
    frames = joint_frames(geometry)
    parts = []
    for name in _LIMB_JOINTS:
        f = frames[name]
        parts += [f.point_mm, f.axis, f.b_x, f.b_y]
    for limb in geometry.limbs:
        parts += [limb.link1_mm, limb.link2_mm]
    parts.append(geometry.home_platform_mm)
    return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])


def _numeric_geometry(geometry: FullGeometry, frames: dict) -> _Geometry:
    links = tuple((limb.link1_mm, limb.link2_mm) for limb in geometry.limbs)
    return _Geometry(frames, links, np.asarray(geometry.home_platform_mm, dtype=float))


def _symbolic_geometry(g) -> _Geometry:
    """`_Geometry` of the symbol g [GEOMETRY_SIZE] (the layout of `geometry_vector`)."""
    frames, k = {}, 0
    for name in _LIMB_JOINTS:
        point, axis, b_x, b_y = (g[k + 3 * n : k + 3 * n + 3] for n in range(4))
        kind = "prismatic" if name.endswith("_P") else "revolute"
        frames[name] = JointFrame(name, kind, point, axis, b_x, b_y)
        k += 12
    links = []
    for _ in range(3):
        links.append((g[k : k + 3], g[k + 3 : k + 6]))
        k += 6
    return _Geometry(frames, tuple(links), g[k : k + 3])


def bind(fun: ca.Function, *values: ArrayLike) -> ca.Function:
    """`fun` with its last len(values) inputs fixed to the numbers `values` (each its
    input's nonzeros, column-major): an SX function with the constants folded, as a
    build with those numbers written in; same name and input/output names."""
    n_free = fun.n_in() - len(values)
    syms = [ca.SX.sym(fun.name_in(i), fun.sparsity_in(i)) for i in range(n_free)]
    fixed = []
    for i, value in enumerate(values):
        sp = fun.sparsity_in(n_free + i)
        nz = np.asarray(value, dtype=float).ravel(order="F")
        if nz.size != sp.nnz():
            raise InputError(f"{fun.name()}: input {n_free + i} takes {sp.nnz()} values")
        fixed.append(ca.DM(sp, ca.DM(nz)))
    outs = fun.call([*syms, *fixed])
    names_in = [fun.name_in(i) for i in range(n_free)]
    names_out = [fun.name_out(i) for i in range(fun.n_out())]
    return ca.Function(fun.name(), syms, outs, names_in, names_out)


_PARAMETRIC: dict = {}
"""Parametric functions of the chain per (error model, rotation scale, closure points):
built once, bound to each geometry (`ErrorChain.__init__`)."""


def content_key(*objects: object) -> str:
    """SHA-256 of the pickled objects (frozen dataclasses of numbers)."""
    import hashlib
    import pickle

    return hashlib.sha256(pickle.dumps(objects)).hexdigest()


@dataclass(frozen=True)
class ChainSolution:
    """A least-squares assembly of the error chain at readings d_mm.

    q: passive angles [9, rad]; residual_mm: ‖closure residual‖ [mm, rotation rows
    scaled by the chain's rotation_scale_mm]; platform_position_mm [3] and platform_rotation
    [3 x 3] of F_1, base frame; iterations of Levenberg–Marquardt.
    """

    d_mm: np.ndarray
    q: np.ndarray
    residual_mm: float
    platform_position_mm: np.ndarray
    platform_rotation: np.ndarray
    iterations: int


class ErrorChain:
    """The closed chain of `geometry` with the error parameters of `model`.

    rotation_scale_mm: L [mm/rad] of the rotation rows; closure_points: one of
    CLOSURE_POINTS (module docstring).
    """

    def __init__(
        self,
        geometry: FullGeometry,
        model: ErrorModel,
        *,
        rotation_scale_mm: float = ROTATION_SCALE_MM,
        closure_points: str = "platform",
    ):
        if not isinstance(geometry, FullGeometry):
            raise InputError(f"geometry: expected a FullGeometry, got {type(geometry).__name__}")
        if not isinstance(model, ErrorModel):
            raise InputError(f"model: expected an ErrorModel, got {type(model).__name__}")
        scale = float(rotation_scale_mm)
        if not np.isfinite(scale) or scale <= 0:
            raise InputError(f"rotation_scale_mm: expected > 0 mm/rad, got {rotation_scale_mm!r}")
        if closure_points not in CLOSURE_POINTS:
            raise InputError(
                f"closure_points: expected one of {', '.join(CLOSURE_POINTS)}, "
                f"got {closure_points!r}"
            )
        self.geometry = geometry
        self.model = model
        self.rotation_scale_mm = scale
        self.closure_points = closure_points
        self.frames = joint_frames(geometry)
        self._geo = _numeric_geometry(geometry, self.frames)
        self.n_errors = len(model)
        self.parametric_key = content_key(model, scale, closure_points)
        functions = _PARAMETRIC.get(self.parametric_key)
        if functions is None:
            functions = _PARAMETRIC[self.parametric_key] = self._parametric_functions()
        self.geometry_values = read_only(geometry_vector(geometry))
        self.parametric = functions
        g = self.geometry_values
        self._residual = bind(functions["closure"], g)
        self._platform = bind(functions["platform"], g)
        self._jacobians = bind(functions["closure_jacobians"], g)
        self._axes = bind(functions["joint_axes"], g)

    def _parametric_functions(self) -> dict[str, ca.Function]:
        """The chain's functions with the geometry as their last input g
        [GEOMETRY_SIZE] (`geometry_vector`): closure (q, d_mm, e, g) → (r, ∂r/∂q),
        platform, closure_jacobians (q, d_mm, e, R0, g), joint_axes (e, g)."""
        model, scale = self.model, self.rotation_scale_mm
        g = ca.SX.sym("geometry", GEOMETRY_SIZE)
        geo = _symbolic_geometry(g)
        q = ca.SX.sym("q", 9)
        d = ca.SX.sym("d_mm", 3)
        e = ca.SX.sym("e", len(model))
        values = {(p.joint, p.name): e[k] for k, p in enumerate(model.parameters)}
        ends = [self._limb(i, q[3 * i : 3 * i + 3], d[i], values, geo=geo) for i in range(3)]
        (r1, p1) = ends[0]
        residual = []
        for k, (rk, pk) in enumerate(ends[1:], start=2):
            if self.closure_points == "platform":
                gap = pk - p1
            else:  # B_k at home: F(x) = p + R (x − P_home)
                lever = geo.frames[f"limb{k}_B"].point_mm - geo.platform_mm
                gap = pk + ca.mtimes(rk, lever) - p1 - ca.mtimes(r1, lever)
            residual += [gap, scale * _vee_skew(ca.mtimes(r1.T, rk))]
        r = ca.vertcat(*residual)
        out = {"closure": ca.Function("closure", [q, d, e, g], [r, ca.jacobian(r, q)])}
        rotation = ca.reshape(r1, 9, 1)
        out["platform"] = ca.Function("platform", [q, d, e, g], [p1, rotation])
        # platform rotation as a vector, linearised about the current rotation R0
        r0 = ca.SX.sym("R0", 3, 3)
        w = _vee_skew(ca.mtimes(r0.T, r1))
        out["closure_jacobians"] = ca.Function(
            "closure_jacobians",
            [q, d, e, r0, g],
            [r, ca.jacobian(r, q), ca.jacobian(r, e), ca.jacobian(p1, q), ca.jacobian(p1, e)]
            + [ca.jacobian(w, q), ca.jacobian(w, e)],
            ["q", "d_mm", "e", "R0", "geometry"],
            ["r", "J_q", "J_e", "P_q", "P_e", "W_q", "W_e"],
        )
        # joint axes at home from the end frames: ∂R_i/∂q_j R_iᵀ = [a_j]×, ∂p_i/∂d_i = u_i1
        zero_q, zero_d = ca.DM.zeros(9), ca.DM.zeros(3)
        columns = []
        for i, (rot, pos) in enumerate(ends):
            columns.append(ca.jacobian(pos, d[i]))
            for k in range(3):
                spin = ca.jacobian(ca.reshape(rot, 9, 1), q[3 * i + k])
                columns.append(_vee_skew(ca.mtimes(ca.reshape(spin, 3, 3), rot.T)))
        axes = ca.substitute([ca.horzcat(*columns)], [q, d], [zero_q, zero_d])[0]
        out["joint_axes"] = ca.Function("joint_axes", [e, g], [axes])
        return out

    # ------------------------------------------------------------ construction
    def _placement_parts(self, joint, values):
        ang = [values.get((joint, n), 0.0) for n in ("rot_x", "rot_y", "rot_z")]
        pos = ca.vertcat(*[values.get((joint, n), 0.0) for n in ("pos_x", "pos_y", "pos_z")])
        eye = np.eye(3)
        rot = ca.mtimes(
            [_rot(ca.DM(eye[0]), ang[0]), _rot(ca.DM(eye[1]), ang[1]), _rot(ca.DM(eye[2]), ang[2])]
        )
        return rot, pos

    def _placement(self, joint, values, geo):
        rot, pos = self._placement_parts(joint, values)
        return _about(rot, geo.frames[joint].point_mm, pos)

    def _axis(self, joint, values, names, geo):
        """Axis after its two angle errors (rotation about b_x, then about b_y)."""
        f = geo.frames[joint]
        r = ca.mtimes(
            _rot(_dm(f.b_y), values.get((joint, names[1]), 0.0)),
            _rot(_dm(f.b_x), values.get((joint, names[0]), 0.0)),
        )
        return ca.mtimes(r, _dm(f.axis))

    def _relative_axis(self, joint, values, reference, k, geo):
        """Axis of revolute joint number k (1: M, 2: B) of its limb rotated from the
        actual previous axis `reference` (error_model: axis_reference "previous")."""
        link = _dm(geo.links[int(joint[4]) - 1][0 if k == 1 else 1])
        w = link - ca.dot(link, reference) * reference
        b_x = w / ca.norm_2(w)
        b_y = ca.cross(reference, b_x)
        r = ca.mtimes(
            _rot(b_y, values.get((joint, "tilt"), 0.0)),
            _rot(b_x, values.get((joint, "twist"), 0.0)),
        )
        return ca.mtimes(r, reference)

    def limb_ends_expr(
        self, q: _In, d_mm: _In, e: _In, bending: _In | None = None, guides: _In | None = None
    ) -> list[tuple[_Expr, _Expr]]:
        """CasADi end frames (R [3 x 3], p [3, mm], base frame) of the three limbs at
        passive angles q [9], readings d_mm [3], errors e [m] (symbols or numbers).

        bending: None (rigid) or [18] small rotations [rad] after each revolute joint,
        joint order limb1_A, limb1_M, …, limb3_B, two per joint: about the joint's home
        b_x, then b_y (`cpm_model.kinematics.joint_frames`), through the point on its
        axis; they are fixed in the link after the bearing (they turn with the joint angle).
        guides: None (rigid) or [12], four per limb: the actuator's axial deflection
        [mm] along the prismatic axis (added to the reading) and small rotations [rad]
        of the carriage about the prismatic joint's home b_x, b_y and axis, through
        the slider point (they travel with the carriage).
        """
        return self._limbs(q, d_mm, e, bending, guides)

    def body_motions_expr(
        self, q: _In, d_mm: _In, e: _In, bending: _In | None = None, guides: _In | None = None
    ) -> dict[str, tuple[_Expr, _Expr]]:
        """CasADi rigid motions (R [3 x 3], t [3, mm]) of the moving bodies at passive
        angles q [9], readings d_mm [3], errors e [m] (arguments as in
        `limb_ends_expr`): a point x of a body at home (base frame, mm) is at
        R x + t. Bodies as in the robot descriptions (`robot_shapes.BODY_NAMES`):
        limb{i}_slider (the carriage, after the prismatic joint), limb{i}_link1 (after
        A and its bending), limb{i}_link2 (after M), limb{i}_link3 (after B), and the
        platform, which moves with limb1_link3."""
        out: dict = {}
        self._limbs(q, d_mm, e, bending, guides, bodies=out)
        out["platform"] = out["limb1_link3"]
        return out

    def _limbs(self, q, d_mm, e, bending, guides, bodies=None, geo=None) -> list:
        """The three end frames (`limb_ends_expr`); `bodies` collects the body motions;
        geo: the geometry's numbers (default) or `_symbolic_geometry`."""
        geo = self._geo if geo is None else geo
        values = {(p.joint, p.name): e[k] for k, p in enumerate(self.model.parameters)}
        return [
            self._limb(
                i,
                q[3 * i : 3 * i + 3],
                d_mm[i],
                values,
                None if bending is None else bending[6 * i : 6 * i + 6],
                None if guides is None else guides[4 * i : 4 * i + 4],
                bodies=bodies,
                geo=geo,
            )
            for i in range(3)
        ]

    def _limb(self, i, q, d, values, bending=None, guide=None, bodies=None, geo=None):
        geo = self._geo if geo is None else geo
        limb = i + 1
        joint = f"limb{limb}_P"
        t = self._placement(joint, values, geo)
        u1 = self._axis(joint, values, ("dir_x", "dir_y"), geo)
        travel = d + values.get((joint, "d0"), 0.0)
        if guide is not None:
            travel = travel + guide[0]
        t = _compose(t, (ca.SX.eye(3), u1 * travel))
        if guide is not None:
            f = geo.frames[joint]
            for axis, angle in ((f.b_x, guide[1]), (f.b_y, guide[2]), (f.axis, guide[3])):
                tilt = _rot(_dm(axis), angle)
                home = _dm(f.point_mm)
                t = _compose(t, (tilt, home - ca.mtimes(tilt, home)))
        if bodies is not None:
            bodies[f"limb{limb}_slider"] = t
        previous = None  # the actual previous revolute axis ("previous" reference)
        for k, name in enumerate(("A", "M", "B")):
            joint = f"limb{limb}_{name}"
            f = geo.frames[joint]
            t = _compose(t, self._placement(joint, values, geo))
            if previous is None:
                axis = self._axis(joint, values, ("twist", "tilt"), geo)
            else:
                axis = self._relative_axis(joint, values, previous, k, geo)
            if self.model.axis_reference == "previous":
                previous = axis
            point = (
                _dm(f.point_mm)
                + values.get((joint, "offset_x"), 0.0) * _dm(f.b_x)
                + values.get((joint, "offset_y"), 0.0) * _dm(f.b_y)
            )
            rot = _rot(axis, q[k])
            t = _compose(t, (rot, point - ca.mtimes(rot, point)))
            if bending is not None:
                for b, angle in ((f.b_x, bending[2 * k]), (f.b_y, bending[2 * k + 1])):
                    bend = _rot(_dm(b), angle)
                    t = _compose(t, (bend, point - ca.mtimes(bend, point)))
            if bodies is not None:
                bodies[f"limb{limb}_link{k + 1}"] = t
        t = _compose(t, (ca.SX.eye(3), _dm(geo.platform_mm)))
        if limb > 1:
            # the weld error acts in the end frame (origin P_home, base orientation)
            rot, pos = self._placement_parts(f"closedloop{limb}", values)
            t = _compose(t, (rot, pos))
        return t

    # ------------------------------------------------------------ evaluation
    def _e(self, e: _Vector | None) -> np.ndarray:
        e = np.zeros(self.n_errors) if e is None else np.asarray(e, dtype=float).ravel()
        if e.shape != (self.n_errors,) or not np.all(np.isfinite(e)):
            raise InputError(f"e: expected {self.n_errors} finite error values, got {e.shape}")
        return e

    def residual(self, q: _Vector, d_mm: _Vector, e: _Vector | None = None) -> np.ndarray:
        """Closure residual [12, mm] at passive angles q [9, rad], readings d_mm [3]."""
        r, _ = self._residual(q, d_mm, self._e(e))
        return np.asarray(r).ravel()

    def joint_axes(self, e: _Vector | None = None) -> dict[str, np.ndarray]:
        """{joint: unit axis [3], base frame at home} of the twelve limb joints
        (limb{i}_P, _A, _M, _B) with errors e: the axes after their angle errors and the
        rotations of the placement errors before them (joint points not included)."""
        axes = np.asarray(self._axes(self._e(e)))
        names = [f"limb{i}_{j}" for i in (1, 2, 3) for j in "PAMB"]
        return {
            name: read_only(axes[:, k] / np.linalg.norm(axes[:, k])) for k, name in enumerate(names)
        }

    def platform_mm(self, q: _Vector, d_mm: _Vector, e: _Vector | None = None) -> np.ndarray:
        """Platform point P [3, mm] of F_1 (base frame) at (q, d_mm, e)."""
        p, _ = self._platform(q, d_mm, self._e(e))
        return np.asarray(p).ravel()

    def jacobians(
        self, q: _Vector, d_mm: _Vector, e: _Vector | None = None
    ) -> dict[str, np.ndarray]:
        """r [12], J_q [12 x 9], J_e [12 x m], P_q [3 x 9], P_e [3 x m] (platform
        position, mm), W_q [3 x 9], W_e [3 x m] (platform rotation vector [rad], frame
        F_1) at (q, d_mm, e)."""
        e = self._e(e)
        _, rot = self._platform(q, d_mm, e)
        r0 = np.asarray(rot).reshape(3, 3, order="F")
        out = self._jacobians(q=q, d_mm=d_mm, e=e, R0=r0)
        return {k: np.asarray(v) for k, v in out.items()}

    def assemble(self, d_mm: _Vector, e: _Vector | None = None) -> ChainSolution:
        """`solve` reached along the straight reading path from the home pose d = 0
        (warm-started steps), for poses far from home."""
        d = np.asarray(d_mm, dtype=float).ravel()
        q = None
        for t in np.linspace(0.0, 1.0, _PATH_STEPS + 1)[1:]:
            solution = self.solve(t * d, e, q)
            q = solution.q
        return solution

    def solve(
        self,
        d_mm: _Vector,
        e: _Vector | None = None,
        q_init: _Vector | None = None,
        *,
        tol_mm: float = 1e-12,
    ) -> ChainSolution:
        """Least-squares assembly (Levenberg–Marquardt on the closure residual) at
        readings d_mm [3] with errors e; the residual is what remains (≈ 0 when the
        errors are compatible). Raises ConvergenceError if the step does not settle."""
        e = self._e(e)
        d = np.asarray(d_mm, dtype=float).ravel()
        q = np.zeros(9) if q_init is None else np.array(q_init, dtype=float).ravel()
        residual = self._buffered("_residual")
        previous = np.inf
        iterations = 0
        for iterations in range(_MAX_ITERATIONS):  # noqa: B007 (count reported)
            r, jq = residual(q, d, e)
            jq = jq.reshape(12, 9, order="F")
            norm = float(np.linalg.norm(r))
            if norm <= tol_mm:
                break
            # Levenberg–Marquardt: (J_qᵀJ_q + μ²I) step = J_qᵀ r, μ² = 1e-12 + 1e-6 |r|²
            damping2 = _LM_DAMPING + 1e-6 * norm**2
            step = np.linalg.solve(jq.T @ jq + damping2 * np.eye(9), jq.T @ r)
            biggest = float(np.max(np.abs(step)))
            if biggest > _MAX_STEP_RAD:
                step *= _MAX_STEP_RAD / biggest
            q = q - step
            if float(np.max(np.abs(step))) < 1e-15 or abs(previous - norm) < 1e-15 * max(norm, 1):
                break
            previous = norm
        else:
            raise ConvergenceError(
                f"error chain: no settled assembly at d_mm = {d.tolist()} after "
                f"{_MAX_ITERATIONS} iterations (residual {norm:.3g} mm)"
            )
        r, _ = residual(q, d, e)
        p, rot = self._buffered("_platform")(q, d, e)
        return ChainSolution(
            d_mm=read_only(d),
            q=read_only(q),
            residual_mm=float(np.linalg.norm(r)),
            platform_position_mm=read_only(p),
            platform_rotation=read_only(rot.reshape(3, 3, order="F")),
            iterations=iterations,
        )

    def _buffered(self, name: str):
        """`compiled.BufferedFunction` of the function attribute `name` (made once)."""
        cache = self.__dict__.setdefault("_buffers", {})
        fun = cache.get(name)
        if fun is None:
            from cpm_model.core.compiled_c import BufferedFunction

            fun = cache[name] = BufferedFunction(getattr(self, name))
        return fun


class PathSolver:
    """Closed-loop solves along a path of readings in one CasADi function: from a
    warm start q0, each pose takes `iterations` Gauss–Newton steps on the closure
    residual (q ← q − (J_qᵀJ_q + μI)⁻¹ J_qᵀ r, μ = 1e-12) starting from the previous
    pose's answer, folded over the n poses (`mapaccum`); compiled to C with the
    toolchain of `cpm_model.core.compiled_c.compile_function` when a compiler works, else run
    in CasADi's virtual machine. Every call returns the final residuals: check them.
    The step is one scalar (SX) expression, the closure residual inlined and the 9 x 9
    normal equations solved by an expanded Cholesky factorisation: its C runs in ~0.4
    of the time of the earlier MX graph's (calls of the residual function and a QR
    solve node), the same answer to rounding (~1e-15 in q).
    """

    def __init__(self, chain: ErrorChain, n_poses: int, iterations: int = 4, compiled=None):
        q = ca.SX.sym("q", 9)
        d = ca.SX.sym("d_mm", 3)
        e = ca.SX.sym("e", chain.n_errors)
        x = q
        for _ in range(int(iterations)):
            r, jq = chain._residual(x, d, e)
            normal = ca.mtimes(jq.T, jq) + _LM_DAMPING * ca.SX.eye(9)
            upper = ca.chol(normal)  # normal = Rᵀ R, symmetric positive definite
            x = x - ca.solve(upper, ca.solve(upper.T, ca.mtimes(jq.T, r)))
        r, _ = chain._residual(x, d, e)
        step = ca.Function("closure_step", [q, d, e], [x, ca.norm_2(r)])
        fold = step.mapaccum("closure_path", int(n_poses), [0], [0])
        self.n_poses = int(n_poses)
        self.compiled = False
        self._fun = fold
        if compiled is not False:
            from cpm_model.core.compiled_c import compile_function

            library = compile_function([fold], f"cpm_closure_path_{chain.n_errors}_{n_poses}")
            if library is not None:
                self._fun, self.compiled = library["closure_path"], True
        self._n_errors = chain.n_errors

    def __call__(
        self, q0: _Vector, d_path_mm: _Vector, e: _Vector | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(q [n x 9], residual_mm [n]) along d_path_mm [n x 3] from the warm start q0."""
        d = np.asarray(d_path_mm, dtype=float)
        if d.shape != (self.n_poses, 3):
            raise InputError(f"d_path_mm: expected shape ({self.n_poses}, 3), got {d.shape}")
        e = np.zeros(self._n_errors) if e is None else np.asarray(e, dtype=float)
        # Through a FunctionBuffer (no DM conversions, ~15 µs an argument): C-ordered
        # [n x k] arrays are CasADi's column-major [k x n] inputs and outputs.
        from cpm_model.core.compiled_c import evaluate

        e_rows = np.tile(e.reshape(1, -1), (self.n_poses, 1))
        q, res = evaluate(self._fun, np.asarray(q0, dtype=float), d, e_rows)
        return q.reshape(self.n_poses, 9), res
