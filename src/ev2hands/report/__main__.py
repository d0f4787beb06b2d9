"""``python -m ev2hands.report <run or multirun dir> [--out DIR]``: tables, PCK and training curves."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Build ``<dir>/report/`` (see ``docs/report.md``); prints the files written. A user error (no run,
    an unreadable or malformed file) prints one line ``ev2hands.report: error: ...`` and returns 2."""
    parser = argparse.ArgumentParser(prog="python -m ev2hands.report", description=__doc__)
    parser.add_argument("path", help="a run directory or a multirun (sweep) directory")
    parser.add_argument("--out", default=None, help="output folder (default: <path>/report)")
    args = parser.parse_args(argv)
    import os

    from ev2hands._cli import print_user_error, user_error_types
    from ev2hands.report.build import build_report

    try:
        out = build_report(args.path, args.out)
    except user_error_types() as err:
        if os.environ.get("HYDRA_FULL_ERROR") == "1":
            raise
        return print_user_error("ev2hands.report", err)
    print(f"report of {len(out.runs)} run(s) in {out.out_dir}:")
    for name in sorted(out.files):
        print(f"  {out.files[name]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
