"""``python -m ev2hands.export_pretrained CKPT [--output F] [--card F] [--metrics F] [--presence F]``.

Writes the shipped weights-only model (default ``src/ev2hands/pretrained/model.pt``) from a training
checkpoint and regenerates the numbers-and-hash section of its ``MODEL_CARD.md`` from the run's
``metrics.json`` (docs/pretrained.md). ``--presence presence_calibration.json`` (from ``python -m
ev2hands.calibrate_presence``) stores per-hand presence thresholds that the tracker uses (docs/tracking.md).
"""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Export; prints the file, its size and sha256. A user error prints one line (exit status 2)."""
    from ev2hands._cli import print_user_error, user_error_types
    from ev2hands.pretrained.export import export_pretrained

    parser = argparse.ArgumentParser(prog="python -m ev2hands.export_pretrained", description=__doc__)
    parser.add_argument("ckpt", help="training checkpoint (best.ckpt, last.ckpt, make demo's model.ckpt)")
    parser.add_argument("--output", default=None, help="weights-only file (default: the package's model.pt)")
    parser.add_argument("--card", default=None, help="model card (default: MODEL_CARD.md beside --output)")
    parser.add_argument("--metrics", default=None, help="metrics.json (default: beside the checkpoint)")
    parser.add_argument(
        "--presence",
        default=None,
        help="presence_calibration.json of python -m ev2hands.calibrate_presence (per-hand thresholds)",
    )
    args = parser.parse_args(argv)
    try:
        result = export_pretrained(args.ckpt, args.output, args.card, args.metrics, args.presence)
    except user_error_types() as exc:
        return print_user_error("ev2hands.export_pretrained", exc)
    print(f"wrote {result['path']} ({result['bytes']:,} bytes, sha256 {result['sha256']})")
    print(f"model card: {result['card']} (numbers from {result['metrics'] or 'no metrics.json'})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
