"""CLI command `cpm reproduce`: the paper's experiment end to end in simulation."""

from __future__ import annotations

from cpm_model.files import check_folder_outputs_writable

from .command import Command
from .values import samples, seed

__all__ = ["COMMANDS", "output_names"]


def output_names() -> tuple[str, ...]:
    """The files `reproduce` writes into its folder."""
    from analysis.reproduce import OUTPUT_FILES

    return OUTPUT_FILES


def _cmd_reproduce(args) -> int:
    check_folder_outputs_writable(args.out, output_names(), args.force)
    from analysis.reproduce import reproduce, write_reproduction

    rep = reproduce(seed=args.seed, verify_samples=args.verify_samples)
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
    print(f"{'parameter':<12}{'paper':>10}{'identified':>12}  sigma")
    for label, paper, value, sd, _ in rep.parameter_rows():
        print(f"{label:<12}{paper:>+10.3f}{value:>+12.4f}  {sd}")
    print(
        f"XY circle R=150 mm, max |radial error|: before {before.max_abs_radial_error_um:.1f} um, "
        f"after {after.max_abs_radial_error_um:.2f} um (paper: 534 -> 128 um, which includes "
        f"non-kinematic errors)"
    )
    print(f"wrote {len(paths)} files to {args.out} in {rep.elapsed_s:.1f} s")
    return 0 if v.passed else 1


def _add_reproduce(p) -> None:
    p.add_argument("--out", required=True, help="output folder (created if missing)")
    p.add_argument("--seed", type=seed, default=0, help="random seed of the simulation")
    p.add_argument(
        "--verify-samples",
        type=samples,
        default=500,
        help="poses of the full-chain verification",
    )
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.set_defaults(func=_cmd_reproduce)


COMMANDS = (
    Command("reproduce", "the paper's experiment end to end, in simulation", _add_reproduce),
)
"""The `reproduce` command."""
