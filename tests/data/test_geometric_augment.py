"""Label-consistent geometric augmentation of synthetic items: events and GT move together.

The fixture rewrites the tiny shards of ``conftest.py`` so that their GT is a real stand-in MANO hand and
their hand events lie on that hand's projected mesh (label 1 left, 2 right), over uniform background
events (label 0).
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate

from ev2hands.data import SyntheticEventsDataModule, SyntheticEventsDataset
from ev2hands.data.datamodules import RealEventsDataModule
from ev2hands.data.encode import encode_window
from ev2hands.data.geometric_targets import hand_param_spaces, transform_targets
from ev2hands.events.augment import EventAugmentation
from ev2hands.events.geometric import GeometricAugmentation, GeometricTransform, camera_rotation, warp_events
from ev2hands.events.stream import EventStream
from ev2hands.hands.layer import load_hand_model
from ev2hands.paths import CONF_DIR

from .conftest import HEIGHT, K_SYNTH, NUM_PCA, WIDTH, ShardSpec, write_dataset

GEOMETRIC = {"rotate_deg": 180.0, "tilt_deg": 10.0, "mirror_prob": 0.5}
HAND_MODEL = {"name": "standin-v1", "num_pca_comps": NUM_PCA, "flat_hand_mean": False}
MARGIN_PX = 12.0


def _posed_hands(rng: np.random.Generator, models: dict) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Random stand-in hands (left at x < 0, right at x > 0, ~0.45 m away) and their vertices (2,778,3)."""
    params = {
        "global_orient": rng.normal(size=(2, 3)) * 0.4 + [[0.0, 0.0, np.pi / 2], [0.0, 0.0, -np.pi / 2]],
        "hand_pose": rng.normal(size=(2, NUM_PCA)) * 0.5,
        "betas": rng.normal(size=(2, 10)) * 0.5,
        "transl": np.zeros((2, 3)),
    }
    joints, vertices = np.zeros((2, 21, 3)), np.zeros((2, 778, 3))
    for h, side in enumerate(("left", "right")):
        args = {k: torch.as_tensor(v[h : h + 1], dtype=torch.float64) for k, v in params.items()}
        centre = models[side](**args).vertices[0].numpy().mean(axis=0)
        goal = np.array([(-0.07 if h == 0 else 0.07) + rng.normal() * 0.02, rng.normal() * 0.02, 0.45])
        params["transl"][h] = goal - centre
        args["transl"] = torch.as_tensor(params["transl"][h : h + 1])
        out = models[side](**args)
        joints[h], vertices[h] = out.joints[0].numpy(), out.vertices[0].numpy()
    params["joints"] = joints
    return params, vertices


def _project_pixels(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    uvw = points @ K_SYNTH.T
    return np.floor(uvw[..., 0] / uvw[..., 2]), np.floor(uvw[..., 1] / uvw[..., 2])


@pytest.fixture(scope="module")
def hand_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = write_dataset(tmp_path_factory.mktemp("geometric"), {
        "train": [ShardSpec(seed=21, num_sequences=3, left_missing_sequences=(1,))],
        "val": [ShardSpec(seed=22)], "test": [ShardSpec(seed=23)],
    })  # fmt: skip
    models = {side: load_hand_model(side, "standin", num_pca_comps=NUM_PCA, dtype=torch.float64)
              for side in ("left", "right")}  # fmt: skip
    rng = np.random.default_rng(5)
    for path in sorted(root.glob("*.h5")):
        with h5py.File(path, "r+") as f:
            event_offset, gt_offset = f["sequences/event_offset"][:], f["sequences/gt_offset"][:]
            present_all = f["gt/present"][:]
            x, y, label = f["events/x"][:], f["events/y"][:], f["events/label"][:]
            gt = {
                key: f[f"gt/{key}"][:] for key in ("global_orient", "hand_pose", "betas", "transl", "joints")
            }
            for s in range(len(event_offset) - 1):
                e0, e1, g0, g1 = event_offset[s], event_offset[s + 1], gt_offset[s], gt_offset[s + 1]
                params, vertices = _posed_hands(rng, models)
                for key in gt:
                    gt[key][g0:g1] = params[key][None].astype(np.float32)
                present = present_all[g0]
                n = e1 - e0
                hand = rng.choice(np.flatnonzero(present), n)
                u, v = _project_pixels(vertices[hand, rng.integers(0, 778, n)])
                on_hand = (rng.random(n) < 0.7) & (u >= 0) & (u < WIDTH) & (v >= 0) & (v < HEIGHT)
                x[e0:e1] = np.where(on_hand, u, rng.integers(0, WIDTH, n))
                y[e0:e1] = np.where(on_hand, v, rng.integers(0, HEIGHT, n))
                label[e0:e1] = np.where(on_hand, hand + 1, 0)
            f["events/x"][:], f["events/y"][:], f["events/label"][:] = x, y, label
            for key, value in gt.items():
                f[f"gt/{key}"][:] = value
    return root


def _dataset(
    root: Path, augment: dict | None, representation: str = "raw", **kwargs
) -> SyntheticEventsDataset:
    return SyntheticEventsDataset(
        root, "train", representation=representation, num_points=kwargs.pop("num_points", 512),
        augment=None if augment is None else EventAugmentation(**augment), train=True, verify="none",
        **kwargs,
    )  # fmt: skip


def _enclosed_fraction(item: dict) -> tuple[float, int]:
    """Share of the hand-labelled raw points inside their hand's projected-joint box (± MARGIN_PX)."""
    points, labels = item["events"].numpy(), item["point_labels"].numpy()
    u = (points[:, 0] + 1.0) * WIDTH / 2 + 0.5
    v = (points[:, 1] + 1.0) * HEIGHT / 2 + 0.5
    inside = total = 0
    for h in np.flatnonzero(item["present"].numpy()):
        box = item["joints_2d"][h].numpy()
        mine = labels == h + 1
        lo, hi = box.min(axis=0) - MARGIN_PX, box.max(axis=0) + MARGIN_PX
        inside += int(np.sum(mine & (u >= lo[0]) & (u <= hi[0]) & (v >= lo[1]) & (v <= hi[1])))
        total += int(mine.sum())
    return inside / max(total, 1), total


def test_augmented_gt_encloses_the_augmented_hand_events_as_well_as_without(hand_dataset: Path) -> None:
    plain, augmented = _dataset(hand_dataset, None), _dataset(hand_dataset, GEOMETRIC)
    windows = [(epoch, i) for epoch in range(4) for i in range(0, len(plain), max(len(plain) // 12, 1))]
    before = np.mean([_enclosed_fraction(plain[w])[0] for w in windows])
    after_items = [augmented[w] for w in windows]
    after = np.mean([_enclosed_fraction(item)[0] for item in after_items])
    assert before > 0.9
    assert abs(after - before) < 0.03, (before, after)
    # The same augmented events against the un-augmented GT: the boxes no longer hold them.
    mismatched = [dict(item, joints_2d=plain[w]["joints_2d"], present=plain[w]["present"])
                  for item, w in zip(after_items, windows)]  # fmt: skip
    assert np.mean([_enclosed_fraction(item)[0] for item in mismatched]) < before - 0.3
    transforms = [augmented.geometric_transform(augmented.resolve(w)[1]) for w in windows]
    assert 0.2 < np.mean([t.mirror for t in transforms]) < 0.8  # both mirrored and plain windows were tested


def test_augmented_gt_is_the_hand_layer_of_the_augmented_params(hand_dataset: Path) -> None:
    augmented = _dataset(hand_dataset, GEOMETRIC)
    models = {side: load_hand_model(side, "standin", num_pca_comps=NUM_PCA) for side in ("left", "right")}
    for w in [(0, 0), (1, 3), (2, 7), (3, len(augmented) - 1)]:
        item = augmented[w]
        for h in np.flatnonzero(item["present"].numpy()):
            args = {k: item[k][h : h + 1] for k in ("global_orient", "hand_pose", "betas", "transl")}
            joints = models[("left", "right")[h]](**args).joints[0]
            torch.testing.assert_close(joints, item["joints"][h], atol=2e-5, rtol=0)
        uvw = item["joints"].double().numpy() @ K_SYNTH.T
        present = item["present"].numpy()
        projected = uvw[..., :2] / np.where(present[:, None, None], uvw[..., 2:], 1.0)
        np.testing.assert_allclose(item["joints_2d"].numpy()[present], projected[present], atol=1e-2)
        assert not item["joints"][~item["present"]].any()


@pytest.mark.parametrize("representation", ["ec", "raw", "lnes"])
def test_every_representation_is_built_from_the_warped_window(
    hand_dataset: Path, representation: str
) -> None:
    ds = _dataset(hand_dataset, GEOMETRIC, representation, lnes_window_us=4000)
    with h5py.File(hand_dataset / ds.shards[0].file, "r") as f:
        events = {k: f[f"events/{k}"][:] for k in ("x", "y", "t", "p", "label")}
    changed = 0
    for w in [(0, 1), (1, 5), (2, 9)]:
        i, seed = ds.resolve(w)
        s, e = int(ds.index.start[i]), int(ds.index.end[i])
        stream = EventStream(
            *(events[k][s:e] for k in ("x", "y", "t", "p")), WIDTH, HEIGHT, events["label"][s:e]
        )
        warped = warp_events(stream, K_SYNTH, ds.geometric_transform(seed))
        expected, labels = encode_window(
            warped.x, warped.y, warped.t, warped.p, WIDTH, HEIGHT, representation=representation,
            num_points=512, seed=seed, labels=warped.label, lnes_window_us=4000,
            t_end_us=int(ds.index.t_end_us[i]),
        )  # fmt: skip
        item = ds[w]
        np.testing.assert_array_equal(item["events"].numpy(), expected)
        if labels is not None:
            np.testing.assert_array_equal(item["point_labels"].numpy(), labels)
        plain = encode_window(
            stream.x, stream.y, stream.t, stream.p, WIDTH, HEIGHT, representation=representation,
            num_points=512, seed=seed, lnes_window_us=4000, t_end_us=int(ds.index.t_end_us[i]),
        )[0]  # fmt: skip
        changed += not np.array_equal(plain, expected)
    assert changed == 3


def test_mirror_only_mirrors_the_raw_points_and_swaps_the_hands(hand_dataset: Path) -> None:
    plain, mirrored = _dataset(hand_dataset, None), _dataset(hand_dataset, {"mirror_prob": 1.0})
    for w in [(0, 2), (1, 6)]:
        a, b = plain[w], mirrored[w]
        # c_x = W/2: pixel x → W - 1 - x exactly, the same events are sampled (same count, same seed).
        x_a = np.round((a["events"][:, 0].numpy() + 1) * WIDTH / 2)
        x_b = np.round((b["events"][:, 0].numpy() + 1) * WIDTH / 2)
        np.testing.assert_array_equal(x_b, WIDTH - 1 - x_a)
        np.testing.assert_array_equal(b["events"][:, 1:].numpy(), a["events"][:, 1:].numpy())
        swap = np.array([0, 2, 1, 3])
        np.testing.assert_array_equal(b["point_labels"].numpy(), swap[a["point_labels"].numpy()])
        np.testing.assert_array_equal(b["present"].numpy(), a["present"].numpy()[::-1])
        joints = a["joints"].numpy()[::-1] * [-1, 1, 1]
        np.testing.assert_allclose(b["joints"].numpy(), joints, atol=1e-6)
        torch.testing.assert_close(b["betas"], a["betas"].flip(0))


def _random_targets(rng: np.random.Generator, present: np.ndarray) -> dict[str, np.ndarray]:
    hands = {
        "global_orient": rng.normal(size=(2, 3)), "hand_pose": rng.normal(size=(2, NUM_PCA)),
        "betas": rng.normal(size=(2, 10)), "transl": rng.normal(size=(2, 3)),
        "joints": rng.normal(size=(2, 21, 3)),
    }  # fmt: skip
    return {k: np.where(present.reshape(2, *[1] * (v.ndim - 1)), v, 0.0).astype(np.float32)
            for k, v in hands.items()}  # fmt: skip


def _rotation_matrices(axis_angle: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    return Rotation.from_rotvec(axis_angle.astype(np.float64)).as_matrix()


@pytest.mark.parametrize("present", [(True, True), (False, True), (True, False)])
@pytest.mark.parametrize("seed", range(4))
def test_targets_transform_then_inverse_is_the_identity(present: tuple[bool, bool], seed: int) -> None:
    spaces = hand_param_spaces(HAND_MODEL)
    rng = np.random.default_rng(seed)
    present = np.array(present)
    hands = _random_targets(rng, present)
    transform = GeometricAugmentation(**GEOMETRIC).sample(rng)
    transform = GeometricTransform(transform.rotation, mirror=bool(seed % 2))  # both cases
    moved, moved_present = transform_targets(hands, present, transform, spaces)
    back, back_present = transform_targets(moved, moved_present, transform.inverse(), spaces)
    np.testing.assert_array_equal(back_present, present)
    np.testing.assert_array_equal(moved_present, present[::-1] if transform.mirror else present)
    for key in ("hand_pose", "betas", "transl", "joints"):
        np.testing.assert_allclose(back[key], hands[key], atol=2e-6, err_msg=key)
    rows = np.flatnonzero(present)  # axis-angle is compared as rotations (|θ| > π has two spellings)
    np.testing.assert_allclose(_rotation_matrices(back["global_orient"][rows]),
                               _rotation_matrices(hands["global_orient"][rows]), atol=2e-6)  # fmt: skip
    for key in hands:
        assert not back[key][~present].any() and not moved[key][~moved_present].any()


def test_mirroring_targets_twice_is_the_identity() -> None:
    spaces = hand_param_spaces(HAND_MODEL)
    present = np.array([True, False])
    hands = _random_targets(np.random.default_rng(9), present)
    mirror = GeometricTransform(np.eye(3), True)
    once, once_present = transform_targets(hands, present, mirror, spaces)
    twice, twice_present = transform_targets(once, once_present, mirror, spaces)
    np.testing.assert_array_equal(once_present, [False, True])
    np.testing.assert_array_equal(twice_present, present)
    np.testing.assert_allclose(once["joints"][1], hands["joints"][0] * [-1, 1, 1])
    for key in hands:
        np.testing.assert_allclose(twice[key], hands[key], atol=1e-6, err_msg=key)


def test_datamodule_augments_only_the_train_split(hand_dataset: Path) -> None:
    dm = SyntheticEventsDataModule(hand_dataset, augment=GEOMETRIC, verify="none", representation="raw",
                                   num_points=256)  # fmt: skip
    dm.setup()
    assert dm.augment.geometric == GeometricAugmentation(**GEOMETRIC)
    assert dm.train_set.geometric is not None
    assert dm.val_set.geometric is None and dm.test_set.geometric is None
    reference = SyntheticEventsDataset(
        hand_dataset, "val", representation="raw", num_points=256, verify="none"
    )
    for i in (0, len(reference) - 1):
        torch.testing.assert_close(dm.val_set[i]["events"], reference[i]["events"])
        torch.testing.assert_close(dm.val_set[i]["joints"], reference[i]["joints"])
    combined = SyntheticEventsDataModule(hand_dataset, augment={**GEOMETRIC, "noise_fraction": 0.03},
                                         verify="none")  # fmt: skip
    assert combined.augment.noise_fraction == 0.03 and combined.augment.geometric is not None
    off = {"rotate_deg": 0, "tilt_deg": 0, "mirror_prob": 0}
    assert SyntheticEventsDataModule(hand_dataset, augment=off).augment is None


def test_real_datamodule_refuses_the_geometric_options(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="synthetic-only"):
        RealEventsDataModule(tmp_path, augment={"rotate_deg": 30})


def test_genuine_mano_dataset_needs_the_mano_files(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("EV2HANDS_MANO_DIR", raising=False)
    with pytest.raises(ValueError, match="EV2HANDS_MANO_DIR"):
        hand_param_spaces({"name": "mano", "num_pca_comps": 6}, where="DIR/manifest.json")


def _compose(config: str, overrides: list[str]):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=config, overrides=overrides)


def test_config_keys_and_defaults(hand_dataset: Path, tmp_path: Path) -> None:
    train = _compose("train", [f"data.root={hand_dataset}", "data.verify=none"])
    assert (train.augment.rotate_deg, train.augment.tilt_deg, train.augment.mirror_prob) == (180, 10, 0.5)
    assert instantiate(train.data).augment.geometric == GeometricAugmentation(180.0, 10.0, 0.5)
    none = _compose("train", ["augment=none", f"data.root={hand_dataset}"])
    assert instantiate(none.data).augment is None
    tilt_only = _compose("train", ["augment=none", "augment.tilt_deg=5", f"data.root={hand_dataset}"])
    assert instantiate(tilt_only.data).augment.geometric == GeometricAugmentation(tilt_deg=5.0)
    finetune = _compose("train", ["finetune=real", f"data.root={tmp_path}"])
    assert finetune.augment.rotate_deg == 0 and finetune.augment.mirror_prob == 0
    assert _compose("data_path", []).augment.rotate_deg == 0  # the data CLI and evaluation stay plain
    assert _compose("eval", []).augment.rotate_deg == 0


def test_rotation_about_the_optical_axis_keeps_depth_and_turns_the_image() -> None:
    spaces = hand_param_spaces(HAND_MODEL)
    hands = _random_targets(np.random.default_rng(3), np.array([True, True]))
    moved, _ = transform_targets(
        hands, np.array([True, True]), GeometricTransform(camera_rotation(90.0)), spaces
    )
    np.testing.assert_allclose(moved["joints"][..., 2], hands["joints"][..., 2], atol=1e-6)
    np.testing.assert_allclose(moved["joints"][..., 0], -hands["joints"][..., 1], atol=1e-6)
    np.testing.assert_allclose(moved["joints"][..., 1], hands["joints"][..., 0], atol=1e-6)


def test_a_draw_that_moves_every_event_off_the_sensor_keeps_the_item_unaugmented(
    hand_dataset: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    plain, augmented = _dataset(hand_dataset, None), _dataset(hand_dataset, GEOMETRIC)
    away = GeometricTransform(camera_rotation(0.0, 0.0, 45.0))  # yaw 45°: images shift by f > W pixels
    monkeypatch.setattr(augmented, "geometric_transform", lambda seed: away)
    a, b = plain[(0, 4)], augmented[(0, 4)]
    for key in ("events", "point_labels", "joints", "joints_2d", "global_orient", "transl", "present"):
        torch.testing.assert_close(b[key], a[key], msg=key)
