"""CLI commands `simulate` and `calibrate` (the calibration package).

    cpm simulate ballbar [--truth FILE] [--center X,Y,Z] [--radii 100,150] [--n 32]
                         [--noise-um 0.5] [--seed S] --out MEAS.csv [--force]
    cpm simulate position [--truth FILE] [--n N] [--noise-um S] [--noise-dist gaussian]
                          [--seed S] --out MEAS.csv [--force]
    cpm calibrate position MEAS.csv --out FIT.json [--force]
    cpm calibrate ballbar MEAS.csv [--center X,Y,Z] [--fit-length-offset]
                          [--monte-carlo N] [--seed S] --out FIT.json [--force]

The default truth is ``cpm_model.machine.default_truth()`` (the paper's section 5
result). FIT.json is a parameter file plus its ``report`` (README, file formats); the
summary goes to stdout. Bad input exits 2 with one line on stderr and writes nothing.
"""

from __future__ import annotations

import sys

from cpm_model.errors import CpmError, InputError
from cpm_model.files import check_outputs_writable

from .command import Command
from .plausible import add_allow_implausible, checked, params_flags
from .values import (
    MAX_MONTE_CARLO_POSES,
    MAX_POSES,
    center_mm,
    int_at_least,
    monte_carlo_runs,
    noise_um,
    radii_mm,
    seed,
)

__all__ = ["COMMANDS"]

_PROGRESS_MIN_RUNS = 20000
"""Without a terminal on stderr, Monte Carlo progress is shown only from this many runs."""

_poses = int_at_least(1, MAX_POSES, "poses")


def _truth(args):
    from cpm_model.machine import default_truth
    from cpm_model.param_files import load_params

    if args.truth is None:
        return default_truth()
    truth = load_params(args.truth)
    params_flags(truth, args.truth, args)
    return truth


def _truth_label(args) -> str:
    return "default (paper section 5)" if args.truth is None else args.truth


def _cmd_simulate_ballbar(args) -> int:
    check_outputs_writable([args.out], args.force, inputs=[args.truth])
    from calibration.measurements import write_ballbar_csv
    from calibration.simulate import simulate_ballbar

    truth = _truth(args)
    meas = simulate_ballbar(
        truth, args.center, args.radii, args.n, noise_um=args.noise_um, seed=args.seed
    )
    path = write_ballbar_csv(meas, args.out, force=args.force)
    radii = ", ".join(f"{r:g}" for r in args.radii)
    centre = ", ".join(f"{c:g}" for c in args.center)
    print(
        f"wrote {path}: {meas.n_poses} ball-bar poses on hemispheres of radius {radii} mm about "
        f"({centre}) mm; truth {_truth_label(args)}; noise uniform +/-{args.noise_um:g} um; "
        f"seed {args.seed}"
    )
    return 0


def _cmd_simulate_position(args) -> int:
    check_outputs_writable([args.out], args.force, inputs=[args.truth])
    from calibration.measurements import write_position_csv
    from calibration.simulate import simulate_position

    truth = _truth(args)
    meas = simulate_position(
        truth, n=args.n, noise_um=args.noise_um, noise=args.noise_dist, seed=args.seed
    )
    path = write_position_csv(meas, args.out, force=args.force)
    print(
        f"wrote {path}: {meas.n_poses} positions uniform in the stroke box; truth "
        f"{_truth_label(args)}; noise {args.noise_dist} {args.noise_um:g} um; seed {args.seed}"
    )
    return 0


def _cmd_calibrate_position(args) -> int:
    check_outputs_writable([args.out], args.force, inputs=[args.meas])
    from calibration.campaign import check_position_campaign
    from calibration.measurements import read_position_csv
    from calibration.position import fit_position
    from calibration.report import format_summary, position_report
    from cpm_model.machine import D0_MM
    from cpm_model.param_files import params_to_dict, save_params
    from cpm_model.plausibility import scale_findings

    meas = read_position_csv(args.meas)
    check_position_campaign(meas, args.meas)
    fit = _in_file(args.meas, fit_position, meas, d0_mm=D0_MM)
    report = position_report(fit)
    cos_gamma = [limb.cos_gamma for limb in fit.limbs]
    report["flags"] += checked(scale_findings(cos_gamma), args.meas, args)
    report["flags"] += params_flags(fit.params, args.meas, args)
    save_params(fit.params, args.out, report=report, force=args.force)
    print(format_summary(report, params_to_dict(fit.params)))
    print(f"wrote {args.out}")
    return 0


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
    check_outputs_writable([args.out], args.force, inputs=[args.meas])
    from calibration.ballbar import fit_ballbar
    from calibration.campaign import check_ballbar_campaign
    from calibration.measurements import read_ballbar_csv
    from calibration.montecarlo import monte_carlo_ballbar
    from calibration.report import ballbar_report, format_summary
    from cpm_model.fit_layout import LAYOUTS
    from cpm_model.machine import D0_MM
    from cpm_model.param_files import params_to_dict, save_params
    from cpm_model.plausibility import centre_findings

    meas = read_ballbar_csv(args.meas)
    if args.monte_carlo is not None and meas.n_poses > MAX_MONTE_CARLO_POSES:
        raise InputError(
            f"--monte-carlo: at most {MAX_MONTE_CARLO_POSES} poses, {args.meas} has "
            f"{meas.n_poses}; the report's linearised sigma holds for large campaigns "
            "(or run the Monte Carlo check on a subset)"
        )
    check_ballbar_campaign(meas, args.meas, args.center, args.fit_length_offset)
    fit = _in_file(
        args.meas,
        fit_ballbar,
        meas,
        center_mm=args.center,
        d0_mm=D0_MM,
        fit_length_offset=args.fit_length_offset,
        layout=LAYOUTS[args.model],
    )
    mc = None
    if args.monte_carlo is not None:
        mc = monte_carlo_ballbar(
            fit, args.monte_carlo, seed=args.seed, progress=_progress_printer(args.monte_carlo)
        )
    report = ballbar_report(fit, mc)
    report["flags"] += params_flags(fit.params, args.meas, args)
    report["flags"] += checked(centre_findings(fit.params.dq_mm, key="--center"), None, args)
    save_params(fit.params, args.out, report=report, force=args.force)
    print(format_summary(report, params_to_dict(fit.params)))
    print(f"wrote {args.out}")
    return 0


def _add_simulate(sim) -> None:
    from cpm_model.machine import BALL_CENTER_MM, BALL_RADII_MM, BALLBAR_ACCURACY_UM, BALLBAR_POSES

    sim_sub = sim.add_subparsers(dest="campaign", metavar="CAMPAIGN")
    sim_sub.required = True

    p = sim_sub.add_parser("ballbar", help="ball-bar lengths on two upper hemispheres (section 5)")
    p.add_argument("--truth", help="true machine: parameter file (default: the paper's result)")
    p.add_argument(
        "--center", type=center_mm, default=list(BALL_CENTER_MM), help="fixed ball X,Y,Z [mm]"
    )
    p.add_argument(
        "--radii", type=radii_mm, default=list(BALL_RADII_MM), help="hemisphere radii [mm]"
    )
    p.add_argument("--n", type=_poses, default=BALLBAR_POSES, help="number of poses")
    p.add_argument(
        "--noise-um", type=noise_um, default=BALLBAR_ACCURACY_UM, help="uniform ±noise [µm]"
    )
    p.add_argument("--seed", type=seed, default=0, help="random seed")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_simulate_ballbar)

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
    p.add_argument("--seed", type=seed, default=0, help="random seed")
    p.add_argument("--out", required=True, help="output CSV")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_simulate_position)


def _add_calibrate(cal) -> None:
    from cpm_model.machine import BALL_CENTER_MM

    cal_sub = cal.add_subparsers(dest="campaign", metavar="CAMPAIGN")
    cal_sub.required = True

    p = cal_sub.add_parser("position", help="full-position calibration (eq. 10-13)")
    p.add_argument("meas", metavar="MEAS.csv", help="position measurements")
    p.add_argument("--out", required=True, help="output FIT.json (plane parameters + report)")
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_calibrate_position)

    p = cal_sub.add_parser("ballbar", help="ball-bar calibration (eq. 15-17, IPOPT)")
    p.add_argument("meas", metavar="MEAS.csv", help="ball-bar measurements")
    p.add_argument(
        "--center", type=center_mm, default=list(BALL_CENTER_MM), help="nominal fixed ball [mm]"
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
    p.add_argument("--force", action="store_true", help="overwrite an existing file")
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_calibrate_ballbar)


COMMANDS = (
    Command("simulate", "simulate a measurement campaign from a known machine", _add_simulate),
    Command("calibrate", "identify the kinematic parameters from measurements", _add_calibrate),
)
"""The `simulate` and `calibrate` commands."""
