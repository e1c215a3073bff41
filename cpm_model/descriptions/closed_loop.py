"""Closed-loop forward kinematics of the full 3-PRRR chain with Pinocchio.

The tree model (URDF + loop YAML, or MJCF) is closed by 6D frame-anchor
constraints ``pin.FrameAnchorConstraintModel``: for a pair (A, B) the closure
error is log6(ᴬM_B) = (v [m], ω [rad]), zero when the frames coincide. With the
motor joints fixed at the actuator readings, the passive joints solve these
equations (12 equations of rank 9 for the CPM: overconstrained) by damped
Gauss-Newton (Levenberg-Marquardt with damping λ‖e‖²), warm-startable; along
a path of readings, each pose starts from the previous one moved along the
chain's tangent (predictor-corrector continuation).

Units: the solver's inputs and outputs are millimetres (readings, platform
position, translation residual) and radians; the Pinocchio configuration ``q``
is in Pinocchio units (prismatic joints in metres). Frame: ``base``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from operator import itemgetter

import numpy as np
import pinocchio as pin
from scipy.linalg.lapack import dgesv as _dgesv

from cpm_model.core.exceptions import ConvergenceError, InputError, ModelFileError
from cpm_model.core.units import M_PER_MM, MM_PER_M, mm_to_m
from cpm_model.core.validation import frozen_rows, frozen_vector, read_only
from cpm_model.descriptions.generation import generate_loop_yaml, generate_urdf
from cpm_model.descriptions.loading import (
    ClosedLoopModel,
    load_closed_loop_model,
    load_mjcf_model,
    parse_closed_loop_model,
)
from cpm_model.kinematics.geometry import FullGeometry

__all__ = ["ClosedLoopPath", "ClosedLoopSolution", "ClosedLoopSolver"]

_MAX_STEP_RAD = 0.5
_LM_LAMBDA = 1e-2
_LM_FLOOR = 1e-14


def _read_only(a: np.ndarray) -> np.ndarray:
    """`a` itself, made read-only: for arrays nothing else refers to."""
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class ClosedLoopSolution:
    """One assembled configuration.

    q: Pinocchio configuration [nq] (prismatic joints in m, revolute in rad).
    d_mm: actuator readings [mm]. platform_position_mm: P in the base frame [mm].
    platform_rotation: [3 x 3] platform orientation in the base frame.
    residual_mm: max |v| component over the pairs' log6(ᴬM_B) = (v, ω), i.e. the
    translation between the closure frames to first order [mm];
    residual_rad: max |ω| component, the rotation between them [rad];
    residual: max(residual_mm, residual_rad).
    iterations: Gauss-Newton steps taken. converged: both residuals within tolerance.
    """

    q: np.ndarray
    d_mm: np.ndarray
    platform_position_mm: np.ndarray
    platform_rotation: np.ndarray
    residual: float
    residual_mm: float
    residual_rad: float
    iterations: int
    converged: bool


@dataclass(frozen=True)
class ClosedLoopPath:
    """Assembled configurations along a path of readings, row k for reading k
    (read-only arrays; see :class:`ClosedLoopSolution` for each quantity).

    q: [n x nq] (Pinocchio units). d_mm: [n x n_motors] readings [mm].
    platform_position_mm: [n x 3] P in the base frame [mm]. platform_rotation:
    [n x 3 x 3] in the base frame. residual_mm, residual_rad: [n] closure residuals
    [mm], [rad]. iterations: [n] steps per pose after the predictor (reused and fresh).
    converged: [n] both residuals within tolerance.
    """

    q: np.ndarray
    d_mm: np.ndarray
    platform_position_mm: np.ndarray
    platform_rotation: np.ndarray
    residual_mm: np.ndarray
    residual_rad: np.ndarray
    iterations: np.ndarray
    converged: np.ndarray


class ClosedLoopSolver:
    """Assemble the closed chain for given actuator readings.

    Build it with :meth:`from_geometry`, :meth:`from_files` or :meth:`from_mjcf`.
    tol_mm / tol_rad: convergence tolerances on the closure translation [mm] and
    rotation [rad] (defaults 1e-11 mm, 1e-13 rad: about 50x the float64 floor of
    this machine's ~1 m chain); max_iterations: default Gauss-Newton step limit.
    A solver holds preallocated Pinocchio data: do not share one between threads.
    """

    def __init__(
        self,
        loop: ClosedLoopModel,
        platform_frame: str = "platform",
        tol_mm: float = 1e-11,
        tol_rad: float = 1e-13,
        max_iterations: int = 50,
    ) -> None:
        model = loop.model
        if not model.existFrame(platform_frame):
            raise ModelFileError(f"{loop.source}: no frame '{platform_frame}' for the platform")
        for joint in model.joints[1:]:
            if joint.nq != 1 or joint.nv != 1:
                raise ModelFileError(
                    f"{loop.source}: joint {joint.shortname()} has nq={joint.nq}; expected "
                    "1-DoF revolute or prismatic joints only"
                )
        if not (tol_mm > 0 and tol_rad > 0 and int(max_iterations) >= 1):
            raise InputError("tol_mm, tol_rad: expected > 0; max_iterations: expected >= 1")
        self._loop = loop
        self._model = model
        self._data = model.createData()
        self._constraints = tuple((cm, cm.createData()) for cm in loop.constraints)
        self._platform_id = model.getFrameId(platform_frame)
        motor = [model.joints[model.getJointId(name)].idx_q for name in loop.motor_joints]
        self._motor_idx = np.array(motor, dtype=int)
        passive = sorted(set(range(model.nq)) - set(motor))
        self._passive_idx = np.array(passive, dtype=int)
        self._n_res = 6 * len(self._constraints)
        if self._n_res < len(passive):
            raise ModelFileError(
                f"{loop.source}: {self._n_res} closure equations for {len(passive)} passive "
                "joints; expected at least as many equations as unknowns"
            )
        self.tol_mm = float(tol_mm)
        self.tol_rad = float(tol_rad)
        self.max_iterations = int(max_iterations)
        self._neutral = pin.neutral(model)
        # Work arrays reused by every solve (hence: one solver per thread), with views
        # per closure pair made once: a Gauss-Newton iteration allocates little.
        self._q = self._neutral.copy()
        self._r = np.zeros(self._n_res)
        self._r_pairs = self._r.reshape(-1, 6)
        self._jac = np.zeros((self._n_res, model.nv))
        self._pairs = tuple(
            (cm, cd, self._r[6 * k : 6 * k + 6], self._jac[6 * k : 6 * k + 6])
            for k, (cm, cd) in enumerate(self._constraints)
        )
        n_pairs = len(self._constraints)
        self._pick_v = itemgetter(*[6 * k + i for k in range(n_pairs) for i in range(3)])
        self._pick_w = itemgetter(*[6 * k + i for k in range(n_pairs) for i in range(3, 6)])
        n_passive = len(passive)
        self._normal = np.zeros((n_passive, n_passive))
        self._normal_diag = self._normal.reshape(-1)[:: n_passive + 1]
        # (J_pᵀJ_p + μ)⁻¹ J_pᵀ [n_passive x n_res] of the last fresh Gauss-Newton step:
        # the path's reused steps and its predictor's tangent.
        self._gain: np.ndarray | None = None

    # ------------------------------------------------------------ constructors
    @classmethod
    def from_geometry(cls, geometry: FullGeometry, strokes_mm, **options) -> ClosedLoopSolver:
        """Generate the URDF/YAML of `geometry` in memory and build the solver;
        strokes_mm: the machine's strokes Δd [mm], the prismatic limits written into it
        (the solve does not use them)."""
        loop = parse_closed_loop_model(
            generate_urdf(geometry, strokes_mm),
            generate_loop_yaml(geometry),
            urdf_name="<generated URDF>",
            yaml_name="<generated YAML>",
        )
        return cls(loop, **options)

    @classmethod
    def from_files(cls, urdf_path, yaml_path, **options) -> ClosedLoopSolver:
        """Load a URDF and its loop YAML (validated) and build the solver."""
        return cls(load_closed_loop_model(urdf_path, yaml_path), **options)

    @classmethod
    def from_mjcf(cls, path_or_text, **options) -> ClosedLoopSolver:
        """Load an MJCF (path or XML text) through Pinocchio's native parser and its
        weld constraints (the route independent of the URDF/YAML pair)."""
        return cls(load_mjcf_model(path_or_text), **options)

    # ------------------------------------------------------------ properties
    @property
    def model(self) -> pin.Model:
        """The Pinocchio tree model (metres, radians)."""
        return self._model

    @property
    def loop(self) -> ClosedLoopModel:
        """The loaded description: closure pairs, constraints, motor joints."""
        return self._loop

    @property
    def motor_joints(self) -> tuple[str, ...]:
        """Motor joint names, in the order of d_mm."""
        return self._loop.motor_joints

    @property
    def passive_q_indices(self) -> np.ndarray:
        """Indices of the passive joints in q (read-only copy)."""
        return self._passive_idx.copy()

    # ------------------------------------------------------------ evaluation
    def _check_d(self, d_mm) -> np.ndarray:
        return frozen_vector(d_mm, len(self._motor_idx), "d_mm")

    def _check_q(self, q) -> np.ndarray:
        return frozen_vector(q, self._model.nq, "q")

    def configuration(self, d_mm, q=None) -> np.ndarray:
        """Configuration with the motor joints at d_mm [mm] and the passive joints
        from q (default: neutral)."""
        out = pin.neutral(self._model) if q is None else self._check_q(q).copy()
        out[self._motor_idx] = mm_to_m(self._check_d(d_mm))
        return out

    def _evaluate(self, q: np.ndarray) -> float:
        """FK at q; fill the closure error with the pairs' log6(ᴬM_B) = (v, ω); return
        ‖e‖² (the residuals, when needed: :meth:`_residuals`)."""
        model, data, r = self._model, self._data, self._r
        pin.forwardKinematics(model, data, q)
        for cm, cd, r_pair, _ in self._pairs:
            cm.calc(model, data, cd)
            r_pair[:] = cd.constraint_position_error
        return float(r.dot(r))

    def _residuals(self) -> tuple[float, float]:
        """(max |v| [m], max |ω| [rad]) over the last evaluated closure error."""
        values = self._r.tolist()
        if not math.isfinite(sum(values)):  # NaN/inf components: numpy's reductions
            err = np.abs(self._r_pairs)
            return float(err[:, :3].max()), float(err[:, 3:].max())
        # A dozen numbers: Python's max over a list is cheaper than numpy reductions
        # (and exact; NaN, which it would not propagate, is excluded just above).
        return max(map(abs, self._pick_v(values))), max(map(abs, self._pick_w(values)))

    def _fill_jacobian(self) -> None:
        """Exact Jacobian of the closure error at the last evaluated q.

        Pinocchio's constraint Jacobian maps q̇ to the relative twist of B with
        respect to A expressed in frame A; d log6(ᴬM_B) = Jlog6(ᴬM_B) · Ad(ᴮM_A) · that,
        and Jlog6(M) · Ad(M⁻¹) = Jlog6(M⁻¹) (the inverse left Jacobian of log(M) is the
        inverse right Jacobian of −log(M)): one Pinocchio call instead of two and a
        product. The joint Jacobians come from the placements of the last forward
        kinematics (the final evaluation of a solve, which needs none, skips them).
        """
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data)
        for cm, cd, _, jac_pair in self._pairs:
            np.dot(pin.Jlog6(cd.c1Mc2.inverse()), cm.jacobian(model, data, cd), out=jac_pair)

    def closure_error(self, q) -> np.ndarray:
        """Closure error [6 n_closures]: per pair log6(ᴬM_B) = (v [m], ω [rad])."""
        self._evaluate(self._check_q(q))
        return self._r.copy()

    def closure_jacobian(self, q) -> np.ndarray:
        """Jacobian of :meth:`closure_error` w.r.t. q: [6 n_closures x nv]."""
        self._evaluate(self._check_q(q))
        self._fill_jacobian()
        return self._jac.copy()

    # ------------------------------------------------------------ solve
    def _correct(
        self, q: np.ndarray, limit: int, chord: bool = False
    ) -> tuple[float, float, int, bool]:
        """Damped Gauss-Newton on the passive joints of `q` (in place, motors fixed)
        until both residuals are within tolerance or `limit` steps were taken; returns
        (residual [m], residual [rad], steps, converged).

        chord: steps may reuse the last step matrix (J_pᵀJ_p + μ)⁻¹ J_pᵀ (the previous
        pose's, then each fresh step's) instead of a new Jacobian: such a step is kept
        if it lowers ‖e‖ (undone otherwise) and followed by another while it divides
        ‖e‖ by 1000 or more. The last fresh step's Jacobian and step matrix stay in the
        work arrays (the path's tangent)."""
        passive, r = self._passive_idx, self._r
        normal, normal_diag = self._normal, self._normal_diag
        tol_m, tol_rad = self.tol_mm * M_PER_MM, self.tol_rad
        # Within tolerance implies ‖e‖² ≤ 3 n_pairs (tol_m² + tol_rad²): above it, the
        # residuals need not be looked at.
        bound = len(self._pairs) * 3 * (tol_m * tol_m + tol_rad * tol_rad)
        iterations = 0
        squared = self._evaluate(q)
        reuse = chord and self._gain is not None
        while True:
            if squared <= bound or not math.isfinite(squared):
                res_m, res_rad = self._residuals()
                converged = res_m <= tol_m and res_rad <= tol_rad
                if converged or not math.isfinite(res_m + res_rad):
                    return res_m, res_rad, iterations, converged
            if iterations >= limit:
                return *self._residuals(), iterations, False
            if reuse and self._gain is not None:
                reuse = False
                before = q[passive]  # a copy (fancy indexing)
                if self._reused_step(q, self._gain.dot(r)):
                    trial = self._evaluate(q)
                    if trial < squared:
                        reuse = trial <= 1e-6 * squared
                        squared, iterations = trial, iterations + 1
                        continue
                    q[passive] = before
                    squared = self._evaluate(q)
                continue
            self._fill_jacobian()
            jp = self._jac[:, passive]
            jp_t = jp.T
            np.dot(jp_t, jp, out=normal)
            normal_diag += _LM_LAMBDA * squared + _LM_FLOOR
            # LAPACK's LU solve (dgesv, as np.linalg.solve) called directly: a quarter
            # of np.linalg.solve's cost on 9 unknowns; info != 0: singular. Solved for
            # the step matrix (J_pᵀ is already column-major), reused by later steps.
            _, _, gain, info = _dgesv(normal, jp_t)
            if info != 0:
                self._gain = None
                return *self._residuals(), iterations, False
            self._gain = gain
            step = gain.dot(r)
            # Python's max (cheaper than numpy's for 9 numbers) misses NaN, where
            # numpy's max would be NaN and not scale: the same choice, checked rarely.
            biggest = max(map(abs, step.tolist()))
            if biggest > _MAX_STEP_RAD and not np.isnan(step).any():
                step *= _MAX_STEP_RAD / biggest
            q[passive] -= step
            iterations += 1
            squared = self._evaluate(q)
            reuse = chord

    def _reused_step(self, q: np.ndarray, step: np.ndarray) -> bool:
        """q_p −= step, capped like a Gauss-Newton step; False (q unchanged) for a
        non-finite step."""
        values = step.tolist()
        if not math.isfinite(sum(values)):  # the sum: NaN or inf if any value is
            return False
        biggest = max(map(abs, values))
        if biggest > _MAX_STEP_RAD:
            step *= _MAX_STEP_RAD / biggest
        q[self._passive_idx] -= step
        return True

    def _predict(self, q: np.ndarray, motor_step_m: np.ndarray) -> None:
        """Move the passive joints of `q` along the chain's tangent for a motor step
        [m]: dq_p = −(J_pᵀJ_p + μ)⁻¹ J_pᵀ J_a Δd, from the last fresh Gauss-Newton
        step's Jacobian (nothing without one)."""
        if self._gain is not None:
            motor_columns = self._jac[:, self._motor_idx]
            self._reused_step(q, self._gain.dot(motor_columns.dot(motor_step_m)))

    def _not_converged(self, d: np.ndarray, res_m: float, res_rad: float, steps: int) -> str:
        return (
            f"closed-loop solve did not converge for d_mm = {d.tolist()}: residual "
            f"{res_m * MM_PER_M:.3g} mm / {res_rad:.3g} rad after {steps} iterations "
            f"(tolerance {self.tol_mm:.3g} mm / {self.tol_rad:.3g} rad)"
        )

    def solve(
        self, d_mm, q_init=None, *, check: bool = True, max_iterations: int | None = None
    ) -> ClosedLoopSolution:
        """Assemble the chain for actuator readings d_mm [mm].

        q_init: start configuration [nq] (e.g. the previous solution's q, for a
        warm start); default: the home configuration (neutral). Raises
        ConvergenceError if the residuals are not within tolerance after
        max_iterations steps, unless check=False (then `converged` says so).
        """
        d = self._check_d(d_mm)
        q = self._q
        if q_init is None:
            q[:] = self._neutral
        else:
            q[:] = self._check_q(q_init)
        q[self._motor_idx] = d * M_PER_MM
        limit = self.max_iterations if max_iterations is None else int(max_iterations)
        res_m, res_rad, iterations, converged = self._correct(q, limit)
        placement = pin.updateFramePlacement(self._model, self._data, self._platform_id)
        if check and not converged:
            raise ConvergenceError(self._not_converged(d, res_m, res_rad, iterations))
        res_mm = res_m * MM_PER_M
        return ClosedLoopSolution(
            q=read_only(q),
            d_mm=_read_only(d),  # _check_d's own copy
            platform_position_mm=_read_only(placement.translation * MM_PER_M),
            platform_rotation=read_only(placement.rotation),
            residual=max(res_mm, res_rad),
            residual_mm=res_mm,
            residual_rad=res_rad,
            iterations=iterations,
            converged=converged,
        )

    def solve_path(
        self, d_mm, q_init=None, *, check: bool = True, max_iterations: int | None = None
    ) -> ClosedLoopPath:
        """Assemble the chain along readings d_mm [n x n_motors] [mm], in order.

        Pose 0 starts from q_init (default: neutral), as :meth:`solve`; pose k from pose
        k−1's solution moved along the chain's tangent for the step d_k − d_(k−1)
        (error second order in the step), then corrected to the same tolerances by
        steps that reuse the last step matrix while they converge fast, fresh
        Gauss-Newton steps otherwise (for steps small against the links, about one
        Jacobian a pose where warm-started :meth:`solve` takes three).
        Raises ConvergenceError naming the first pose that does not converge, unless
        check=False (then `converged` says which did not; the next pose starts from it).
        """
        d_all = frozen_rows(d_mm, "d_mm")
        if d_all.shape[1] != len(self._motor_idx):
            raise InputError(
                f"d_mm: expected {len(self._motor_idx)} readings per row, got {d_all.shape[1]}"
            )
        n, model, data = len(d_all), self._model, self._data
        q, motor = self._q, self._motor_idx
        q[:] = self._neutral if q_init is None else self._check_q(q_init)
        limit = self.max_iterations if max_iterations is None else int(max_iterations)
        q_out = np.empty((n, model.nq))
        position, rotation = np.empty((n, 3)), np.empty((n, 3, 3))
        res_mm, res_rad = np.empty(n), np.empty(n)
        steps, converged = np.empty(n, dtype=int), np.empty(n, dtype=bool)
        self._gain = None
        d_m = d_all * M_PER_MM
        motor_steps_m = np.diff(d_m, axis=0)
        for k in range(n):
            if k:
                self._predict(q, motor_steps_m[k - 1])
            q[motor] = d_m[k]
            res_m, res_rad[k], steps[k], converged[k] = self._correct(q, limit, chord=k > 0)
            if check and not converged[k]:
                text = self._not_converged(d_all[k], res_m, res_rad[k], steps[k])
                raise ConvergenceError(f"pose {k}: {text}")
            placement = pin.updateFramePlacement(model, data, self._platform_id)
            q_out[k], res_mm[k] = q, res_m * MM_PER_M
            position[k], rotation[k] = placement.translation, placement.rotation
        position *= MM_PER_M
        arrays = (q_out, position, rotation, res_mm, res_rad, steps, converged)
        for a in arrays:
            a.setflags(write=False)
        return ClosedLoopPath(
            q=q_out,
            d_mm=d_all,
            platform_position_mm=position,
            platform_rotation=rotation,
            residual_mm=res_mm,
            residual_rad=res_rad,
            iterations=steps,
            converged=converged,
        )
