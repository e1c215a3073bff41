"""MuJoCo as an independent consumer of the generated MJCF (needs ``mujoco``).

`hold_readings` loads the MJCF of a machine (`urdf_gen.generate_mjcf`), starts
every reading from the home configuration (d = 0, where the chain is assembled
exactly), ramps the position servos to the reading, holds it until the joints
are still, and compares MuJoCo's platform point P with the plane model of the
machine (`PlaneModel(spec.plane_params())`, base frame). With gravity off the
difference measures how well MuJoCo's dynamics and weld closures reproduce the
kinematics; with gravity on it is the sag of the platform under the weight of
the machine (weld compliance plus servo droop). `stroke_box_readings` gives
the corners and the centre of the stroke box. `render_png` draws MuJoCo's own
picture of the held machine (offscreen OpenGL: headless, set MUJOCO_GL=egl
before MuJoCo is first imported). MuJoCo is imported lazily.

Commanding the MJCF. The controls are the readings d_i [m] (the actuator gear
1/k_i makes the slide travel k_i d_i). The position servos are stiff and
force-limited (F = m_moving (10 m/s² + g), `urdf_gen.force_limit_n`; 160.6 N on
the default machine), so command a motion the force limit can follow: a ramp
(a cosine ramp of duration T over a distance Δ needs a peak acceleration
Δ/2 (π/T)²: 7.9 m/s² for 400 mm in 0.5 s, `command_readings` with ramp_s=0.5)
or a rate-limited set point (advance ctrl by at most v_max · timestep per
step). A step (ctrl set straight to the target) still ends at the target: the
servos saturate at the force limit, the elbow hinges keep their elbow side
(limited by `urdf_gen.elbow_ranges_rad`), but on the way the slides overshoot
into their stroke ends. Measured by `command_readings` on the default machine
from home to the far corner d = (400, 400, 300) mm, gravity off: a step settles
in 0.40 s, 6 pm from the plane model, the slides at most 3.28 mm past their
range on the way, the elbows never nearer than 14 deg to their limits; a 0.5 s
cosine ramp peaks at 135 N and settles in 0.67 s without passing a stroke end.
With gravity on the platform ends 25.1 µm off (the droop of the P servos).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike

from cpm_model.core.exceptions import ConvergenceError, InputError
from cpm_model.core.units import mm_to_m
from cpm_model.descriptions.generation import CLOSURE_PAIRS, MOTOR_JOINTS, generate_mjcf
from cpm_model.kinematics.plane_model import PlaneModel
from cpm_model.machines.machine_file import MachineSpec

if TYPE_CHECKING:
    import mujoco

__all__ = [
    "HoldResult",
    "MotionResult",
    "command_readings",
    "compile_mjcf",
    "hold_readings",
    "hold_summary",
    "render_png",
    "stroke_box_readings",
]

_RAMP_S = 0.5  # cosine ramp of the set points from d = 0 [s] (default machine: unsaturated)
_MAX_HOLD_S = 2.0  # longest hold after the ramp [s]
_STILL_M_S = 1e-8  # settled when every joint speed is below this [m/s or rad/s]
_CHECK_EVERY = 50  # steps between stillness checks


@dataclass(frozen=True)
class HoldResult:
    """One settled reading (base frame, mm / µm / µrad).

    d_mm: commanded readings. gravity: whether gravity was on.
    platform_mm: MuJoCo's platform point P. plane_mm: the plane model at d_mm.
    error_um: |platform − plane model at the commanded d_mm|.
    sag_um: |platform − plane model at the slide positions MuJoCo reached|
    (what a machine reading its encoders would see: the servo droop removed).
    slide_error_um: max_i |slide position − d_i| (servo droop).
    weld_residual_um / weld_residual_urad: largest translational / rotational
    mismatch of a closure site pair. settled_s: simulated time to stillness
    (ramp included); max_speed: largest joint speed at the end [m/s, rad/s].
    """

    d_mm: np.ndarray
    gravity: bool
    platform_mm: np.ndarray
    plane_mm: np.ndarray
    error_um: float
    sag_um: float
    slide_error_um: float
    weld_residual_um: float
    weld_residual_urad: float
    settled_s: float
    max_speed: float


def _mujoco() -> ModuleType:
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise InputError("MuJoCo checks need the 'mujoco' package: pip install mujoco") from exc
    return mujoco


@contextmanager
def _collect_warnings(mujoco: ModuleType) -> Iterator[list[str]]:
    """Collect MuJoCo's warnings (mju_warning) in a list instead of printing them
    and writing MUJOCO_LOG.TXT; the previous handler is restored."""
    previous = mujoco.get_mju_user_warning()
    messages: list[str] = []
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def compile_mjcf(text: str) -> mujoco.MjModel:
    """A `mujoco.MjModel` from MJCF text; InputError if MuJoCo refuses it or
    warns while compiling."""
    mujoco = _mujoco()
    with _collect_warnings(mujoco) as messages:
        try:
            model = mujoco.MjModel.from_xml_string(text)
        except ValueError as exc:
            raise InputError(f"MJCF: MuJoCo cannot load it: {' '.join(str(exc).split())}") from exc
    if messages:
        raise InputError(f"MJCF: MuJoCo warned: {' '.join(messages[0].split())}")
    return model


def stroke_box_readings(spec: MachineSpec) -> np.ndarray:
    """[9 x 3] readings [mm]: the 8 corners of the stroke box, then its centre."""
    lower, upper = spec.stroke_box_mm()
    corners = [[(lower, upper)[(k >> i) & 1][i] for i in range(3)] for k in range(8)]
    return np.array([*corners, 0.5 * (lower + upper)], dtype=float)


def _ids(mujoco: ModuleType, model: Any) -> tuple[int, list[tuple[int, int]], list[int]]:
    def one(kind: Any, name: str) -> int:
        idx = mujoco.mj_name2id(model, kind, name)
        if idx < 0:
            raise InputError(f"MJCF: no {kind.name[6:].lower()} named {name!r}")
        return idx

    body = mujoco.mjtObj.mjOBJ_BODY
    site = mujoco.mjtObj.mjOBJ_SITE
    joint = mujoco.mjtObj.mjOBJ_JOINT
    return (
        one(body, "platform"),
        [(one(site, a), one(site, b)) for a, b in CLOSURE_PAIRS],
        [model.jnt_qposadr[one(joint, name)] for name in MOTOR_JOINTS],
    )


def _hold_one(
    mujoco: ModuleType,
    model: Any,
    ids: tuple[int, list[tuple[int, int]], list[int]],
    d_mm: ArrayLike,
    max_hold_s: float,
    ramp_s: float = _RAMP_S,
    watch: Callable[[Any], None] | None = None,
) -> tuple[np.ndarray, np.ndarray, float, float, float, float, Any]:
    """Command the servos from home to the reading d_mm [mm]: a cosine ramp of ramp_s
    [s] (0: a step), then hold until still or max_hold_s [s]. watch(data), if given,
    is called after every step."""
    platform, pairs, slides = ids
    data = mujoco.MjData(model)
    target = mm_to_m(np.asarray(d_mm, dtype=float))
    dt = model.opt.timestep
    ramp_steps = round(ramp_s / dt)
    for k in range(1, ramp_steps + 1):
        data.ctrl[:] = target * 0.5 * (1.0 - np.cos(np.pi * k / ramp_steps))
        mujoco.mj_step(model, data)
        if watch is not None:
            watch(data)
    data.ctrl[:] = target
    speed = np.inf
    for _ in range(max(1, round(max_hold_s / dt / _CHECK_EVERY))):
        if watch is None:
            mujoco.mj_step(model, data, nstep=_CHECK_EVERY)
        else:
            for _ in range(_CHECK_EVERY):
                mujoco.mj_step(model, data)
                watch(data)
        speed = float(np.max(np.abs(data.qvel)))
        if np.any(data.warning.number):  # e.g. MuJoCo reset an unstable simulation
            speed = np.inf
            break
        if speed < _STILL_M_S:
            break
    weld_m = weld_rad = 0.0
    for a, b in pairs:
        weld_m = max(weld_m, float(np.linalg.norm(data.site_xpos[a] - data.site_xpos[b])))
        rel = data.site_xmat[a].reshape(3, 3).T @ data.site_xmat[b].reshape(3, 3)
        skew = rel - rel.T
        sin_angle = 0.5 * float(np.linalg.norm([skew[2, 1], skew[0, 2], skew[1, 0]]))
        weld_rad = max(weld_rad, float(np.arctan2(sin_angle, 0.5 * (np.trace(rel) - 1.0))))
    slides_mm = data.qpos[slides] * 1000.0
    return data.xpos[platform] * 1000.0, slides_mm, weld_m, weld_rad, data.time, speed, data


@dataclass(frozen=True)
class MotionResult:
    """One commanded motion from home (d = 0) to the readings d_mm, as MuJoCo ran it
    (the MJCF's base frame, mm; `command_readings`).

    d_mm: commanded readings (control = reading). ramp_s: ramp duration [s], 0 for a
    step. platform_mm: the platform point P at the end. slides_mm: the slide joint
    positions at the end (slider travel k_i d_i) [mm]. overrun_mm: the largest
    excursion of a slide beyond its range [0, k_i Δd_i] during the motion (MuJoCo's
    limits are soft) [mm]. elbow_clearance_deg: the smallest distance of an elbow
    hinge ``limb{i}_M`` to an end of its range during the motion (negative: into the
    limit) [deg]. peak_force: largest |actuator force| [N in actuator units; the
    slide force is gear × this]. force_limit: the actuators' largest force limit
    (inf if one is not force-limited).
    settled_s: simulated time to stillness; max_speed: largest joint speed at the end.
    """

    d_mm: np.ndarray
    ramp_s: float
    platform_mm: np.ndarray
    slides_mm: np.ndarray
    overrun_mm: float
    elbow_clearance_deg: float
    peak_force: float
    force_limit: float
    settled_s: float
    max_speed: float


def command_readings(
    mjcf_text: str,
    d_mm: ArrayLike,
    ramp_s: float = _RAMP_S,
    gravity: bool = False,
    max_hold_s: float = _MAX_HOLD_S,
) -> MotionResult:
    """Run the MJCF from home to the readings d_mm [mm] (controls in reading units):
    a cosine ramp of ramp_s [s] (0: a step), then held until still; the largest
    slide overrun, elbow-limit approach and actuator force on the way (`MotionResult`).

    gravity: MuJoCo's −9.81 m/s² along base Z if True, else none. ConvergenceError if
    not still after max_hold_s [s] or MuJoCo warns; InputError if d_mm is outside the
    control ranges or ramp_s < 0.
    """
    mujoco = _mujoco()
    model = compile_mjcf(mjcf_text)
    if not gravity:
        model.opt.gravity[:] = 0.0
    d = np.asarray(d_mm, dtype=float).reshape(-1)
    ramp_s = float(ramp_s)
    if not (math.isfinite(ramp_s) and ramp_s >= 0.0):
        raise InputError(f"ramp_s: expected a duration >= 0 s, got {ramp_s!r}")
    ids = _ids(mujoco, model)
    actuators = [
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, f"{j}_motor") for j in MOTOR_JOINTS
    ]
    ctrl_mm = model.actuator_ctrlrange[actuators] * 1000.0
    if d.shape != (3,) or np.any(d < ctrl_mm[:, 0]) or np.any(d > ctrl_mm[:, 1]):
        raise InputError(
            f"d_mm: expected 3 readings in the control ranges {ctrl_mm.tolist()} mm, got {d_mm!r}"
        )
    joint = mujoco.mjtObj.mjOBJ_JOINT
    slide_ids = [mujoco.mj_name2id(model, joint, name) for name in MOTOR_JOINTS]
    elbow_ids = [mujoco.mj_name2id(model, joint, f"limb{i}_M") for i in (1, 2, 3)]
    slide_adr, slide_range = model.jnt_qposadr[slide_ids], model.jnt_range[slide_ids]
    elbow_adr, elbow_range = model.jnt_qposadr[elbow_ids], model.jnt_range[elbow_ids]
    peaks = {"overrun": 0.0, "clearance": math.inf, "force": 0.0}

    def watch(data: Any) -> None:
        q = data.qpos[slide_adr]
        over = max(float(np.max(slide_range[:, 0] - q)), float(np.max(q - slide_range[:, 1])))
        e = data.qpos[elbow_adr]
        clear = min(float(np.min(e - elbow_range[:, 0])), float(np.min(elbow_range[:, 1] - e)))
        peaks["overrun"] = max(peaks["overrun"], over)
        peaks["clearance"] = min(peaks["clearance"], clear)
        peaks["force"] = max(peaks["force"], float(np.max(np.abs(data.actuator_force))))

    with _collect_warnings(mujoco) as messages:
        p_mm, slides_mm, _, _, t, speed, _ = _hold_one(
            mujoco, model, ids, d, max_hold_s, ramp_s=ramp_s, watch=watch
        )
    if messages or speed >= _STILL_M_S:
        why = f"warning: {' '.join(messages[0].split())}" if messages else "still moving"
        raise ConvergenceError(
            f"MuJoCo: not settled at d_mm = {d.tolist()} after {t:.2f} s "
            f"(joint speed {speed:.2g}; {why})"
        )
    return MotionResult(
        d_mm=d.copy(),
        ramp_s=ramp_s,
        platform_mm=np.array(p_mm),
        slides_mm=np.array(slides_mm),
        overrun_mm=peaks["overrun"] * 1000.0,
        elbow_clearance_deg=math.degrees(peaks["clearance"]),
        peak_force=peaks["force"],
        force_limit=float(
            np.max(
                np.where(
                    model.actuator_forcelimited[actuators],
                    np.max(np.abs(model.actuator_forcerange[actuators]), axis=1),
                    np.inf,
                )
            )
        ),
        settled_s=float(t),
        max_speed=speed,
    )


def hold_readings(
    spec: MachineSpec,
    readings_mm: ArrayLike | None = None,
    gravity: bool = False,
    max_hold_s: float = _MAX_HOLD_S,
    mjcf_text: str | None = None,
) -> tuple[HoldResult, ...]:
    """Settle MuJoCo at each reading (module docstring); one `HoldResult` each.

    spec: the machine (its MJCF is generated unless `mjcf_text` is given).
    readings_mm: [N x 3] in the stroke box (default `stroke_box_readings`).
    gravity: MuJoCo's default −9.81 m/s² along base Z if True, else none.
    ConvergenceError if a reading is not still after `max_hold_s` [s] or MuJoCo
    warns (e.g. an unstable simulation).
    """
    if not isinstance(spec, MachineSpec):
        raise InputError(f"spec: expected a MachineSpec, got {type(spec).__name__}")
    mujoco = _mujoco()
    if mjcf_text is None:
        mjcf_text = generate_mjcf(spec.geometry(), spec.strokes_mm, machine=spec)
    model = compile_mjcf(mjcf_text)
    if not gravity:
        model.opt.gravity[:] = 0.0
    readings = stroke_box_readings(spec) if readings_mm is None else readings_mm
    readings = np.asarray(readings, dtype=float).reshape(-1, 3)
    lower, upper = spec.stroke_box_mm()
    if np.any(readings < lower) or np.any(readings > upper):
        raise InputError(f"readings_mm: expected readings inside the stroke box {upper.tolist()}")
    plane = PlaneModel(spec.plane_params())
    ids = _ids(mujoco, model)
    out = []
    for d in readings:
        with _collect_warnings(mujoco) as messages:
            p_mm, slides_mm, weld_m, weld_rad, t, speed, _ = _hold_one(
                mujoco, model, ids, d, max_hold_s
            )
        if messages or speed >= _STILL_M_S:
            why = f"warning: {' '.join(messages[0].split())}" if messages else "still moving"
            raise ConvergenceError(
                f"MuJoCo: not settled at d_mm = {d.tolist()} after {t:.2f} s "
                f"(joint speed {speed:.2g}; {why})"
            )
        ref = plane.forward(d)
        out.append(
            HoldResult(
                d_mm=d.copy(),
                gravity=bool(gravity),
                platform_mm=np.array(p_mm),
                plane_mm=ref,
                error_um=float(np.linalg.norm(p_mm - ref)) * 1000.0,
                sag_um=float(np.linalg.norm(p_mm - plane.forward(slides_mm))) * 1000.0,
                slide_error_um=float(np.max(np.abs(slides_mm - d))) * 1000.0,
                weld_residual_um=weld_m * 1e6,
                weld_residual_urad=weld_rad * 1e6,
                settled_s=float(t),
                max_speed=speed,
            )
        )
    return tuple(out)


def hold_summary(spec: MachineSpec, results: Iterable[HoldResult]) -> str:
    """One line: the largest platform error, servo droop and weld residual."""
    results = tuple(results)
    gravity = "on" if results and results[0].gravity else "off"
    return (
        f"{spec.name}: MuJoCo hold, gravity {gravity}, {len(results)} readings: "
        f"max |P - plane(d)| = {max(r.error_um for r in results):.3g} um, "
        f"sag |P - plane(slides)| <= {max(r.sag_um for r in results):.3g} um, "
        f"servo droop <= {max(r.slide_error_um for r in results):.3g} um, "
        f"weld residual <= {max(r.weld_residual_um for r in results):.3g} um / "
        f"{max(r.weld_residual_urad for r in results):.3g} urad, "
        f"settled in <= {max(r.settled_s for r in results):.2f} s"
    )


def render_png(
    spec: MachineSpec,
    d_mm: ArrayLike,
    path: str | Path,
    force: bool = False,
    width: int = 800,
    height: int = 600,
    azimuth_deg: float = -120.0,
    elevation_deg: float = -20.0,
) -> Path:
    """MuJoCo's offscreen picture of the machine held at readings d_mm [mm]
    (gravity off, as `hold_readings`), written as PNG to `path` (atomic; refuses
    to overwrite unless `force`). InputError if MuJoCo has no OpenGL context
    (headless: set MUJOCO_GL=egl or osmesa before MuJoCo is imported)."""
    import io

    from matplotlib.image import imsave

    from cpm_model.core.guarded_files import atomic_write_text, check_output_path

    check_output_path(path, force)
    d = np.asarray(d_mm, dtype=float).reshape(-1)
    lower, upper = spec.stroke_box_mm()
    if d.shape != (3,) or np.any(d < lower) or np.any(d > upper):
        raise InputError(f"reading: expected 3 readings in the stroke box, got {d_mm!r}")
    mujoco = _mujoco()
    model = compile_mjcf(generate_mjcf(spec.geometry(), spec.strokes_mm, machine=spec))
    model.opt.gravity[:] = 0.0
    with _collect_warnings(mujoco):
        data = _hold_one(mujoco, model, _ids(mujoco, model), d, _MAX_HOLD_S)[-1]
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = model.stat.center
    camera.distance = 1.6 * model.stat.extent
    camera.azimuth, camera.elevation = azimuth_deg, elevation_deg
    try:
        renderer = mujoco.Renderer(model, height, width)
    except Exception as exc:  # no OpenGL context (MuJoCo raises several kinds)
        raise InputError(
            f"MuJoCo rendering: no OpenGL context ({' '.join(str(exc).split())}); "
            "headless, set MUJOCO_GL=egl or osmesa"
        ) from exc
    try:
        renderer.update_scene(data, camera=camera)
        image = renderer.render()
    finally:
        renderer.close()
    buffer = io.BytesIO()
    imsave(buffer, image, format="png")
    return atomic_write_text(path, buffer.getvalue(), force=force)
