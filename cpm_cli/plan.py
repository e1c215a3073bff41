"""CLI command `plan ballbar`: optimal ball-bar poses (see :mod:`calibration.plans.planning`).

    cpm plan ballbar [--n 32] [--center X,Y,Z] [--radii 100,150] [--hemisphere upper|full]
                     [--order balanced|interleaved|random|spiral] [--repeats N]
                     [--criterion D|A|E] [--kinematic-only] [--truth FILE] [--seed S]
                     [--margin-mm 1] [--noise-um 0.5] [--length-scale-mm L]
                     [--candidates 2000] [--starts 4] [--fit-length-offset]
                     [--compare-monte-carlo N] [--figures] --out POSES.csv [--force]

Writes POSES.csv (``d1_mm,d2_mm,d3_mm,x_mm,y_mm,z_mm``: actuator commands and the
nominal base-frame points) and POSES.json beside it (predicted σ of every parameter
and the criteria for the plan and the paper-style pattern, their ratios, and with
``--compare-monte-carlo N`` the Monte Carlo comparison including the post-compensation
XY circle error); ``--figures`` adds POSES_poses.png and POSES_sigma.png. The CSV
lists the poses in visiting order (``--order``, default ``balanced``: no kinematic
parameter confounded with a drift in time; ``--repeats N``: N reference poses read
again in the middle and at the end, see :mod:`calibration.plans.pose_order`). All files
are written together or not at all. Bad input exits 2 with one line, nothing written.
"""

from __future__ import annotations

from pathlib import Path

from cpm_model.core.exceptions import InputError
from cpm_model.core.guarded_files import check_outputs_writable, json_text, write_files

from .command import Command, add_actions
from .machine_option import (
    add_machine_option,
    checked_params,
    machine_inputs,
    machine_of,
    or_machine,
)
from .output import add_force_option
from .plausible import add_allow_implausible
from .values import (
    MAX_CANDIDATE_POSES,
    MAX_CANDIDATES_PER_SPHERE,
    MAX_PLAN_POSES,
    MAX_STARTS,
    center_mm,
    compare_runs,
    int_at_least,
    noise_um,
    nonnegative_float,
    positive_float,
    radii_mm,
    seed,
)

__all__ = ["COMMANDS", "add_order_options", "check_plan_outputs", "output_paths"]

_CRITERIA = ("D", "A", "E")
"""Optimality criteria of `--criterion`."""

_finite_nonneg = nonnegative_float("a finite number >= 0 mm")


def output_paths(out: str, figures: bool) -> dict[str, Path]:
    """Every file `plan ballbar --out OUT` writes: {"csv", "json"[, "poses", "sigma"]}."""
    path = Path(out)
    if path.suffix.lower() != ".csv":
        raise InputError(f"{out}: expected a .csv path for the poses (POSES.csv)")
    paths = {"csv": path, "json": path.with_suffix(".json")}
    if figures:
        paths["poses"] = path.with_name(f"{path.stem}_poses.png")
        paths["sigma"] = path.with_name(f"{path.stem}_sigma.png")
    return paths


_FLAGS = {
    "center": "--center",
    "radii": "--radii",
    "n": "--n",
    "hemisphere": "--hemisphere",
    "criterion": "--criterion",
    "margin_mm": "--margin-mm",
    "noise_um": "--noise-um",
    "length_scale_mm": "--length-scale-mm",
    "candidates": "--candidates",
    "starts": "--starts",
    "seed": "--seed",
}
"""PlanSpec field names in its messages → the options that set them."""


def _flag_names(make, **fields):
    """make(**fields); an InputError about a field names the option instead."""
    try:
        return make(**fields)
    except InputError as exc:
        name, sep, rest = str(exc).partition(":")
        if sep and name in _FLAGS:
            raise InputError(f"{_FLAGS[name]}:{rest}") from None
        raise


def check_plan_outputs(args) -> dict[str, Path]:
    """Pre-flight: every output of the plan may be written and none is the --truth file."""
    paths = output_paths(args.out, args.figures)
    check_outputs_writable(
        paths.values(), args.force, inputs=[args.truth, *machine_inputs(args)], make_dirs=True
    )
    return paths


def _cmd_plan_ballbar(args) -> int:
    from dataclasses import replace
    from functools import partial

    paths = check_plan_outputs(args)
    from analysis.circle_tests.metrics import xy_circle_error_um
    from calibration.plans.comparison import compare_monte_carlo
    from calibration.plans.planning import PlanSpec, plan_ballbar, plan_csv_text, plan_visiting_rows
    from calibration.plans.report import plan_figures, plan_report
    from cpm_model.kinematics.params import ReducedParams
    from cpm_model.machines.builtin import default_truth

    folder = paths["csv"].parent
    machine = machine_of(args)
    bb = machine.ballbar
    if args.truth is not None:
        truth = checked_params(args.truth, machine, args)
        if not isinstance(truth, ReducedParams):
            raise InputError(f"{args.truth}: expected a reduced parameter file for --truth")
    else:  # the paper's result on the machine's d̄0
        truth = replace(default_truth(), d0_mm=machine.d0_mm)
    if args.n is None and bb.poses > MAX_PLAN_POSES:  # --n itself is capped by its type
        raise InputError(
            f"{args.machine}: ballbar.poses: {bb.poses} poses to plan, at most "
            f"{MAX_PLAN_POSES} (give --n)"
        )
    radii = or_machine(args.radii, list(bb.lengths_mm))
    poses = args.candidates * len(radii) // (1 if args.hemisphere == "full" else 2)
    if poses > MAX_CANDIDATE_POSES:
        raise InputError(
            f"--candidates: {args.candidates} per sphere on {len(radii)} radii "
            f"({args.hemisphere}) give {poses} candidate poses, at most {MAX_CANDIDATE_POSES}"
        )
    spec = _flag_names(
        PlanSpec,
        center_mm=or_machine(args.center, list(bb.pivot_mm)),
        radii_mm=radii,
        n=or_machine(args.n, bb.poses),
        hemisphere=args.hemisphere,
        criterion=args.criterion,
        margin_mm=args.margin_mm,
        noise_um=or_machine(args.noise_um, bb.accuracy_um),
        length_scale_mm=args.length_scale_mm,
        candidates_per_sphere=args.candidates,
        starts=args.starts,
        seed=args.seed,
        fit_length_offset=args.fit_length_offset,
        kinematic_only=args.kinematic_only,
        machine=machine,
    )
    if args.repeats > spec.n - 2:
        raise InputError(
            f"--repeats: {args.repeats} reference poses of {spec.n}; expected at most {spec.n - 2}"
        )
    plan = plan_ballbar(spec, truth)
    comparison = None
    if args.compare_monte_carlo is not None:
        comparison = compare_monte_carlo(
            plan,
            args.compare_monte_carlo,
            seed=args.seed,
            circle_error=partial(xy_circle_error_um, machine=machine),
        )
    label = "default (paper section 5)" if args.truth is None else args.truth
    report = plan_report(plan, comparison, truth_label=label)
    visit = plan_visiting_rows(plan, args.order, args.repeats, args.seed)
    report["visiting_order"] = {
        "order": args.order,
        "repeats": args.repeats,
        "rows": int(visit.size),
        "pose_of_row": [int(v) for v in visit],
        "explanation": (
            "CSV rows in visiting order; pose_of_row: index of each row's pose in the plan's "
            "sorted list (radius, then azimuth: the 'spiral' order); the repeats are "
            "reference poses read at the start, middle and end (drift, see the "
            "calibration report's drift section)"
        ),
    }
    texts: dict[str, str | bytes] = {
        paths["csv"].name: plan_csv_text(plan, args.order, args.repeats, args.seed),
        paths["json"].name: json_text(report, paths["json"].name),
    }
    if args.figures:
        for key, data in plan_figures(plan, comparison).items():
            texts[paths[key].name] = data
    write_files(folder, texts, force=args.force)
    imp = report["improvement"]
    line = (
        f"wrote {paths['csv']} and {paths['json'].name}: {spec.n} poses "
        f"({spec.criterion}-optimal, {spec.hemisphere}, {plan.n_candidates} candidates, "
        f"{plan.seconds:.1f} s; visiting order {args.order}"
        + (f", {args.repeats} reference poses repeated" if args.repeats else "")
        + ")"
    )
    if imp is not None:
        line += (
            f"; vs paper-style: D x{imp['D']:.3f}, A x{imp['A']:.3f}, E x{imp['E']:.3f}, "
            f"sigma ratio geometric mean {imp['sigma_ratio_geometric_mean']:.3f}"
        )
    print(line)
    if comparison is not None and "std_ratio_geometric_mean" in report["monte_carlo"]:
        mc = report["monte_carlo"]
        print(
            f"monte carlo ({comparison.n_runs} runs): std ratio geometric mean "
            f"{mc['std_ratio_geometric_mean']:.3f}; XY circle mean max|dr| "
            f"{mc['plan']['circle_xy_max_abs_radial_error_um']['mean']:.3f} um (plan) vs "
            f"{mc['reference']['circle_xy_max_abs_radial_error_um']['mean']:.3f} um (paper-style)"
        )
    return 0


def _add_plan(plan) -> None:
    plan_sub = add_actions(plan, "campaign", "CAMPAIGN")
    p = plan_sub.add_parser("ballbar", help="optimal ball-bar poses (Fedorov exchange)")
    p.add_argument(
        "--n",
        type=int_at_least(1, MAX_PLAN_POSES, "poses"),
        help="number of poses (default: the machine's)",
    )
    p.add_argument("--center", type=center_mm, help="pivot X,Y,Z [mm] (default: the machine's)")
    p.add_argument("--radii", type=radii_mm, help="bar lengths [mm] (default: the machine's)")
    p.add_argument("--hemisphere", choices=("upper", "full"), default="upper")
    add_order_options(p, default="balanced")
    p.add_argument(
        "--criterion",
        type=lambda text: text.strip().upper(),
        choices=_CRITERIA,
        default="D",
        metavar="CRITERION",
        help="D, A or E",
    )
    p.add_argument(
        "--kinematic-only", action="store_true", help="A/E on beta' only (dq, dl nuisance)"
    )
    p.add_argument("--truth", help="linearisation machine: reduced parameter file")
    p.add_argument("--seed", type=seed, default=0, help="random seed (starts, Monte Carlo)")
    p.add_argument("--margin-mm", type=_finite_nonneg, default=1.0, help="stroke-end margin [mm]")
    p.add_argument(
        "--noise-um", type=noise_um, help="uniform ±noise [µm] (default: the machine's accuracy)"
    )
    p.add_argument(
        "--length-scale-mm",
        type=positive_float("a finite length > 0 mm"),
        help="A/E characteristic length [mm]",
    )
    p.add_argument(
        "--candidates",
        type=int_at_least(16, MAX_CANDIDATES_PER_SPHERE, "candidates per sphere"),
        default=2000,
        help="lattice per sphere",
    )
    p.add_argument(
        "--starts",
        type=int_at_least(1, MAX_STARTS, "starts"),
        default=4,
        help="exchange starts",
    )
    p.add_argument("--fit-length-offset", action="store_true", help="also identify δl")
    p.add_argument("--compare-monte-carlo", type=compare_runs, metavar="N", help="Monte Carlo runs")
    p.add_argument("--figures", action="store_true", help="also write the PNG figures")
    p.add_argument("--out", required=True, help="output POSES.csv (POSES.json beside it)")
    add_force_option(p, "existing files")
    add_machine_option(p)
    add_allow_implausible(p)
    p.set_defaults(func=_cmd_plan_ballbar)


def add_order_options(p, default: str) -> None:
    """--order and --repeats (calibration.plans.pose_order)."""
    p.add_argument(
        "--order",
        choices=("balanced", "interleaved", "random", "spiral"),
        default=default,
        help=f"visiting order of the poses (default {default}): balanced (swaps until no "
        "parameter is confounded with a linear drift in time), interleaved (bit-reversed "
        "index), random (--seed), spiral (as generated)",
    )
    p.add_argument(
        "--repeats",
        type=int_at_least(0, MAX_PLAN_POSES, "repeats"),
        default=0,
        metavar="N",
        help="N reference poses read at the start, middle and end (drift check)",
    )


COMMANDS = (Command("plan", "plan a measurement campaign (optimal poses)", _add_plan),)
"""The `plan` command."""
