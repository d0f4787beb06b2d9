"""``python -m ev2hands.data data=synthetic|real representation=ec|raw|lnes data.root=DIR [verify=full]``.

Builds the configured DataModule (``conf/data_path.yaml``), prints split sizes and batch layouts and says
what was verified. ``verify=full`` scans every value of every split before any batch is drawn (synthetic:
the shard checks of ``verify="full"`` in :mod:`ev2hands.data.verify`, test split included; real: every
recording through :func:`ev2hands.data.real.scan_recording`, which refuses what reading for training would
drop or re-sort). Without it only the default checks run and only ``num_batches`` batches are read, so a
bad value further in a file is not seen; the output says so. Any error (missing, corrupt or inconsistent
data, bad config) is printed and the exit status is 1.
"""

from __future__ import annotations

import sys
from typing import Any

import hydra
from omegaconf import DictConfig, open_dict

from ev2hands.paths import CONF_DIR

VERIFY_CHOICES = (None, "none", "quick", "full")
_SYNTHETIC_FULL = (
    "sha256 of every shard against the manifest; every event: 0 <= x < width, 0 <= y < height, t >= 0 and "
    "non-decreasing, p in {-1, +1}, label in 0..3; every GT row: t strictly increasing, values finite where "
    "present"
)
_SYNTHETIC_QUICK = (
    "manifest splits, shard sizes, counts, offsets, t order and content checksums (when recorded); event "
    "values were NOT scanned (only the {n} batch(es) read below were checked) — use verify=full"
)
_REAL_QUICK = (
    "every recording of the configured splits was read (events outside the sensor dropped and unsorted "
    "events re-sorted with warnings); values were NOT scanned for errors — use verify=full"
)


def _verify_synthetic(datamodule: Any, mode: str, num_batches: int) -> list[str]:
    if mode == "none":
        return ["verified (none): only what indexing needs; use verify=full to scan every value"]
    if mode != "full":
        return [f"verified (quick): {_SYNTHETIC_QUICK.format(n=num_batches)}"]
    from ev2hands.data.synthetic import load_manifest

    splits = load_manifest(datamodule.root).get("splits", {})
    events = shards = 0
    opened = []
    for role in ("train", "val", "test"):
        split = datamodule.split_names[role]
        if not splits.get(split):
            continue
        dataset = datamodule._dataset(role)  # opening a split runs verify="full" on each of its shards
        setattr(datamodule, f"{role}_set", dataset)  # kept: describing the batches does not reopen it
        opened.append(f"{split} ({len(dataset.shards)} shard(s))")
        shards += len(dataset.shards)
        events += sum(int(info.event_offset[-1]) for info in dataset.shards)
    return [
        f"verified (full): {shards} shard(s), {events:,} events in {', '.join(opened) or 'no split'}",
        f"  checked: {_SYNTHETIC_FULL}",
    ]


def _verify_real(datamodule: Any, mode: str) -> list[str]:
    if mode != "full":
        return [f"verified (quick): {_REAL_QUICK}"]
    from ev2hands.data.real import SCAN_CHECKS, scan_recording

    paths = []
    for role, subjects in datamodule.subjects.items():
        if subjects:
            paths.extend(p for p in datamodule.recordings(role) if p not in paths)
    events = frames = 0
    for path in paths:
        n_events, n_frames = scan_recording(path)
        events, frames = events + n_events, frames + n_frames
    return [
        f"verified (full): {len(paths)} recording(s), {events:,} events, {frames:,} GT frames",
        f"  checked: {SCAN_CHECKS}",
    ]


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="data_path")
def main(cfg: DictConfig) -> None:
    """Instantiate ``cfg.data``, verify it as ``cfg.verify`` says and print what it serves."""
    from hydra.utils import instantiate

    from ev2hands.data.inspect import describe_datamodule

    try:
        mode = cfg.get("verify")
        if mode not in VERIFY_CHOICES:
            raise ValueError(
                f"verify must be quick, full or none (null: the data config's own), got {mode!r}"
            )
        synthetic = "verify" in cfg.data
        if synthetic and mode is not None:
            with open_dict(cfg):
                cfg.data.verify = mode
        mode = mode or (str(cfg.data.verify) if synthetic else "quick")
        datamodule = instantiate(cfg.data)
        if synthetic:
            verified = _verify_synthetic(datamodule, mode, int(cfg.num_batches))
        else:
            verified = _verify_real(datamodule, mode)
        summary = describe_datamodule(datamodule, num_batches=int(cfg.num_batches))
    except Exception as exc:  # any failure (missing or corrupt data, bad config) → message and exit status 1
        cause = exc.__cause__ if type(exc).__name__ == "InstantiationException" and exc.__cause__ else exc
        print(f"error: {type(cause).__name__}: {cause}", file=sys.stderr)
        raise SystemExit(1) from exc
    print(f"{type(datamodule).__name__} at {cfg.data.root} (representation={cfg.representation.name})")
    for line in verified:
        print(f"  {line}")
    for split, size in summary["splits"].items():
        print(f"  {split:<5} {size:,} windows")
    for index, layout in enumerate(summary["batches"]):
        print(f"  batch {index}:")
        for key, text in layout.items():
            print(f"    {key:<16} {text}")


if __name__ == "__main__":
    main()
