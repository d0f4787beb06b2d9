"""Long silences are no-data spans: an outlier timestamp costs one record, not 10^8 rows (issue 18 §2)."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

from ev2hands.events.readers import write_events
from ev2hands.events.stream import EventStream
from ev2hands.predict import Tracker, load_predictions, track_recording
from ev2hands.predict.outputs import expand_gaps, write_predictions_table

from .conftest import FakeNet, make_stream

EC = {"name": "ec", "num_points": 128, "counts": "raw"}
FIELDS = ("t_us", "valid", "num_events", "joints", "present", "presence_prob", "transl")


def _outlier_npy(path) -> None:
    """The issue's input: a 16 kB ``.npy`` of 1,000 events, the last one at t = 1e11 µs."""
    rng = np.random.default_rng(0)
    n = 1000
    t = np.sort(rng.integers(0, 50_000, n)).astype(np.int64)
    t[-1] = 10**11
    rec = np.zeros(n, dtype=[("x", "<u2"), ("y", "<u2"), ("t", "<i8"), ("p", "i1")])
    rec["x"], rec["y"] = rng.integers(0, 346, n), rng.integers(0, 260, n)
    rec["t"], rec["p"] = t, rng.choice([-1, 1], n)
    np.save(path, rec)


@pytest.mark.filterwarnings("ignore:.*sensor size not stored")
def test_outlier_timestamp_gives_a_bounded_no_data_span(tmp_path) -> None:
    path = tmp_path / "outlier.npy"
    _outlier_npy(path)
    assert path.stat().st_size < 20_000
    kw = {"table": "csv", "video": None, "progress": False}
    track_recording(path, output_dir=tmp_path / "warm", tracker=Tracker(FakeNet(), EC), **kw)  # imports
    tracker = Tracker(FakeNet(), EC)  # predict's defaults: 2 ms windows every 1 ms, batches of 64
    tracemalloc.start()
    try:
        out = track_recording(path, output_dir=tmp_path / "o", tracker=tracker, **kw)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # before: one row per 1 ms step, 10^8 rows (3.5 GB after 52 s, then MemoryError)
    assert peak < 200 * 2**20, peak
    pred = load_predictions(out.predictions)
    T = len(pred["t_us"])
    assert T < 1000 and out.num_steps > 99_000_000 and out.num_gap_steps == int(pred["gap_steps"].sum())
    assert len(pred["gap_t_us"]) == 1  # the whole silence is one record
    stride = pred["meta"]["stride_us"]
    gap_first, gap_last = (
        int(pred["gap_t_us"][0]),
        int(pred["gap_t_us"][0]) + (int(pred["gap_steps"][0]) - 1) * stride,
    )
    assert pred["t_us"][pred["t_us"] < gap_first].max() < gap_first and gap_last < 10**11
    assert (pred["t_us"] > gap_last).any()  # the rows around the outlier are kept
    assert T + out.num_gap_steps == out.num_steps  # every step is a row or inside the span
    assert pred["gap_num_events"][0] == 999  # the backward extension reaches every earlier event
    csv_rows = np.genfromtxt(out.table, delimiter=",", names=True)
    assert len(csv_rows) == T  # the table holds the stored rows; dense rows only on request


def _dense_and_spans(stream: EventStream, **kw):
    runs = {}
    for name, gap_min in (("dense", None), ("spans", 32)):
        tr = Tracker(FakeNet(), EC, batch_size=8, gap_min_steps=gap_min, **kw)
        runs[name] = list(tr.run_batches(stream, chunk_events=kw.pop("chunk", 1500)))
    return runs["dense"], runs["spans"]


@pytest.mark.parametrize("smoothing", ["one_euro", "kalman", "none"])
def test_spans_expand_to_exactly_the_rows_of_the_dense_run(smoothing) -> None:
    a = make_stream(duration_us=30_000, rate_per_ms=800, seed=1)
    b = make_stream(duration_us=30_000, rate_per_ms=800, seed=2, t0=400_000)  # a 370 ms silence
    c = make_stream(duration_us=20_000, rate_per_ms=800, seed=3, t0=900_000)
    stream = EventStream.concatenate([a, b, c])
    dense, spans = _dense_and_spans(stream, smoothing={"method": smoothing})
    gaps = [b.gap for b in spans if b.gap is not None]
    assert len(gaps) == 2 and all(g.num_steps % 8 == 0 and g.num_steps >= 32 for g in gaps)
    assert all(b.gap is None for b in dense)
    d = {k: np.concatenate([getattr(x, k) for x in dense]) for k in FIELDS}
    s = {k: np.concatenate([getattr(x, k) for x in spans]) for k in FIELDS}
    assert len(s["t_us"]) < len(d["t_us"]) - 700
    arrays = {**s, "global_orient": s["transl"], "hand_pose": s["transl"], "betas": s["transl"],
              "joints_2d": s["joints"][..., :2], "gap_t_us": np.array([g.t_first_us for g in gaps]),
              "gap_steps": np.array([g.num_steps for g in gaps]),
              "gap_num_events": np.array([g.num_events for g in gaps])}  # fmt: skip
    full = expand_gaps(arrays, stride_us=1000)
    for key in FIELDS:
        np.testing.assert_array_equal(full[key], d[key], err_msg=key)  # rows after the silence identical


def test_a_short_silence_keeps_one_row_per_step() -> None:
    s = make_stream(duration_us=150_000, rate_per_ms=1000, gaps=[(40_000, 120_000)])
    batches = list(Tracker(FakeNet(), EC, batch_size=16).run_batches(s))  # default gap_min_steps=1000
    assert all(b.gap is None for b in batches)
    t = np.concatenate([b.t_us for b in batches])
    assert np.all(np.diff(t) == 1000)


def test_dense_table_on_request(tmp_path) -> None:
    a = make_stream(duration_us=20_000, rate_per_ms=800, seed=1)
    b = make_stream(duration_us=20_000, rate_per_ms=800, seed=2, t0=1_500_000)
    path = tmp_path / "rec.h5"
    write_events(path, EventStream.concatenate([a, b]))
    kw = {"tracker_options": {"batch_size": 16}, "table": "csv", "video": None, "progress": False}
    tr = Tracker(FakeNet(), EC, batch_size=16)
    out = track_recording(path, output_dir=tmp_path / "sparse", tracker=tr, **kw)
    tr = Tracker(FakeNet(), EC, batch_size=16)
    dense = track_recording(path, output_dir=tmp_path / "dense", tracker=tr, dense_table=True, **kw)
    pred = load_predictions(out.predictions)
    assert out.num_gap_steps >= 1000 and len(pred["gap_t_us"]) == 1
    rows = np.genfromtxt(dense.table, delimiter=",", names=True)
    assert len(rows) == out.num_steps and np.all(np.diff(rows["t_us"]) == 1000)
    assert len(np.genfromtxt(out.table, delimiter=",", names=True)) == len(pred["t_us"])
    gap_rows = (rows["t_us"] >= pred["gap_t_us"][0]) & (rows["t_us"] < pred["gap_t_us"][0] + 1000 * 1000)
    assert gap_rows.sum() == 1000 and not rows["valid"][gap_rows].any()
    assert np.isnan(rows["joint_left_0_x"][gap_rows]).all()
    # the public writer takes expanded arrays too
    write_predictions_table(tmp_path / "again.csv", expand_gaps(pred), "csv")
    assert (tmp_path / "again.csv").read_text() == dense.table.read_text()


def test_spans_do_not_depend_on_the_chunking() -> None:
    a = make_stream(duration_us=20_000, rate_per_ms=800, seed=1)
    b = make_stream(duration_us=20_000, rate_per_ms=800, seed=2, t0=700_000)
    stream = EventStream.concatenate([a, b])
    runs = []
    for chunks in ([stream], [stream[i : i + 777] for i in range(0, len(stream), 777)]):
        tr = Tracker(FakeNet(), EC, batch_size=8, gap_min_steps=32)
        runs.append(list(tr.run_batches(chunks)))
    assert [b.gap for b in runs[0] if b.gap] == [b.gap for b in runs[1] if b.gap] != []
    for key in FIELDS:
        np.testing.assert_array_equal(
            *(np.concatenate([getattr(x, key) for x in r]) for r in runs), err_msg=key
        )
