"""The streaming tracker with a stand-in network: rows, order, causality, gaps, presence, cameras."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from ev2hands.events.readers import write_events
from ev2hands.events.windows import window_bounds
from ev2hands.predict import CameraMapping, CameraSpec, Tracker
from ev2hands.predict.tracker import training_camera_spec

from .conftest import FakeNet, make_stream

EC = {"name": "ec", "num_points": 256, "counts": "raw"}


def _track(stream_or_source, **kw):
    kw.setdefault("batch_size", 16)
    tr = Tracker(FakeNet(), EC, **kw)
    batches = list(tr.run_batches(stream_or_source, chunk_events=kw.pop("chunk", 4096)))
    cat = {
        k: np.concatenate([getattr(b, k) for b in batches])
        for k in ("t_us", "valid", "joints", "present", "num_events")
    }
    return tr, batches, cat


def test_one_row_per_step_in_order_and_gaps_are_no_data() -> None:
    s = make_stream(duration_us=150_000, rate_per_ms=2000, gaps=[(40_000, 120_000)])
    _, _, out = _track(s)
    _, _, t_end = window_bounds(s.t, 2000, 1000, 2048)
    np.testing.assert_array_equal(out["t_us"], t_end)  # every 1 ms step keeps its row
    assert np.all(np.diff(out["t_us"]) == 1000)
    t_gap_end = int(s.t[np.searchsorted(s.t, 120_000)])
    t_gap_start = int(s.t[np.searchsorted(s.t, 40_000) - 1])
    in_gap = (out["t_us"] > t_gap_start) & (out["t_us"] <= t_gap_end)
    gap = in_gap & (out["t_us"] - t_gap_start > 10_000)  # newest event older than max_event_age_us
    assert gap.sum() > 60 and not out["valid"][gap].any()
    assert out["valid"][in_gap & ~gap].all()  # short silences are bridged by the backward extension
    assert np.isnan(out["joints"][gap]).all() and not out["present"][gap].any()
    ok = out["valid"]
    assert ok.sum() > 60 and np.isfinite(out["joints"][ok]).all() and out["present"][ok].all()
    # the blob moves right: joints follow the events (FakeNet's transl x = mean x')
    xs = out["joints"][ok, 0, 0, 0]
    assert xs[-1] > xs[0]


def test_results_do_not_depend_on_the_source_or_its_chunking(tmp_path) -> None:
    s = make_stream(duration_us=60_000, rate_per_ms=1500)
    path = tmp_path / "rec.npz"
    write_events(path, s)
    _, _, a = _track(s)
    _, _, b = _track(path)
    _, _, c = _track([s[i : i + 999] for i in range(0, len(s), 999)])
    for other in (b, c):
        for key in a:
            np.testing.assert_array_equal(a[key], other[key], err_msg=key)


def test_causal_a_prefix_gives_the_same_rows() -> None:
    s = make_stream(duration_us=60_000, rate_per_ms=1500)
    cut = int(np.searchsorted(s.t, 35_000))
    _, _, full = _track(s)
    _, _, pre = _track(s[:cut])
    n = len(pre["t_us"])
    assert 25 < n < len(full["t_us"])
    for key in full:
        np.testing.assert_array_equal(full[key][:n], pre[key], err_msg=key)


def test_run_yields_timestamped_results_in_order() -> None:
    s = make_stream(duration_us=20_000, rate_per_ms=3000)
    tr = Tracker(FakeNet(), EC, batch_size=8)
    results = list(tr.run(s))
    assert [r.t_us for r in results] == sorted(r.t_us for r in results)
    assert results[0].joints.shape == (2, 21, 3) and results[0].joints_2d.shape == (2, 21, 2)
    assert all(r.index == i for i, r in enumerate(results))
    assert all(tr.timings[k] > 0 for k in ("event_cloud", "network", "filter"))


def test_presence_hysteresis_two_thresholds_and_invalid_rows() -> None:
    tr = Tracker(FakeNet(), EC, presence_on=0.6, presence_off=0.4)
    p = np.array([0.5, 0.7, 0.5, 0.45, 0.3, 0.5, 0.65, 0.55])
    prob = np.stack([p, p[::-1]], 1)
    valid = np.ones(len(p), bool)
    got = tr._hysteresis(prob, valid)
    np.testing.assert_array_equal(got[:, 0], [0, 1, 1, 1, 0, 0, 1, 1])
    np.testing.assert_array_equal(got[:, 1], [0, 1, 1, 0, 0, 0, 1, 1])
    # the state carries over to the next batch; an invalid row switches off
    got2 = tr._hysteresis(np.full((3, 2), 0.5), np.array([True, False, True]))
    np.testing.assert_array_equal(got2[:, 0], [1, 0, 0])


def test_absent_hands_from_a_low_presence_logit() -> None:
    s = make_stream(duration_us=10_000, rate_per_ms=3000)
    tr = Tracker(FakeNet(presence_logit=-3.0), EC)
    out = list(tr.run_batches(s))
    assert not np.concatenate([b.present for b in out]).any()
    assert np.concatenate([b.valid for b in out]).all()


def test_camera_mapping_rule() -> None:
    train = training_camera_spec(None)
    assert CameraMapping(train, train).identity
    rec = CameraSpec(640, 480, np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]]))
    m = CameraMapping(rec, train)
    x = np.array([320, 0, 639], np.uint16)
    y = np.array([240, 0, 479], np.uint16)
    xt, yt, keep = m.map(x, y)
    expected = train.K @ np.linalg.inv(rec.K) @ np.stack([x + 0.5, y + 0.5, np.ones(3)])
    inside = (expected[0] >= 0) & (expected[0] < 346) & (expected[1] >= 0) & (expected[1] < 260)
    np.testing.assert_array_equal(keep, inside)
    np.testing.assert_array_equal(xt, np.floor(expected[0][inside]).astype(int))
    np.testing.assert_array_equal(yt, np.floor(expected[1][inside]).astype(int))
    assert m.num_dropped == int((~inside).sum())
    wide = CameraMapping(CameraSpec.same_vfov(train, 1280, 720), train)
    assert 0.5 < wide.coverage < 1.0  # 16:9 sides fall outside the 4:3 training view
    with pytest.raises(ValueError, match="do not fit"):
        m.map(np.array([700], np.uint16), np.array([0], np.uint16))


def test_another_resolution_is_mapped_and_projected_with_its_own_camera() -> None:
    s = make_stream(duration_us=20_000, rate_per_ms=3000, width=240, height=180)
    tr, batches, out = _track(s)
    rec = tr.recording_camera
    assert (rec.width, rec.height) == (240, 180)
    np.testing.assert_allclose(rec.K[0, 0], 485.1701 * 180 / 260, rtol=1e-4)  # same vertical FoV
    assert tr.mapping.coverage == 1.0 and tr.mapping.num_dropped == 0
    j2d = np.concatenate([b.joints_2d for b in batches])
    np.testing.assert_allclose(j2d, rec.project(out["joints"]), rtol=1e-5)


@pytest.mark.parametrize("name", ["raw", "lnes"])
def test_other_representations_run(name: str) -> None:
    s = make_stream(duration_us=12_000, rate_per_ms=3000)
    rep = {"name": name, "num_points": 128, "window_us": 5000}
    tr = Tracker(FakeNet(in_channels=4 if name == "raw" else 2), rep, batch_size=4)
    out = list(tr.run_batches(s))
    assert sum(len(b) for b in out) == len(window_bounds(s.t)[2]) and np.isfinite(out[0].joints).all()


def test_the_event_clouds_count_channels_follow_the_representation() -> None:
    """``counts="raw"`` feeds each pixel's P/N event counts, ``"normalized"`` its ON/OFF fractions
    (P + N = 1), as the network was trained (a checkpoint's ``representation.counts``)."""
    s = make_stream(duration_us=8_000, rate_per_ms=3000)
    seen = {}
    for counts in ("raw", "normalized"):
        net = FakeNet()
        inputs = []
        forward = net.forward
        net.forward = lambda points, forward=forward, inputs=inputs: inputs.append(points) or forward(points)
        tr = Tracker(net, {**EC, "counts": counts}, batch_size=4)
        list(tr.run_batches(s))
        seen[counts] = torch.cat(inputs)[..., 3:5].sum(-1)
    assert seen["raw"].max() >= 2  # some pixel fires more than once in a window
    torch.testing.assert_close(seen["normalized"], torch.ones_like(seen["normalized"]))


def test_network_of_another_representation_is_refused() -> None:
    with pytest.raises(ValueError, match="another representation"):
        Tracker(FakeNet(in_channels=4), EC)
    with pytest.raises(ValueError, match="another representation"):
        Tracker(FakeNet(in_channels=5), {"name": "lnes"})
    with pytest.raises(ValueError, match="representation name"):
        Tracker(FakeNet(), {"name": "voxels"})


def test_mirror_tta_runs_in_the_tracker_and_changes_the_rows() -> None:
    from ev2hands.model import build_network
    from ev2hands.model.tta import MirrorTTA

    s = make_stream(duration_us=8_000, rate_per_ms=3000)
    net = build_network({"name": "ev2hands", "size": "small", "rotation": "rot6d"}).eval()
    for p in net.parameters():  # an untrained net predicts ~ its prior: make the outputs depend on the input
        p.data.add_(0.05 * torch.randn_like(p))
    rep = {"name": "ec", "num_points": 128, "counts": "raw"}
    plain = Tracker(net, rep, batch_size=4, smoothing={"method": "none"})
    tta = Tracker(net, rep, batch_size=4, smoothing={"method": "none"}, tta="mirror")
    assert isinstance(tta.net, MirrorTTA) and tta.tta == "mirror" and not isinstance(plain.net, MirrorTTA)
    a = np.concatenate([b.joints for b in plain.run_batches(s)])
    b = np.concatenate([b.joints for b in tta.run_batches(s)])
    ok = np.isfinite(a).all(axis=(1, 2, 3))
    assert ok.sum() > 3 and np.isfinite(b[ok]).all()
    assert np.abs(a[ok] - b[ok]).max() > 1e-4  # the mirrored pass is averaged in
    with pytest.raises(ValueError, match="tta must be one of"):
        Tracker(net, rep, tta="flip")
