"""The demo's building blocks: pose grid, event picture, full run."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from ev2hands.demo import DEMO_POSES, event_frame, render_hand_poses, run_demo


def test_event_frame_colours_on_and_off_pixels() -> None:
    x = np.array([1, 2, 2], dtype=np.uint16)
    y = np.array([0, 1, 1], dtype=np.uint16)
    p = np.array([1, -1, -1], dtype=np.int8)
    image = event_frame(x, y, p, width=4, height=3)
    assert image.shape == (3, 4, 3)
    assert tuple(image[0, 1]) == (255, 170, 170)  # one ON event: reddish
    assert tuple(image[1, 2]) == (85, 85, 255)  # two OFF events: stronger blue
    assert (image[2] == 255).all()  # no events: white


def test_render_hand_poses_writes_grid_and_meshes(tmp_path) -> None:
    png, meshes = render_hand_poses(tmp_path, tile=(120, 100))
    image = np.asarray(Image.open(png))
    assert image.shape == (200, 120 * len(DEMO_POSES), 3)
    assert len(meshes) == 2 * len(DEMO_POSES) and all(m.stat().st_size > 0 for m in meshes)
    # every tile shows a hand: skin-coloured pixels (red channel well above blue) cover part of it
    for row in range(2):
        for col in range(len(DEMO_POSES)):
            tile = image[row * 100 : (row + 1) * 100, col * 120 : (col + 1) * 120].astype(int)
            skin = (tile[..., 0] - tile[..., 2]) > 30
            assert 0.02 < skin.mean() < 0.9


@pytest.mark.slow
def test_run_demo_simulates_both_hands(tmp_path) -> None:
    outputs = run_demo(tmp_path, duration_s=0.1)
    assert outputs.clip_png.is_file() and outputs.poses_png.is_file()
    assert outputs.num_left > 0 and outputs.num_right > 0
