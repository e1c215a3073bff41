"""cpm_cli: the `cpm` command line (entry point :func:`cpm_cli.main.main`, or `python -m cpm_cli`).

`main` (parser, exit codes, error lines), `command` (a subcommand before it runs),
`values` (argparse value types), `output` (JSON on stdout) and one module per group
of commands; the libraries cpm_model, calibration and analysis never import it.
"""

from __future__ import annotations

__all__: list[str] = []
