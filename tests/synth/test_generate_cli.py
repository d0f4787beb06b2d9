"""`python -m ev2hands.generate`: layout, manifest, resume, foreign/corrupt shards, sharded runs, CLI."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ev2hands.generate.cli import run
from ev2hands.paths import CONF_DIR
from ev2hands.synth.dataset.dataset import generate_dataset
from ev2hands.synth.dataset.manifest import DatasetStateError, file_sha256, tmp_shard_path

REPO = Path(__file__).resolve().parents[2]
# A very small dataset: 4 one-sequence shards (2 train, 1 val, 1 test), 20 ms each.
MICRO = [
    "size=tiny",
    "size.sequences_per_shard=1",
    "size.splits.train.num_sequences=2",
    "size.splits.train.duration_s=0.02",
    "size.splits.val.num_sequences=1",
    "size.splits.val.duration_s=0.02",
    "size.splits.test.num_sequences=1",
    "size.splits.test.duration_s=0.02",
    "scene.distractors_max=0",
    "progress=false",
]


def _cfg(out: Path, *overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("generate", overrides=[*MICRO, f"output_dir={out}", *overrides])
    container = OmegaConf.to_container(cfg, resolve=True)
    assert isinstance(container, dict)
    return container


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("micro")
    summary = generate_dataset(_cfg(out))
    return out, summary


def _events(path: Path) -> dict[str, np.ndarray]:
    with h5py.File(path) as f:
        return {k: f[f"events/{k}"][:] for k in ("x", "y", "t", "p", "label")}


def test_manifest_and_shard_layout_as_documented(dataset) -> None:
    out, summary = dataset
    assert summary["generated"] == ["train-00000.h5", "train-00001.h5", "val-00000.h5", "test-00000.h5"]
    man = json.loads((out / "manifest.json").read_text())
    assert man["format"] == "ev2hands-synthetic" and man["format_version"] == 1 and man["size"] == "tiny"
    assert man["seed"] == 0 and len(man["actions"]) == 8
    assert man["camera"]["width"] == 346 and man["camera"]["height"] == 260
    f = 130 / np.tan(np.radians(15.0))
    np.testing.assert_allclose(man["camera"]["K"], [[f, 0, 173], [0, f, 130], [0, 0, 1]], atol=1e-9)
    assert man["hand_model"]["num_pca_comps"] == 6 and man["hand_model"]["flat_hand_mean"] is False
    assert man["splits"] == {
        "train": ["train-00000.h5", "train-00001.h5"],
        "val": ["val-00000.h5"],
        "test": ["test-00000.h5"],
    }
    assert set(man["versions"]) >= {"numpy", "numba", "torch", "h5py", "ev2hands"}
    assert man["config"]["seed"] == 0 and "output_dir" not in man["config"]
    total = 0
    subjects = {}
    for entry in man["shards"]:
        path = out / entry["file"]
        assert entry["sha256"] == file_sha256(path)
        with h5py.File(path) as f:
            n = f["events/t"].shape[0]
            assert n == entry["num_events"] > 0
            assert f["events/x"].dtype == np.uint16 and f["events/y"].dtype == np.uint16
            assert f["events/t"].dtype == np.int64 and f["events/p"].dtype == np.int8
            assert f["events/label"].dtype == np.uint8
            assert set(np.unique(f["events/p"][:])) <= {-1, 1}
            assert set(np.unique(f["events/label"][:])) <= {0, 1, 2, 3}  # 3: sensor noise
            assert np.all(np.diff(f["events/t"][:]) >= 0)
            assert f["events/x"][:].max() < 346 and f["events/y"][:].max() < 260
            gt_t = f["gt/t"][:]
            assert gt_t.dtype == np.int64 and np.all(np.diff(gt_t) == 1000)  # 1 kHz
            T = gt_t.size
            assert T == entry["num_gt"] == 21
            assert f["gt/joints"].shape == (T, 2, 21, 3) and f["gt/present"].shape == (T, 2)
            assert f["gt/global_orient"].shape == (T, 2, 3) and f["gt/hand_pose"].shape == (T, 2, 6)
            assert f["gt/betas"].shape == (T, 2, 10) and f["gt/transl"].shape == (T, 2, 3)
            assert f["gt/action"].dtype == np.int16 and f["gt/sequence"].dtype == np.int32
            assert f["sequences/event_offset"][:].tolist() == [0, n]
            assert f["sequences/gt_offset"][:].tolist() == [0, T]
            assert f["camera/K"].shape == (3, 3) and f["camera/K"].attrs["width"] == 346
            assert (
                f.attrs["split"] == entry["split"] and f.attrs["seed"] == 0 and f.attrs["format_version"] == 1
            )
            assert "size:" in f.attrs["config"]
            subjects.setdefault(entry["split"], set()).update(f["sequences/subject"][:].tolist())
        total += n
    assert man["totals"]["num_events"] == total
    assert not (subjects["train"] & subjects["val"]) and not (subjects["train"] & subjects["test"])
    assert not (subjects["val"] & subjects["test"])


def test_rerun_skips_finished_shards_and_redoes_killed_one(dataset) -> None:
    out, _ = dataset
    before = {p.name: (p.stat().st_mtime_ns, _events(p)) for p in out.glob("*.h5")}
    summary = generate_dataset(_cfg(out))
    assert summary["generated"] == [] and len(summary["skipped"]) == 4
    assert {p.name: p.stat().st_mtime_ns for p in out.glob("*.h5")} == {k: v[0] for k, v in before.items()}
    # simulate a job killed while writing val-00000: its final file never appeared, a tmp file is left behind
    victim = out / "val-00000.h5"
    victim.unlink()
    (out / ".val-00000.h5.json").unlink()
    tmp_shard_path(victim).write_bytes(b"half a shard")
    summary = generate_dataset(_cfg(out))
    assert summary["generated"] == ["val-00000.h5"]
    assert not tmp_shard_path(victim).exists()
    regenerated = _events(victim)
    for key, arr in before["val-00000.h5"][1].items():
        assert regenerated[key].tobytes() == arr.tobytes(), key  # deterministic: byte-identical events


def test_foreign_and_corrupt_shards_are_errors(dataset, tmp_path) -> None:
    out, _ = dataset
    foreign = out / "mine.h5"
    foreign.write_bytes(b"x")
    try:
        with pytest.raises(DatasetStateError, match="not in this dataset plan"):
            generate_dataset(_cfg(out))
    finally:
        foreign.unlink()
    # a planned shard without a record (e.g. copied in by hand) is foreign too
    other = tmp_path / "o"
    other.mkdir()
    (other / "train-00000.h5").write_bytes(b"x")
    with pytest.raises(DatasetStateError, match="no shard record"):
        generate_dataset(_cfg(other, "stage=shards", "shard=0"))
    # overwrite=true deletes it and regenerates
    summary = generate_dataset(_cfg(other, "stage=shards", "shard=0", "overwrite=true"))
    assert summary["generated"] == ["train-00000.h5"]
    # a corrupted shard fails its checksum
    size = (other / "train-00000.h5").stat().st_size
    with open(other / "train-00000.h5", "r+b") as fh:
        fh.seek(size // 2)
        chunk = fh.read(8)
        fh.seek(size // 2)
        fh.write(bytes(b ^ 0xFF for b in chunk))
    with pytest.raises(DatasetStateError, match="sha256"):
        generate_dataset(_cfg(other, "stage=shards", "shard=0"))
    # a different seed cannot resume into a dataset of another seed
    with pytest.raises(DatasetStateError, match="different config"):
        generate_dataset(_cfg(out, "seed=1"))


def test_sharded_runs_then_manifest_stage(dataset, tmp_path) -> None:
    ref, _ = dataset
    out = tmp_path / "sharded"
    s = generate_dataset(_cfg(out, "shard=2"))
    assert s["generated"] == ["val-00000.h5"] and not (out / "manifest.json").exists()
    with pytest.raises(DatasetStateError, match="not finished"):
        generate_dataset(_cfg(out, "stage=manifest"))
    for index in (0, 1, 3):
        generate_dataset(_cfg(out, f"shard={index}"))
    summary = generate_dataset(_cfg(out, "stage=manifest"))
    assert (out / "manifest.json").exists() and summary["dataset_events"] > 0
    ref_man = json.loads((ref / "manifest.json").read_text())
    man = json.loads((out / "manifest.json").read_text())
    assert [e["num_events"] for e in man["shards"]] == [e["num_events"] for e in ref_man["shards"]]
    for name in ("train-00001.h5", "test-00000.h5"):
        assert _events(out / name)["t"].tobytes() == _events(ref / name)["t"].tobytes()
    with pytest.raises(ValueError, match=r"shard must be in 0\.\.3"):
        generate_dataset(_cfg(out, "shard=4"))


def test_tiny_plan_has_every_action_all_splits_and_disjoint_subjects() -> None:
    from ev2hands.synth.dataset.dataset import plan_dataset
    from ev2hands.synth.motion.actions import ACTIONS
    from ev2hands.synth.motion.subjects import split_of_subject

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("generate", overrides=["size=tiny", "output_dir=/nonexistent"]))
    assert isinstance(cfg, dict)
    plan = plan_dataset(cfg)
    seqs = [q for shard in plan for q in shard.sequences]
    by_split = {split: [q for q in seqs if q.split == split] for split in ("train", "val", "test")}
    assert all(by_split.values())
    assert {q.action for q in by_split["train"]} == set(ACTIONS)  # every action in train alone
    subjects = {split: {q.subject_id for q in qs} for split, qs in by_split.items()}
    assert not (subjects["train"] & subjects["val"]) and not (subjects["train"] & subjects["test"])
    assert not (subjects["val"] & subjects["test"])
    assert all(split_of_subject(i) == split for split, ids in subjects.items() for i in ids)
    assert len({q.seed_key for q in seqs}) == len(seqs)  # no two sequences share a seed
    assert all(s.name.startswith(f"{s.split}-") for s in plan)
    summary = generate_dataset({**cfg, "stage": "plan"})
    assert [s["file"] for s in summary["shards"]] == [s.name for s in plan]


def test_unknown_action_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(ValueError, match=r"unknown action.*'jazz_hands'.*palm_wave"):
        generate_dataset(_cfg(tmp_path, "motion.actions=[palm_wave,jazz_hands]"))


def _gt_joints(models, motion, t_us: np.ndarray) -> np.ndarray:
    from ev2hands.synth.motion.motion import hand_meshes

    hm = motion.sample(t_us)
    return hand_meshes(models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl, hm.present, 0.0)[1]


def _sequence_gt(path: Path, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Local GT times, joints, present and the stored duration of sequence ``index`` of a shard."""
    with h5py.File(path) as f:
        lo, hi = f["sequences/gt_offset"][index : index + 2]
        start = int(f["sequences/t_start_us"][index])
        return (
            f["gt/t"][lo:hi] - start,
            f["gt/joints"][lo:hi],
            f["gt/present"][lo:hi],
            int(f["sequences/duration_us"][index]),
        )


def test_interhand_source_with_official_time_scale_end_to_end(tmp_path) -> None:
    """motion=interhand + time_scale=0.03: each sequence is the first duration/0.03 s of a capture, and the
    stored GT is exactly that capture motion (loader → camera frame → slerp/spline) at the stamped times."""
    from ev2hands.synth.dataset.pipeline import load_hand_models
    from ev2hands.synth.motion.interhand import interhand_sequences

    fixtures = REPO / "tests" / "synth" / "fixtures"
    cfg = _cfg(
        tmp_path,
        "motion=interhand",
        f"interhand_dir={fixtures}",
        "time_scale=0.03",
        "size.sequences_per_shard=2",
        "size.splits.train.num_sequences=0",
        "size.splits.val.num_sequences=0",
        "size.splits.test.num_sequences=2",
        "size.splits.test.duration_s=0.005",
    )
    summary = generate_dataset(cfg)
    assert summary["generated"] == ["test-00000.h5"] and summary["num_events"] > 0
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert man["actions"] == ["interhand"] and man["totals"]["duration_s"] == pytest.approx(0.01)
    models = load_hand_models(6, False)
    captures = interhand_sequences(
        fixtures / "InterHand2.6M_test_MANO_NeuralAnnot.json",
        fixtures / "InterHand2.6M_test_camera.json",
        0,
        "400002",
        models=models,
        data_json=fixtures / "InterHand2.6M_test_data.json",
    )
    for index in (0, 1):
        t_us, joints, present, duration = _sequence_gt(tmp_path / "test-00000.h5", index)
        assert duration == 5000 and t_us.tolist() == list(range(0, 5001, 1000))
        expected = _gt_joints(models, captures[index].with_time_scale(0.03), t_us)
        np.testing.assert_allclose(joints, expected, atol=1e-5)
        assert present.all()
        # 1 ms stamped = 33.3 ms of capture: the stored GT is not the real-time motion.
        real = _gt_joints(models, captures[index], t_us)
        assert np.abs(joints[-1] - real[-1]).max() > 1e-3
    with h5py.File(tmp_path / "test-00000.h5") as f:
        counts = np.bincount(f["events/label"][:], minlength=3)
    assert counts[1] > 0 and counts[2] > 0
    with pytest.raises(ValueError, match="missing"):
        generate_dataset(_cfg(tmp_path / "x", "motion=interhand", f"interhand_dir={tmp_path}"))


def test_procedural_time_scale_keeps_the_stamped_duration(tmp_path) -> None:
    """time_scale=0.03 with a procedural action: duration_s stays the recorded length, the motion inside it
    is duration_s / 0.03 seconds long (the official 33x compression)."""
    from ev2hands.synth.dataset.dataset import plan_dataset
    from ev2hands.synth.dataset.pipeline import load_hand_models
    from ev2hands.synth.motion.actions import make_action
    from ev2hands.synth.motion.subjects import make_subject

    cfg = _cfg(
        tmp_path,
        "time_scale=0.03",
        "stage=shards",
        "shard=0",
        "size.splits.train.duration_s=0.003",
        "motion.actions=[wrist_rotation]",
        "variety.enabled=false",  # the plain action, rebuilt below
    )
    generate_dataset(cfg)
    spec = plan_dataset(cfg)[0].sequences[0]
    t_us, joints, _, duration = _sequence_gt(tmp_path / "train-00000.h5", 0)
    assert duration == 3000 and t_us[-1] == 3000
    models = load_hand_models(6, False)
    motion = make_action(
        "wrist_rotation",
        0.003 / 0.03,
        make_subject(spec.subject_id),
        spec.motion_seed,
        models=models,
        time_scale=0.03,
    )
    np.testing.assert_allclose(joints, _gt_joints(models, motion, t_us), atol=1e-5)


def test_preview_writes_the_panels(dataset, tmp_path) -> None:
    from PIL import Image
    from scipy.ndimage import binary_dilation

    from ev2hands.generate.preview import main
    from ev2hands.synth.dataset.preview import LABEL_COLOURS

    out, _ = dataset
    png = main([str(out / "train-00000.h5"), "--out", str(tmp_path / "p.png"), "--time", "0.015"])
    with Image.open(png) as im:
        assert im.size == (4 * 346, 260)
        arr = np.asarray(im)
    by_label, label_map = arr[:, 2 * 346 : 3 * 346], arr[:, 3 * 346 :]
    # The re-rendered label map lines up with the events of the window ending at that time: events
    # labelled left/right lie on (within 3 px of) that hand's rendered mask, not on the other hand's.
    for side, other in ((1, 2), (2, 1)):
        events = (by_label == LABEL_COLOURS[side]).all(-1)
        mask = binary_dilation((label_map == LABEL_COLOURS[side]).all(-1), iterations=3)
        other_mask = binary_dilation((label_map == LABEL_COLOURS[other]).all(-1), iterations=3)
        assert events.sum() > 100 and mask.sum() > 500
        assert (events & mask).sum() / events.sum() > 0.95
        assert (events & other_mask).sum() / events.sum() < 0.2
    gif = main([str(out / "test-00000.h5"), "--out", str(tmp_path / "p.gif"), "--frames", "3"])
    with Image.open(gif) as im:
        assert im.n_frames == 3
    with pytest.raises(ValueError, match=r"--time must lie in \[0, 0\.02\] s"):
        main([str(out / "train-00000.h5"), "--out", str(tmp_path / "q.png"), "--time", "0.5"])
    with pytest.raises(ValueError, match=r"--sequence must be in 0\.\.0"):
        main([str(out / "train-00000.h5"), "--out", str(tmp_path / "q.png"), "--sequence", "3"])


def test_cli_subprocess_end_to_end(tmp_path) -> None:
    out = tmp_path / "cli"
    args = [a for a in MICRO if not a.startswith("size.splits.train.num")] + [
        "size.splits.train.num_sequences=1"
    ]
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.generate", *args, f"output_dir={out}", "seed=3"],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "events" in proc.stdout and "simulated" in proc.stdout and "manifest" in proc.stdout
    man = json.loads((out / "manifest.json").read_text())
    assert man["seed"] == 3 and man["totals"]["num_shards"] == 3
    assert not list(tmp_path.glob("outputs"))  # Hydra's run dir lives under output_dir/.hydra
    assert list((out / ".hydra").glob("run-*/.hydra/config.yaml"))


def test_cli_help_is_fast() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.generate", "--help"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0 and "size: demo, paper, pretrain, quick, tiny" in proc.stdout
    assert "torch" not in proc.stderr


def test_run_prints_summary(tmp_path, capsys) -> None:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("generate", overrides=[*MICRO, f"output_dir={tmp_path}", "stage=plan"])
    summary = run(cfg)
    assert summary["num_shards"] == 4 and "train-00000.h5" in capsys.readouterr().out


@pytest.mark.slow
def test_tiny_end_to_end_every_action_and_both_hands(tmp_path) -> None:
    out = tmp_path / "tiny"
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.generate", "size=tiny", f"output_dir={out}", "seed=0"],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    man = json.loads((out / "manifest.json").read_text())
    seen, with_events, there_total = set(), np.zeros(2, int), np.zeros(2, int)
    for entry in man["shards"]:
        with h5py.File(out / entry["file"]) as f:
            eo, go = f["sequences/event_offset"][:], f["sequences/gt_offset"][:]
            labels, present = f["events/label"][:], f["gt/present"][:]
            for s, action in enumerate(f["sequences/action"][:]):
                counts = np.bincount(labels[eo[s] : eo[s + 1]], minlength=3)
                # the scene variety may leave a hand out of a sequence (it then makes no event) or pause it
                # for the whole of a short clip (there, but still: no event either)
                there = present[go[s] : go[s + 1]].any(0)
                for hand in (0, 1):
                    if not there[hand]:
                        assert counts[1 + hand] == 0, (entry["file"], s, counts, there)
                    with_events[hand] += int(there[hand] and counts[1 + hand] > 0)
                there_total += there
                seen.add(man["actions"][action])
    assert seen == set(man["actions"]) and len(seen) == 8
    assert np.all(with_events >= 0.5 * there_total) and np.all(with_events > 0), (with_events, there_total)
    assert all(man["splits"][k] for k in ("train", "val", "test"))


def test_slurm_launcher_config_uses_submitit_fields() -> None:
    """conf/hydra/launcher/generate_slurm.yaml extends the submitit SLURM launcher with known fields only."""
    cfg = OmegaConf.load(CONF_DIR / "hydra" / "launcher" / "generate_slurm.yaml")
    assert list(cfg.pop("defaults")) == ["submitit_slurm"]
    submitit_fields = {  # hydra-submitit-launcher 1.2 SlurmQueueConf
        "submitit_folder", "timeout_min", "cpus_per_task", "gpus_per_node", "tasks_per_node", "mem_gb",
        "nodes", "name", "partition", "qos", "comment", "constraint", "exclude", "gres", "cpus_per_gpu",
        "gpus_per_task", "mem_per_gpu", "mem_per_cpu", "account", "signal_delay_s", "max_num_timeout",
        "additional_parameters", "array_parallelism", "setup",
    }  # fmt: skip
    assert set(cfg) <= submitit_fields and cfg.cpus_per_task == 1


@pytest.mark.slow
def test_joblib_multirun_shards_then_manifest(tmp_path) -> None:
    """The documented parallel recipe: Hydra multirun over shard=... with the joblib launcher, then merge."""
    out = tmp_path / "multi"
    common = [*MICRO, f"output_dir={out}"]
    proc = subprocess.run(
        [sys.executable, "-m", "ev2hands.generate", "-m", *common, "shard=0,1,2,3", "hydra/launcher=joblib",
         "hydra.launcher.n_jobs=2"],
        capture_output=True, text=True, timeout=900, cwd=tmp_path,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert sorted(p.name for p in out.glob("*.h5")) == sorted(
        ["train-00000.h5", "train-00001.h5", "val-00000.h5", "test-00000.h5"]
    )
    assert not (out / "manifest.json").exists()  # shard jobs never write the manifest
    summary = generate_dataset(_cfg(out, "stage=manifest"))
    assert summary["dataset_events"] > 0 and (out / "manifest.json").exists()
