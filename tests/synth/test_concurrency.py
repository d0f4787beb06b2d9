"""Generation is safe under concurrency and faults (issue 10 §3): locks, unique temporary files, stale-file
cleanup, a full disk as a clear ``OSError`` that leaves the directory resumable with identical bytes."""

from __future__ import annotations

import contextlib
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ev2hands.paths import CONF_DIR
from ev2hands.synth.dataset.dataset import generate_dataset
from ev2hands.synth.dataset.manifest import (
    DIR_LOCK_NAME,
    DatasetStateError,
    file_lock,
    file_sha256,
    shard_lock_path,
)

# Two one-sequence shards of 20 ms (train, val).
MICRO = [
    "size=tiny",
    "size.sequences_per_shard=1",
    "size.splits.train.num_sequences=1",
    "size.splits.train.duration_s=0.02",
    "size.splits.val.num_sequences=1",
    "size.splits.val.duration_s=0.02",
    "size.splits.test.num_sequences=0",
    "scene.distractors_max=0",
    "progress=false",
]
SHARDS = ["train-00000.h5", "val-00000.h5"]


def _cfg(out: Path, *overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("generate", overrides=[*MICRO, f"output_dir={out}", *overrides])
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    return container


@pytest.fixture(scope="module")
def clean(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A dataset generated without interference (the reference bytes)."""
    out = tmp_path_factory.mktemp("clean")
    generate_dataset(_cfg(out))
    return out


def _shas(out: Path) -> dict[str, str]:
    return {name: file_sha256(out / name) for name in SHARDS}


def test_record_and_manifest_carry_size_summary_and_checksum_of_the_renamed_file(clean: Path) -> None:
    manifest = json.loads((clean / "manifest.json").read_text())
    for entry in manifest["shards"]:
        path = clean / entry["file"]
        assert entry["sha256"] == file_sha256(path) and entry["size_bytes"] == path.stat().st_size
        assert set(entry["summary"]["sha256"]) >= {"camera/K", "sequences/event_offset", "events/t", "gt/t"}
    from ev2hands.data import SyntheticEventsDataset

    assert len(SyntheticEventsDataset(clean, "val", num_points=32, verify="full", show_progress=False)) > 0


def test_a_second_run_on_a_locked_directory_touches_nothing(tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    in_progress = out / ".train-00000.h5.4242-beef.tmp"  # the other run's temporary file
    in_progress.write_bytes(b"being written")
    with file_lock(out / DIR_LOCK_NAME):  # another full run holds the directory
        with pytest.raises(
            DatasetStateError, match=r"\.generate\.lock is locked .*another process is writing"
        ):
            generate_dataset(_cfg(out))
        with pytest.raises(DatasetStateError, match=r"\.generate\.lock is locked"):
            generate_dataset(_cfg(out, "shard=1"))
        with pytest.raises(DatasetStateError, match=r"\.generate\.lock is locked"):
            generate_dataset(_cfg(out, "stage=manifest"))
    assert in_progress.read_bytes() == b"being written" and not list(out.glob("*.h5"))


def test_parallel_shard_jobs_share_the_directory_but_not_a_shard(tmp_path: Path, clean: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    with file_lock(out / DIR_LOCK_NAME, shared=True), file_lock(shard_lock_path(out / SHARDS[0])):
        with pytest.raises(DatasetStateError, match=r"\.train-00000\.h5\.lock is locked .*shard train-00000"):
            generate_dataset(_cfg(out, "shard=0"))
        with pytest.raises(DatasetStateError, match=r"\.generate\.lock is locked"):
            generate_dataset(_cfg(out))  # a full run waits for no one: it refuses
        summary = generate_dataset(_cfg(out, "shard=1"))  # another shard runs beside it
    assert summary["generated"] == [SHARDS[1]]
    assert file_sha256(out / SHARDS[1]) == _shas(clean)[SHARDS[1]]


def test_stale_tmp_and_part_files_of_a_killed_run_are_cleaned(tmp_path: Path, clean: Path) -> None:
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(clean, out)
    stale = [
        out / ".val-00000.h5.json.31337-dead.part",  # killed while writing the shard record
        out / ".manifest.json.31337-dead.part",  # killed while writing the manifest
        out / ".val-00000.h5.31337-dead.tmp",  # killed while writing the shard
        out / ".train-00000.h5.tmp",  # the old fixed temporary name
    ]
    for path in stale:
        path.write_bytes(b"partial")
    summary = generate_dataset(_cfg(out))
    assert summary["generated"] == [] and sorted(summary["skipped"]) == sorted(SHARDS)
    assert not [p for p in stale if p.exists()]
    assert _shas(out) == _shas(clean)


@contextlib.contextmanager
def _file_size_limit(limit_bytes: int):
    """RLIMIT_FSIZE for this process (Python ignores SIGXFSZ, so writes past it fail with EFBIG)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def test_full_disk_is_a_clear_oserror_and_the_rerun_recovers_identical_bytes(
    tmp_path: Path, clean: Path
) -> None:
    out = tmp_path / "out"
    limit = min((clean / name).stat().st_size for name in SHARDS) // 2
    with (
        _file_size_limit(limit),
        pytest.raises(OSError, match=r"train-00000\.h5: cannot write the shard") as info,
    ):
        generate_dataset(_cfg(out))
    assert info.value.errno == 27  # EFBIG, as a full disk gives ENOSPC
    assert not list(out.glob("*.h5")) and not list(out.glob(".*.tmp"))  # nothing that looks finished
    summary = generate_dataset(_cfg(out))  # resumable: the rerun redoes what failed
    assert sorted(summary["generated"]) == sorted(SHARDS)
    assert _shas(out) == _shas(clean)


@pytest.mark.slow
def test_two_runs_started_apart_on_one_directory(tmp_path: Path, clean: Path) -> None:
    out = tmp_path / "out"
    code = (
        "import sys; from pathlib import Path; from tests.synth.test_concurrency import _cfg; "
        "from ev2hands.synth.dataset.dataset import generate_dataset; "
        "generate_dataset(_cfg(Path(sys.argv[1])))"
    )
    root = Path(__file__).resolve().parents[2]
    first = subprocess.Popen(
        [sys.executable, "-c", code, str(out)], cwd=root, stderr=subprocess.PIPE, text=True
    )
    # start the second run while the first holds the lock: once the first's temporary shard file exists
    # (it exists only while a shard is written), whatever the machine's speed
    deadline = time.monotonic() + 300
    while not list(out.glob(".*.tmp")) and first.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert first.poll() is None, "the first run ended before it was seen writing: nothing to race against"
    second = subprocess.run([sys.executable, "-c", code, str(out)], cwd=root, capture_output=True, text=True)
    _, first_err = first.communicate(timeout=600)
    codes = sorted([first.returncode, second.returncode])
    assert codes == [0, 1], (first_err[-2000:], second.stderr[-2000:])
    loser = second.stderr if second.returncode else first_err
    assert "is locked" in loser
    assert _shas(out) == _shas(clean)
    assert generate_dataset(_cfg(out))["generated"] == []
