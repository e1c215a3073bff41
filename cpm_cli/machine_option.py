"""The `--machine FILE` option the machine-dependent `cpm` commands share.

Without it a command runs on the embedded default machine (`cpm_model.machines.builtin`),
exactly as before machine files existed; with it, on the machine of the TOML file
(`cpm_model.machines.machine_file`; `cpm machine init` writes a starting point).
"""

from __future__ import annotations

from .plausible import params_flags

__all__ = [
    "add_machine_option",
    "checked_params",
    "machine_inputs",
    "machine_of",
    "or_machine",
]


def add_machine_option(p) -> None:
    """Add `--machine FILE` to the parser `p` (default: the embedded default machine)."""
    p.add_argument(
        "--machine",
        metavar="FILE",
        help="machine file (TOML, `cpm machine init` writes one; default: the built-in prototype)",
    )


def machine_of(args):
    """The `MachineSpec` of `args.machine` (validated), or the embedded default."""
    from cpm_model.machines.machine_file import default_machine, load_machine

    path = getattr(args, "machine", None)
    return default_machine() if path is None else load_machine(path)


def machine_inputs(args) -> list:
    """[the machine file] when one is given (an input that outputs must not replace)."""
    path = getattr(args, "machine", None)
    return [] if path is None else [path]


def or_machine(value, machine_value):
    """`value` (an option given on the command line) or else the machine's value."""
    return machine_value if value is None else value


def checked_params(path, machine, args):
    """The parameter file at `path` read for `machine`, after `params_flags` on it."""
    from cpm_model.machines.param_files import load_params

    params = load_params(path, machine)
    params_flags(params, path, args, machine)
    return params
