"""Tiny synthetic shards (exact layout of docs/architecture.md) and Ev2Hands-R pickles for the data tests."""

from __future__ import annotations

import json
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
import pytest

WIDTH, HEIGHT = 346, 260
FOCAL = 130.0 / np.tan(np.deg2rad(15.0))
K_SYNTH = np.array([[FOCAL, 0.0, 173.0], [0.0, FOCAL, 130.0], [0.0, 0.0, 1.0]])
NUM_PCA = 6
ACTIONS = ["palm_wave", "clap", "fist"]


@dataclass
class ShardSpec:
    """What one tiny shard holds: sequences of ``duration_us`` with ``rate_per_ms`` events per ms."""

    num_sequences: int = 2
    duration_us: int = 12_000
    rate_per_ms: int = 300
    gap_us: int = 50_000
    left_missing_sequences: tuple[int, ...] = (1,)
    silent_span_us: tuple[int, int] | None = None  # (from, to) µs within each sequence without events
    region: int | None = None  # events only in the top-left region x region pixels (pixels repeat)
    seed: int = 0
    extras: dict = field(default_factory=dict)


def pixel_label(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Deterministic label per pixel: 1 or 2 in vertical stripes 8 px wide (callers mix some pixels)."""
    return np.where((x // 8) % 2 == 0, 1, 2).astype(np.uint8)


def write_shard(path: Path, split: str, spec: ShardSpec) -> dict:
    """Write one shard with the architecture.md layout; returns its manifest entry."""
    rng = np.random.default_rng(spec.seed)
    xs, ys, ts, ps, labels = [], [], [], [], []
    gt: dict[str, list[np.ndarray]] = {k: [] for k in
                                       ("t", "joints", "present", "global_orient", "hand_pose", "betas",
                                        "transl", "action", "sequence")}  # fmt: skip
    event_offset, gt_offset, seq_actions, t_starts = [0], [0], [], []
    t0 = 1_000_000
    for s in range(spec.num_sequences):
        t_starts.append(t0)
        n = spec.rate_per_ms * spec.duration_us // 1000
        t = np.sort(rng.integers(t0, t0 + spec.duration_us, n))
        if spec.silent_span_us is not None:
            a, b = spec.silent_span_us
            t = t[(t < t0 + a) | (t >= t0 + b)]
            n = len(t)
        x = rng.integers(0, spec.region or WIDTH, n)
        y = rng.integers(0, spec.region or HEIGHT, n)
        label = pixel_label(x, y)
        mixed = x % 7 == 0
        label[mixed] = rng.integers(0, 3, int(mixed.sum()))
        xs.append(x), ys.append(y), ts.append(t), ps.append(rng.choice([-1, 1], n)), labels.append(label)
        gt_t = np.arange(t0, t0 + spec.duration_us + 1, 1000, dtype=np.int64)
        T = len(gt_t)
        joints = rng.uniform(-0.1, 0.1, (T, 2, 21, 3))
        joints[..., 2] += 0.5
        present = np.ones((T, 2), bool)
        if s in spec.left_missing_sequences:
            present[:, 0] = False
            joints[:, 0] = 7.0  # garbage that the dataset must not pass on
        gt["t"].append(gt_t)
        gt["joints"].append(joints.astype(np.float32))
        gt["present"].append(present)
        gt["global_orient"].append(rng.normal(size=(T, 2, 3)).astype(np.float32))
        gt["hand_pose"].append(rng.normal(size=(T, 2, NUM_PCA)).astype(np.float32))
        gt["betas"].append(rng.normal(size=(T, 2, 10)).astype(np.float32))
        gt["transl"].append(rng.normal(size=(T, 2, 3)).astype(np.float32))
        action = s % len(ACTIONS)
        gt["action"].append(np.full(T, action, np.int16))
        gt["sequence"].append(np.full(T, 100 + s, np.int32))
        seq_actions.append(action)
        event_offset.append(event_offset[-1] + n)
        gt_offset.append(gt_offset[-1] + T)
        t0 += spec.duration_us + spec.gap_us
    tmp = path.with_suffix(".tmp")
    with h5py.File(tmp, "w") as f:
        ev = f.create_group("events")
        for name, parts, dtype in (("x", xs, np.uint16), ("y", ys, np.uint16), ("t", ts, np.int64),
                                   ("p", ps, np.int8), ("label", labels, np.uint8)):  # fmt: skip
            data = np.concatenate(parts).astype(dtype)
            if name in spec.extras.get("truncate_events", ()):
                data = data[:-5]
            ev.create_dataset(name, data=data, chunks=True, compression="gzip")
        g = f.create_group("gt")
        for name, parts in gt.items():
            g.create_dataset(name, data=np.concatenate(parts), chunks=True, compression="gzip")
        seqs = f.create_group("sequences")
        seqs["event_offset"] = np.asarray(event_offset, np.int64)
        seqs["gt_offset"] = np.asarray(gt_offset, np.int64)
        seqs["action"] = np.asarray(seq_actions, np.int16)
        seqs["subject"] = np.arange(spec.num_sequences, dtype=np.int32)
        seqs["t_start_us"] = np.asarray(t_starts, np.int64)
        seqs["duration_us"] = np.full(spec.num_sequences, spec.duration_us, np.int64)
        cam = f.create_group("camera")
        cam["K"] = K_SYNTH
        cam["K"].attrs["width"] = WIDTH
        cam["K"].attrs["height"] = HEIGHT
        f.attrs.update(split=split, seed=spec.seed, config="size: test", format_version=1)
    tmp.rename(path)
    entry = {"file": path.name, "split": split, "num_events": int(event_offset[-1]),
             "num_gt": int(gt_offset[-1]), "num_sequences": spec.num_sequences}  # fmt: skip
    if spec.extras.get("summary", True):  # what the generator records (docs/data.md, "Verification")
        from ev2hands.synth.dataset.integrity import content_summary
        from ev2hands.synth.dataset.manifest import file_sha256

        with h5py.File(path, "r") as f:
            entry["summary"] = content_summary(f)
        entry["size_bytes"] = path.stat().st_size
        entry["sha256"] = file_sha256(path)
    return entry


def write_dataset(root: Path, shards: dict[str, list[ShardSpec]]) -> Path:
    """A dataset folder with ``manifest.json`` and the given shards per split."""
    root.mkdir(parents=True, exist_ok=True)
    splits, entries = {}, []
    for split, specs in shards.items():
        splits[split] = []
        for k, spec in enumerate(specs):
            name = f"{split}-{k:05d}.h5"
            entries.append(write_shard(root / name, split, spec))
            splits[split].append(name)
    manifest = {
        "format": "ev2hands-synthetic", "format_version": 1, "ev2hands_version": "test", "seed": 0,
        "size": "test", "actions": ACTIONS,
        "camera": {"width": WIDTH, "height": HEIGHT, "K": K_SYNTH.tolist()},
        "hand_model": {"name": "standin-v1", "num_pca_comps": NUM_PCA, "flat_hand_mean": False},
        "splits": splits, "shards": entries, "totals": {}, "versions": {},
    }  # fmt: skip
    (root / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return root


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """train (2 shards), val and test (1 shard each); sequence 1 of every shard lacks the left hand."""
    root = tmp_path_factory.mktemp("synthetic")
    return write_dataset(root, {
        "train": [ShardSpec(seed=1), ShardSpec(seed=2, num_sequences=1, left_missing_sequences=())],
        "val": [ShardSpec(seed=3)],
        "test": [ShardSpec(seed=4)],
    })  # fmt: skip


# ---------------------------------------------------------------------------------------------- Ev2Hands-R


K_REAL = np.array([[520.0, 0.0, 170.0], [0.0, 515.0, 128.0], [0.0, 0.0, 1.0]])


def make_real_pickle(path: Path, seed: int = 0, num_frames: int = 40, frame_us: int = 33_333,
                     rate_per_ms: int = 600, left_missing_frames: slice = slice(5, 9),
                     drop_keys: tuple[str, ...] = ()) -> dict:  # fmt: skip
    """An Ev2Hands-R style pickle: ``events (N, 5)`` = x, y, t µs, p (1 = ON, 0 = OFF), frame_index;
    ``joints (F, 2, 21, 3)`` mm; ``camera`` with ``camera_matrix`` and ``dist``. Returns the written dict."""
    rng = np.random.default_rng(seed)
    t0 = 5_000_000
    duration = num_frames * frame_us
    n = rate_per_ms * duration // 1000
    t = np.sort(rng.integers(t0, t0 + duration, n))
    frame_index = (t - t0) // frame_us
    events = np.stack([rng.integers(0, WIDTH, n), rng.integers(0, HEIGHT, n), t, rng.integers(0, 2, n),
                       frame_index], axis=1).astype(np.float64)  # fmt: skip
    joints = rng.uniform(-80.0, 80.0, (num_frames, 2, 21, 3))
    joints[..., 2] += 450.0
    joints[left_missing_frames, 0] = 0.0
    data = {"events": events, "joints": joints,
            "camera": {"camera_matrix": K_REAL.copy(), "dist": np.zeros(5)}}  # fmt: skip
    for key in drop_keys:
        data.pop(key)
    with open(path, "wb") as f:
        pickle.dump(data, f)
    return data


@pytest.fixture(scope="session")
def real_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Ev2Hands-R folder: subject_1, subject_3, hands_2, hands_4 pickles."""
    root = tmp_path_factory.mktemp("real")
    for k, name in enumerate(("subject_1_event.pickle", "subject_3_event.pickle", "hands_2_event.pickle",
                              "hands_4_event.pickle")):  # fmt: skip
        make_real_pickle(root / name, seed=10 + k, num_frames=12)
    return root
