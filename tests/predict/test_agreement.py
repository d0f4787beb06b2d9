"""The label-free agreement (density lift, constant baseline, wild steps) on inputs with known answers."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from ev2hands.events.readers import write_events
from ev2hands.predict import CameraSpec, Tracker, track_recording
from ev2hands.predict.agreement import (
    AgreementAccumulator,
    agreement_summary,
    constant_joints_2d,
    density_lift,
    hand_boxes,
    sensor_footprint,
    union_box_area,
    wild_hands,
)
from ev2hands.predict.tracker import training_camera_spec

from .conftest import FakeNet, make_stream

W, H = 346, 260
SENSOR = np.array([0.0, 0.0, W, H])


def _square_joints(cx: float, cy: float, half: float) -> np.ndarray:
    """21 joints ``(21, 2)`` px spread over the square of side ``2·half`` centred at ``(cx, cy)``."""
    a = np.linspace(-half, half, 21)
    return np.stack([cx + a, cy + a[::-1]], axis=-1)


def _events(rng, n: int, box: tuple[float, float, float, float] | None, share: float) -> tuple:
    """``n`` events, ``share`` of them uniform in ``box``, the rest uniform over the sensor."""
    inside = rng.random(n) < share if box is not None else np.zeros(n, bool)
    x = rng.uniform(0, W, n)
    y = rng.uniform(0, H, n)
    if box is not None:
        x[inside] = rng.uniform(box[0], box[2], inside.sum())
        y[inside] = rng.uniform(box[1], box[3], inside.sum())
    return np.floor(x).astype(np.uint16), np.floor(y).astype(np.uint16)


def test_hand_boxes_widen_the_joints_box_by_the_margin() -> None:
    uv = _square_joints(100, 50, 10)  # joints box 90..110 x 40..60
    np.testing.assert_allclose(hand_boxes(uv, margin=0.15), [87, 37, 113, 63])
    uv[3, 0] = np.nan
    assert np.isnan(hand_boxes(uv)).all()


def test_union_area_counts_the_overlap_once_and_clips_to_the_sensor() -> None:
    boxes = np.array([[[0, 0, 20, 10], [10, 0, 30, 10]], [[-50, -50, 10, 10], [400, 400, 500, 500]]], float)
    both = np.ones((2, 2), bool)
    np.testing.assert_allclose(union_box_area(boxes, both, SENSOR), [300.0, 100.0])
    one = np.array([[True, False], [False, True]])
    np.testing.assert_allclose(union_box_area(boxes, one, SENSOR), [200, 0])


def test_events_concentrated_in_the_box_give_a_large_lift() -> None:
    rng = np.random.default_rng(0)
    box = (100.0, 80.0, 150.0, 130.0)  # 2.8 % of the sensor
    x, y = _events(rng, 20_000, box, share=0.9)
    uv = _square_joints(125, 105, 25 / 1.3)  # widened by 15 % on each side: exactly the 50 px box
    boxes = hand_boxes(np.stack([uv, uv])[None])
    lift, f_events, f_area = density_lift(x, y, [0, len(x)], boxes, np.array([[True, False]]), SENSOR)
    assert f_area[0] == pytest.approx(2500 / (W * H), rel=1e-6)
    assert f_events[0] == pytest.approx(0.9 + 0.1 * 2500 / (W * H), abs=0.01)
    assert lift[0] > 25  # 0.9 / 0.028 = 32


def test_uniform_events_give_a_lift_near_one_wherever_the_boxes_are() -> None:
    rng = np.random.default_rng(1)
    steps, n = 40, 5000
    xs, ys = zip(*[_events(rng, n, None, 0.0) for _ in range(steps)], strict=True)
    x, y = np.concatenate(xs), np.concatenate(ys)
    offsets = np.arange(steps + 1) * n
    centres = rng.uniform([40, 40], [W - 40, H - 40], (steps, 2, 2))
    joints = np.stack([[_square_joints(*c, 30) for c in step] for step in centres])
    lift, _, _ = density_lift(x, y, offsets, hand_boxes(joints), np.ones((steps, 2), bool), SENSOR)
    assert np.all(np.abs(lift - 1) < 0.25) and abs(np.mean(lift) - 1) < 0.05


def test_absent_hands_and_boxes_off_the_sensor() -> None:
    rng = np.random.default_rng(2)
    x, y = _events(rng, 1000, (0, 0, 50, 50), share=1.0)
    on = _square_joints(25, 25, 20)
    off = _square_joints(-1000, 25, 20)
    boxes = hand_boxes(np.stack([np.stack([on, off]), np.stack([off, off]), np.stack([on, on])]))
    present = np.array([[False, True], [True, True], [False, False]])
    x, y = np.tile(x, 3), np.tile(y, 3)
    lift, f_events, _ = density_lift(x, y, [0, 1000, 2000, 3000], boxes, present, SENSOR)
    # an absent hand's box on the events counts for nothing; boxes off the sensor explain nothing
    assert lift[0] == 0.0 and f_events[0] == 0.0 and lift[1] == 0.0
    assert np.isnan(lift[2])  # no present hand: not measured


def test_wild_hands() -> None:
    inside = _square_joints(170, 130, 20)
    near = _square_joints(-W / 2 + 5, 130, 20)  # centre outside the sensor, but by less than W/2
    far = _square_joints(-W / 2 - 5, 130, 20)
    below = _square_joints(170, 1.5 * H + 1, 20)
    uv = np.stack([inside, near, far, below, np.full((21, 2), np.nan)])
    np.testing.assert_array_equal(wild_hands(uv, W, H), [False, False, True, True, True])
    z = np.full((5, 21), 0.4)
    z[0, 3] = -0.1  # one joint behind the camera
    np.testing.assert_array_equal(wild_hands(uv, W, H, z), [True, False, True, True, True])


def test_constant_is_the_median_over_present_steps() -> None:
    uv = np.zeros((5, 2, 21, 2))
    uv[:, 0] = np.arange(5)[:, None, None]  # left hand at 0..4
    uv[:, 1] = 100.0
    present = np.array([[1, 0], [1, 0], [0, 0], [1, 0], [0, 0]], bool)  # left present at 0, 1, 3
    const = constant_joints_2d(uv, present)
    np.testing.assert_allclose(const[0], 1.0)  # median of 0, 1, 3
    assert np.isnan(const[1]).all()  # the right hand is never present


def test_summary_model_on_the_events_beats_a_constant_that_is_not() -> None:
    rng = np.random.default_rng(3)
    steps, n = 30, 3000
    centres = np.stack([np.linspace(60, W - 60, steps), np.full(steps, H / 2)], -1)
    parts = [_events(rng, n, (cx - 25, cy - 25, cx + 25, cy + 25), 0.8) for cx, cy in centres]
    x, y = (np.concatenate(a) for a in zip(*parts, strict=True))
    joints = np.stack([np.stack([_square_joints(cx, cy, 25 / 1.3)] * 2) for cx, cy in centres])
    present = np.zeros((steps, 2), bool)
    present[:, 0] = True
    const = constant_joints_2d(joints, present)
    wild = np.zeros(steps, bool)
    wild[:3] = True
    out = agreement_summary(x, y, np.arange(steps + 1) * n, joints, present, SENSOR, const, wild)
    assert out["measured_steps"] == steps and out["present_steps"] == steps
    assert out["lift_mean"] > 10 and out["lift_mean"] > 3 * out["constant_lift_mean"]
    assert out["lift_vs_constant"] == pytest.approx(out["lift_mean"] / out["constant_lift_mean"])
    assert out["wild_pct"] == pytest.approx(10.0) and out["wild_steps"] == 3


def test_sensor_footprint_of_a_smaller_recording() -> None:
    train = training_camera_spec(None)
    assert np.allclose(sensor_footprint(train, train), SENSOR)
    half = CameraSpec(173, 130, np.array([[485.17 / 2, 0, 86.5], [0, 485.17 / 2, 65], [0, 0, 1]]))
    np.testing.assert_allclose(sensor_footprint(half, train), SENSOR, atol=0.05)  # same FoV
    zoom = CameraSpec(346, 260, np.array([[485.17 / 2, 0, 173], [0, 485.17 / 2, 130], [0, 0, 1]]))
    np.testing.assert_allclose(sensor_footprint(zoom, train), SENSOR)  # wider FoV: clipped
    narrow = CameraSpec(346, 260, np.array([[485.17 * 2, 0, 173], [0, 485.17 * 2, 130], [0, 0, 1]]))
    np.testing.assert_allclose(sensor_footprint(narrow, train), [86.5, 65, 259.5, 195], atol=0.01)


def test_accumulator_keeps_evenly_spread_steps_under_its_cap() -> None:
    class Batch:
        def __init__(self, first: int, B: int) -> None:
            self.index = np.arange(first, first + B)
            self.valid = np.ones(B, bool)
            self.present = np.ones((B, 2), bool)
            self.joints = np.zeros((B, 2, 21, 3))
            self.window_offsets = np.arange(B + 1) * 10
            self.window_xy = np.zeros((B * 10, 2), np.uint16)

        def __len__(self) -> int:
            return len(self.index)

    acc = AgreementAccumulator(max_steps=100, max_events=4)
    for first in range(0, 1000, 64):
        acc.add(Batch(first, 64))
    kept = sorted(acc.steps)
    assert len(kept) <= 100 and acc.stride == 16
    assert kept == list(range(0, 1024, 16))[: len(kept)] and kept[-1] >= 1000 - 16
    assert all(len(v[0]) <= 4 for v in acc.steps.values())  # windows thinned to max_events


class BlobNet(nn.Module):
    """Both hands' joints on the centroid of the input events (training camera, z = 0.5 m)."""

    in_channels = 5

    def __init__(self) -> None:
        super().__init__()
        self.dummy = nn.Parameter(torch.zeros(1))
        self.cam = training_camera_spec(None)

    def forward(self, points: torch.Tensor) -> dict[str, torch.Tensor]:
        B = points.shape[0]
        K = torch.as_tensor(self.cam.K, dtype=torch.float32)
        u = (points[..., 0].mean(1) + 1) * W / 2
        v = (points[..., 1].mean(1) + 1) * H / 2
        spread = torch.linspace(-12, 12, 21)
        ju, jv = u[:, None] + spread, v[:, None] - spread
        z = 0.5
        X, Y = (ju - K[0, 2]) * z / K[0, 0], (jv - K[1, 2]) * z / K[1, 1]
        joints = torch.stack([X, Y, torch.full_like(ju, z)], -1)
        joints = joints[:, None].expand(B, 2, 21, 3).clone()
        return {
            "global_orient": torch.zeros(B, 2, 3),
            "hand_pose": torch.zeros(B, 2, 6),
            "betas": torch.zeros(B, 2, 10),
            "transl": joints[:, :, 0].clone(),
            "presence_logit": torch.full((B, 2), 3.0),
            "joints": joints,
        }


def test_track_recording_writes_the_agreement_and_a_following_model_beats_the_constant(tmp_path) -> None:
    path = tmp_path / "rec.h5"
    write_events(path, make_stream(duration_us=60_000, rate_per_ms=2000))  # a blob moving 0.3 W -> 0.7 W
    rep = {"name": "ec", "num_points": 256}
    tracker = Tracker(BlobNet(), rep, batch_size=16, smoothing={"method": "none"})
    out = track_recording(path, output_dir=tmp_path / "out", tracker=tracker, video=None, progress=False)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    agreement = summary["agreement"]
    assert agreement == out.agreement and agreement["measured_steps"] == out.num_valid > 40
    assert agreement["lift_mean"] > 1.5 * agreement["constant_lift_mean"] > 1.5
    assert agreement["wild_pct"] == 0.0
    assert "density lift" in out.summary() and "wild 0.0%" in out.summary()


def test_tracker_window_events_are_the_windows_events() -> None:
    stream = make_stream(duration_us=30_000, rate_per_ms=1500)
    tracker = Tracker(FakeNet(), {"name": "ec", "num_points": 256}, batch_size=8, keep_window_events=True)
    batches = list(tracker.run_batches(stream))
    b = batches[1]
    counts = np.diff(b.window_offsets)
    np.testing.assert_array_equal(counts, np.where(b.valid, b.num_events, 0))
    i = int(np.flatnonzero(b.valid)[0])
    t_end = int(b.t_us[i])
    last = np.flatnonzero(stream.t < t_end)[-1]
    mine = b.window_xy[b.window_offsets[i] : b.window_offsets[i + 1]]
    np.testing.assert_array_equal(mine[:, 0], stream.x[last + 1 - counts[i] : last + 1])
    np.testing.assert_array_equal(mine[:, 1], stream.y[last + 1 - counts[i] : last + 1])


def test_undefined_figures_are_null_in_json_and_na_in_the_line() -> None:
    from ev2hands.predict.api import agreement_line

    rng = np.random.default_rng(4)
    x, y = _events(rng, 2000, (100, 100, 150, 150), 0.9)
    joints = np.stack([_square_joints(125, 125, 20)] * 2)[None]
    const = np.stack([_square_joints(-5000, 125, 20)] * 2)  # the constant lies off the sensor: lift 0
    present, wild = np.array([[True, False]]), np.zeros(1, bool)
    out = agreement_summary(x, y, [0, 2000], joints, present, SENSOR, const, wild)
    assert out["constant_lift_mean"] == 0.0 and out["lift_vs_constant"] is None
    assert json.loads(json.dumps(out))["lift_vs_constant"] is None  # valid JSON, no NaN
    assert "= n/ax" not in agreement_line(out) and "= n/a over 1 steps" in agreement_line(out)
