"""``python -m ev2hands.generate.preview`` on things that are not a shard: clear errors (issue 9 §5)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from ev2hands.generate.preview import check_shard, main


def _dataset_folder(tmp_path: Path) -> Path:
    root = tmp_path / "ds"
    root.mkdir()
    (root / "manifest.json").write_text(json.dumps({"splits": {"train": ["train-00000.h5"], "val": []}}))
    return root


def test_manifest_is_not_a_shard(tmp_path: Path) -> None:
    root = _dataset_folder(tmp_path)
    with pytest.raises(
        ValueError, match=r"manifest.json: is a dataset manifest \(JSON\), not a shard.*train-00000"
    ):
        main([str(root / "manifest.json")])


def test_dataset_folder_points_to_a_shard(tmp_path: Path) -> None:
    root = _dataset_folder(tmp_path)
    with pytest.raises(ValueError, match=r"ds: is a dataset folder, not a shard; .* e.g. .*train-00000.h5"):
        check_shard(root)


def test_other_files(tmp_path: Path) -> None:
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    with pytest.raises(ValueError, match=r"notes.h5: not an HDF5 shard"):
        check_shard(text)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f["x"] = [1, 2, 3]
    with pytest.raises(ValueError, match=r"other.h5: not an ev2hands synthetic shard \(missing"):
        check_shard(other)
    with pytest.raises(FileNotFoundError, match=r"absent.h5: no such shard file"):
        check_shard(tmp_path / "absent.h5")


def test_cli_prints_the_error_and_exits_non_zero(tmp_path: Path) -> None:
    root = _dataset_folder(tmp_path)
    result = subprocess.run(
        [sys.executable, "-m", "ev2hands.generate.preview", str(root / "manifest.json")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert result.returncode == 1
    assert "is a dataset manifest" in result.stderr and "Traceback" not in result.stderr
