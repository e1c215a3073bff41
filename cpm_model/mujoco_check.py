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
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from .errors import ConvergenceError, InputError
from .machine_file import MachineSpec
from .plane import PlaneModel
from .units import mm_to_m
from .urdf_gen import CLOSURE_PAIRS, MOTOR_JOINTS, generate_mjcf

__all__ = [
    "HoldResult",
    "compile_mjcf",
    "hold_readings",
    "hold_summary",
    "render_png",
    "stroke_box_readings",
]

_RAMP_S = 0.25  # cosine ramp of the servo set points from d = 0 [s]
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


def _mujoco():
    try:
        import mujoco
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise InputError("MuJoCo checks need the 'mujoco' package: pip install mujoco") from exc
    return mujoco


@contextmanager
def _collect_warnings(mujoco):
    """Collect MuJoCo's warnings (mju_warning) in a list instead of printing them
    and writing MUJOCO_LOG.TXT; the previous handler is restored."""
    previous = mujoco.get_mju_user_warning()
    messages: list[str] = []
    mujoco.set_mju_user_warning(messages.append)
    try:
        yield messages
    finally:
        mujoco.set_mju_user_warning(previous)


def compile_mjcf(text: str):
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


def _ids(mujoco, model):
    def one(kind, name):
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


def _hold_one(mujoco, model, ids, d_mm, max_hold_s):
    platform, pairs, slides = ids
    data = mujoco.MjData(model)
    target = mm_to_m(np.asarray(d_mm, dtype=float))
    dt = model.opt.timestep
    ramp_steps = max(1, round(_RAMP_S / dt))
    for k in range(1, ramp_steps + 1):
        data.ctrl[:] = target * 0.5 * (1.0 - np.cos(np.pi * k / ramp_steps))
        mujoco.mj_step(model, data)
    data.ctrl[:] = target
    speed = np.inf
    for _ in range(max(1, round(max_hold_s / dt / _CHECK_EVERY))):
        mujoco.mj_step(model, data, nstep=_CHECK_EVERY)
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


def hold_readings(
    spec: MachineSpec,
    readings_mm=None,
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


def hold_summary(spec: MachineSpec, results) -> str:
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
    d_mm,
    path,
    force: bool = False,
    width: int = 800,
    height: int = 600,
    azimuth_deg: float = -120.0,
    elevation_deg: float = -20.0,
):
    """MuJoCo's offscreen picture of the machine held at readings d_mm [mm]
    (gravity off, as `hold_readings`), written as PNG to `path` (atomic; refuses
    to overwrite unless `force`). InputError if MuJoCo has no OpenGL context
    (headless: set MUJOCO_GL=egl or osmesa before MuJoCo is imported)."""
    import io

    from matplotlib.image import imsave

    from .files import atomic_write_text, check_output_path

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
