"""Self-contained HDF5 files only: the check every HDF5 read of the project runs on open.

HDF5 can make a dataset read another file: external links (``h5py.ExternalLink``), external raw storage
(``create_dataset(..., external=[...])``) and virtual datasets (``h5py.VirtualLayout``). A low-level module
so that every layer (synthetic shards in ``synth``/``data``, event files in ``events``, ``predict``) can
call it without importing upward.
"""

from __future__ import annotations

import os
from typing import Any

__all__ = ["MAX_HDF5_LINKS", "UnsafeHDF5Error", "check_hdf5_self_contained"]

#: Most links (groups + datasets) a file may hold; event files and shards hold a few dozen.
MAX_HDF5_LINKS = 100_000


class UnsafeHDF5Error(ValueError):
    """An HDF5 file would make the reader read another file (external/soft link, external or virtual data)."""


def check_hdf5_self_contained(fh: Any, source: str | os.PathLike[str]) -> None:
    """Refuse ``fh`` (an open ``h5py.File``) unless every object is reached by hard links and stored in it.

    Walks every link of every group (``visititems_links``: links are inspected, never followed) and every
    dataset (``Dataset.external``, ``Dataset.is_virtual``). Raises :class:`UnsafeHDF5Error` naming
    ``source`` and the first offending object.
    """
    import h5py

    count = 0

    def refuse(name: str, what: str) -> UnsafeHDF5Error:
        return UnsafeHDF5Error(
            f"{source}: '{name}' {what}; HDF5 files are read only when self-contained (no external or soft "
            "links, no external or virtual datasets), so nothing was read"
        )

    # Callbacks return the error (a non-None value stops the visit); raising inside h5py's callbacks
    # leaves its lock in a broken state.
    def check_link(name: str, link: Any) -> UnsafeHDF5Error | None:
        nonlocal count
        count += 1
        if count > MAX_HDF5_LINKS:
            return UnsafeHDF5Error(f"{source}: holds more than {MAX_HDF5_LINKS:,} links; not an event file")
        if isinstance(link, h5py.ExternalLink):
            return refuse(name, f"is an external link to {link.filename}:{link.path}")
        if isinstance(link, h5py.SoftLink):
            return refuse(name, f"is a soft link to {link.path}")
        if not isinstance(link, h5py.HardLink):
            return refuse(name, f"is a link of unknown kind ({type(link).__name__})")
        return None

    def check_object(name: str, obj: Any) -> UnsafeHDF5Error | None:
        if isinstance(obj, h5py.Dataset):
            if obj.is_virtual:
                sources = sorted({vds.file_name for vds in obj.virtual_sources()})
                return refuse(name, f"is a virtual dataset reading {sources[:3]}")
            if obj.external:
                return refuse(name, f"is stored in external file(s) {[e[0] for e in obj.external][:3]}")
        return None

    try:
        found = fh.visititems_links(check_link) or fh.visititems(check_object)
    except (OSError, RuntimeError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{source}: corrupt HDF5 structure ({type(err).__name__}: {err})") from err
    if found is not None:
        raise found
