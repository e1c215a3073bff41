"""``python -m cpm_cli``: the `cpm` command line."""

from __future__ import annotations

import sys

from cpm_cli.console import run

sys.exit(run())
