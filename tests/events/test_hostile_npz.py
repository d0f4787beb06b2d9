"""A small .npz must not decompress into gigabytes: declared sizes are checked before any array is made."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ev2hands.events.readers import read_events


def test_npz_that_decompresses_far_beyond_its_size_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "zeros.npz"
    n = 40_000_000  # 4 x 40 MB of zeros deflate to ~160 kB: a 1000:1 file
    zeros = np.zeros(n, np.uint8)
    np.savez_compressed(path, x=zeros, y=zeros, t=zeros, p=zeros, width=np.array(32), height=np.array(24))
    assert path.stat().st_size < 1_000_000
    with pytest.raises(ValueError, match=r"zeros.npz: the archive's arrays declare 160,000,\d+ bytes in a"):
        read_events(path)
