"""Shard writer layout, atomic finish, records and the manifest merge (no simulation needed)."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from ev2hands.synth.dataset.manifest import (
    DatasetStateError,
    exclusive_lock,
    file_sha256,
    read_shard_record,
    shard_record_path,
    tmp_shard_path,
    write_manifest,
)
from ev2hands.synth.dataset.writer import ShardWriter
from ev2hands.synth.sensor.esim import LABELED_EVENT_DTYPE

P = 6


def _events(n: int, t0: int, rng: np.random.Generator) -> np.ndarray:
    ev = np.zeros(n, dtype=LABELED_EVENT_DTYPE)
    ev["x"] = rng.integers(0, 346, n)
    ev["y"] = rng.integers(0, 260, n)
    ev["t"] = np.sort(rng.integers(t0, t0 + 5000, n))
    ev["p"] = rng.choice([-1, 1], n)
    ev["label"] = rng.integers(0, 3, n)
    return ev


def _gt(t: np.ndarray) -> dict[str, np.ndarray]:
    n = t.size
    return {
        "joints": np.random.default_rng(0).normal(size=(n, 2, 21, 3)),
        "present": np.ones((n, 2), bool),
        "global_orient": np.zeros((n, 2, 3)),
        "hand_pose": np.zeros((n, 2, P)),
        "betas": np.zeros((n, 2, 10)),
        "transl": np.zeros((n, 2, 3)),
    }


def _write(path, rng, seqs=2):
    w = ShardWriter(
        path,
        split="train",
        seed=3,
        config_yaml="a: 1\n",
        K=np.eye(3),
        width=346,
        height=260,
        num_pca_comps=P,
        gap_us=1000,
    )
    for s in range(seqs):
        w.begin_sequence(action=s, subject=10 + s, duration_us=10_000, seed=99)
        for k in range(2):
            w.add_events(_events(50, 5000 * k, rng))
        w.add_gt(np.arange(0, 10_001, 1000), _gt(np.arange(0, 10_001, 1000)))
        w.end_sequence()
    return w


def test_layout_and_record(tmp_path) -> None:
    rng = np.random.default_rng(0)
    final = tmp_path / "train-00000.h5"
    w = _write(final, rng)
    assert w.tmp_path.exists() and w.tmp_path.name.startswith(".train-00000.h5.") and not final.exists()
    rec = w.finish()
    assert final.exists() and not w.tmp_path.exists()
    assert read_shard_record(final) == json.loads(shard_record_path(final).read_text())
    assert rec["sha256"] == file_sha256(final)
    assert rec["num_events"] == 200 and rec["num_gt"] == 22 and rec["num_sequences"] == 2
    with h5py.File(final) as f:
        assert {k: f[f"events/{k}"].dtype for k in "xytp"} == {
            "x": np.uint16,
            "y": np.uint16,
            "t": np.int64,
            "p": np.int8,
        }
        assert f["events/label"].dtype == np.uint8
        for name in ("x", "y", "t", "p", "label"):
            ds = f[f"events/{name}"]
            assert ds.ndim == 1 and ds.chunks is not None and ds.compression == "gzip"
        t = f["events/t"][:]
        assert np.all(np.diff(t) >= 0)
        gt_t = f["gt/t"][:]
        assert gt_t.dtype == np.int64 and np.all(np.diff(gt_t) > 0)
        assert f["gt/joints"].shape == (22, 2, 21, 3) and f["gt/joints"].dtype == np.float32
        assert f["gt/present"].dtype == np.bool_ and f["gt/hand_pose"].shape == (22, 2, P)
        assert f["gt/action"].dtype == np.int16 and f["gt/sequence"].dtype == np.int32
        assert f["gt/sequence"][:].tolist() == [0] * 11 + [1] * 11
        eo = f["sequences/event_offset"][:]
        go = f["sequences/gt_offset"][:]
        assert eo.tolist() == [0, 100, 200] and go.tolist() == [0, 11, 22]
        assert f["sequences/action"][:].tolist() == [0, 1] and f["sequences/subject"][:].tolist() == [10, 11]
        # the second sequence starts after the first ends plus the gap
        assert t[eo[1]] >= 10_000 + 1000 and gt_t[go[1]] == 11_000
        assert f["camera/K"].shape == (3, 3) and f["camera/K"].attrs["width"] == 346
        assert f["camera/K"].attrs["height"] == 260
        assert f.attrs["split"] == "train" and f.attrs["seed"] == 3 and f.attrs["format_version"] == 1
        assert f.attrs["config"] == "a: 1\n"


def test_abort_removes_tmp(tmp_path) -> None:
    final = tmp_path / "val-00000.h5"
    with pytest.raises(RuntimeError, match="boom"), _write(final, np.random.default_rng(1)):
        raise RuntimeError("boom")
    assert not tmp_shard_path(final).exists() and not final.exists()


def test_out_of_order_and_bad_shapes_rejected(tmp_path) -> None:
    w = ShardWriter(
        tmp_path / "a.h5",
        split="test",
        seed=0,
        config_yaml="",
        K=np.eye(3),
        width=4,
        height=4,
        num_pca_comps=P,
    )
    w.begin_sequence(action=0, subject=0, duration_us=100, seed=0)
    ev = _events(10, 0, np.random.default_rng(0))
    with pytest.raises(ValueError, match="non-decreasing"):
        w.add_events(ev[::-1])
    bad = _gt(np.arange(3))
    bad["joints"] = np.zeros((3, 2, 20, 3))
    with pytest.raises(ValueError, match="joints"):
        w.add_gt(np.arange(3), bad)
    w.abort()


def test_manifest_keys_and_lock(tmp_path) -> None:
    rng = np.random.default_rng(0)
    rec = _write(tmp_path / "train-00000.h5", rng).finish()
    man = write_manifest(
        tmp_path,
        [rec],
        seed=3,
        size="tiny",
        actions=["palm_wave"],
        camera={"width": 346, "height": 260, "K": np.eye(3).tolist()},
        hand_model={"name": "standin-v1", "num_pca_comps": P, "flat_hand_mean": False},
        config={"seed": 3},
    )
    on_disk = json.loads((tmp_path / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(man))
    for key in (
        "format",
        "format_version",
        "ev2hands_version",
        "seed",
        "size",
        "actions",
        "camera",
        "hand_model",
        "splits",
        "shards",
        "totals",
        "versions",
    ):
        assert key in on_disk
    assert on_disk["format"] == "ev2hands-synthetic" and on_disk["splits"]["train"] == ["train-00000.h5"]
    assert on_disk["shards"][0]["sha256"] == file_sha256(tmp_path / "train-00000.h5")
    assert set(on_disk["versions"]) >= {"numpy", "numba", "torch", "h5py", "ev2hands"}
    assert on_disk["totals"]["num_events"] == 200
    with (
        exclusive_lock(tmp_path / ".manifest.json.lock"),
        pytest.raises(DatasetStateError, match="another process"),
    ):
        write_manifest(tmp_path, [rec], seed=3, size="tiny", actions=[], camera={}, hand_model={}, config={})
