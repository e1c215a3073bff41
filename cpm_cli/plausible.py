"""Plausibility checks of the `cpm` commands (limits in :mod:`cpm_model.machines.plausibility`).

Impossible values are refused (exit 2, one line naming the file and key) unless
``--allow-implausible``; implausible ones are printed on stderr as
"cpm: warning: ..." and added to the report's flags where there is a report.
"""

from __future__ import annotations

import sys

__all__ = ["add_allow_implausible", "checked", "params_flags"]


def add_allow_implausible(p) -> None:
    """The override option of the plausibility checks."""
    p.add_argument(
        "--allow-implausible",
        action="store_true",
        help="accept values no real machine has (reported as warnings instead of refused)",
    )


def checked(findings, source: str | None, args) -> list[str]:
    """Refuse impossible findings (unless --allow-implausible); warn about the others on
    stderr; return their flags."""
    from cpm_model.machines.plausibility import check_findings

    flags = check_findings(findings, source, getattr(args, "allow_implausible", False))
    for flag in flags:
        print(f"cpm: warning: {flag}", file=sys.stderr)
    return flags


def params_flags(params, source, args, machine=None) -> list[str]:
    """`checked` on a parameter set loaded from the file `source` (or fitted from it);
    `machine` (a `MachineSpec`) gives the actuator directions of the reversed-axis check."""
    from cpm_model.machines.plausibility import params_findings

    axes = None if machine is None else [limb.prismatic_axis for limb in machine.limbs]
    return checked(params_findings(params, axes), str(source), args)
