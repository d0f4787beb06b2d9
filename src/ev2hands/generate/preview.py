"""Preview a generated shard: ``python -m ev2hands.generate.preview SHARD.h5 [--out P.png|P.gif] [--time T]``.

Writes RGB render | events by polarity | events by label | label map
(see :mod:`ev2hands.synth.dataset.preview`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["main"]


def main(argv: list[str] | None = None) -> Path:
    """CLI entry; returns the written path."""
    from PIL import Image

    from ev2hands.synth.dataset.preview import preview_frame, shard_timeline

    parser = argparse.ArgumentParser(
        prog="python -m ev2hands.generate.preview", description=__doc__.split("\n")[0]
    )
    parser.add_argument("shard", type=Path)
    parser.add_argument(
        "--out", type=Path, default=None, help="PNG or GIF path (default: <shard>.preview.png)"
    )
    parser.add_argument("--sequence", type=int, default=0, help="sequence index within the shard")
    parser.add_argument(
        "--time", type=float, default=None, help="seconds from the sequence start (default: middle)"
    )
    parser.add_argument("--window-ms", type=float, default=5.0, help="event window ending at --time")
    parser.add_argument("--frames", type=int, default=12, help="number of GIF frames")
    args = parser.parse_args(argv)
    out = args.out or args.shard.with_suffix(".preview.png")
    if out.suffix.lower() == ".gif":
        duration = shard_timeline(args.shard, args.sequence)
        times = np.linspace(args.window_ms * 1e-3, duration, max(args.frames, 2))
        frames = [
            Image.fromarray(preview_frame(args.shard, args.sequence, float(t), args.window_ms)) for t in times
        ]
        tmp = out.with_name(f".{out.name}.tmp.gif")
        frames[0].save(tmp, save_all=True, append_images=frames[1:], duration=120, loop=0)
    else:
        tmp = out.with_name(f".{out.name}.tmp.png")
        Image.fromarray(preview_frame(args.shard, args.sequence, args.time, args.window_ms)).save(tmp)
    tmp.replace(out)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    main()
