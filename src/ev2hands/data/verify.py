"""Verification of a synthetic dataset on open: a dataset is what its manifest says.

Modes (``verify=`` of :class:`~ev2hands.data.synthetic.SyntheticEventsDataset` and the DataModule):

* ``"none"``: only what indexing needs (datasets present, lengths, offsets rising to the counts).
* ``"quick"`` (default, cheap: reads only what indexing reads anyway plus a few small arrays):
  manifest splits (no shard in two splits, every shard entry listed under its own split, no shard file of
  the dataset left out of the splits), each shard's file size, counts and root ``split`` attribute against
  the manifest, structural checks (offsets monotonic, consistent with the event count and with the
  sequences' start times, ``events/t`` non-decreasing, ``gt/t`` strictly increasing, ``camera/K`` finite
  and equal to the manifest's camera) and the per-dataset checksums of the content summary written at
  generation (:mod:`ev2hands.synth.dataset.integrity`). Datasets generated before the summary existed fall
  back to the structural checks, with one :class:`DatasetIntegrityWarning` saying so.
* ``"full"``: ``"quick"`` plus the shard's sha256 against the manifest and a scan of every event and GT
  value: ``x < width``, ``y < height``, ``t >= 0`` (events and GT), ``p`` in {-1, +1}, ``label`` in 0..3,
  GT finite where ``present``. ``python -m ev2hands.data verify=full`` runs it on every split.

Every failure raises :class:`DatasetIntegrityError` (a ``ValueError``) naming the file and the field; HDF5
errors are wrapped with the file name. Independently of the mode, every item read checks its own events
and targets (:func:`check_item`), so corrupt values never reach training silently.
"""

from __future__ import annotations

import contextlib
import re
import warnings
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "MAX_LABEL",
    "VERIFY_MODES",
    "DatasetIntegrityError",
    "DatasetIntegrityWarning",
    "ShardArrays",
    "check_item",
    "check_manifest_splits",
    "check_verify",
    "read_shard_arrays",
]

VERIFY_MODES = ("quick", "full", "none")
#: Largest event label: 0 background/forearm, 1 left, 2 right, 3 sensor noise.
MAX_LABEL = 3
EVENT_FIELDS = ("x", "y", "t", "p", "label")
GT_FIELDS = ("t", "joints", "present", "global_orient", "hand_pose", "betas", "transl", "action", "sequence")
GT_FLOAT_FIELDS = ("joints", "global_orient", "hand_pose", "betas", "transl")
SHARD_NAME = re.compile(r"^(train|val|test)-\d{5}\.h5$")
_SCAN_BLOCK = 1 << 20


class DatasetIntegrityError(ValueError):
    """A shard or the manifest is not what the dataset claims (corrupt, modified or inconsistent)."""


class DatasetIntegrityWarning(UserWarning):
    """A check could not be made (e.g. a dataset generated before content summaries existed)."""


def check_verify(verify: str) -> str:
    """``verify`` if it is one of :data:`VERIFY_MODES`, else ``ValueError``."""
    if verify not in VERIFY_MODES:
        raise ValueError(f"verify must be one of {VERIFY_MODES}, got {verify!r}")
    return verify


def check_manifest_splits(
    manifest: Mapping[str, Any], manifest_path: Path, verify: str
) -> dict[str, dict[str, Any]]:
    """Check the manifest's ``splits`` against its ``shards``; returns the shard entries by file name.

    Raises :class:`DatasetIntegrityError` when a shard is listed in two splits, a shard entry is listed
    under another split than its own ``split`` (or in none), or (``verify != "none"``) a shard file of the
    dataset's naming scheme in the folder belongs to no split (it would silently drop out of training).
    """
    splits = manifest["splits"]
    owner: dict[str, str] = {}
    for split, files in splits.items():
        if not isinstance(files, list) or not all(isinstance(f, str) for f in files):
            raise DatasetIntegrityError(
                f"{manifest_path}: field 'splits.{split}' must be a list of file names"
            )
        for name in files:
            if name in owner:
                raise DatasetIntegrityError(
                    f"{manifest_path}: shard {name!r} is listed in both splits.{owner[name]} and "
                    f"splits.{split}; a shard belongs to one split (train data would leak into {split})"
                )
            if Path(name).name != name or name in ("", ".", ".."):
                raise DatasetIntegrityError(
                    f"{manifest_path}: field 'splits.{split}' names {name!r}, expected a file name in the "
                    "dataset folder (no paths)"
                )
            owner[name] = split
    shards = manifest.get("shards", [])
    if not isinstance(shards, list) or not all(isinstance(e, dict) and "file" in e for e in shards):
        raise DatasetIntegrityError(f"{manifest_path}: field 'shards' must be a list of objects with 'file'")
    entries = {str(e["file"]): e for e in shards}
    if verify == "none":
        return entries
    for name, entry in entries.items():
        split = entry.get("split")
        if name not in owner:
            raise DatasetIntegrityError(
                f"{manifest_path}: shard {name!r} (split {split!r} in 'shards') is missing from "
                f"splits.{split}; it would silently drop out of the dataset"
            )
        if split is not None and owner[name] != split:
            raise DatasetIntegrityError(
                f"{manifest_path}: shard {name!r} is listed under splits.{owner[name]} but its 'shards' "
                f"entry says split {split!r}"
            )
    root = manifest_path.parent
    unlisted = sorted(p.name for p in root.glob("*.h5") if SHARD_NAME.match(p.name) and p.name not in owner)
    if unlisted:
        raise DatasetIntegrityError(
            f"{manifest_path}: shard file(s) {unlisted[:5]} in {root} belong to no split of 'splits'; "
            "the manifest does not describe this folder (regenerate the manifest or remove the files)"
        )
    return entries


@dataclass(frozen=True)
class ShardArrays:
    """What indexing needs from one shard (already checked)."""

    K: np.ndarray
    width: int
    height: int
    t: np.ndarray
    gt_t: np.ndarray
    gt_sequence: np.ndarray
    event_offset: np.ndarray
    gt_offset: np.ndarray
    actions: np.ndarray
    subjects: np.ndarray


class _Shard:
    """Reads of one open shard whose errors name the file and the dataset."""

    def __init__(self, f: Any, path: Path) -> None:
        self.f = f
        self.path = path

    def fail(self, field: str, message: str) -> DatasetIntegrityError:
        return DatasetIntegrityError(f"{self.path}: field '{field}' {message}")

    def read(self, name: str, sl: Any = ()) -> np.ndarray:
        if name not in self.f:
            raise DatasetIntegrityError(f"{self.path}: dataset '{name}' is missing")
        try:
            return np.asarray(self.f[name][sl])
        except (OSError, RuntimeError, ValueError, TypeError) as err:
            raise DatasetIntegrityError(
                f"{self.path}: cannot read dataset '{name}' ({type(err).__name__}: {err}); the shard is "
                "corrupt or truncated — regenerate it"
            ) from err

    def length(self, name: str) -> int:
        if name not in self.f:
            raise DatasetIntegrityError(f"{self.path}: dataset '{name}' is missing")
        shape = self.f[name].shape
        if not shape:
            raise self.fail(name, "must be an array, got a scalar")
        return int(shape[0])


@contextlib.contextmanager
def _open(path: Path) -> Iterator[_Shard]:
    import h5py

    from ev2hands.events.readers.hdf5_io import check_hdf5_self_contained

    try:
        f = h5py.File(path, "r")
    except OSError as err:
        raise DatasetIntegrityError(
            f"{path}: cannot open the HDF5 shard ({err}); it is truncated or corrupt — regenerate it"
        ) from err
    try:
        check_hdf5_self_contained(f, path)  # no external/soft links, external or virtual data
        yield _Shard(f, path)
    finally:
        f.close()


def _file_sha256(path: Path) -> str:
    from ev2hands.synth.dataset.manifest import file_sha256

    return file_sha256(path)


def read_shard_arrays(
    path: Path,
    split: str,
    entry: Mapping[str, Any] | None,
    manifest: Mapping[str, Any],
    verify: str,
) -> ShardArrays:
    """Open ``path``, run the checks of ``verify`` (module docstring) and return what indexing needs."""
    if verify != "none":
        _check_file(path, entry, verify)
    with _open(path) as sh:
        lengths = {}
        for group, fields in (("events", EVENT_FIELDS), ("gt", GT_FIELDS)):
            for field in fields:
                lengths[f"{group}/{field}"] = sh.length(f"{group}/{field}")
        n_events, n_gt = lengths["events/t"], lengths["gt/t"]
        for name, n in lengths.items():
            want = n_events if name.startswith("events/") else n_gt
            if n != want:
                ref = "events/t" if name.startswith("events/") else "gt/t"
                raise sh.fail(name, f"has {n} entries, '{ref}' has {want}")
        event_offset = sh.read("sequences/event_offset").astype(np.int64)
        gt_offset = sh.read("sequences/gt_offset").astype(np.int64)
        for label, offsets, total in (
            ("event_offset", event_offset, n_events),
            ("gt_offset", gt_offset, n_gt),
        ):
            rising = offsets.ndim == 1 and len(offsets) >= 2 and offsets[0] == 0 and offsets[-1] == total
            if not rising or np.any(np.diff(offsets) < 0):
                raise sh.fail(
                    f"sequences/{label}", f"must rise from 0 to {total}, got {offsets.tolist()[:8]}"
                )
        num_seq = len(event_offset) - 1
        if len(gt_offset) - 1 != num_seq:
            raise sh.fail(
                "sequences/gt_offset", f"has {len(gt_offset) - 1} sequences, event_offset {num_seq}"
            )
        K = sh.read("camera/K").astype(np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)):
            raise sh.fail("camera/K", f"must be a finite (3, 3) matrix, got shape {K.shape}")
        try:
            width, height = int(sh.f["camera/K"].attrs["width"]), int(sh.f["camera/K"].attrs["height"])
        except (KeyError, TypeError, ValueError) as err:
            raise sh.fail("camera/K", f"needs integer attributes 'width' and 'height' ({err})") from err
        if not (0 < width <= 1 << 16 and 0 < height <= 1 << 16):
            raise sh.fail("camera/K", f"attributes width={width}, height={height} are out of range")
        t = sh.read("events/t").astype(np.int64, copy=False)
        gt_t = sh.read("gt/t").astype(np.int64, copy=False)
        actions = sh.read("sequences/action").astype(np.int64)
        if len(actions) != num_seq:
            raise sh.fail("sequences/action", f"has {len(actions)} entries for {num_seq} sequences")
        subjects = (
            sh.read("sequences/subject").astype(np.int64)
            if "sequences/subject" in sh.f
            else np.zeros(num_seq, np.int64)
        )
        arrays = ShardArrays(
            K=K, width=width, height=height, t=t, gt_t=gt_t, gt_sequence=sh.read("gt/sequence"),
            event_offset=event_offset, gt_offset=gt_offset, actions=actions, subjects=subjects,
        )  # fmt: skip
        if verify != "none":
            _check_structure(sh, arrays, split, entry, manifest)
        if verify == "full":
            _scan_content(sh, arrays)
    return arrays


def _check_file(path: Path, entry: Mapping[str, Any] | None, verify: str) -> None:
    if entry is None:
        raise DatasetIntegrityError(
            f"{path}: the shard has no entry in the manifest's 'shards' list (cannot verify it; "
            "verify='none' skips the check)"
        )
    size = path.stat().st_size
    if "size_bytes" in entry and int(entry["size_bytes"]) != size:
        raise DatasetIntegrityError(
            f"{path}: the file has {size:,} bytes, the manifest recorded {int(entry['size_bytes']):,} "
            "(truncated or modified) — regenerate it"
        )
    if verify == "full":
        if "sha256" not in entry:
            warnings.warn(
                f"{path}: the manifest records no sha256 for this shard; only the content scan is done",
                DatasetIntegrityWarning,
                stacklevel=4,
            )
        elif _file_sha256(path) != entry["sha256"]:
            raise DatasetIntegrityError(
                f"{path}: field 'sha256' does not match the manifest (the file was modified or is corrupt) "
                "— regenerate it"
            )


def _check_structure(
    sh: _Shard,
    a: ShardArrays,
    split: str,
    entry: Mapping[str, Any] | None,
    manifest: Mapping[str, Any],
) -> None:
    if entry is not None and entry.get("summary") is None:
        _warn_no_summary(sh.path)
    attr_split = sh.f.attrs.get("split")
    attr_split = attr_split.decode() if isinstance(attr_split, bytes) else attr_split
    if attr_split is not None and str(attr_split) != split:
        raise sh.fail(
            "split", f"(root attribute) is {attr_split!r} but the manifest lists the shard under {split!r}"
        )
    entry = entry or {}
    counts = {"num_events": len(a.t), "num_gt": len(a.gt_t), "num_sequences": len(a.event_offset) - 1}
    for key, value in counts.items():
        if key in entry and int(entry[key]) != value:
            raise DatasetIntegrityError(
                f"{sh.path}: holds {value} for '{key}' but the manifest's entry says {int(entry[key])}"
            )
    bad = np.flatnonzero(np.diff(a.t) < 0)
    if len(bad):
        raise sh.fail(
            "events/t",
            f"steps backwards at index {int(bad[0]) + 1} ({int(a.t[bad[0]])} → {int(a.t[bad[0] + 1])} µs)",
        )
    bad = np.flatnonzero(np.diff(a.gt_t) <= 0)
    if len(bad):
        raise sh.fail("gt/t", f"is not strictly increasing at index {int(bad[0]) + 1}")
    if "sequences/t_start_us" in sh.f:
        t_start = sh.read("sequences/t_start_us").astype(np.int64)
        if len(t_start) == len(a.event_offset) - 1:
            # sequences occupy disjoint time ranges: an offset must be the number of samples before the start
            for label, times, offsets in (
                ("event_offset", a.t, a.event_offset),
                ("gt_offset", a.gt_t, a.gt_offset),
            ):
                expected = np.searchsorted(times, t_start, side="left")
                wrong = np.flatnonzero(expected != offsets[:-1])
                if len(wrong):
                    s = int(wrong[0])
                    raise sh.fail(
                        f"sequences/{label}",
                        f"entry {s} is {int(offsets[s])} but sequence {s} starts at sample "
                        f"{int(expected[s])} (t_start_us {int(t_start[s])})",
                    )
    camera = manifest.get("camera") or {}
    if "K" in camera:
        K_manifest = np.asarray(camera["K"], dtype=np.float64)
        if K_manifest.shape != (3, 3) or not np.allclose(a.K, K_manifest, rtol=1e-12, atol=0.0):
            raise sh.fail(
                "camera/K", f"is {a.K.tolist()} but the manifest's camera.K is {K_manifest.tolist()}"
            )
    for key, value in (("width", a.width), ("height", a.height)):
        if key in camera and int(camera[key]) != value:
            raise sh.fail(
                "camera/K", f"attribute {key}={value} but the manifest's camera.{key} is {camera[key]}"
            )
    summary = entry.get("summary")
    if summary is None:
        return
    from ev2hands.synth.dataset.integrity import content_summary

    arrays = {"events/t": a.t, "gt/t": a.gt_t, "gt/present": sh.read("gt/present")}
    try:
        actual = content_summary(sh.f, arrays)
    except (OSError, RuntimeError) as err:
        raise DatasetIntegrityError(f"{sh.path}: cannot read the shard to verify it ({err})") from err
    recorded = summary.get("sha256", {})
    for name in sorted(set(recorded) | set(actual["sha256"])):
        if recorded.get(name) != actual["sha256"].get(name):
            what = "root attributes 'split'/'format_version'" if name == "attrs" else f"dataset '{name}'"
            raise DatasetIntegrityError(
                f"{sh.path}: field '{name}' does not match the content summary recorded at generation "
                f"({what} was modified or is corrupt) — regenerate the shard"
            )


_WARNED: set[str] = set()


def _warn_no_summary(path: Path) -> None:
    folder = str(path.parent)
    if folder in _WARNED:
        return
    _WARNED.add(folder)
    warnings.warn(
        f"{folder}: the manifest has no content summaries (generated by an older version), so "
        "verify='quick' checks sizes, counts and structure only; use verify='full' for checksums and a "
        "scan of every value, or regenerate the manifest",
        DatasetIntegrityWarning,
        stacklevel=5,
    )


def _scan_content(sh: _Shard, a: ShardArrays) -> None:
    n = len(a.t)
    for name, times in (("events/t", a.t), ("gt/t", a.gt_t)):  # both are checked sorted: t[0] is the min
        if len(times) and int(times[0]) < 0:
            raise sh.fail(name, f"holds {int(times[0])} µs at index 0, expected times >= 0")
    for i0 in range(0, n, _SCAN_BLOCK):
        block = slice(i0, min(i0 + _SCAN_BLOCK, n))
        _check_values(
            sh.path, sh.read("events/x", block), sh.read("events/y", block), sh.read("events/p", block),
            sh.read("events/label", block), a.width, a.height, offset=i0,
        )  # fmt: skip
    n_gt = len(a.gt_t)
    rows = max(1, _SCAN_BLOCK // 128)
    for i0 in range(0, n_gt, rows):
        block = slice(i0, min(i0 + rows, n_gt))
        present = sh.read("gt/present", block).astype(bool)
        for field in GT_FLOAT_FIELDS:
            _check_gt(sh.path, field, sh.read(f"gt/{field}", block), present, offset=i0)


def _check_values(
    path: Path | str,
    x: np.ndarray,
    y: np.ndarray,
    p: np.ndarray,
    label: np.ndarray,
    width: int,
    height: int,
    offset: int = 0,
) -> None:
    for name, values, low, high in (
        ("x", x, 0, width - 1),
        ("y", y, 0, height - 1),
        ("label", label, 0, MAX_LABEL),
    ):
        bad = np.flatnonzero((values < low) | (values > high))
        if len(bad):
            raise DatasetIntegrityError(
                f"{path}: field 'events/{name}' holds {values[bad[0]]} at event {offset + int(bad[0])}, "
                f"expected {low}..{high}"
            )
    bad = np.flatnonzero((p != 1) & (p != -1))
    if len(bad):
        raise DatasetIntegrityError(
            f"{path}: field 'events/p' holds {p[bad[0]]} at event {offset + int(bad[0])}, expected -1 or +1"
        )


def _check_gt(path: Path | str, field: str, values: np.ndarray, present: np.ndarray, offset: int = 0) -> None:
    values = np.asarray(values)
    finite = np.isfinite(values.reshape(values.shape[0], values.shape[1], -1)).all(axis=2)
    bad = np.argwhere(present & ~finite)
    if len(bad):
        row, hand = (int(v) for v in bad[0])
        raise DatasetIntegrityError(
            f"{path}: field 'gt/{field}' holds NaN or Inf at row {offset + row} for the "
            f"{('left', 'right')[hand]} hand, which gt/present marks present"
        )


def check_item(
    path: Path | str,
    x: np.ndarray,
    y: np.ndarray,
    t: np.ndarray,
    p: np.ndarray,
    label: np.ndarray,
    width: int,
    height: int,
    gt: Mapping[str, np.ndarray],
    present: np.ndarray,
    start: int,
    row: int,
) -> None:
    """Checks of one item's raw window (events from index ``start``) and target (GT ``row``); a few
    reductions on the fast path, the slow locating pass only when something is wrong."""
    if len(x):
        ok = (
            int(x.max()) < width and int(y.max()) < height and int(label.max()) <= MAX_LABEL
            and int(x.min()) >= 0 and int(y.min()) >= 0 and int(label.min()) >= 0
            and int(p.min()) >= -1 and int(p.max()) <= 1 and not np.any(p == 0)
        )  # fmt: skip
        if not ok:
            _check_values(path, x, y, p, label, width, height, offset=start)
        if len(t) > 1 and np.any(t[1:] < t[:-1]):
            raise DatasetIntegrityError(f"{path}: field 'events/t' steps backwards within events {start}..")
    present = np.asarray(present, dtype=bool)
    if gt and present.any():
        for field in GT_FLOAT_FIELDS:
            if field in gt and not np.isfinite(np.asarray(gt[field])[present]).all():
                _check_gt(path, field, np.asarray(gt[field])[None], present[None], offset=row)
