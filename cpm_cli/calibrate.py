"""CLI commands `simulate` and `calibrate` (the calibration package).

    cpm simulate ballbar [--truth FILE] [--center X,Y,Z] [--radii 100,150] [--n 32]
                         [--noise-um 0.5] [--order spiral|balanced|interleaved|random]
                         [--repeats N] [--temp-C START,END [--seconds-per-row S]]
                         [--seed S] --out MEAS.csv [--force]
    cpm simulate position [--truth FILE] [--n N] [--noise-um S] [--noise-dist gaussian]
                          [--seed S] --out MEAS.csv [--force]
    cpm simulate truth [--seed S] [--machine FILE] --out TRUTH.json [--force]
    cpm calibrate position MEAS.csv [--frame base|tracker] [--fit-alpha [axis|common]]
                           --out FIT.json [--force]
    cpm calibrate ballbar MEAS.csv [--center X,Y,Z] [--fit-length-offset]
                          [--bar-uncertainty-um U] [--centring-uncertainty-um U]
                          [--temperature-uncertainty-K U] [--monte-carlo N [--error-budget FILE]]
                          [--fit-alpha [axis|common]] [--seed S] --out FIT.json [--force]

A campaign with temperature columns is compensated to 20 C with the machine file's
``[thermal]`` and ``[ballbar] bar_alpha_ppm_per_K`` (calibration.campaigns.thermal); --fit-alpha
fits the scales' α too (calibration.ballbar_fits.thermal_fit). The report's ``thermal`` section says
which.

The default truth is ``cpm_model.machines.builtin.default_truth()`` (the paper's section 5
result). FIT.json is a parameter file plus its ``report`` (README, file formats); the
summary goes to stdout. Bad input exits 2 with one line on stderr and writes nothing.
"""

from __future__ import annotations

import sys

from cpm_model.core.exceptions import CpmError, InputError
from cpm_model.core.guarded_files import check_outputs_writable

from .command import Command, add_actions
from .gravity import add_gravity_options, deflection_function, sag_sentence
from .machine_option import (
    add_machine_option,
    checked_params,
    machine_inputs,
    machine_of,
    or_machine,
)
from .output import add_force_option
from .plan import add_order_options
from .plausible import add_allow_implausible, checked, params_flags
from .values import (
    MAX_MONTE_CARLO_POSES,
    MAX_POSES,
    center_mm,
    int_at_least,
    monte_carlo_runs,
    monte_carlo_size,
    noise_um,
    nonnegative_float,
    per_axis_um,
    radii_mm,
    seed,
)

__all__ = ["COMMANDS"]

_PROGRESS_MIN_RUNS = 20000
"""Without a terminal on stderr, Monte Carlo progress is shown only from this many runs."""

_poses = int_at_least(1, MAX_POSES, "poses")


def _truth(args, machine):
    """The --truth file read for `machine`, or the paper's result on the machine's d̄0."""
    if args.truth is not None:
        return checked_params(args.truth, machine, args)
    return _default_truth(machine)


def _default_truth(machine):
    """The paper's result (`default_truth()`) on the d̄0 of `machine`."""
    from dataclasses import replace

    from cpm_model.machines.builtin import default_truth

    truth = default_truth()
    return replace(truth, d0_mm=machine.d0_mm) if machine.d0_mm != tuple(truth.d0_mm) else truth


def _truth_label(args) -> str:
    return "default (paper section 5)" if args.truth is None else args.truth


def _cmd_simulate_ballbar(args) -> int:
    check_outputs_writable(
        [args.out], args.force, inputs=[args.truth, args.error_budget, *machine_inputs(args)]
    )
    from calibration.instruments.registry import instrument as registered

    machine = machine_of(args)
    bb = machine.ballbar
    args.center = or_machine(args.center, list(bb.pivot_mm))
    args.radii = or_machine(args.radii, list(bb.lengths_mm))
    args.n = or_machine(args.n, bb.poses)
    if args.repeats and args.repeats > args.n - 2:
        raise InputError(
            f"--repeats: {args.repeats} reference poses of {args.n}; expected at most {args.n - 2}"
        )
    if args.n < len(args.radii):  # (the machine file's own poses are checked when read)
        raise InputError(
            f"--n: {args.n} poses for {len(args.radii)} bar lengths; expected at least one "
            "pose per bar length"
        )
    truth = _truth(args, machine)
    deflection = deflection_function(args, machine)
    meas, instrument, pivot_text, noise_text = _simulated_campaign(args, truth, machine, deflection)
    path = registered("ballbar").write(meas, args.out, machine, force=args.force)
    radii = ", ".join(f"{r:g}" for r in args.radii)
    centre = ", ".join(f"{c:g}" for c in args.center)
    deviation = float(abs(instrument.deviation_mm(meas.length_mm)).max())
    print(
        f"wrote {path}: {meas.n_poses} ball-bar poses on hemispheres of radius {radii} mm about "
        f"({centre}) mm; truth {_truth_label(args)}; {noise_text}; seed {args.seed}"
    )
    if args.order != "spiral" or args.repeats:
        print(
            f"  order: {args.order}; {args.repeats} reference poses read at the start, middle "
            f"and end ({meas.n_poses} rows for {meas.n_poses - 2 * args.repeats} poses)"
        )
    print(
        f"  pivot: {pivot_text}; max |length - nominal| {deviation:.4f} mm within the bar's "
        f"range +/-{instrument.range_mm + args.widen_range_mm:g} mm"
    )
    if deflection is not None:
        print(sag_sentence(deflection.last))
    return 0


# --- set-up, instrument range and error budget of a simulated ball-bar campaign -------------
def _simulated_campaign(args, truth, machine, deflection=None):
    """(measurements, instrument, pivot description, noise description) of `simulate ballbar`.

    --pivot setup: the fixed ball is located with the nominal controller at q̄ before the
    run, plus the operator's --centring-error-um (calibration.campaigns.instrument_setup);
    --pivot paper: the
    ball at q̄ + δq of the truth. With --error-budget the non-kinematic errors and the
    budget's instrument noise are simulated (analysis.accuracy.error_budget). The readings are
    checked against the bar's range (widened by --widen-range-mm). deflection: the
    platform's deflection under gravity (--gravity), added at every reading.
    """
    from calibration.campaigns.instrument_setup import BallbarInstrument, simulate_located_campaign
    from cpm_model.kinematics.params import ReducedParams

    centring = _per_axis3(args.centring_error_um)
    if args.pivot == "paper" and args.centring_error_um is not None:
        raise InputError("--centring-error-um: applies to --pivot setup only")
    thermal = _temperature_ramp(args, machine)
    campaign = {  # the pattern, pivot and visiting order, with or without an error budget
        "center_mm": args.center,
        "radii_mm": args.radii,
        "n": args.n,
        "seed": args.seed,
        "locate_pivot": args.pivot == "setup",
        "centring_error_um": centring,
        "order": args.order,
        "repeats": args.repeats,
        "deflection": deflection,
    }
    if args.error_budget is not None:
        from analysis.accuracy.error_budget import budget_measurements, read_error_budget

        if args.noise_um is not None:
            raise InputError("--noise-um: with --error-budget the noise is the budget's noise_um")
        if not isinstance(truth, ReducedParams):
            raise InputError(f"{args.truth}: --error-budget needs a reduced truth")
        budget = read_error_budget(args.error_budget)
        meas, _ = budget_measurements(budget, truth, machine, **campaign)
        noise = budget.noise_of(machine)
        noise_text = f"error budget {args.error_budget} (noise uniform +/-{noise:g} um)"
    else:
        noise = machine.ballbar.accuracy_um if args.noise_um is None else args.noise_um
        noise_text = f"noise uniform +/-{noise:g} um"
        meas = simulate_located_campaign(
            truth, machine, noise_um=noise, thermal=thermal, **campaign
        )
        if thermal is not None:
            noise_text += (
                f"; temperature {thermal.start_C:g} to {thermal.end_C:g} C, scales alpha "
                f"{', '.join(f'{a:g}' for a in thermal.scale_alpha_ppm_per_K)} ppm/K"
                + (
                    ""
                    if thermal.bar_alpha_ppm_per_K is None
                    else f", bar {thermal.bar_alpha_ppm_per_K:g} ppm/K"
                )
            )
    instrument = BallbarInstrument(args.radii, range_mm=machine.ballbar.range_mm, accuracy_um=noise)
    try:
        instrument.check(meas, args.widen_range_mm)
    except InputError as exc:  # rows of the simulated campaign: name what moved them
        source = args.error_budget or args.truth or getattr(args, "machine", None)
        where = f"{source}: " if source else ""
        raise InputError(f"{where}the simulated campaign leaves the bar's range: {exc}") from None
    if args.pivot == "paper":
        pivot_text = "ball at q + dq of the truth (--pivot paper)"
    else:
        pivot_text = (
            "located with the nominal controller at q before the run (--pivot setup), "
            f"centring error {', '.join(f'{v:g}' for v in centring)} um"
        )
    return meas, instrument, pivot_text, noise_text


_SECONDS_PER_ROW = 60.0
"""Time between two rows of a simulated temperature ramp without --seconds-per-row [s]."""


def _temperature_ramp(args, machine):
    """The TemperatureRamp of --temp-C START,END (the machine's [thermal] α for the true
    scales, its [ballbar] bar α for the bar), or None."""
    if args.temp_C is None:
        if args.seconds_per_row is not None:
            raise InputError("--seconds-per-row: give --temp-C START,END too")
        return None
    from calibration.campaigns.thermal import TemperatureRamp

    if args.error_budget is not None:
        raise InputError("--temp-C: not with --error-budget (the budget has its own thermal term)")
    if machine.thermal is None:
        raise InputError(
            "--temp-C: the machine file has no [thermal] table (scale_alpha_ppm_per_K): "
            "pass --machine FILE with one"
        )
    start, end = args.temp_C
    return TemperatureRamp(
        start_C=start,
        end_C=end,
        scale_alpha_ppm_per_K=machine.thermal.scale_alpha_ppm_per_K,
        bar_alpha_ppm_per_K=machine.ballbar.bar_alpha_ppm_per_K,
        seconds_per_row=_SECONDS_PER_ROW if args.seconds_per_row is None else args.seconds_per_row,
    )


def _per_axis3(values) -> list[float]:
    """One value or three [µm] as three (default zeros)."""
    if values is None:
        return [0.0, 0.0, 0.0]
    return list(values) * 3 if len(values) == 1 else list(values)


def _cmd_simulate_budget(args) -> int:
    from dataclasses import replace

    from analysis.accuracy.error_budget import default_error_budget, error_budget_toml
    from cpm_model.core.guarded_files import atomic_write_text

    check_outputs_writable([args.out], args.force, inputs=machine_inputs(args))
    machine = machine_of(args)
    header = (
        "# cpm error budget of a ball-bar campaign (per axis X, Y, Z of the actuators).\n"
        "# Defaults: preloaded ground ball screws (backlash 2 um, C3 periodic error 3 um at a\n"
        "# 10 mm lead), precision profile rails (straightness 3 um over the stroke), steel\n"
        "# screws 11.5 ppm/K with a 0.5 K drift over the campaign, the noise of the machine's\n"
        f"# ball bar ({machine.name!r}: +/-{machine.ballbar.accuracy_um:g} um).\n"
        '# approach: "direct" (pose to pose) or "unidirectional" (from below after 1 mm).\n'
    )
    budget = replace(default_error_budget(), noise_um=machine.ballbar.accuracy_um)
    path = atomic_write_text(args.out, header + error_budget_toml(budget), force=args.force)
    print(f"wrote {path}: the default error budget (edit it, then --error-budget {path})")
    return 0


def _cmd_simulate_position(args) -> int:
    check_outputs_writable([args.out], args.force, inputs=[args.truth, *machine_inputs(args)])
    from calibration.instruments.registry import instrument

    position = instrument("position")
    machine = machine_of(args)
    truth = _truth(args, machine)
    deflection = deflection_function(args, machine)
    meas = position.simulate(
        truth,
        machine,
        n=args.n,
        noise_um=args.noise_um,
        noise=args.noise_dist,
        seed=args.seed,
        deflection=deflection,
    )
    from .model import frame_of

    path = position.write(meas, args.out, machine, force=args.force, frame=frame_of(truth))
    print(
        f"wrote {path}: {meas.n_poses} positions uniform in the stroke box; truth "
        f"{_truth_label(args)}; noise {args.noise_dist} {args.noise_um:g} um; seed {args.seed}"
    )
    if deflection is not None:
        print(sag_sentence(deflection.last))
    return 0


def _cmd_simulate_truth(args) -> int:
    check_outputs_writable([args.out], args.force, inputs=machine_inputs(args))
    from cpm_model.machines.builtin import RANDOM_TRUTH_ANGLE_DEG, RANDOM_TRUTH_DQ_MM, random_truth
    from cpm_model.machines.param_files import save_params

    machine = machine_of(args)
    if args.seed is None:
        truth = _default_truth(machine)
        origin = "the paper's identified result (section 5)"
        report = {"simulated_truth": "default (paper section 5)", "seed": None}
    else:
        truth = random_truth(args.seed, machine.d0_mm)
        origin = (
            f"random (seed {args.seed}): gamma, theta uniform in +/-{RANDOM_TRUTH_ANGLE_DEG:g} "
            f"deg, dq uniform in +/-{RANDOM_TRUTH_DQ_MM:g} mm, dl 0, scale 1"
        )
        report = {"simulated_truth": origin, "seed": args.seed}
    report["frame"] = "reduced"
    path = save_params(truth, args.out, report=report, force=args.force, machine=machine)
    d0 = ", ".join(f"{v:g}" for v in truth.d0_mm)
    print(f"wrote {path}: a simulated true machine, {origin}; d0 ({d0}) mm")
    return 0


def _cmd_calibrate_position(args) -> int:
    check_outputs_writable([args.out], args.force, inputs=[args.meas, *machine_inputs(args)])
    from calibration.instruments.registry import instrument
    from calibration.reports.fit_report import format_summary
    from calibration.uncertainty.pre_fit_checks import check_position_campaign
    from cpm_model.machines.param_files import params_to_dict
    from cpm_model.machines.plausibility import scale_findings

    machine = machine_of(args)
    # the same file of either instrument: --frame says which frame its points are in
    position = instrument("tracker" if args.frame == "tracker" else "position")
    meas = position.read(args.meas, machine)
    check_position_campaign(meas, args.meas)
    if args.frame == "tracker":
        for flag, used in (("--gravity", args.gravity), ("--fit-alpha", args.fit_alpha)):
            if used:
                raise InputError(
                    f"{flag}: not with --frame tracker (the temperature and deflection models "
                    "are in the base frame; calibrate in the base frame)"
                )
        return _calibrate_tracker(args, meas, machine, position)
    deflection = deflection_function(args, machine)
    if deflection is not None:  # the weightless machine's points: p − δ(d)
        from dataclasses import replace

        from cpm_model.core.validation import read_only

        sag = deflection(meas.d_mm)
        meas = replace(meas, p_mm=read_only(meas.p_mm - sag))
    fit, thermal = _thermal_fit(args, meas, machine)
    report = position.report(fit, machine)
    if deflection is not None:
        from .gravity import gravity_section

        report["gravity"] = gravity_section(deflection.last)
    thermal_lines = _add_thermal(args, report, meas, thermal)
    cos_gamma = [limb.cos_gamma for limb in fit.limbs]
    report["flags"] += checked(scale_findings(cos_gamma), args.meas, args)
    report["flags"] += params_flags(fit.params, args.meas, args, machine)
    summary = format_summary(report, params_to_dict(fit.params), gamma_reading=args.gamma_reading)
    return _save_fit(args, fit.params, report, machine, [summary, *thermal_lines])


def _save_fit(args, params, report: dict, machine, lines: list[str]) -> int:
    """Write the fitted `params` with `report` to --out, print `lines` (the summary
    first) and where it wrote; exit code 0."""
    from cpm_model.machines.param_files import save_params

    save_params(params, args.out, report=report, force=args.force, machine=machine)
    for line in lines:
        print(line)
    print(f"wrote {args.out}")
    return 0


def _calibrate_tracker(args, meas, machine, tracker) -> int:
    """`calibrate position --frame tracker`: kinematics and registration fitted together
    (tracker: the ``tracker`` instrument)."""
    from calibration.reports.tracker_report import tracker_summary
    from cpm_model.machines.param_files import params_to_dict
    from cpm_model.machines.plausibility import scale_findings

    fit = _in_file(args.meas, tracker.fit, meas, machine)
    report = tracker.report(fit, machine)
    report["flags"] += checked(scale_findings(fit.factors), args.meas, args)
    report["flags"] += params_flags(fit.params, args.meas, args, machine)
    return _save_fit(
        args, fit.params, report, machine, [tracker_summary(report, params_to_dict(fit.params))]
    )


def _thermal_fit(args, meas, machine, **fit_options):
    """(fit, (ThermalCompensation, AlphaFit or None)) of a campaign: compensated to 20 C
    with the machine's thermal model, and with α fitted under --fit-alpha."""
    from calibration.ballbar_fits.fit import fit_ballbar
    from calibration.ballbar_fits.thermal_fit import fit_ballbar_alpha, fit_position_alpha
    from calibration.campaigns.measurements import BallbarMeasurements
    from calibration.campaigns.thermal import compensate_campaign
    from calibration.position_fits.fit import fit_position

    compensated, comp = compensate_campaign(meas, machine)
    ballbar = isinstance(meas, BallbarMeasurements)
    if args.fit_alpha is None:
        if ballbar:
            return _in_file(args.meas, fit_ballbar, compensated, **fit_options), (comp, None)
        return _in_file(args.meas, fit_position, compensated, d0_mm=machine.d0_mm), (comp, None)
    alpha0 = None if machine.thermal is None else machine.thermal.scale_alpha_ppm_per_K
    options = {"alpha0_ppm_per_K": alpha0, "common": args.fit_alpha == "common"}
    if ballbar:
        options["bar_alpha_ppm_per_K"] = comp.bar_alpha_ppm_per_K
        af = _in_file(args.meas, fit_ballbar_alpha, meas, **fit_options, **options)
    else:
        af = _in_file(args.meas, fit_position_alpha, meas, machine.d0_mm, **options)
    return af.fit, (comp, af)


def _add_thermal(args, report: dict, meas, thermal) -> list[str]:
    """Add the thermal section and its flags (and the implausible temperatures) to the
    report; the summary lines to print."""
    from calibration.campaigns.columns import temperature_findings
    from calibration.reports.thermal_report import thermal_flags, thermal_lines, thermal_section

    section = thermal_section(meas, *thermal)
    report["thermal"] = section
    report["flags"] += checked(temperature_findings(meas), args.meas, args)
    report["flags"] += thermal_flags(section, report["scale"]["sigma_ppm"])
    return thermal_lines(section)


def _in_file(path: str, fn, *args, **kwargs):
    """Call fn; a CpmError it raises gets the measurement file's name in front."""
    try:
        return fn(*args, **kwargs)
    except CpmError as exc:
        msg = str(exc)
        if msg.startswith(str(path)):
            raise
        raise type(exc)(f"{path}: {msg}") from None


def _progress_printer(total: int):
    """Monte Carlo progress on stderr: a live line on a terminal, else 10 % steps for big N."""
    tty = sys.stderr.isatty()
    if not tty and total < _PROGRESS_MIN_RUNS:
        return None
    shown = [0]

    def show(done: int, total: int) -> None:
        if tty:
            end = "\n" if done >= total else ""
            print(f"\rmonte carlo: {done}/{total}", end=end, file=sys.stderr, flush=True)
        elif done >= total or done * 10 // total > shown[0]:
            shown[0] = done * 10 // total
            print(f"monte carlo: {done}/{total}", file=sys.stderr, flush=True)

    return show


def _cmd_calibrate_ballbar(args) -> int:
    check_outputs_writable(
        [args.out], args.force, inputs=[args.meas, args.error_budget, *machine_inputs(args)]
    )
    from calibration.instruments.registry import instrument
    from calibration.reports.fit_report import format_summary
    from calibration.uncertainty.montecarlo import monte_carlo_ballbar
    from calibration.uncertainty.pre_fit_checks import check_ballbar_campaign
    from cpm_model.kinematics.fit_layout import LAYOUTS
    from cpm_model.machines.param_files import params_to_dict
    from cpm_model.machines.plausibility import centre_findings

    machine = machine_of(args)
    args.center = or_machine(args.center, list(machine.ballbar.pivot_mm))
    args.bar_lengths_mm = or_machine(args.bar_lengths_mm, list(machine.ballbar.lengths_mm))
    bar = instrument("ballbar")
    meas = bar.read(args.meas, machine)
    budget = None
    if args.error_budget is not None:  # read before any work: a bad file costs nothing
        from analysis.accuracy.error_budget import read_error_budget

        budget = read_error_budget(args.error_budget)
    if args.monte_carlo is not None and meas.n_poses > MAX_MONTE_CARLO_POSES:
        raise InputError(
            f"--monte-carlo: at most {MAX_MONTE_CARLO_POSES} poses, {args.meas} has "
            f"{meas.n_poses}; the report's linearised sigma holds for large campaigns "
            "(or run the Monte Carlo check on a subset)"
        )
    if args.monte_carlo is not None:
        monte_carlo_size(args.monte_carlo, meas.n_poses, args.meas)
    check_ballbar_campaign(
        meas, args.meas, args.center, args.fit_length_offset, d0_mm=machine.d0_mm
    )
    _check_range(args, meas, machine)
    options = {"fit_length_offset": args.fit_length_offset, "layout": LAYOUTS[args.model]}
    gravity = sag = None
    if args.gravity:
        from calibration.campaigns.thermal import compensate_campaign

        from .gravity import fit_ballbar_gravity

        if args.fit_alpha is not None:
            raise InputError("--fit-alpha: not with --gravity (fit alpha without --gravity)")
        compensated, comp = compensate_campaign(meas, machine)
        loaded, gravity = _in_file(
            args.meas, fit_ballbar_gravity, args, machine, compensated, **options
        )
        fit, sag = loaded.fit, loaded.factor * loaded.deflection_mm  # c δ: what the fit holds
        thermal = (comp, None)
    else:
        deflection_function(args, machine)  # the option checks
        fit, thermal = _thermal_fit(
            args, meas, machine, center_mm=args.center, d0_mm=machine.d0_mm, **options
        )
    mc = None
    if args.monte_carlo is not None:
        mc = monte_carlo_ballbar(
            fit, args.monte_carlo, seed=args.seed, progress=_progress_printer(args.monte_carlo)
        )
    inputs = _budget_inputs(args, machine)
    uncertainty = _uncertainty(args, fit, machine, budget, inputs)
    report = bar.report(fit, machine, monte_carlo=mc, inputs=inputs, uncertainty=uncertainty)
    report["flags"] += params_flags(fit.params, args.meas, args, machine)
    report["flags"] += checked(centre_findings(fit.params.dq_mm, key="--center"), None, args)
    _gravity_records(args, fit, machine, report, gravity)
    extra = _add_thermal(args, report, meas, thermal)
    if report["thermal"]["compensated"]:  # repeated poses by their raw readings
        from calibration.reports.thermal_report import compensated_drift

        noise_um = machine.ballbar.accuracy_um / 3**0.5
        drift, flags = compensated_drift(meas.d_mm, fit.residuals_mm, noise_um)
        if drift is not None:
            report["drift"], report["flags"] = drift, report["flags"] + flags
    extra += _monte_carlo_extras(args, fit, mc, report, machine, budget, uncertainty, sag)
    summary = format_summary(report, params_to_dict(fit.params), gamma_reading=args.gamma_reading)
    return _save_fit(args, fit.params, report, machine, [summary, *extra])


def _gravity_records(args, fit, machine, report: dict, gravity) -> None:
    """The report's gravity record (--gravity) and gravity-signature test (one line on
    stderr when it flags the fit)."""
    from .gravity import signature_record, wants_signature_check

    if gravity is not None:
        report["gravity"] = gravity
    if not wants_signature_check(args, machine):
        report["gravity_signature"] = {
            "checked": False,
            "reason": "the machine file declares no [stiffness] or [payload]; "
            "--gravity-check runs the test",
        }
        return
    record, flags = signature_record(fit, machine)
    report["gravity_signature"] = {"checked": True, **record}
    report["flags"] += flags
    for line in flags:
        print(f"{args.meas}: {line}", file=sys.stderr)


# --- uncertainty budget, instrument range and error-budget Monte Carlo of a ball-bar fit ----
def _thermal_alpha(machine):
    """The machine's thermal expansion per axis [ppm/K] (its ``[thermal]`` table), or
    None when the machine has no thermal model."""
    thermal = machine.thermal
    return None if thermal is None else thermal.scale_alpha_ppm_per_K


def _budget_inputs(args, machine):
    """What the bar (the machine's accuracy), the machine's thermal model and the
    options declare for the report and its uncertainty budget."""
    from calibration.uncertainty.budget import BudgetInputs

    return BudgetInputs(
        machine.ballbar.accuracy_um,
        bar_lengths_mm=args.bar_lengths_mm,
        bar_uncertainty_um=args.bar_uncertainty_um,
        centring_uncertainty_um=args.centring_uncertainty_um,
        temperature_uncertainty_K=args.temperature_uncertainty_K,
        thermal_alpha_ppm_per_K=_thermal_alpha(machine),
    )


def _uncertainty(args, fit, machine, budget, inputs):
    """The report's uncertainty budget of `inputs`; with --error-budget its sources are
    declared terms and its noise is the budget's instrument accuracy."""
    from dataclasses import replace

    from calibration.uncertainty.budget import uncertainty_budget

    if fit.n_poses <= len(fit.names):
        return None  # no residual dof: the report has no uncertainty budget
    if budget is not None:
        import numpy as np

        from analysis.accuracy.uncertainty_coverage import budget_terms

        centre = np.asarray(args.center, dtype=float)
        terms = budget_terms(
            budget, fit.params, machine, fit.measurements.d_mm, centre, centre - fit.d0_mm
        )
        inputs = replace(inputs, accuracy_um=budget.noise_of(machine), systematic_terms=terms)
    return _in_file(args.meas, uncertainty_budget, fit, inputs)


def _check_range(args, meas, machine) -> None:
    """Refuse readings outside the bar's range about its nominal lengths (InputError, row named)."""
    from calibration.campaigns.instrument_setup import BallbarInstrument

    if args.error_budget is not None and args.monte_carlo is None:
        raise InputError("--error-budget: give --monte-carlo N too (the runs of the budget)")
    if args.error_budget is not None and args.fit_length_offset:
        raise InputError("--error-budget: the budget Monte Carlo fits without the bar offset δl")
    instrument = BallbarInstrument(
        args.bar_lengths_mm,
        range_mm=machine.ballbar.range_mm,
        accuracy_um=machine.ballbar.accuracy_um,
    )
    _in_file(args.meas, instrument.check, meas, args.widen_range_mm)


def _monte_carlo_extras(
    args, fit, mc, report: dict, machine, budget=None, uncertainty=None, deflection_mm=None
) -> list[str]:
    """Bias and RMS error of the noise Monte Carlo and, with --error-budget, the budget
    Monte Carlo (bias, spread, RMS error beside the instrument-only and residual-based σ,
    the XY circle after compensation, and the coverage of the report's 95 % intervals:
    ``report.uncertainty.coverage_95``), added to the report; the lines to print.
    deflection_mm: the deflection a gravity-aware fit held at its poses (--gravity).
    """
    import numpy as np

    from cpm_model.core.jsonable import to_json_builtin

    lines = []
    if mc is not None:
        sigma = np.asarray(mc.sigma_linear)
        section = report["monte_carlo"]
        section["bias_bounded"] = to_json_builtin(np.asarray(mc.bias_bounded))
        section["rms_error_bounded"] = to_json_builtin(np.asarray(mc.rms_error_bounded))
        lines.append("  Monte Carlo bias / sigma and RMS error / sigma (bounded estimator):")
        for name, b, r, sd in zip(
            mc.names, mc.bias_bounded, mc.rms_error_bounded, sigma, strict=True
        ):
            lines.append(f"    {name:8s} bias {b / sd:+.3f}  rms error {r / sd:.3f}")
    if budget is None:
        return lines
    from analysis.accuracy.error_budget import budget_monte_carlo

    try:
        bmc = budget_monte_carlo(
            budget,
            fit.params,
            machine,
            n_runs=args.monte_carlo,
            seed=args.seed,
            center_mm=args.center,
            d_mm=fit.measurements.d_mm,
            locate_pivot=False,
            layout=fit.layout,
            # --gravity: every run deflects as the fit predicted and is fitted with it
            **(
                {}
                if deflection_mm is None
                else {"deflection_mm": deflection_mm, "gravity_fit": True}
            ),
        )
    except InputError as exc:
        raise InputError(f"{args.error_budget}: budget Monte Carlo {exc}") from None
    if uncertainty is not None:
        from analysis.accuracy.uncertainty_coverage import coverage_95

        coverage = coverage_95(bmc, uncertainty)
        report["uncertainty"]["coverage_95"] = {
            "budget_file": str(args.error_budget),
            **coverage.to_dict(),
            "explanation": (
                "fraction of the simulated campaigns (the fitted machine, the file's readings, "
                "the budget's errors) whose interval value + correction +/- U95 holds the "
                "truth; coverage_white_noise_interval: of t sigma sqrt(diag((J^T J)^-1)), "
                "the interval without the declared terms"
            ),
        }
    rows, summary = bmc.rows(), bmc.summary()
    report["error_budget_monte_carlo"] = {
        "budget_file": str(args.error_budget),
        "about": "the fitted machine, the file's readings in file order, the budget's errors",
        "parameters": rows,
        **summary,
        "explanation": (
            "bias, std, rms_error: of the refits about the fitted machine under the budget; "
            "sigma_instrument: linearised with the instrument noise only; sigma_residual: "
            "linearised and scaled by each run's residual (what one campaign's report says)"
        ),
    }
    lines.append(
        f"  error budget Monte Carlo ({summary['n_runs']} runs, {args.error_budget}): residual "
        f"RMS mean {summary['residual_rms_um_mean']:.3f} um; XY circle after compensation "
        f"max |dr| mean {summary['circle_after_max_abs_radial_error_um_mean']:.3f} um, "
        f"95 % {summary['circle_after_max_abs_radial_error_um_p95']:.3f} um"
    )
    lines.append(
        f"    {'parameter':10s}{'unit':>5s}{'bias':>11s}{'std':>10s}{'rms err':>10s}"
        f"{'sigma instr':>13s}{'sigma resid':>13s}"
    )
    for row in rows:
        lines.append(
            f"    {row['parameter']:10s}{row['unit']:>5s}{row['bias']:>+11.4g}{row['std']:>10.4g}"
            f"{row['rms_error']:>10.4g}{row['sigma_instrument']:>13.4g}"
            f"{row['sigma_residual']:>13.4g}"
        )
    return lines


def _add_simulate(sim) -> None:
    sim_sub = add_actions(sim, "campaign", "CAMPAIGN")

    p = sim_sub.add_parser("ballbar", help="ball-bar lengths on two upper hemispheres (section 5)")
    p.add_argument("--truth", help="true machine: parameter file (default: the paper's result)")
    p.add_argument(
        "--center", type=center_mm, help="fixed ball X,Y,Z [mm] (default: the machine's pivot)"
    )
    p.add_argument(
        "--radii", type=radii_mm, help="hemisphere radii [mm] (default: the machine's lengths)"
    )
    p.add_argument("--n", type=_poses, help="number of poses (default: the machine's)")
    p.add_argument(
        "--noise-um", type=noise_um, help="uniform ±noise [µm] (default: the machine's accuracy)"
    )
    add_machine_option(p)
    p.add_argument("--seed", type=seed, default=0, help="random seed")
    p.add_argument("--out", required=True, help="output CSV")
    add_force_option(p)
    add_order_options(p, default="spiral")
    _add_setup_options(p)
    add_gravity_options(p)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_simulate_ballbar)

    p = sim_sub.add_parser("budget", help="write the default error budget (TOML) to edit")
    p.add_argument("--out", required=True, help="output budget.toml")
    add_force_option(p)
    add_machine_option(p)
    p.set_defaults(func=_cmd_simulate_budget)

    p = sim_sub.add_parser("position", help="laser-tracker points at random readings")
    p.add_argument("--truth", help="true machine: parameter file (default: the paper's result)")
    p.add_argument("--n", type=_poses, default=50, help="number of poses")
    p.add_argument("--noise-um", type=noise_um, default=10.0, help="noise level [µm]")
    p.add_argument(
        "--noise-dist",
        choices=("gaussian", "uniform"),
        default="gaussian",
        help="gaussian: σ = noise; uniform: ±noise",
    )
    add_machine_option(p)
    p.add_argument("--seed", type=seed, default=0, help="random seed")
    p.add_argument("--out", required=True, help="output CSV")
    add_force_option(p)
    add_gravity_options(p)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_simulate_position)

    p = sim_sub.add_parser(
        "truth", help="write a simulated true machine (parameter file) for --truth"
    )
    p.description = (
        "Write a reduced parameter file to use as --truth (circle-test, simulate ballbar, "
        "simulate position). Without --seed: the paper's identified result (section 5) "
        "on the machine's d0. With --seed S: a random plausible machine, gamma_i and "
        "theta_k uniform in +/-0.15 deg, dq_k uniform in +/-1 mm, dl = 0, scale 1."
    )
    p.add_argument(
        "--seed", type=seed, help="random plausible machine of this seed (default: the paper's)"
    )
    add_machine_option(p)
    p.add_argument("--out", required=True, help="output TRUTH.json (reduced parameters)")
    add_force_option(p)
    p.set_defaults(func=_cmd_simulate_truth)


def _add_setup_options(p) -> None:
    """The set-up, instrument-range and error-budget options of `simulate ballbar`."""
    p.add_argument(
        "--pivot",
        choices=("setup", "paper"),
        default="setup",
        help="setup (default): the fixed ball is located with the nominal controller at the "
        "centre before the run; paper: the ball at q + dq of the truth (outside a real bar's "
        "range for the default truth: needs --widen-range-mm)",
    )
    p.add_argument(
        "--centring-error-um",
        type=per_axis_um(nonnegative=False),
        metavar="E",
        help="operator's centring error of the located ball [µm, truth frame]: E or EX,EY,EZ",
    )
    _add_range_and_budget(
        p, "simulate the non-kinematic errors of this TOML budget (cpm simulate budget)"
    )
    p.add_argument(
        "--temp-C",
        type=_temperature_pair,
        metavar="START,END",
        help="machine and bar temperature [C] at the first and last row, linear in between: "
        "the true scales expand with the machine file's [thermal] alpha (the bar with its "
        "[ballbar] bar_alpha_ppm_per_K); writes t_s, temp_C (and bar_temp_C)",
    )
    p.add_argument(
        "--seconds-per-row",
        type=nonnegative_float("a time >= 0 s"),
        metavar="S",
        help=f"time between rows with --temp-C [s] (default {_SECONDS_PER_ROW:g})",
    )


def _temperature_pair(text: str) -> list[float]:
    """START,END [°C], neither below absolute zero (an argparse type)."""
    import argparse

    from .values import float_list

    values = float_list(text, "two comma-separated temperatures START,END in C", (2,))
    if min(values) < -273.15:
        raise argparse.ArgumentTypeError(
            f"expected temperatures >= -273.15 C (absolute zero), got {text!r}"
        )
    return values


def _add_range_and_budget(p, budget_help: str) -> None:
    """--widen-range-mm (the bar's measuring range) and --error-budget FILE."""
    p.add_argument(
        "--widen-range-mm",
        type=nonnegative_float("a widening >= 0 mm"),
        default=0.0,
        metavar="W",
        help="accept readings up to W mm beyond the bar's range (the machine's [ballbar] range_mm)",
    )
    p.add_argument("--error-budget", metavar="FILE", help=budget_help)


def _add_calibrate(cal) -> None:
    cal_sub = add_actions(cal, "campaign", "CAMPAIGN")

    p = cal_sub.add_parser("position", help="full-position calibration (eq. 10-13)")
    p.add_argument("meas", metavar="MEAS.csv", help="position measurements")
    p.add_argument(
        "--frame",
        choices=("base", "tracker"),
        default="base",
        help="frame of x_mm,y_mm,z_mm: base (the machine's, default: plane parameters) or "
        "tracker (an unknown rigid frame: the registration is fitted with the kinematics, "
        "reduced parameters written)",
    )
    p.add_argument("--out", required=True, help="output FIT.json (plane parameters + report)")
    add_force_option(p)
    _add_fit_alpha(p)
    _add_gamma_reading(p)
    add_machine_option(p)
    add_gravity_options(p, calibrate=True)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_calibrate_position)

    p = cal_sub.add_parser("ballbar", help="ball-bar calibration (eq. 15-17, IPOPT)")
    p.add_argument("meas", metavar="MEAS.csv", help="ball-bar measurements")
    p.add_argument(
        "--center", type=center_mm, help="nominal fixed ball [mm] (default: the machine's pivot)"
    )
    p.add_argument("--fit-length-offset", action="store_true", help="also fit the bar offset δl")
    p.add_argument(
        "--model",
        choices=("scale", "paper"),
        default="scale",
        help="scale: per-axis scale k_i = scale_i cos(gamma_i), unbounded (default); "
        "paper: the paper's incident angles, 1 - cos(gamma_i) >= 0",
    )
    p.add_argument(
        "--monte-carlo",
        type=monte_carlo_runs,
        metavar="N",
        help="check σ with N noise re-simulations",
    )
    p.add_argument("--seed", type=seed, default=0, help="Monte Carlo random seed")
    p.add_argument("--out", required=True, help="output FIT.json (reduced parameters + report)")
    add_force_option(p)
    _add_fit_alpha(p)
    _add_gamma_reading(p)
    _add_instrument_options(p)
    add_machine_option(p)
    add_gravity_options(p, calibrate=True, ballbar=True)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_calibrate_ballbar)


def _add_fit_alpha(p) -> None:
    p.add_argument(
        "--fit-alpha",
        nargs="?",
        const="axis",
        choices=("axis", "common"),
        help="also fit the scales' thermal expansion alpha [ppm/K] from the campaign's "
        "temperature columns: one per axis (axis, the default) or one common; the report "
        "gives its sigma, its correlation with k and whether the span identifies it",
    )


def _add_gamma_reading(p) -> None:
    p.add_argument(
        "--gamma-reading",
        action="store_true",
        help="also print each scale k_i read as an incident angle gamma_i = acos k_i (exact "
        "lead assumed; lead error and cos gamma cannot be told apart by any position "
        "measurement)",
    )


def _add_instrument_options(p) -> None:
    """The instrument-range and error-budget options of `calibrate ballbar`."""

    p.add_argument(
        "--bar-lengths-mm",
        type=radii_mm,
        metavar="L1,L2",
        help="nominal (calibrated) lengths of the bar [mm] (default: the machine's lengths)",
    )
    p.add_argument(
        "--bar-uncertainty-um",
        type=nonnegative_float("a standard uncertainty >= 0 um"),
        metavar="U",
        help="standard uncertainty of each calibrated bar length [µm] (its certificate): "
        "propagated into sigma(k), sigma(theta), sigma(dq) of the report's bar_length",
    )
    p.add_argument(
        "--centring-uncertainty-um",
        type=per_axis_um(nonnegative=True),
        metavar="U",
        help="standard uncertainty of the located ball's centring [µm]: U or UX,UY,UZ "
        "(enters dq of the uncertainty budget)",
    )
    p.add_argument(
        "--temperature-uncertainty-K",
        type=nonnegative_float("a standard uncertainty >= 0 K"),
        metavar="U",
        help="standard uncertainty of the measured machine temperature [K] (with the "
        "machine's thermal model)",
    )
    _add_range_and_budget(
        p,
        "with --monte-carlo N: bias, spread and RMS error of every parameter under this "
        "TOML error budget (cpm simulate budget), the XY circle after compensation, the "
        "budget's sources in the uncertainty budget and the coverage of its 95 %% intervals",
    )


COMMANDS = (
    Command("simulate", "simulate a measurement campaign from a known machine", _add_simulate),
    Command("calibrate", "identify the kinematic parameters from measurements", _add_calibrate),
)
"""The `simulate` and `calibrate` commands."""
