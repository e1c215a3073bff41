"""CLI commands on the models: `fk`, `ik`, `verify`, `urdf`."""

from __future__ import annotations

import re

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import check_folder_outputs_writable, shorten

from .command import Command
from .machine_option import add_machine_option, checked_params, machine_inputs, machine_of
from .output import add_force_option, print_json, print_written
from .plausible import add_allow_implausible, checked
from .values import positive_float, samples, seed

__all__ = ["COMMANDS", "frame_of", "robot_file_names", "verify_summary"]


def _finite3(values, name: str):
    import numpy as np

    arr = np.array(values, dtype=float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite numbers, got {values}")
    return arr


def frame_of(params) -> str:
    """The frame the positions of a parameter set's model are in: "reduced" for a
    reduced parameter file (eq. 14), "base" for a plane one (`ParameterFamily.frame`)."""
    from cpm_model.kinematics.families import family_of

    return family_of(params).frame


def _check_strokes(args, d, what: str) -> None:
    """With --machine: InputError unless readings d [mm] lie in the machine's strokes."""
    if getattr(args, "machine", None) is None:
        return
    machine = machine_of(args)
    bad = machine.outside_strokes(d)
    if bad.any():
        i = int(bad.argmax())
        raise InputError(
            f"{what} d{i + 1} = {d[i]:.6g} mm, outside the stroke [0, {machine.strokes_mm[i]:g}] "
            f"mm of machine {machine.name!r} ({args.machine})"
        )


def _gravity_record(loaded, payload_kg: float, d) -> dict:
    """The `gravity` record of fk/ik --gravity at readings d [3] mm."""
    return {
        "payload_kg": payload_kg,
        "deflection_mm": loaded.table.deflection_mm(d, payload_kg)[0],
        "deflection_frame": "base (platform point P, loaded minus weightless)",
        "frame_error_bound_um": loaded.frame_error_um(payload_kg),
        "ik_steps": loaded.ik_steps,
        "assumptions": loaded.table.assumptions,
    }


def _cmd_fk(args) -> int:
    from cpm_model.machines.param_files import model_of
    from cpm_model.machines.plausibility import readings_findings

    from .gravity import loaded_of

    d = _finite3([args.d1, args.d2, args.d3], "D1 D2 D3")
    machine = machine_of(args)
    params = checked_params(args.params, machine, args)
    _check_strokes(args, d, "reading")  # with --machine: refused outside its strokes
    checked(readings_findings(d, machine.strokes_mm), None, args)
    loaded = loaded_of(args, machine, params)
    if loaded is None:
        print_json({"p_mm": model_of(params).forward(d), "frame": frame_of(params)})
        return 0
    kin, payload = loaded
    p = kin.forward(d, payload)[0]
    record = {"p_mm": p, "frame": frame_of(params), "gravity": _gravity_record(kin, payload, d)}
    print_json(record)
    return 0


def _cmd_ik(args) -> int:
    from cpm_model.machines.param_files import model_of
    from cpm_model.machines.plausibility import readings_findings

    from .gravity import loaded_of

    p = _finite3([args.x, args.y, args.z], "X Y Z")
    machine = machine_of(args)
    params = checked_params(args.params, machine, args)
    loaded = loaded_of(args, machine, params)
    if loaded is None:
        d = model_of(params).inverse(p)
    else:
        d = loaded[0].inverse(p, loaded[1])[0]
    _check_strokes(args, d, "the point needs")  # with --machine: refused outside its strokes
    checked(readings_findings(d, machine.strokes_mm, key="X Y Z: reading d"), None, args)
    record = {"d_mm": d, "frame": frame_of(params)}
    if loaded is not None:
        record["gravity"] = _gravity_record(loaded[0], loaded[1], d)
    print_json(record)
    return 0


def _cmd_verify(args) -> int:
    from cpm_model.verification.plane_vs_closed_loop import verify

    machine = machine_of(args)
    report = verify(
        samples=args.samples,
        seed=args.seed,
        tolerance_mm=args.tolerance_mm,
        strokes_mm=machine.strokes_mm,
        designs=machine.designs(),
    )
    if args.json:
        print_json(report.to_dict())
    else:
        print(verify_summary(report))
    return 0 if report.passed else 1


def verify_summary(report) -> str:
    """One line per route: the full chain vs the plane model."""
    verdict = "PASS" if report.passed else "FAIL"
    return (
        f"verify {verdict}: {report.samples} poses on {report.geometries} perturbed geometries, "
        f"max |P_chain - P_plane| = {report.max_position_error_mm:.2e} mm "
        f"(tolerance {report.tolerance_mm:.0e}), platform rotation <= "
        f"{report.max_platform_rotation_rad:.1e} rad, {report.failures} failures, "
        f"<= {report.max_iterations} iterations\n"
        f"verify MJCF route: {report.mjcf_samples} poses, max error "
        f"{report.mjcf_max_position_error_mm:.2e} mm, {report.mjcf_failures} failures; "
        f"{report.elapsed_s:.1f} s"
    )


def robot_file_names(stem: str) -> tuple[str, ...]:
    """The files `urdf --stem STEM` writes into its folder."""
    return (f"{stem}.urdf", f"{stem}.yaml", f"{stem}.mjcf.xml")


def _cmd_urdf(args) -> int:
    _check_stem(args.stem)
    check_folder_outputs_writable(
        args.out, robot_file_names(args.stem), args.force, inputs=machine_inputs(args)
    )
    from cpm_model.descriptions.generation import robot_name, write_robot_files

    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.-]*", args.stem):
        raise InputError(
            f"--stem: expected a file name stem of letters, digits, '_', '.', '-' "
            f"(starting with a letter or '_'), got {args.stem!r}"
        )
    machine = machine_of(args)
    paths = write_robot_files(
        machine.geometry(),
        args.out,
        stem=args.stem,
        strokes_mm=machine.strokes_mm,
        force=args.force,
        machine=machine,
        name=robot_name(machine.name),
    )
    return print_written(paths.values())


def _check_stem(stem: str) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.-]*", stem):
        raise InputError(
            f"--stem: expected a file name stem of letters, digits, '_', '.', '-' "
            f"(starting with a letter or '_'), got {shorten(repr(stem))}"
        )


_positive_tol = positive_float("a tolerance > 0 mm")


def _add_point(p, names: tuple[str, str, str], help_text: str) -> None:
    """Three float positionals (a tuple metavar breaks argparse's messages in 3.11)."""
    for name in names:
        p.add_argument(name.lower(), type=float, metavar=name, help=f"{name} {help_text}")


def _add_kinematics(p, names: tuple[str, str, str], what: str, func) -> None:
    """The options of fk and ik: --params, the three values, --machine, --allow-implausible,
    --gravity and its payload."""
    from .gravity import add_compensation_options

    p.add_argument("--params", required=True, help="parameter file (reduced or plane)")
    _add_point(p, names, what)
    add_machine_option(p)
    add_allow_implausible(p)
    add_compensation_options(p)
    p.set_defaults(func=func)


def _add_fk(p) -> None:
    _add_kinematics(p, ("D1", "D2", "D3"), "actuator reading [mm] (from d0)", _cmd_fk)


def _add_ik(p) -> None:
    what = "platform point [mm] (frame: reduced or base, by the file)"
    _add_kinematics(p, ("X", "Y", "Z"), what, _cmd_ik)


def _add_verify(p) -> None:
    from cpm_model.verification.plane_vs_closed_loop import TOLERANCE_MM

    p.add_argument("--samples", type=samples, default=2000, help="random (geometry, pose) samples")
    p.add_argument("--seed", type=seed, default=0, help="random seed")
    p.add_argument("--json", action="store_true", help="print the result as one JSON object")
    p.add_argument(
        "--tolerance-mm",
        type=_positive_tol,
        default=TOLERANCE_MM,
        help="max position error accepted [mm] (exit 1 above it)",
    )
    add_machine_option(p)
    p.set_defaults(func=_cmd_verify)


def _add_urdf(p) -> None:
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--stem", default="cpm", help="file name stem")
    add_force_option(p, "existing files")
    add_machine_option(p)
    p.set_defaults(func=_cmd_urdf)


COMMANDS = (
    Command("fk", "forward kinematics: actuator readings → platform point", _add_fk),
    Command("ik", "inverse kinematics: platform point → actuator readings", _add_ik),
    Command(
        "verify",
        "verify the plane model numerically against the Pinocchio full closed chain",
        _add_verify,
    ),
    Command("urdf", "write the machine's URDF, loop YAML and MJCF", _add_urdf),
)
"""The model commands."""
