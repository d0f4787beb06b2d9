"""``python -m ev2hands.data`` checks what it says: ``verify=full`` scans every value and fails with rc 1."""

from __future__ import annotations

import contextlib
import io
import json
import pickle
import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from .conftest import ShardSpec, make_real_pickle, write_dataset


def _cli(*args: str) -> subprocess.CompletedProcess:
    """Run the data CLI in this process (Hydra's entry point, as ``python -m ev2hands.data`` does)."""
    from ev2hands.data.__main__ import main

    argv = ["ev2hands.data", *args, "data.batch_size=2", "representation=raw", "representation.num_points=64"]
    out, err = io.StringIO(), io.StringIO()
    code = 0
    old = sys.argv
    sys.argv = argv
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            main()
    except SystemExit as exc:
        code = int(exc.code or 0)
    finally:
        sys.argv = old
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def _bad_x_as_generated(root: Path, shard: str, index: int, value: int) -> None:
    """Write ``events/x[index] = value`` and record the shard as the generator would (summary, size,
    sha256): a generator bug that the manifest checks cannot see, only a scan of the values."""
    from ev2hands.synth.dataset.integrity import content_summary
    from ev2hands.synth.dataset.manifest import file_sha256

    path = root / shard
    with h5py.File(path, "r+") as f:
        f["events/x"][index] = value
    manifest = json.loads((root / "manifest.json").read_text())
    for entry in manifest["shards"]:
        if entry["file"] == shard:
            with h5py.File(path, "r") as f:
                entry["summary"] = content_summary(f)
            entry["size_bytes"], entry["sha256"] = path.stat().st_size, file_sha256(path)
    (root / "manifest.json").write_text(json.dumps(manifest))


def test_shard_with_x_60000_passes_quick_but_fails_full(tmp_path: Path) -> None:
    small = ShardSpec(num_sequences=1, duration_us=20_000, rate_per_ms=100, left_missing_sequences=())
    root = write_dataset(tmp_path / "ds", {"train": [small], "val": [small], "test": [small]})
    _bad_x_as_generated(root, "test-00000.h5", 1500, 60_000)  # 2,000 events, one of them at x = 60000
    quick = _cli(f"data.root={root}")
    assert quick.returncode == 0, quick.stderr[-2000:]
    assert "verified (quick):" in quick.stdout and "event values were NOT scanned" in quick.stdout
    full = _cli(f"data.root={root}", "verify=full")
    assert full.returncode == 1, full.stdout[-2000:]
    assert "test-00000.h5: field 'events/x' holds 60000 at event 1500, expected 0..345" in full.stderr


def test_full_verification_of_a_clean_dataset_says_what_it_checked(tmp_path: Path) -> None:
    small = ShardSpec(num_sequences=1, duration_us=20_000, rate_per_ms=100, left_missing_sequences=())
    root = write_dataset(tmp_path / "ds", {"train": [small, small], "val": [small]})
    full = _cli(f"data.root={root}", "verify=full")
    assert full.returncode == 0, full.stderr[-2000:]
    assert "verified (full): 3 shard(s), 6,000 events in train (2 shard(s)), val (1 shard(s))" in full.stdout
    assert "0 <= x < width" in full.stdout and "t >= 0 and non-decreasing" in full.stdout


def test_real_recording_out_of_sensor_is_dropped_by_default_and_refused_by_full(tmp_path: Path) -> None:
    root = tmp_path / "real"
    root.mkdir()
    path = root / "subject_3_event.pickle"
    data = make_real_pickle(path, seed=3, num_frames=12)
    data["events"][700, 0] = 60_000
    path.write_bytes(pickle.dumps(data, protocol=2))
    args = ("data=real", f"data.root={root}", "data.train_subjects=[3]", "data.test_subjects=[]",
            "data.min_events=64")  # fmt: skip
    quick = _cli(*args)
    assert quick.returncode == 0, quick.stderr[-2000:]
    assert "values were NOT scanned for errors" in quick.stdout
    full = _cli(*args, "verify=full")
    assert full.returncode == 1, full.stdout[-2000:]
    assert "subject_3_event.pickle" in full.stderr and "verify=full accepts no repairs" in full.stderr


def test_bad_verify_value_exits_1() -> None:
    result = _cli("verify=thorough")
    assert result.returncode == 1 and "verify must be quick, full or none" in result.stderr


@pytest.mark.parametrize(
    ("column", "index", "value", "message"),
    [
        (3, 10, 2.0, r"field 'events\[:, 3\]' \(p\) holds 2.0 at event 10, expected 0 \(OFF\) or 1 \(ON\)"),
        (2, 0, -5.0, r"field 'events\[:, 2\]' \(t\) holds -5.0 at event 0, expected >= 0"),
        (2, 500, 0.0, r"verify=full accepts no repairs"),  # a backward step the reader would re-sort
        (4, 20, 999.0, r"verify=full accepts no repairs"),  # frame_index outside the GT
    ],
)
def test_scan_recording_names_file_field_and_event(tmp_path: Path, column: int, index: int, value: float,
                                                   message: str) -> None:  # fmt: skip
    from ev2hands.data.real import scan_recording

    path = tmp_path / "subject_1_event.pickle"
    data = make_real_pickle(path, seed=1, num_frames=8)
    assert scan_recording(path) == (len(data["events"]), 8)
    data["events"][index, column] = value
    path.write_bytes(pickle.dumps(data, protocol=2))
    with pytest.raises(ValueError, match=rf"subject_1_event.pickle: .*{message}"):
        scan_recording(path)
