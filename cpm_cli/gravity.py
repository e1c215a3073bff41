"""Gravity options of `simulate` and `calibrate`: the machine's weight and payload.

--gravity                 deflect the platform under the machine's loads (its
                          [stiffness], bodies and [payload]) at every reading
--payload-kg M            payload mass [kg] (replaces the machine file's [payload])
--payload-com-mm X,Y,Z    its centre of mass, platform frame [mm]
--fit-compliance          (calibrate ballbar --gravity) fit one factor on the
                          predicted deflection
--gravity-check           (calibrate ballbar) test the residual for an unmodelled
                          load (runs anyway when the machine declares [stiffness]
                          or [payload])

`fk`, `ik` and `codegen` take --gravity too (`add_compensation_options`): the
kinematics with the tabulated deflection (`cpm_model.weight.loaded_kinematics`).
"""

from __future__ import annotations

from cpm_model.core.exceptions import InputError

from .values import center_mm, nonnegative_float

__all__ = [
    "add_compensation_options",
    "add_gravity_options",
    "deflection_function",
    "fit_ballbar_gravity",
    "gravity_section",
    "loaded_of",
    "loads_of",
    "sag_sentence",
    "signature_record",
    "wants_signature_check",
]

_MAX_PAYLOAD_KG = 1.0e4


def _payload_kg(text: str) -> float:
    value = nonnegative_float("a payload mass >= 0 kg")(text)
    if value >= _MAX_PAYLOAD_KG:
        from .values import _fail

        raise _fail(f"a payload mass < {_MAX_PAYLOAD_KG:g} kg", text)
    return value


def _add_payload_options(p, *, mass: bool = True) -> None:
    """--payload-kg (unless mass is False) and --payload-com-mm."""
    if mass:
        p.add_argument(
            "--payload-kg",
            type=_payload_kg,
            metavar="M",
            help="payload mass [kg] (default: the machine file's [payload], else 0)",
        )
    p.add_argument(
        "--payload-com-mm",
        type=center_mm,
        metavar="X,Y,Z",
        help="payload centre of mass in the platform frame [mm] (default: the machine's, else 0)",
    )


def add_gravity_options(p, *, calibrate: bool = False, ballbar: bool = False) -> None:
    """--gravity, --payload-kg, --payload-com-mm (and for calibrate ballbar
    --fit-compliance, --gravity-check)."""
    what = (
        "fit with the platform's predicted deflection under the machine's weight and payload "
        "(needs the machine file's [stiffness])"
        if calibrate
        else "deflect the platform under the machine's weight and payload at every reading "
        "(needs the machine file's [stiffness])"
    )
    p.add_argument("--gravity", action="store_true", help=what)
    _add_payload_options(p)
    if calibrate and ballbar:
        p.add_argument(
            "--fit-compliance",
            action="store_true",
            help="with --gravity: also fit one factor on the predicted deflection (its sigma "
            "and correlations with the kinematic parameters are reported)",
        )
        p.add_argument(
            "--gravity-check",
            action="store_true",
            help="test the residual for the signature of an unmodelled load (about 1-2 s; "
            "runs anyway when the machine file declares [stiffness] or [payload])",
        )


def loads_of(args, machine):
    """The `MachineLoads` of the run (InputError for payload options without a use)."""
    from cpm_model.machines.loads import machine_loads

    used = args.gravity or getattr(args, "gravity_check", False)
    if not used and (args.payload_kg is not None or args.payload_com_mm is not None):
        flag = "--payload-kg" if args.payload_kg is not None else "--payload-com-mm"
        raise InputError(f"{flag}: applies with --gravity (or --gravity-check)")
    if getattr(args, "fit_compliance", False) and not args.gravity:
        raise InputError("--fit-compliance: applies with --gravity")
    return machine_loads(machine, payload_kg=args.payload_kg, payload_com_mm=args.payload_com_mm)


def deflection_function(args, machine):
    """None without --gravity; else readings [n x 3] → deflection [n x 3] mm under the
    run's loads (the machine's [stiffness] required: InputError naming the file)."""
    if not args.gravity:
        loads_of(args, machine)  # the option checks
        return None
    import numpy as np

    from cpm_model.weight.deflection import gravity_deflection, stiffness_of

    stiffness_of(machine)
    loads = loads_of(args, machine)
    cache: dict = {}

    def deflection(d_mm):
        d = np.atleast_2d(np.asarray(d_mm, dtype=float))
        key = d.tobytes()
        if key not in cache:
            cache[key] = gravity_deflection(machine, d, loads=loads)
        deflection.last = cache[key]
        return np.asarray(cache[key].position_mm)

    deflection.last = None
    return deflection


def wants_signature_check(args, machine) -> bool:
    """Run the gravity-signature test: --gravity-check, or a machine with declared
    [stiffness] or [payload]."""
    return bool(
        getattr(args, "gravity_check", False)
        or machine.stiffness_table is not None
        or machine.payload is not None
    )


def gravity_section(sag) -> dict:
    """The report's `gravity` record of a `GravityDeflection` (a simulation's or a
    gravity-aware fit's): its range over the campaign [µm] and its assumptions."""
    import numpy as np

    size = np.linalg.norm(sag.position_mm, axis=1) * 1e3
    horizontal = np.linalg.norm(sag.position_mm[:, :2], axis=1) * 1e3
    return {
        "deflection_um": {
            "min": float(size.min()),
            "max": float(size.max()),
            "rms": float(np.sqrt(np.mean(size**2))),
            "max_horizontal": float(horizontal.max()),
        },
        "moving_mass_kg": sag.total_mass_kg,
        "frame": "base (platform point P, loaded minus weightless)",
        "assumptions": sag.assumptions,
    }


def sag_sentence(sag) -> str:
    """One line: the deflection's range over the readings and its assumptions."""
    sec = gravity_section(sag)["deflection_um"]
    return (
        f"  gravity: platform deflection {sec['min']:.1f} to {sec['max']:.1f} um "
        f"(horizontal up to {sec['max_horizontal']:.1f} um), base frame; {sag.assumptions}"
    )


def fit_ballbar_gravity(args, machine, meas, **options):
    """(`LoadedFit`, report record) of `calibrate ballbar --gravity`: the fit with the
    predicted deflection (`calibration.ballbar_fits.loaded_fit`)."""
    from calibration.ballbar_fits.loaded_fit import fit_ballbar_loaded

    deflection = deflection_function(args, machine)
    sag = deflection(meas.d_mm)
    loaded = fit_ballbar_loaded(
        meas,
        args.center,
        machine.d0_mm,
        sag,
        fit_compliance=getattr(args, "fit_compliance", False),
        **options,
    )
    record = gravity_section(deflection.last)
    record["length_correction_um"] = {
        "min": float(loaded.correction_mm.min() * 1e3),
        "max": float(loaded.correction_mm.max() * 1e3),
    }
    record["compliance_factor"] = {
        "value": loaded.factor,
        "fitted": loaded.factor_sigma is not None,
        "sigma": loaded.factor_sigma,
        "correlation": loaded.factor_correlation,
    }
    return loaded, record


def signature_record(fit, machine) -> tuple[dict, list[str]]:
    """(report record, flags) of the gravity-signature test of `fit`."""
    from calibration.ballbar_fits.gravity_signature import gravity_signature_test

    test = gravity_signature_test(fit, machine)
    flags = [test.sentence()] if test.flagged else []
    return test.to_dict(), flags


def add_compensation_options(p, *, codegen: bool = False) -> None:
    """--gravity and its payload options for fk/ik (--payload-kg, --payload-com-mm) or
    codegen (--payload-com-mm, --max-payload-kg)."""
    if codegen:
        what = (
            "add the gravity compensation (cpm_fk_loaded/cpm_ik_loaded; linuxcnc: the "
            "payload-kg pin) from a deflection map of the machine (needs its [stiffness])"
        )
    else:
        what = (
            "apply the platform's deflection under the machine's weight and the payload "
            "(a deflection map of the machine; needs its [stiffness])"
        )
    p.add_argument("--gravity", action="store_true", help=what)
    _add_payload_options(p, mass=not codegen)
    if codegen:
        p.add_argument(
            "--max-payload-kg",
            type=_payload_kg,
            metavar="M",
            help="largest payload the generated inverse is designed for [kg] (default: twice "
            "the machine file's payload, else 2)",
        )


def loaded_of(args, machine, params):
    """(LoadedKinematics, payload_kg) of the run, or None without --gravity (its
    options refused then); the machine's [stiffness] required (InputError naming the
    file). The map is built once per machine and kept (`cpm_model.weight.deflection_cache`)."""
    names = ("payload_kg", "payload_com_mm", "max_payload_kg")
    if not args.gravity:
        for name in names:
            if getattr(args, name, None) is not None:
                raise InputError(f"--{name.replace('_', '-')}: applies with --gravity")
        return None
    from cpm_model.weight.deflection import stiffness_of
    from cpm_model.weight.deflection_cache import cached_deflection_map
    from cpm_model.weight.loaded_kinematics import loaded_kinematics

    stiffness_of(machine)
    payload = getattr(args, "payload_kg", None)
    payload = machine.payload_kg if payload is None else payload
    table = cached_deflection_map(machine, payload_com_mm=args.payload_com_mm)
    top = getattr(args, "max_payload_kg", None)
    if top is None:
        top = max(2.0 * table.reference_kg, payload)
    return loaded_kinematics(params, table, max_payload_kg=top), payload
