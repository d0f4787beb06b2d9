"""Atomic file and folder writes for every layer (events, hands, training, predict, report).

A target path either holds its previous content or the complete new one, never half a file: the content
is written under a temporary sibling name ``.<name>.<pid>-<rand>.tmp<suffix>`` (the target's suffix kept, so
format-sniffing writers such as imageio still work) and renamed into place. Files get the permissions any
new file gets under the user's umask (``0o666 & ~umask``: 0644 under umask 022), folders ``0o777 & ~umask``
(0755) — unlike ``tempfile.mkstemp``/``mkdtemp``, whose private 0600/0700 would survive the rename.

An error (or Ctrl-C) removes the temporary; a killed process cannot, so :func:`remove_stale_temporaries`
deletes the temporaries of processes that no longer run (the process id is part of the name).
"""

from __future__ import annotations

import contextlib
import os
import re
import secrets
import shutil
from collections.abc import Callable
from pathlib import Path

__all__ = [
    "atomic_dir",
    "atomic_write",
    "atomic_write_bytes",
    "atomic_write_text",
    "remove_stale_temporaries",
    "temporary_sibling",
]

#: ``.<name>.<pid>-<8 hex>.tmp<suffix>`` (files), ``.<name>.<pid>-<8 hex>.tmpdir`` / ``.olddir`` (folders).
_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)-[0-9a-f]{8}\.(?:tmp.*|tmpdir|olddir)$")


def temporary_sibling(path: str | os.PathLike[str], kind: str = "tmp") -> Path:
    """A fresh temporary name next to ``path``: ``.<name>.<pid>-<rand>.<kind>`` (``kind="tmp"`` keeps the
    target's suffix after it)."""
    path = Path(path)
    tail = "tmp" + path.suffix if kind == "tmp" else kind
    return path.with_name(f".{path.name}.{os.getpid()}-{secrets.token_hex(4)}.{tail}")


def _create_empty(path: Path) -> None:
    """Create ``path`` exclusively with mode ``0o666 & ~umask`` (what ``open(..., "w")`` gives)."""
    os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666))


def atomic_write(path: str | os.PathLike[str], write: Callable[[Path], None]) -> None:
    """Call ``write(tmp_path)`` on an empty temporary file next to ``path`` and rename it into place.

    ``write`` may reopen, truncate or replace the temporary file; the parent folders are created (umask
    permissions). On any exception the temporary file is removed and the exception propagates.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path)
    _create_empty(tmp)
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: str | os.PathLike[str], payload: bytes) -> None:
    """Write ``payload`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: tmp.write_bytes(payload))


def atomic_write_text(path: str | os.PathLike[str], text: str, encoding: str = "utf-8") -> None:
    """Write ``text`` to ``path`` atomically (:func:`atomic_write`)."""
    atomic_write(path, lambda tmp: tmp.write_text(text, encoding=encoding))


def atomic_dir(path: str | os.PathLike[str], fill: Callable[[Path], None]) -> Path:
    """Fill a new temporary folder next to ``path`` (``fill(tmp_dir)``), then replace ``path`` by it.

    The old folder (if any) is moved aside and removed after the new one is in place, so ``path`` never
    holds a mix of old and new files.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_sibling(path, "tmpdir")
    os.mkdir(tmp, 0o777)
    try:
        fill(tmp)
        if path.exists():
            old = temporary_sibling(path, "olddir")
            os.replace(path, old)
            os.replace(tmp, path)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return path


def _process_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale_temporaries(folder: str | os.PathLike[str], names: set[str] | None = None) -> list[Path]:
    """Delete the temporaries in ``folder`` left by :func:`atomic_write` / :func:`atomic_dir` of processes
    that no longer run (optionally only those of target ``names``); returns what was removed.

    Live processes' temporaries (this one's included) are kept. The check uses process ids, so it is for
    folders written from one machine.
    """
    folder = Path(folder)
    removed: list[Path] = []
    if not folder.is_dir():
        return removed
    for entry in folder.iterdir():
        match = _TEMP_RE.match(entry.name)
        if match is None or (names is not None and match["name"] not in names):
            continue
        if _process_alive(int(match["pid"])):
            continue
        with contextlib.suppress(OSError):
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry)
            else:
                entry.unlink()
            removed.append(entry)
    return sorted(removed)
