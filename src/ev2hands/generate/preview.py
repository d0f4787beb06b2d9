"""Preview a generated shard: ``python -m ev2hands.generate.preview SHARD.h5 [--out P.png|P.gif] [--time T]``.

Writes RGB render | events by polarity | events by label | label map
(see :mod:`ev2hands.synth.dataset.preview`).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

__all__ = ["check_shard", "main"]


def check_shard(path: Path) -> Path:
    """``path`` if it is an ev2hands synthetic shard; else ``ValueError``/``FileNotFoundError`` saying what
    it is instead (a dataset folder, its manifest, another file)."""
    import json

    import h5py

    from ev2hands._hdf5 import check_hdf5_self_contained

    def shards_of(manifest: Path) -> list[str]:
        try:
            splits = json.loads(manifest.read_text()).get("splits", {})
            return [name for files in splits.values() for name in files][:3]
        except (OSError, ValueError, AttributeError, TypeError):
            return []

    if path.is_dir():
        hint = shards_of(path / "manifest.json")
        example = path / (hint[0] if hint else "train-00000.h5")
        raise ValueError(f"{path}: is a dataset folder, not a shard; pass one of its shards, e.g. {example}")
    if path.name == "manifest.json" or path.suffix.lower() == ".json":
        hint = shards_of(path)
        listed = f" (it lists {', '.join(hint)}, ...)" if hint else ""
        raise ValueError(
            f"{path}: is a dataset manifest (JSON), not a shard; pass a shard file from its folder{listed}"
        )
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such shard file")
    try:
        with h5py.File(path, "r") as f:
            check_hdf5_self_contained(f, path)
            missing = [name for name in ("events/t", "gt/t", "sequences/event_offset") if name not in f]
    except OSError as exc:
        raise ValueError(f"{path}: not an HDF5 shard ({exc})") from exc
    if missing:
        raise ValueError(f"{path}: not an ev2hands synthetic shard (missing {missing})")
    return path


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
    check_shard(args.shard)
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
    try:
        main()
    except (ValueError, OSError) as error:
        raise SystemExit(f"error: {error}") from None
