"""``python -m cpm_cli``: the `cpm` command line."""

from __future__ import annotations

import sys

from cpm_cli.main import main

sys.exit(main())
