"""The video's event panel: the present hands' projected skeletons drawn where their joints project."""

from __future__ import annotations

import numpy as np

from ev2hands.predict.tracker import training_camera_spec
from ev2hands.predict.video import HAND_RGB, render_panels

CAM = training_camera_spec(None)  # 346 x 260
FACES = np.zeros((0, 3), np.int64)


def _joints_at(uv: np.ndarray, z: float = 0.5) -> np.ndarray:
    """Camera-frame joints ``(21, 3)`` m that project to pixels ``uv (21, 2)``."""
    K = CAM.K
    return np.stack(
        [(uv[:, 0] - K[0, 2]) * z / K[0, 0], (uv[:, 1] - K[1, 2]) * z / K[1, 1], np.full(21, z)], -1
    )


def _frame(joints: np.ndarray, present: list[bool], valid: bool = True) -> np.ndarray:
    return render_panels(0, None, None, np.array(present), CAM, FACES, joints=joints, valid=valid)


def test_present_hands_skeletons_are_drawn_where_their_joints_project() -> None:
    left = np.stack([np.full(21, 100.5), np.linspace(60.5, 200.5, 21)], -1)  # a vertical line at u = 100
    right = np.stack([np.full(21, 250.5), np.linspace(60.5, 200.5, 21)], -1)
    joints = np.stack([_joints_at(left), _joints_at(right)])
    frame = _frame(joints, [True, False])
    assert frame.shape == (260, 3 * 346, 3)
    events = frame[:, :346]
    drawn = np.all(events == HAND_RGB[0], axis=-1)
    rows = np.arange(61, 200)
    assert drawn[rows, 100].all()  # along the projected bones of the present left hand
    assert not drawn[rows, 120].any()  # nowhere else
    assert not np.any(np.all(events == HAND_RGB[1], axis=-1))  # the absent right hand is not drawn
    both = _frame(joints, [True, True])[:, :346]
    assert np.all(both[rows, 250] == HAND_RGB[1], axis=-1).all()


def test_no_skeleton_for_absent_hands_or_steps_without_data() -> None:
    uv = np.stack([np.full(21, 100.5), np.linspace(60.5, 200.5, 21)], -1)
    joints = np.stack([_joints_at(uv)] * 2)
    for present, valid in (([False, False], True), ([True, True], False)):
        events = _frame(joints, present, valid)[:, :346]
        assert not np.any(np.all(events == HAND_RGB[0], axis=-1))


def test_a_skeleton_off_the_panel_stays_inside_it() -> None:
    uv = np.stack([np.linspace(300.5, 2000.5, 21), np.full(21, 130.5)], -1)  # runs far to the right
    frame = _frame(np.stack([_joints_at(uv)] * 2), [True, False])
    assert np.all(frame[130, 301:346] == HAND_RGB[0], axis=-1).all()
    assert not np.any(np.all(frame[:, 346:] == HAND_RGB[0], axis=-1))  # nothing spills into the next panel
