"""cpm_cli: the `cpm` command line (entry point :func:`cpm_cli.main.main`).

One module a concept: `main` (parser, exit codes), `values` (argparse value types)
and one module per command group; the libraries cpm_model, calibration and analysis
never import it.
"""

from __future__ import annotations

__all__: list[str] = []
