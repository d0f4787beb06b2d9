"""collate_event_batch: stacking, missing hands, mixed MANO / segmentation availability."""

from __future__ import annotations

import pytest
import torch

from ev2hands.data.collate import collate_event_batch
from ev2hands.data.targets import IGNORE_INDEX


def _synthetic_item(left_present: bool, seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    present = torch.tensor([left_present, True])
    joints = torch.rand(2, 21, 3, generator=g)
    joints[~present] = 0
    return {
        "events": torch.rand(16, 5, generator=g),
        "point_labels": torch.randint(0, 4, (16,), generator=g),
        "global_orient": torch.rand(2, 3, generator=g) * present[:, None],
        "hand_pose": torch.rand(2, 6, generator=g) * present[:, None],
        "betas": torch.rand(2, 10, generator=g),
        "transl": torch.rand(2, 3, generator=g),
        "joints": joints,
        "joints_2d": torch.rand(2, 21, 2, generator=g),
        "present": present,
        "t_end_us": 1000 + seed,
        "index": seed,
        "shard": "train-00000.h5",
        "sequence": seed,
        "action": "clap",
        "has_mano": True,
        "has_seg": True,
    }


def _real_item(seed: int) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {
        "events": torch.rand(16, 5, generator=g),
        "joints": torch.rand(2, 21, 3, generator=g),
        "joints_2d": torch.rand(2, 21, 2, generator=g),
        "present": torch.tensor([True, True]),
        "t_end_us": 5000,
        "index": seed,
        "recording": "subject_1",
        "subject": 1,
        "has_mano": False,
        "has_seg": False,
    }


def test_collate_with_a_missing_hand() -> None:
    items = [_synthetic_item(True, 0), _synthetic_item(False, 1), _synthetic_item(True, 2)]
    batch = collate_event_batch(items)
    assert batch["events"].shape == (3, 16, 5) and batch["joints"].shape == (3, 2, 21, 3)
    assert batch["present"].tolist() == [[True, True], [False, True], [True, True]]
    assert torch.all(batch["joints"][1, 0] == 0) and torch.equal(batch["joints"][1, 1], items[1]["joints"][1])
    assert batch["t_end_us"].dtype == torch.int64 and batch["t_end_us"].tolist() == [1000, 1001, 1002]
    assert batch["shard"] == ["train-00000.h5"] * 3 and batch["sequence"] == [0, 1, 2]
    assert batch["has_mano"].tolist() == [True] * 3


def test_collate_mixed_mano_and_segmentation() -> None:
    items = [_synthetic_item(True, 0), _real_item(1)]
    batch = collate_event_batch(items)
    assert batch["has_mano"].tolist() == [True, False] and batch["has_seg"].tolist() == [True, False]
    assert torch.equal(batch["point_labels"][0], items[0]["point_labels"])
    assert torch.all(batch["point_labels"][1] == IGNORE_INDEX)
    for key in ("global_orient", "hand_pose", "betas", "transl"):
        assert torch.equal(batch[key][0], items[0][key]) and torch.all(batch[key][1] == 0)
    assert batch["recording"] == [None, "subject_1"] and batch["shard"] == ["train-00000.h5", None]


def test_collate_real_only_has_no_mano_keys() -> None:
    batch = collate_event_batch([_real_item(0), _real_item(1)])
    assert "hand_pose" not in batch and "point_labels" not in batch
    assert batch["has_mano"].tolist() == [False, False]


def test_collate_rejects_shape_mismatch_and_empty() -> None:
    a, b = _synthetic_item(True, 0), _synthetic_item(True, 1)
    b["events"] = torch.rand(8, 5)
    with pytest.raises(ValueError, match="'events' has different shapes"):
        collate_event_batch([a, b])
    with pytest.raises(ValueError, match="at least one item"):
        collate_event_batch([])
