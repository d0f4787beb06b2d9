"""Dataset manifest (``DIR/manifest.json``), per-shard records and the resumability checks.

Layout and keys are fixed by docs/architecture.md ("Synthetic dataset layout"). Each finished shard has a
hidden sidecar record ``DIR/.<shard>.json`` (written atomically *before* the shard is renamed into place), so
parallel shard jobs never touch ``manifest.json``; one final merge step (:func:`write_manifest`) assembles it
under an exclusive lock file.

Concurrency: locks are advisory ``flock`` s (released by the kernel when a process dies): a full run holds
``DIR/.generate.lock`` exclusively, a ``shard=<i>`` job holds it shared plus ``.<shard>.lock`` exclusively,
so two runs can never write one shard; temporary files have unique names (pid + random) and stale ones
(:func:`stale_files`) are only deleted under the shard's lock.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import secrets
from collections.abc import Iterable, Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

__all__ = [
    "DIR_LOCK_NAME",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MANIFEST_NAME",
    "DatasetStateError",
    "atomic_write_text",
    "exclusive_lock",
    "file_lock",
    "file_sha256",
    "read_manifest",
    "read_shard_record",
    "shard_lock_path",
    "shard_record_path",
    "software_versions",
    "stale_files",
    "tmp_shard_path",
    "write_manifest",
    "write_shard_record",
]

FORMAT_NAME = "ev2hands-synthetic"
FORMAT_VERSION = 1
MANIFEST_NAME = "manifest.json"


class DatasetStateError(ValueError):
    """The output directory holds files that do not belong to the dataset being generated."""


def file_sha256(path: str | Path, block_size: int = 1 << 22) -> str:
    """Hex sha256 of a file's bytes."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(block_size), b""):
            digest.update(block)
    return digest.hexdigest()


def _unique_token() -> str:
    return f"{os.getpid()}-{secrets.token_hex(4)}"


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` via a uniquely named temporary sibling (``.<name>.<pid>-<rand>.part``) and
    ``os.replace`` (never half a file). A write error (full disk) removes the temporary file and raises
    ``OSError`` naming ``path``."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{_unique_token()}.part")
    try:
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise OSError(exc.errno, f"{path}: cannot write the file ({exc.strerror or exc})") from exc


def _lock_holder(path: Path) -> str:
    with contextlib.suppress(OSError, ValueError):
        pid = path.read_text().strip()
        if pid:
            return f" (held by pid {pid})"
    return ""


@contextlib.contextmanager
def file_lock(
    path: str | Path, *, shared: bool = False, what: str = "this output directory"
) -> Iterator[None]:
    """Hold an advisory ``flock`` on ``path`` for the block (exclusive, or ``shared``), without waiting.

    The kernel releases it when the process dies, so a killed run never leaves a stale lock. A lock held by
    another process raises :class:`DatasetStateError` naming the lock file (and the holder's pid).
    """
    import fcntl

    path = Path(path)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, (fcntl.LOCK_SH if shared else fcntl.LOCK_EX) | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise DatasetStateError(
                f"{path} is locked{_lock_holder(path)}: another process is writing {what}; wait for it "
                "to finish (a run that died releases its lock by itself)"
            ) from exc
        if not shared:
            with contextlib.suppress(OSError):
                os.ftruncate(fd, 0)
                os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        os.close(fd)


@contextlib.contextmanager
def exclusive_lock(path: str | Path) -> Iterator[None]:
    """Exclusive :func:`file_lock` on ``path`` (used around the manifest merge)."""
    with file_lock(path, what="the manifest"):
        yield


#: Lock file of a whole output directory: a full run holds it exclusively, shard jobs shared.
DIR_LOCK_NAME = ".generate.lock"


def shard_lock_path(final: Path) -> Path:
    """Lock file ``.<name>.lock`` a run holds while it owns shard ``final``."""
    return final.with_name(f".{final.name}.lock")


def tmp_shard_path(final: Path, unique: bool = False) -> Path:
    """Temporary name a shard is written under until it is complete: ``.<name>.<pid>-<rand>.tmp`` with
    ``unique=True`` (what the writer uses, so two runs never share one), else the legacy ``.<name>.tmp``."""
    if unique:
        return final.with_name(f".{final.name}.{_unique_token()}.tmp")
    return final.with_name(f".{final.name}.tmp")


def stale_files(final: Path) -> list[Path]:
    """Temporary files of shard ``final`` left by a killed run: shard ``.tmp`` files and record ``.part``
    files. Only delete them while holding the shard's lock (then no live run can own them)."""
    import glob

    folder, name = final.parent, glob.escape(final.name)
    record = glob.escape(shard_record_path(final).name)  # ".<name>.json": its temporaries start with ".."
    found = list(folder.glob(f".{name}.*tmp")) + list(folder.glob(f".{record}.*.part"))
    found += folder.glob(f".{name}.json.*.part")  # the name older versions documented
    return sorted(set(found))


def shard_record_path(final: Path) -> Path:
    """Sidecar record ``.<name>.json`` of a finished shard."""
    return final.with_name(f".{final.name}.json")


def write_shard_record(final: Path, record: dict[str, Any]) -> None:
    """Atomically write the sidecar record of shard ``final``."""
    atomic_write_text(shard_record_path(final), json.dumps(record, indent=1, sort_keys=True))


def read_shard_record(final: Path) -> dict[str, Any] | None:
    """The sidecar record of ``final`` or None; a corrupt record → DatasetStateError."""
    path = shard_record_path(final)
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetStateError(
            f"shard record {path} is not valid JSON ({exc}); delete it to redo the shard"
        ) from exc


def read_manifest(directory: str | Path) -> dict[str, Any] | None:
    """``DIR/manifest.json`` as a dict, or None if absent."""
    path = Path(directory) / MANIFEST_NAME
    if not path.exists():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise DatasetStateError(f"{path} is not valid JSON: {exc}") from exc


def software_versions() -> dict[str, str]:
    """Versions of the packages that determine the generated bytes."""
    versions: dict[str, str] = {}
    for name in ("numpy", "numba", "torch", "h5py", "scipy", "ev2hands"):
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions


def write_manifest(
    directory: str | Path,
    records: Iterable[dict[str, Any]],
    *,
    seed: int,
    size: str,
    actions: list[str],
    camera: dict[str, Any],
    hand_model: dict[str, Any],
    config: dict[str, Any],
    extra: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Assemble and atomically write ``DIR/manifest.json`` from the shard records (in shard order)."""
    directory = Path(directory)
    shard_entries = []
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    total_events, total_us = 0, 0
    for rec in records:
        entry = {
            key: rec[key]
            for key in ("file", "split", "num_events", "num_gt", "duration_us", "num_sequences", "sha256")
        }
        for key in (
            "num_events_by_label",
            "actions",
            "subjects",
            "wall_s",
            "sensor",
            "size_bytes",
            "summary",
        ):
            if key in rec:
                entry[key] = rec[key]
        shard_entries.append(entry)
        splits.setdefault(rec["split"], []).append(rec["file"])
        total_events += int(rec["num_events"])
        total_us += int(rec["duration_us"])
    manifest = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "ev2hands_version": software_versions()["ev2hands"],
        "seed": int(seed),
        "size": size,
        "actions": list(actions),
        "camera": camera,
        "hand_model": hand_model,
        "splits": splits,
        "shards": shard_entries,
        "totals": {
            "num_events": total_events,
            "duration_s": total_us * 1e-6,
            "num_shards": len(shard_entries),
        },
        "versions": software_versions(),
        "config": config,
    }
    if extra:
        manifest.update(extra)
    with exclusive_lock(directory / f".{MANIFEST_NAME}.lock"):
        atomic_write_text(directory / MANIFEST_NAME, json.dumps(manifest, indent=1))
    return manifest
