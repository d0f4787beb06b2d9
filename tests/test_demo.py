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


def _fake_jaer_npy(path, duration_ms: int = 40, per_ms: int = 2500, seed: int = 0):
    """A small jAER-style ``.npy`` (int32 (4, N): x, y, t µs, p ∈ {0, 1}; y = 0 is the bottom row) of a
    240x180 sensor with every event in the bottom 40 rows, i.e. image rows 140..179 once flipped."""
    rng = np.random.default_rng(seed)
    n = duration_ms * per_ms
    x = rng.integers(60, 180, n)
    y = rng.integers(0, 40, n)
    t = np.sort(rng.integers(0, duration_ms * 1000, n))
    p = rng.integers(0, 2, n)
    x[0], y[0], x[1], y[1] = 239, 179, 0, 0  # the full sensor extent, so the size is inferred as 240x180
    path.parent.mkdir(parents=True, exist_ok=True)
    np.save(path, np.stack([x, y, t, p]).astype(np.int32))
    return path


def test_real_step_is_skipped_with_one_message_without_the_recording(tmp_path, capsys) -> None:
    from ev2hands.demo import track_real_recording

    assert track_real_recording(tmp_path / "out", real_dir=tmp_path / "nowhere") is None
    out = capsys.readouterr().out
    assert out.count("real recording: skipped") == 1 and "EV2HANDS_REAL_EVENTS_DIR" in out
    assert not (tmp_path / "out").exists()


def test_real_events_dir_follows_the_environment(monkeypatch, tmp_path) -> None:
    from ev2hands import demo

    monkeypatch.setenv("EV2HANDS_REAL_EVENTS_DIR", str(tmp_path))
    assert demo.real_events_dir() == tmp_path
    monkeypatch.delenv("EV2HANDS_REAL_EVENTS_DIR")
    assert demo.real_events_dir().parts[-2:] == ("shared", "real_events")


def test_real_step_tracks_the_recording_with_the_shipped_model_flipped(tmp_path, monkeypatch) -> None:
    """A fake EDAT24 file: the shipped model tracks it into predictions.npz, video.gif and summary.json,
    and the file is read with flip_y (events drawn at the bottom of the image, where jAER's y = 0 is)."""
    import json

    from ev2hands import demo
    from ev2hands.events.readers import read_events
    from ev2hands.predict import api, load_predictions
    from ev2hands.pretrained import pretrained_checkpoint

    real = tmp_path / "real"
    _fake_jaer_npy(real / demo.REAL_RECORDING)
    seen = {}
    original = api.track_recording

    def spy(input, ckpt_path, output_dir, **kwargs):
        seen.update(input=input, ckpt=ckpt_path, read_options=kwargs.get("read_options"))
        return original(input, ckpt_path, output_dir, **kwargs)

    monkeypatch.setattr(api, "track_recording", spy)
    monkeypatch.setattr("ev2hands.predict.track_recording", spy)
    out = tmp_path / "demo_output" / "tracking_real"
    result = demo.track_real_recording(out, real_dir=real)
    assert result is not None
    assert seen["ckpt"] == pretrained_checkpoint() and seen["read_options"] == {"flip_y": True}
    events = read_events(seen["input"], **seen["read_options"])
    assert (events.y >= 140).mean() > 0.999  # flipped: the bottom rows of the image (bar the 2 corners)
    for name in ("predictions.npz", "video.gif", "summary.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "summary.json").read_text())
    assert "shipped pretrained model" in summary["model"]
    pred = load_predictions(out / "predictions.npz")
    assert pred["valid"].sum() > 10
