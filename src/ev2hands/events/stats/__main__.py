"""``python -m ev2hands.events.stats A [B ...]``: event statistics, one column per source.

Sources: event files (any format ``ev2hands.events.read_events`` reads) or synthetic dataset directories
(``DIR``, ``DIR:split``, ``DIR:split:action``; ``--per split|action`` expands every directory given).
``--flip-y FILE`` (repeatable) reads that event file with ``flip_y=True`` (a bottom-left pixel origin, e.g.
the jAER ``.npy`` of EDAT24; it changes only the frames of ``--png``). Prints a plain table; ``--markdown F``
/ ``--json F`` / ``--png F`` also write a Markdown table, a JSON ``{source: {stat: value}}`` and a panel of
10 ms event frames side by side.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ev2hands._atomic import atomic_write_bytes
from ev2hands.events.stats import (
    dataset_sources,
    event_statistics,
    format_markdown,
    format_table,
    frames_panel,
    load_source,
)


def _write_atomic(path: Path, data: bytes) -> None:
    atomic_write_bytes(path, data)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ev2hands.events.stats", description=__doc__.split("\n")[0]
    )
    parser.add_argument(
        "sources", nargs="+", help="event files or synthetic dataset dirs (DIR[:split[:action]])"
    )
    parser.add_argument("--per", choices=("none", "split", "action"), default="none")
    parser.add_argument("--max-events", type=int, default=None, help="use only the first N events")
    parser.add_argument(
        "--flip-y",
        action="append",
        default=[],
        metavar="FILE",
        help="read this event file with flip_y=True (bottom-left origin); repeatable",
    )
    parser.add_argument("--markdown", type=Path, default=None)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--png", type=Path, default=None, help="10 ms event frames side by side")
    args = parser.parse_args(argv)
    specs: list[str] = []
    for spec in args.sources:
        if args.per != "none" and Path(spec).is_dir():
            specs.extend(dataset_sources(spec, args.per))
        else:
            specs.append(spec)
    flipped = {str(Path(f)) for f in args.flip_y}
    unknown = sorted(flipped - {str(Path(s)) for s in specs})
    if unknown:
        print(f"error: --flip-y {unknown[0]}: not one of the sources given", file=sys.stderr)
        return 2
    columns, sources = {}, []
    for spec in specs:
        try:
            src = load_source(spec, **({"flip_y": True} if str(Path(spec)) in flipped else {}))
            stats = event_statistics(src, max_events=args.max_events)
        except (ValueError, OSError) as err:
            print(f"error: {err}", file=sys.stderr)
            return 2
        name = src.name
        while name in columns:
            name += "'"
        columns[name] = stats
        sources.append(src)
    print(format_table(columns))
    if args.markdown is not None:
        _write_atomic(args.markdown, (format_markdown(columns) + "\n").encode())
    if args.json is not None:
        _write_atomic(args.json, (json.dumps(columns, indent=1, allow_nan=True) + "\n").encode())
    if args.png is not None:
        import io

        from PIL import Image

        buf = io.BytesIO()
        Image.fromarray(frames_panel(sources)).save(buf, format="PNG")
        _write_atomic(args.png, buf.getvalue())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
