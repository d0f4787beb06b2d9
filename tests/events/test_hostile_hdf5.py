"""Event .h5 files must not read other files: external storage, external/soft links, virtual datasets."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest

from ev2hands.events.readers import iter_event_chunks, read_events
from ev2hands.events.readers.hdf5_io import UnsafeHDF5Error

N = 64


def _columns() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "x": rng.integers(0, 32, N).astype(np.uint16),
        "y": rng.integers(0, 24, N).astype(np.uint16),
        "t": np.arange(N, dtype=np.int64) * 10,
        "p": rng.choice(np.array([-1, 1], np.int8), N),
    }


def _secret(tmp_path: Path) -> Path:
    """Another local file whose bytes must never come back as events."""
    path = tmp_path / "secret.bin"
    path.write_bytes(bytes(range(256)) * 4)
    return path


def _event_file(path: Path, hostile: str, tmp_path: Path) -> Path:
    cols = _columns()
    with h5py.File(path, "w") as fh:
        group = fh.create_group("events")
        group.attrs["width"], group.attrs["height"] = 32, 24
        for name, data in cols.items():
            if name == "x" and hostile == "external_storage":
                group.create_dataset(
                    "x", shape=(N,), dtype="<u2", external=[(str(_secret(tmp_path)), 0, 2 * N)]
                )
            elif name == "x" and hostile == "virtual":
                other = tmp_path / "other.h5"
                with h5py.File(other, "w") as fo:
                    fo["x"] = np.full(N, 31, np.uint16)
                layout = h5py.VirtualLayout(shape=(N,), dtype="<u2")
                layout[:] = h5py.VirtualSource(str(other), "x", shape=(N,))
                group.create_virtual_dataset("x", layout)
            elif name == "x" and hostile == "soft_link":
                fh["stash/x"] = data
                group["x"] = h5py.SoftLink("/stash/x")
            else:
                group.create_dataset(name, data=data)
        if hostile == "external_link":
            other = tmp_path / "linked.h5"
            with h5py.File(other, "w") as fo:
                fo["ev/x"] = cols["x"]
            del group["x"]
            group["x"] = h5py.ExternalLink(str(other), "/ev/x")
        if hostile == "external_group":
            other = tmp_path / "linked_group.h5"
            with h5py.File(other, "w") as fo:
                for name, data in cols.items():
                    fo[f"ev/{name}"] = data
            fh["extra"] = h5py.ExternalLink(str(other), "/ev")  # not even a dataset the reader needs
    return path


HOSTILE = {
    "external_storage": r"'events/x' is stored in external file\(s\) \[.*secret.bin",
    "external_link": r"'events/x' is an external link to .*linked.h5:/ev/x",
    "external_group": r"'extra' is an external link to .*linked_group.h5:/ev",
    "virtual": r"'events/x' is a virtual dataset reading \[.*other.h5",
    "soft_link": r"'events/x' is a soft link to /stash/x",
}


@pytest.mark.parametrize("hostile", sorted(HOSTILE))
def test_hostile_hdf5_is_refused_naming_file_and_dataset(tmp_path: Path, hostile: str) -> None:
    path = _event_file(tmp_path / "events.h5", hostile, tmp_path)
    with h5py.File(path, "r") as fh:  # the file is live: plain h5py follows the indirection and reads
        assert len(fh["extra/x" if hostile == "external_group" else "events/x"][:]) == N
    for read in (lambda: read_events(path), lambda: list(iter_event_chunks(path, chunk_events=16))):
        with pytest.raises(UnsafeHDF5Error, match=rf"{path}: {HOSTILE[hostile]}"):
            read()


def test_external_storage_would_return_another_files_bytes(tmp_path: Path) -> None:
    path = _event_file(tmp_path / "events.h5", "external_storage", tmp_path)
    with h5py.File(path, "r") as fh:  # what the reader returned before the check: the secret's bytes
        leaked = fh["events/x"][:]
    assert leaked.tobytes() == (bytes(range(256)) * 4)[: 2 * N]


def test_self_contained_file_still_reads(tmp_path: Path) -> None:
    path = _event_file(tmp_path / "events.h5", "none", tmp_path)
    stream = read_events(path)
    np.testing.assert_array_equal(stream.x, _columns()["x"])
