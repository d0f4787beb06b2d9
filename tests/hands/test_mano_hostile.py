"""Hostile MANO files: declared sizes are checked against the MANO format before anything is densified."""

from __future__ import annotations

import pickle
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse

from ev2hands.hands.mano_io import load_mano_params, read_mano_pickle
from ev2hands.hands.standin import standin_params


def _write(folder: Path, **replace: object) -> Path:
    params = standin_params("right")
    params.update(replace)
    path = folder / "MANO_RIGHT.pkl"
    path.write_bytes(pickle.dumps(params, protocol=2))
    return path


def test_huge_sparse_regressor_is_refused_naming_file_and_field(tmp_path: Path) -> None:
    # 200000 x 200000 with no stored values: densifying it would ask for 298 GiB
    huge = scipy.sparse.csc_matrix((200_000, 200_000))
    normal = _write(tmp_path).stat().st_size
    path = _write(tmp_path, J_regressor=huge)
    assert path.stat().st_size < normal + 2_000_000  # the matrix adds under 2 MB to the file
    with pytest.raises(ValueError, match=r"MANO_RIGHT.pkl: key 'J_regressor' holds a sparse matrix of shape "
                       r"\(200000, 200000\), expected \(16, 778\) \(not densified\)"):  # fmt: skip
        load_mano_params("right", tmp_path, cache=False)


def test_huge_sparse_matrix_under_another_key_is_refused(tmp_path: Path) -> None:
    path = _write(tmp_path, bs_style=scipy.sparse.csc_matrix((100_000, 100_000)))
    with pytest.raises(ValueError, match=r"key 'bs_style' holds a sparse matrix of shape \(100000, 100000\)"):
        read_mano_pickle(path)


def test_sparse_matrix_with_out_of_range_indices_is_refused(tmp_path: Path) -> None:
    good = scipy.sparse.csc_matrix(standin_params("right")["J_regressor"])
    bad = scipy.sparse.csc_matrix(good, copy=True)
    bad.indices = bad.indices.copy()
    bad.indices[0] = 10_000  # beyond the 16 rows: scipy's dense conversion would write outside the array
    path = _write(tmp_path, J_regressor=bad)
    with pytest.raises(ValueError, match=r"MANO_RIGHT.pkl: key 'J_regressor' holds an inconsistent sparse"):
        read_mano_pickle(path)
    _write(tmp_path, J_regressor=good)
    loaded = load_mano_params("right", tmp_path, cache=False)["J_regressor"]
    np.testing.assert_allclose(loaded, standin_params("right")["J_regressor"])
