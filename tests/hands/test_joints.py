"""Joint-order tables and converters."""

from __future__ import annotations

import numpy as np
import torch

from ev2hands.hands import joints as J
from ev2hands.hands import load_hand_model


def test_known_index_maps() -> None:
    assert J.MANO21_TO_OPENPOSE == (0, 13, 14, 15, 16, 1, 2, 3, 17, 4, 5, 6, 18, 10, 11, 12, 19, 7, 8, 9, 20)
    assert J.INTERHAND_TO_OPENPOSE == (
        20,
        3,
        2,
        1,
        0,
        7,
        6,
        5,
        4,
        11,
        10,
        9,
        8,
        15,
        14,
        13,
        12,
        19,
        18,
        17,
        16,
    )
    assert J.OPENPOSE_TO_INTERHAND == (
        4,
        3,
        2,
        1,
        8,
        7,
        6,
        5,
        12,
        11,
        10,
        9,
        16,
        15,
        14,
        13,
        20,
        19,
        18,
        17,
        0,
    )
    assert J.OPENPOSE_JOINT_NAMES[0] == "wrist" and J.OPENPOSE_JOINT_NAMES[4] == "thumb_tip"
    assert J.INTERHAND_JOINT_NAMES[0] == "thumb_tip" and J.INTERHAND_JOINT_NAMES[20] == "wrist"
    assert J.MANO16_JOINT_NAMES[7] == "pinky_mcp" and J.MANO16_JOINT_NAMES[13] == "thumb_cmc"
    for names in (J.OPENPOSE_JOINT_NAMES, J.MANO21_JOINT_NAMES, J.INTERHAND_JOINT_NAMES):
        assert len(set(names)) == 21


def test_round_trips_numpy_and_torch() -> None:
    x = np.random.default_rng(0).standard_normal((4, 21, 3))
    np.testing.assert_array_equal(J.openpose_to_interhand(J.interhand_to_openpose(x)), x)
    np.testing.assert_array_equal(J.openpose_to_mano21(J.mano21_to_openpose(x)), x)
    t = torch.as_tensor(x)
    torch.testing.assert_close(J.interhand_to_openpose(t), torch.as_tensor(J.interhand_to_openpose(x)))
    pair = J.interhand42_to_pair(np.random.default_rng(1).standard_normal((5, 42, 3)))
    assert pair.shape == (5, 2, 21, 3)
    np.testing.assert_array_equal(J.interhand42_to_pair(J.pair_to_interhand42(pair)), pair)


def test_interhand_pair_uses_left_right_order() -> None:
    ih = np.zeros((42, 1))
    ih[20] = 1.0  # right wrist
    ih[41] = 2.0  # left wrist
    pair = J.interhand42_to_pair(ih)
    assert pair[0, 0, 0] == 2.0 and pair[1, 0, 0] == 1.0


def test_parents_follow_chains() -> None:
    names = J.OPENPOSE_JOINT_NAMES
    for child, parent in enumerate(J.OPENPOSE_PARENTS[1:], start=1):
        assert parent == 0 or names[parent].split("_")[0] == names[child].split("_")[0]


def test_layer_joints_are_mano21_reordered() -> None:
    model = load_hand_model("right", dtype=torch.float64)
    out = model(hand_pose=torch.randn(3, 6, dtype=torch.float64))
    mano21 = torch.cat([out.skeleton_joints, out.vertices[:, model.tip_vertex_ids]], dim=1)
    torch.testing.assert_close(J.mano21_to_openpose(mano21), out.joints)
    torch.testing.assert_close(J.openpose_to_mano21(out.joints), mano21)


def test_wrong_joint_count_rejected() -> None:
    import pytest

    with pytest.raises(ValueError, match="21 entries"):
        J.interhand_to_openpose(np.zeros((20, 3)))
    with pytest.raises(ValueError, match=r"\(\.\.\., 42, D\)"):
        J.interhand42_to_pair(np.zeros((21, 3)))
