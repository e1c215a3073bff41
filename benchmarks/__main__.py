"""``python -m benchmarks [--quick] [--only GROUP ...] [--json FILE]``."""

from __future__ import annotations

import argparse
import json
import sys

from .runner import GROUPS, format_table, machine_line, run_benchmarks, write_json

__all__ = ["main"]


def main(argv: list[str] | None = None) -> int:
    """Run, print the table (and details), write the JSON if asked; exit code 0."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repeats (smoke test)")
    parser.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    parser.add_argument("--details", action="store_true", help="also print every note")
    parser.add_argument(
        "--only",
        nargs="+",
        choices=tuple(GROUPS),
        help="run only these groups of figures (studies: only when named here)",
    )
    args = parser.parse_args(argv)
    results = run_benchmarks(quick=args.quick, only=None if args.only is None else tuple(args.only))
    print(machine_line())
    print(format_table(results))
    if args.details:
        for r in results:
            if r.notes:
                print(f"\n{r.name}: {json.dumps(r.notes, default=str)}")
    if args.json:
        write_json(results, args.quick, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
