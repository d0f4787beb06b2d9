"""Atomic writes keep the user's umask: 0644 files / 0755 folders under umask 022 (issue 18 §5)."""

from __future__ import annotations

import contextlib
import os
import stat
from pathlib import Path

import numpy as np
import pytest

from ev2hands._atomic import (
    atomic_dir,
    atomic_write,
    atomic_write_bytes,
    remove_stale_temporaries,
    temporary_sibling,
)


@contextlib.contextmanager
def _umask(mask: int):
    old = os.umask(mask)
    try:
        yield
    finally:
        os.umask(old)


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _tree_modes(root: Path) -> dict[str, int]:
    return {p.relative_to(root).as_posix(): _mode(p) for p in [root, *root.rglob("*")]}


@pytest.mark.parametrize(("mask", "file_mode", "dir_mode"), [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_atomic_file_and_folder_follow_the_umask(tmp_path, mask, file_mode, dir_mode) -> None:
    with _umask(mask):
        atomic_write(tmp_path / "new" / "a.json", lambda tmp: tmp.write_text("{}"))
        atomic_write_bytes(tmp_path / "b.bin", b"xyz")
        atomic_write(tmp_path / "c.npz", lambda tmp: np.savez(open(tmp, "wb"), a=np.arange(3)))

        def fill(d: Path) -> None:
            (d / "sub").mkdir()
            (d / "sub" / "f.txt").write_text("x")

        atomic_dir(tmp_path / "meshes", fill)
        atomic_dir(tmp_path / "meshes", fill)  # replacing an existing folder too
    assert {n: _mode(tmp_path / n) for n in ("new/a.json", "b.bin", "c.npz")} == dict.fromkeys(
        ("new/a.json", "b.bin", "c.npz"), file_mode
    )
    assert _mode(tmp_path / "new") == dir_mode and _mode(tmp_path / "meshes") == dir_mode
    assert _mode(tmp_path / "meshes" / "sub" / "f.txt") == file_mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["b.bin", "c.npz", "meshes", "new"]  # no temporaries


def test_an_error_removes_the_temporary_and_keeps_the_old_file(tmp_path) -> None:
    target = tmp_path / "x.txt"
    target.write_text("old")

    def fail(tmp: Path) -> None:
        tmp.write_text("half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, fail)
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["x.txt"]


def test_stale_temporaries_of_dead_processes_are_removed(tmp_path) -> None:
    import subprocess
    import sys

    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    )
    dead_pid = int(dead.stdout)
    stale = tmp_path / f".video.gif.{dead_pid}-0123abcd.tmp.gif"
    stale_dir = tmp_path / f".meshes.{dead_pid}-0123abcd.tmpdir"
    live = temporary_sibling(tmp_path / "video.gif")  # this process: still writing
    other = tmp_path / ".hidden.txt"
    for p in (stale, live, other):
        p.write_bytes(b"partial")
    stale_dir.mkdir()
    (stale_dir / "000.ply").write_bytes(b"x")
    assert live.name.endswith(".tmp.gif") and f".{os.getpid()}-" in live.name
    removed = remove_stale_temporaries(tmp_path)
    assert removed == sorted([stale, stale_dir])
    assert live.exists() and other.exists() and not stale.exists() and not stale_dir.exists()


@pytest.mark.parametrize(("mask", "file_mode", "dir_mode"), [(0o022, 0o644, 0o755), (0o077, 0o600, 0o700)])
def test_every_writer_of_the_issue_follows_the_umask(tmp_path, mask, file_mode, dir_mode) -> None:
    """write_events, predict (npz, table, meshes/, video, summary, completion), training run files,
    report files: each as the umask says (before: 0600 files and 0700 folders whatever the umask)."""
    from ev2hands.events.readers import write_events
    from ev2hands.predict import Tracker, track_recording
    from ev2hands.predict.outputs import write_meshes
    from ev2hands.predict.video import write_video
    from ev2hands.report import build_report
    from ev2hands.training.run import _write_json, _write_npz
    from tests.predict.conftest import FakeNet, make_stream
    from tests.report.conftest import make_sweep

    with _umask(mask):
        events = tmp_path / "events"
        stream = make_stream(duration_us=20_000, rate_per_ms=1000)
        for name in ("rec.npz", "rec.h5", "rec.txt", "rec.npy"):
            write_events(events / name, stream)
        out = tmp_path / "predict"
        tracker = Tracker(FakeNet(), {"name": "ec", "num_points": 64, "counts": "raw"}, batch_size=16)
        track_recording(events / "rec.h5", output_dir=out, tracker=tracker, table="csv", progress=False)
        rng = np.random.default_rng(0)
        faces = np.array([[0, 1, 2]])
        write_meshes(out / "meshes", np.arange(3), rng.random((3, 2, 3, 3)) + 1, np.ones((3, 2), bool),
                     "ply", faces=faces)  # fmt: skip
        write_video(out / "again.gif", [np.zeros((8, 8, 3), np.uint8)] * 2)
        run = tmp_path / "run"
        _write_json(run / "metrics.json", {"test/r_auc": 0.5})
        _write_json(run / "run_info.json", {"name": "x"})
        _write_npz(run / "test_predictions.npz", {"pred_joints": np.zeros((1, 2, 21, 3))})
        sweep = make_sweep(tmp_path / "sweep")
        report = build_report(sweep, tmp_path / "report")
    expected_files = [events / n for n in ("rec.npz", "rec.h5", "rec.txt", "rec.npy")]
    expected_files += [out / n for n in ("predictions.npz", "predictions.csv", "video.gif", "summary.json",
                                         "completion.json", "again.gif")]  # fmt: skip
    expected_files += sorted((out / "meshes").iterdir())
    expected_files += [run / n for n in ("metrics.json", "run_info.json", "test_predictions.npz")]
    expected_files += [p for p in report.out_dir.rglob("*") if p.is_file()]
    assert len(expected_files) > 20
    assert {str(p): _mode(p) for p in expected_files} == {str(p): file_mode for p in expected_files}
    for folder in (events, out, out / "meshes", run, report.out_dir):
        assert _mode(folder) == dir_mode, folder
