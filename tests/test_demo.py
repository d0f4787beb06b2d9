"""The demo's building blocks: pose grid, event picture, full run."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from ev2hands.demo import DEMO_POSES, render_hand_poses, run_demo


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
