"""Sensor-level event statistics, to compare synthetic and real event streams side by side.

``event_statistics(stream_or_path)`` → a flat dict of numbers (rates per s and per pixel per s, 2 ms
windows, ON fraction, active pixels, same-pixel intervals, isolated events, polarity flips, hot pixels,
event-rate spectrum and mains flicker locking, even/odd column imbalance). Everything is vectorised (sorts,
``bincount``, ``searchsorted``): about a million events in a few seconds on one core.

``python -m ev2hands.events.stats A [B ...]`` prints one column per source (see :mod:`.__main__`); sources
are event files in any format :func:`ev2hands.events.read_events` reads, or synthetic dataset directories
(``DIR``, ``DIR:split`` or ``DIR:split:action``), see :func:`load_source`.
"""

from __future__ import annotations

import itertools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands.events.stream import EventStream

__all__ = [
    "STAT_DOC",
    "STAT_KEYS",
    "Source",
    "aggregate_statistics",
    "dataset_sources",
    "event_frame",
    "event_statistics",
    "format_markdown",
    "format_table",
    "load_source",
]

ISOLATION_PX = 1
ISOLATION_US = 5000
HOT_FACTOR = 10.0
HOT_MIN_RATE_HZ = 20.0
HOT_MIN_SPREAD = 0.5
MAINS_HZ = (100.0, 120.0, 200.0, 240.0)
"""Phase-locking frequencies (Hz): 100 / 120 Hz light flicker (50 / 60 Hz mains), and twice that, where
the *event rate* of a sinusoidal flicker peaks (ON events on the rise, OFF on the fall of every period)."""
MOTION_BAND_HZ = 50.0
"""A spectrum peak below this is counted as motion (real hand and body motion: ~20 Hz)."""

# key → (description with unit, format)
STAT_DOC: dict[str, tuple[str, str]] = {
    "num_events": ("events", "{:.0f}"),
    "duration_s": ("duration (s)", "{:.3f}"),
    "width": ("sensor width (px)", "{:.0f}"),
    "height": ("sensor height (px)", "{:.0f}"),
    "events_per_s": ("event rate (ev/s)", "{:.4g}"),
    "events_per_pixel_per_s": ("event rate per pixel (ev/px/s)", "{:.3g}"),
    "window_2ms_median": ("events per 2 ms window, median", "{:.4g}"),
    "window_2ms_p10": ("events per 2 ms window, p10", "{:.4g}"),
    "window_2ms_p90": ("events per 2 ms window, p90", "{:.4g}"),
    "window_2048_span_ms": ("time spanned by 2048 events, median (ms)", "{:.3g}"),
    "events_per_active_pixel_2048": ("events per active pixel in 2048 events (EC's P + N)", "{:.3f}"),
    "events_in_busy_pixels_2048": ("  share of events in pixels firing >= 3 times in them", "{:.3f}"),
    "on_fraction": ("ON fraction", "{:.3f}"),
    "active_pixels_2ms": ("share of pixels active in 2 ms, median", "{:.3g}"),
    "active_pixels_10ms": ("share of pixels active in 10 ms, median", "{:.3g}"),
    "events_per_active_pixel_2ms": ("events per active pixel per 2 ms", "{:.3f}"),
    "same_pixel_interval_ms_p1": ("same-pixel interval p1 (ms)", "{:.3g}"),
    "same_pixel_interval_ms_p10": ("same-pixel interval p10 (ms)", "{:.3g}"),
    "same_pixel_interval_ms_median": ("same-pixel interval median (ms)", "{:.3g}"),
    "same_pixel_interval_ms_p90": ("same-pixel interval p90 (ms)", "{:.3g}"),
    "isolated_fraction": ("isolated events (none within ±1 px, ±5 ms)", "{:.3f}"),
    "isolated_rate_hz_per_pixel": ("isolated-event rate per pixel (Hz)", "{:.3g}"),
    "polarity_flip_fraction": ("same-pixel successive events of opposite polarity", "{:.3f}"),
    "hot_pixels": ("hot pixels (count; per sequence for a dataset)", "{:.3g}"),
    "hot_pixel_rate_hz_median": ("hot-pixel rate, median (Hz)", "{:.3g}"),
    "hot_pixel_rate_hz_max": ("hot-pixel rate, max (Hz)", "{:.3g}"),
    "hot_pixel_event_share": ("share of events from hot pixels", "{:.3g}"),
    "spectrum_peak_hz": ("event-rate spectrum: strongest peak (Hz)", "{:.1f}"),
    "spectrum_peak_ratio": ("  its power / mean power (20-500 Hz)", "{:.3g}"),
    "spectrum_peak_hz_median": ("  strongest peak, median over sequences (Hz)", "{:.1f}"),
    "spectrum_peak_below_50hz": ("  share of sequences whose peak is < 50 Hz (motion)", "{:.2f}"),
    "mains_locking_100hz": ("phase locking to 100 Hz (vector strength)", "{:.3f}"),
    "mains_locking_120hz": ("phase locking to 120 Hz (vector strength)", "{:.3f}"),
    "mains_locking_200hz": ("phase locking to 200 Hz (100 Hz flicker's event rate)", "{:.3f}"),
    "mains_locking_240hz": ("phase locking to 240 Hz (120 Hz flicker's event rate)", "{:.3f}"),
    "column_even_odd_imbalance": ("(even − odd column events) / all", "{:+.3f}"),
}
STAT_KEYS = tuple(STAT_DOC)


def _percentiles(values: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    if values.size == 0:
        return [float("nan")] * len(qs)
    return [float(v) for v in np.percentile(values, qs)]


def _isolated(x: np.ndarray, y: np.ndarray, t: np.ndarray, width: int, height: int) -> np.ndarray:
    """bool (N,): no other event within ±ISOLATION_PX pixels and ±ISOLATION_US µs (own pixel included).

    Events are put in (pixel, time) key order; for a fixed neighbour offset the query keys are then sorted
    too, so the nine ``searchsorted`` passes walk memory in order.
    """
    t_rel = t - t[0]
    span = np.int64(t_rel[-1]) + 2 * ISOLATION_US + 2
    pix = y.astype(np.int64) * width + x.astype(np.int64)
    key = pix * span + t_rel
    order = np.argsort(key, kind="stable")
    sorted_key = key[order]
    xs, ys, ts = x[order].astype(np.int64), y[order].astype(np.int64), t_rel[order]
    lo_t = np.maximum(ts - ISOLATION_US, 0)
    hi_t = ts + ISOLATION_US
    neighbours = np.zeros(len(t), dtype=np.int64)
    for dy in range(-ISOLATION_PX, ISOLATION_PX + 1):
        for dx in range(-ISOLATION_PX, ISOLATION_PX + 1):
            qx, qy = xs + dx, ys + dy
            ok = (qx >= 0) & (qx < width) & (qy >= 0) & (qy < height)
            q = (qy * width + qx)[ok] * span
            lo = np.searchsorted(sorted_key, q + lo_t[ok], side="left")
            hi = np.searchsorted(sorted_key, q + hi_t[ok], side="right")
            neighbours[ok] += hi - lo
    out = np.empty(len(t), dtype=bool)
    out[order] = neighbours <= 1  # the event itself is counted once (own pixel, dx = dy = 0)
    return out


def _hot_pixels(counts: np.ndarray, spread_us: np.ndarray, duration_s: float) -> np.ndarray:
    """bool (H, W): rate ≥ HOT_MIN_RATE_HZ, ≥ HOT_FACTOR × the mean of its 8 neighbours (+1 event), and
    firing over at least HOT_MIN_SPREAD of the recording (first to last event), unlike a passing edge."""
    padded = np.pad(counts.astype(np.float64), 1)
    h, w = counts.shape
    box = sum(padded[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1))
    valid = np.pad(np.ones_like(counts, dtype=np.float64), 1)
    n_nb = sum(valid[1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dy in (-1, 0, 1) for dx in (-1, 0, 1)) - 1
    neighbour_mean = (box - counts) / n_nb
    return (
        (counts >= HOT_MIN_RATE_HZ * duration_s)
        & (counts >= HOT_FACTOR * (neighbour_mean + 1.0))
        & (spread_us >= HOT_MIN_SPREAD * duration_s * 1e6)
    )


def event_statistics(
    stream_or_path: EventStream | str | os.PathLike[str],
    *,
    max_events: int | None = None,
    **read_options: Any,
) -> dict[str, float]:
    """Sensor-level statistics of an event stream (see :data:`STAT_DOC` for every key and its unit).

    Args:
        stream_or_path: an :class:`EventStream`, an event file (any format :func:`read_events` reads) or a
            synthetic dataset directory (all of it; ``DIR:split[:action]`` selects, see :func:`load_source`;
            each sequence is measured on its own and the results combined, see :func:`aggregate_statistics`),
            or a :class:`Source`.
        max_events: if given, only the first ``max_events`` events are used.
        read_options: passed to the reader for a file path.

    Returns:
        A dict of floats with every key of :data:`STAT_KEYS` (NaN where undefined, e.g. no hot pixels).

    Raises:
        ValueError: the stream is empty or spans no time (naming the source).
    """
    if isinstance(stream_or_path, Source):
        src = stream_or_path
    elif isinstance(stream_or_path, EventStream):
        src = Source("stream", stream_or_path)
    else:
        src = load_source(stream_or_path, **read_options)
    if src.sequences and max_events is None:
        return aggregate_statistics([event_statistics(seq) for seq in src.sequences if _has_span(seq)])
    stream, name = src.stream, src.name
    if max_events is not None:
        stream = stream[: int(max_events)]
    n = len(stream.t)
    if n == 0:
        raise ValueError(f"event_statistics: {name} is an empty event stream (0 events); nothing to measure")
    t = np.asarray(stream.t, dtype=np.int64)
    span_us = int(t[-1] - t[0])
    if span_us <= 0:
        raise ValueError(f"event_statistics: {name}: all {n} events have the same timestamp; duration is 0")
    width, height = int(stream.width), int(stream.height)
    npix = width * height
    x = np.asarray(stream.x, dtype=np.int64)
    y = np.asarray(stream.y, dtype=np.int64)
    p = np.asarray(stream.p)
    pix = y * width + x
    duration_s = span_us * 1e-6
    out: dict[str, float] = {
        "num_events": float(n),
        "duration_s": duration_s,
        "width": float(width),
        "height": float(height),
        "events_per_s": n / duration_s,
        "events_per_pixel_per_s": n / duration_s / npix,
        "on_fraction": float(np.count_nonzero(p > 0)) / n,
    }
    t_rel = t - t[0]
    # fixed 2 ms / 10 ms windows over the whole span
    for win_us, tag in ((2000, "2ms"), (10000, "10ms")):
        nbins = span_us // win_us + 1
        b = t_rel // win_us
        ev_per_bin = np.bincount(b, minlength=nbins)
        key = np.unique(b * npix + pix)
        act_per_bin = np.bincount(key // npix, minlength=nbins)
        full = ev_per_bin[: max(1, span_us // win_us)]  # drop the partial last window
        out[f"active_pixels_{tag}"] = float(np.median(act_per_bin[: len(full)])) / npix
        if tag == "2ms":
            out["window_2ms_median"], out["window_2ms_p10"], out["window_2ms_p90"] = _percentiles(
                full, (50, 10, 90)
            )
            out["events_per_active_pixel_2ms"] = n / len(key)
    if n >= 2048:
        starts = np.arange(0, n - 2047, 2048)
        out["window_2048_span_ms"] = float(np.median(t[starts + 2047] - t[starts])) * 1e-3
        whole = len(starts) * 2048  # consecutive 2048-event windows: the event cloud's P + N per pixel
        _, per_pixel = np.unique((np.arange(whole) // 2048) * npix + pix[:whole], return_counts=True)
        out["events_per_active_pixel_2048"] = whole / per_pixel.size
        out["events_in_busy_pixels_2048"] = float(per_pixel[per_pixel >= 3].sum()) / whole
    else:
        out["window_2048_span_ms"] = float("nan")
        out["events_per_active_pixel_2048"] = float("nan")
        out["events_in_busy_pixels_2048"] = float("nan")
    # same-pixel successive events (t is sorted, so a stable sort by pixel keeps time order)
    order = np.argsort(pix, kind="stable")
    sp, st, spol = pix[order], t[order], p[order]
    same = sp[1:] == sp[:-1]
    intervals_ms = (st[1:] - st[:-1])[same] * 1e-3
    (
        out["same_pixel_interval_ms_p1"],
        out["same_pixel_interval_ms_p10"],
        out["same_pixel_interval_ms_median"],
        out["same_pixel_interval_ms_p90"],
    ) = _percentiles(intervals_ms, (1, 10, 50, 90))
    flips = (spol[1:] != spol[:-1])[same]
    out["polarity_flip_fraction"] = float(flips.mean()) if flips.size else float("nan")
    iso = _isolated(x, y, t, width, height)
    out["isolated_fraction"] = float(iso.mean())
    out["isolated_rate_hz_per_pixel"] = float(iso.sum()) / duration_s / npix
    counts = np.bincount(pix, minlength=npix).reshape(height, width)
    first = np.r_[True, ~same]  # sp sorted by pixel: run starts and ends
    last = np.r_[~same, True]
    spread = np.zeros(npix, dtype=np.int64)
    spread[sp[first]] = st[last] - st[first]
    hot = _hot_pixels(counts, spread.reshape(height, width), duration_s)
    hot_counts = counts[hot]
    out["hot_pixels"] = float(hot.sum())
    rates = hot_counts / duration_s
    out["hot_pixel_rate_hz_median"] = float(np.median(rates)) if rates.size else float("nan")
    out["hot_pixel_rate_hz_max"] = float(rates.max()) if rates.size else float("nan")
    out["hot_pixel_event_share"] = float(hot_counts.sum()) / n
    out.update(_spectrum(t_rel, span_us))
    col = np.bincount(x & 1, minlength=2)
    out["column_even_odd_imbalance"] = float(col[0] - col[1]) / n
    return out


def _has_span(stream: EventStream) -> bool:
    return len(stream.t) > 1 and int(stream.t[-1]) > int(stream.t[0])


_SUMMED = ("num_events", "duration_s")
_BY_TIME = (
    "window_2ms_median",
    "window_2ms_p10",
    "window_2ms_p90",
    "window_2048_span_ms",
    "active_pixels_2ms",
    "active_pixels_10ms",
    "hot_pixels",
    "hot_pixel_rate_hz_median",
    "hot_pixel_rate_hz_max",
    "spectrum_peak_hz",
    "spectrum_peak_ratio",
    "mains_locking_100hz",
    "mains_locking_120hz",
    "mains_locking_200hz",
    "mains_locking_240hz",
    "spectrum_peak_below_50hz",
    "isolated_rate_hz_per_pixel",
)


def aggregate_statistics(parts: list[dict[str, float]]) -> dict[str, float]:
    """Combine the statistics of several recordings (the sequences of a synthetic dataset).

    Totals are summed and the rates recomputed from them; window, hot-pixel, spectrum and isolated-rate
    statistics are duration-weighted means over the recordings (``hot_pixels`` = mean count per recording:
    each synthetic sequence draws its own hot pixels); per-event statistics (ON fraction, intervals,
    isolated share, flips, ...) are event-weighted means. ``spectrum_peak_hz_median`` is the
    duration-weighted median of the recordings' peaks (a mean of peak frequencies, ``spectrum_peak_hz``,
    mixes 20 Hz motion with 200 Hz flicker into a frequency none of them has). NaNs are left out.
    """
    if not parts:
        raise ValueError("event_statistics: no sequence with events to measure")
    out: dict[str, float] = {k: float(sum(p[k] for p in parts)) for k in _SUMMED}
    out["width"], out["height"] = parts[0]["width"], parts[0]["height"]
    out["events_per_s"] = out["num_events"] / out["duration_s"]
    out["events_per_pixel_per_s"] = out["events_per_s"] / (out["width"] * out["height"])
    t_w = np.array([p["duration_s"] for p in parts])
    e_w = np.array([p["num_events"] for p in parts])
    for key in STAT_KEYS:
        if key in out:
            continue
        values = np.array([p.get(key, float("nan")) for p in parts], dtype=np.float64)
        weights = t_w if key in _BY_TIME else e_w
        ok = np.isfinite(values)
        if not ok.any():
            out[key] = float("nan")
        elif key == "spectrum_peak_hz_median":
            values = np.array([p.get("spectrum_peak_hz", float("nan")) for p in parts], dtype=np.float64)
            ok = np.isfinite(values)
            out[key] = _weighted_median(values[ok], t_w[ok])
        else:
            out[key] = float(np.average(values[ok], weights=weights[ok]))
    return out


def _weighted_median(values: np.ndarray, weights: np.ndarray) -> float:
    """The smallest value whose cumulative weight reaches half the total."""
    order = np.argsort(values, kind="stable")
    cum = np.cumsum(weights[order])
    return float(values[order][np.searchsorted(cum, 0.5 * cum[-1])])


def _spectrum(t_rel: np.ndarray, span_us: int) -> dict[str, float]:
    """Strongest peak of the 1 kHz-binned event-rate spectrum in 20–500 Hz and phase locking at
    :data:`MAINS_HZ`."""
    res: dict[str, float] = {}
    nbins = span_us // 1000 + 1
    if nbins >= 64:
        rate = np.bincount(t_rel // 1000, minlength=nbins).astype(np.float64)
        power = np.abs(np.fft.rfft(rate - rate.mean())) ** 2
        freq = np.fft.rfftfreq(nbins, d=1e-3)
        band = (freq >= 20.0) & (freq <= 500.0)
        if band.any() and power[band].mean() > 0:
            k = np.argmax(np.where(band, power, -1.0))
            res["spectrum_peak_hz"] = float(freq[k])
            res["spectrum_peak_ratio"] = float(power[k] / power[band].mean())
    res.setdefault("spectrum_peak_hz", float("nan"))
    res.setdefault("spectrum_peak_ratio", float("nan"))
    res["spectrum_peak_hz_median"] = res["spectrum_peak_hz"]
    peak = res["spectrum_peak_hz"]
    res["spectrum_peak_below_50hz"] = float(peak < MOTION_BAND_HZ) if np.isfinite(peak) else float("nan")
    ts = t_rel * 1e-6
    for f in MAINS_HZ:
        phase = 2.0 * np.pi * f * ts
        res[f"mains_locking_{int(f)}hz"] = float(np.hypot(np.cos(phase).mean(), np.sin(phase).mean()))
    return res


# ---------------------------------------------------------------------------------------------------------
# sources: event files and synthetic dataset directories


@dataclass(frozen=True, eq=False)
class Source:
    """A named event stream to measure (``name`` is the table column header)."""

    name: str
    stream: EventStream
    sequences: tuple[EventStream, ...] = ()
    """For a synthetic dataset: each sequence on its own (statistics are per sequence, then combined)."""


def _split_spec(spec: str) -> tuple[Path, str | None, str | None]:
    """``DIR[:split[:action]]`` → (dir, split, action); a plain path that exists wins over the syntax."""
    path = Path(spec)
    if path.exists() or ":" not in spec:
        return path, None, None
    base, _, rest = spec.partition(":")
    split, _, action = rest.partition(":")
    return Path(base), split or None, action or None


def _read_shard_sequences(shard: Path, action_index: int | None) -> tuple[list[np.ndarray], int, int]:
    """Events of every sequence of one shard (optionally one action), times made local to each sequence."""
    import h5py

    from ev2hands._hdf5 import check_hdf5_self_contained

    parts = []
    try:
        with h5py.File(shard, "r") as f:
            check_hdf5_self_contained(f, shard)
            cam = f["camera"]
            width, height = int(cam.attrs["width"]), int(cam.attrs["height"])
            offsets = f["sequences/event_offset"][()]
            actions = f["sequences/action"][()]
            starts = f["sequences/t_start_us"][()]
            durations = f["sequences/duration_us"][()]
            ev = f["events"]
            for s in range(len(actions)):
                if action_index is not None and int(actions[s]) != action_index:
                    continue
                lo, hi = int(offsets[s]), int(offsets[s + 1])
                arr = np.empty(hi - lo, dtype=[("x", "u2"), ("y", "u2"), ("t", "i8"), ("p", "i1")])
                for k in ("x", "y", "t", "p"):
                    arr[k] = ev[k][lo:hi]
                arr["t"] -= int(starts[s])
                parts.append((arr, int(durations[s])))
    except (OSError, KeyError) as err:
        raise ValueError(f"{shard}: not a readable ev2hands synthetic shard ({err})") from err
    return parts, width, height  # type: ignore[return-value]


def _dataset_stream(
    root: Path, split: str | None, action: str | None
) -> tuple[EventStream, tuple[EventStream, ...]]:
    import json

    manifest_path = root / "manifest.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError) as err:
        raise ValueError(f"{manifest_path}: cannot read the synthetic dataset manifest ({err})") from err
    splits = manifest.get("splits", {})
    if split is not None and split not in splits:
        raise ValueError(f"{root}: unknown split {split!r}; the manifest has {sorted(splits)}")
    actions = list(manifest.get("actions", []))
    action_index = None
    if action is not None:
        if action not in actions:
            raise ValueError(f"{root}: unknown action {action!r}; the manifest has {actions}")
        action_index = actions.index(action)
    files = [f for s, names in splits.items() if split in (None, s) for f in names]
    chunks, t_base, width, height = [], 0, 0, 0
    for name in files:
        parts, width, height = _read_shard_sequences(root / name, action_index)
        for arr, dur in parts:  # sequences laid end to end, without the gaps between them
            arr["t"] += t_base
            chunks.append(arr)
            t_base += dur
    if not chunks:
        raise ValueError(f"{root}: no sequences for split={split!r}, action={action!r}")
    ev = np.concatenate(chunks)
    whole = EventStream.from_arrays(
        ev["x"], ev["y"], ev["t"], ev["p"], width, height, source=str(root), validate=False
    )
    bounds = np.cumsum([0] + [len(c) for c in chunks])
    return whole, tuple(whole[int(a) : int(b)] for a, b in itertools.pairwise(bounds))


def load_source(spec: str | os.PathLike[str], **read_options: Any) -> Source:
    """An event file or a synthetic dataset directory (``DIR``, ``DIR:split``, ``DIR:split:action``).

    Raises:
        ValueError: unreadable file or directory, unknown split or action (naming it).
    """
    path, split, action = _split_spec(os.fspath(spec))
    if path.is_dir():
        if not (path / "manifest.json").is_file():
            raise ValueError(f"{path}: a directory but not a synthetic dataset (no manifest.json)")
        name = path.name + "".join(f":{s}" for s in (split, action) if s)
        whole, sequences = _dataset_stream(path, split, action)
        return Source(name, whole, sequences)
    from ev2hands.events.readers import read_events

    name = f"{path.parent.name}/{path.name}" if path.parent.name else path.name
    return Source(name, read_events(path, relative_time=True, **read_options))


def dataset_sources(root: str | os.PathLike[str], per: str) -> list[str]:
    """Source specs of a dataset directory, one per split (``per="split"``) or per split and action."""
    import json

    root = Path(root)
    manifest = json.loads((root / "manifest.json").read_text())
    if per == "split":
        return [f"{root}:{s}" for s, files in manifest["splits"].items() if files]
    if per == "action":
        out = []
        for shard in manifest.get("shards", []):
            for a in shard.get("actions", []):
                spec = f"{root}:{shard['split']}:{a}"
                if spec not in out:
                    out.append(spec)
        return out
    raise ValueError(f"per must be 'split' or 'action', got {per!r}")


# ---------------------------------------------------------------------------------------------------------
# output


def _fmt(key: str, value: float) -> str:
    if value is None or (isinstance(value, float) and np.isnan(value)):
        return "–"
    return STAT_DOC[key][1].format(value) if key in STAT_DOC else f"{value:.4g}"


def format_table(columns: dict[str, dict[str, float]]) -> str:
    """Plain-text table: a row per statistic, a column per source."""
    names = list(columns)
    label_w = max(len(STAT_DOC[k][0]) for k in STAT_KEYS)
    widths = [max(len(n), 10) for n in names]
    lines = [" " * label_w + "  " + "  ".join(n.rjust(w) for n, w in zip(names, widths))]
    for k in STAT_KEYS:
        cells = [_fmt(k, columns[n].get(k, float("nan"))).rjust(w) for n, w in zip(names, widths)]
        lines.append(STAT_DOC[k][0].ljust(label_w) + "  " + "  ".join(cells))
    return "\n".join(lines)


def format_markdown(columns: dict[str, dict[str, float]]) -> str:
    """Markdown table: a row per statistic, a column per source."""
    names = list(columns)
    lines = ["| statistic | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for k in STAT_KEYS:
        cells = [_fmt(k, columns[n].get(k, float("nan"))) for n in names]
        lines.append(f"| {STAT_DOC[k][0].strip()} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def event_frame(stream: EventStream, window_us: int = 10_000, t_start_us: int | None = None) -> np.ndarray:
    """An RGB ``(H, W, 3)`` uint8 frame of the events in ``[t_start, t_start + window_us)`` µs.

    White background, ON red, OFF blue (the last event of a pixel wins). ``t_start_us=None`` picks the
    window with the median event count among the full windows, so the frame shows typical activity.
    """
    t = np.asarray(stream.t, dtype=np.int64)
    img = np.full((stream.height, stream.width, 3), 255, dtype=np.uint8)
    if t.size == 0:
        return img
    if t_start_us is None:
        b = (t - t[0]) // window_us
        counts = np.bincount(b)
        full = counts[:-1] if len(counts) > 1 else counts
        k = int(np.argsort(full, kind="stable")[len(full) // 2])
        t_start_us = int(t[0]) + k * window_us
    lo, hi = np.searchsorted(t, [t_start_us, t_start_us + window_us], side="left")
    xs, ys, ps = stream.x[lo:hi].astype(np.int64), stream.y[lo:hi].astype(np.int64), stream.p[lo:hi]
    img[ys, xs] = np.where((ps > 0)[:, None], np.array([220, 30, 30]), np.array([30, 60, 220])).astype(
        np.uint8
    )
    return img


def frames_panel(sources: list[Source], window_us: int = 10_000, height: int = 260) -> np.ndarray:
    """Frames of every source side by side (each scaled to ``height`` rows, nearest neighbour), RGB uint8."""
    tiles = []
    for src in sources:
        img = event_frame(src.stream, window_us)
        scale = height / img.shape[0]
        rows = np.minimum((np.arange(height) / scale).astype(int), img.shape[0] - 1)
        new_w = max(1, round(img.shape[1] * scale))
        cols = np.minimum((np.arange(new_w) / scale).astype(int), img.shape[1] - 1)
        tiles.append(img[rows][:, cols])
        tiles.append(np.full((height, 6, 3), 80, dtype=np.uint8))
    return np.concatenate(tiles[:-1], axis=1)
