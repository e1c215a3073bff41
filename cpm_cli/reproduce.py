"""CLI command `cpm reproduce`: the paper's experiment end to end in simulation."""

from __future__ import annotations

from cpm_model.core.guarded_files import check_folder_outputs_writable

from .command import Command
from .machine_option import add_machine_option, machine_inputs, machine_of
from .output import add_force_option
from .values import samples, seed

__all__ = ["COMMANDS", "output_names"]


def output_names() -> tuple[str, ...]:
    """The files `reproduce` writes into its folder."""
    from analysis.reproduction.pipeline import OUTPUT_FILES

    return OUTPUT_FILES


def _cmd_reproduce(args) -> int:
    from .circle import checked_pivot_options

    pivot_offset_um = checked_pivot_options(args)
    check_folder_outputs_writable(args.out, output_names(), args.force, inputs=machine_inputs(args))
    from analysis.reproduction.pipeline import reproduce, write_reproduction

    rep = reproduce(
        seed=args.seed,
        verify_samples=args.verify_samples,
        pivot=args.pivot,
        pivot_offset_um=pivot_offset_um,
        pivot_at_mm=args.pivot_at_mm,
        explain=args.explain,
        machine=machine_of(args),
    )
    paths = write_reproduction(rep, args.out, force=args.force)
    before, after = rep.before[1], rep.after[1]
    v = rep.verification
    print(
        f"verify: {v.samples} poses, max |P_chain - P_plane| = {v.max_position_error_mm:.2e} mm, "
        f"{v.failures} failures ({'PASS' if v.passed else 'FAIL'})"
    )
    print(
        f"ball-bar calibration: {rep.fit.n_poses} poses, IPOPT {rep.fit.status} in "
        f"{rep.fit.iterations} iterations, residual RMS {rep.fit.rms_um:.3f} um"
    )
    print(f"{'parameter':<12}{'paper':>10}{'|paper|':>9}{'identified':>12}  sigma")
    for label, paper, magnitude, value, sd, _ in rep.parameter_rows():
        mag = "" if magnitude is None else f"{magnitude:.3f}"
        print(f"{label:<12}{paper:>+10.3f}{mag:>9}{value:>+12.4f}  {sd}")
    print(
        f"XY circle R=150 mm, max |radial error|: before {before.max_abs_radial_error_um:.1f} um, "
        f"after {after.max_abs_radial_error_um:.2f} um (paper: 534 -> 128 um, which includes "
        f"non-kinematic errors)"
    )
    for line in _setup_lines(rep):
        print(line)
    print(f"wrote {len(paths)} files to {args.out} in {rep.elapsed_s:.1f} s")
    return 0 if v.passed else 1


def _setup_lines(rep) -> list[str]:
    """The centring diagnostics, the set-up variant and, with --explain, the search."""
    lines = []
    for name, c in zip(("before", "after"), rep.centring, strict=True):
        d = c.to_dict()
        a, b = (round(v, 1) + 0.0 for v in d["iso_centre_pivot_offset_um"])  # no "-0.0"
        lines.append(
            f"centring {name} (pivot {_pivot_of(rep)}): contribution max "
            f"{d['centring_contribution_max_abs_um']:.1f} um, ISO 230-4 centre offset "
            f"({a:.1f}, {b:.1f}) um, centred {d['max_abs_radial_error_centred_um']:.2f} um"
        )
    sv = rep.setup_variant
    lines.append(
        f"set-up variant (ball located with the nominal controller): readings within "
        f"{sv['max_abs_length_deviation_mm']:.3f} mm of nominal, fit RMS {sv['fit']['rms_um']:.3f} "
        f"um, XY circle before {sv['circle_xy_before']['max_abs_radial_error_um']:.1f} um, after "
        f"{sv['circle_xy_after']['max_abs_radial_error_um']:.2f} um"
    )
    pb = rep.paper_ball
    lines.append(
        f"ball left at the paper's q+dq: before {pb['before']['max_abs_radial_error_um']:.0f} um, "
        f"after {pb['after']['max_abs_radial_error_um']:.0f} um"
    )
    if rep.explanation is not None:
        s = rep.explanation["summary"]
        o = rep.explanation["required_offsets"]
        lines.append(
            f"explanation search: {s['reproducing']} of {s['combinations']} combinations "
            f"reproduce 534 and 128 um within {rep.explanation['tolerance']:.0%}; a centred "
            f"test needs a pivot offset of {o['offset_for_534_before_um']:.0f} um before and "
            f"{o['offset_for_128_after_um']:.0f} um after"
        )
    return lines


def _pivot_of(rep) -> str:
    """The placement of the run's pivots, as given."""
    return rep.placement["pivot"] if rep.placement else "controller"


def _add_reproduce(p) -> None:
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the simulation")
    p.add_argument(
        "--verify-samples",
        type=samples,
        default=500,
        help="poses of the full-chain verification",
    )
    add_force_option(p, "existing outputs")
    _add_setup_options(p)
    add_machine_option(p)
    p.set_defaults(func=_cmd_reproduce)


def _add_setup_options(p) -> None:
    """Pivot placement of the circular tests and the 534 -> 128 um search."""
    from .circle import add_pivot_options

    add_pivot_options(p)
    p.add_argument(
        "--explain",
        action="store_true",
        help="also search the set-up, centring and non-kinematic combinations for the paper's "
        "534 -> 128 um (about a minute; results in report.md and summary.json)",
    )


COMMANDS = (
    Command("reproduce", "the paper's experiment end to end, in simulation", _add_reproduce),
)
"""The `reproduce` command."""
