"""A kill while a shard record is written leaves ``..<shard>.json.<pid>-<rand>.part`` (the record's own name
starts with a dot): the next run removes it (issue 18 §5; docs/reliability.md #30)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from ev2hands.synth.dataset import manifest
from ev2hands.synth.dataset.dataset import generate_dataset
from ev2hands.synth.dataset.manifest import shard_record_path, stale_files

from .test_concurrency import SHARDS, _cfg


def _killed_record_write(final: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """Write the shard record of ``final`` and stop the process at fsync (as a kill would: no cleanup)."""

    def killed(fd: int) -> None:
        raise SystemExit("killed")  # not an OSError: atomic_write_text's cleanup does not run, like SIGKILL

    with monkeypatch.context() as m:
        m.setattr(manifest.os, "fsync", killed)
        with pytest.raises(SystemExit):
            manifest.write_shard_record(final, {"x": 1})
    left = sorted(p for p in final.parent.iterdir() if p.name.endswith(".part"))
    assert len(left) == 1
    return left[0]


def test_the_real_leftover_name_of_a_killed_record_write_is_stale(tmp_path, monkeypatch) -> None:
    final = tmp_path / "train-00000.h5"
    left = _killed_record_write(final, monkeypatch)
    assert left.name.startswith("..train-00000.h5.json.") and f".{os.getpid()}-" in left.name
    assert left.name.startswith("." + shard_record_path(final).name + ".")
    assert left in stale_files(final)  # before: the pattern expected one leading dot and missed it
    assert stale_files(tmp_path / "val-00000.h5") == []  # another shard's temporaries are not its own


def test_a_rerun_removes_the_killed_runs_record_temporary(tmp_path, monkeypatch) -> None:
    out = tmp_path / "data"
    generate_dataset(_cfg(out))
    shas = json.loads((out / "manifest.json").read_text())
    left = _killed_record_write(out / SHARDS[0], monkeypatch)
    summary = generate_dataset(_cfg(out))
    assert sorted(summary["skipped"]) == sorted(SHARDS) and not left.exists()
    assert json.loads((out / "manifest.json").read_text()) == shas
