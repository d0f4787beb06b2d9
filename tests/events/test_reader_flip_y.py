"""``flip_y=True``: files with a bottom-left pixel origin (jAER, EDAT24 DAVIS240C) read top-left."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ev2hands.events.readers import iter_event_chunks, read_events, write_events
from ev2hands.events.stream import EventStream
from ev2hands.paths import CONF_DIR


def _stream() -> EventStream:
    rng = np.random.default_rng(0)
    n = 500
    return EventStream(
        rng.integers(0, 240, n).astype(np.uint16), rng.integers(0, 180, n).astype(np.uint16),
        np.sort(rng.integers(0, 10_000, n)).astype(np.int64), rng.choice(np.array([-1, 1], np.int8), n),
        240, 180, rng.integers(0, 4, n).astype(np.uint8),
    )  # fmt: skip


@pytest.mark.parametrize("suffix", [".npz", ".h5", ".txt"])
def test_flip_y_maps_rows_and_keeps_everything_else(tmp_path: Path, suffix: str) -> None:
    stream = _stream()
    path = tmp_path / f"rec{suffix}"
    write_events(path, stream)
    flipped = read_events(path, flip_y=True)
    np.testing.assert_array_equal(flipped.y, 179 - stream.y.astype(np.int64))
    plain = read_events(path)
    for name in ("x", "t", "p"):
        np.testing.assert_array_equal(getattr(flipped, name), getattr(plain, name))
    chunks = list(iter_event_chunks(path, chunk_events=64, flip_y=True))
    np.testing.assert_array_equal(np.concatenate([c.y for c in chunks]), flipped.y)
    if suffix != ".txt":  # the npy/HDF5 format option does the same
        np.testing.assert_array_equal(read_events(path, y_origin="bottom").y, flipped.y)


def test_flip_y_must_be_a_boolean(tmp_path: Path) -> None:
    path = tmp_path / "rec.npz"
    write_events(path, _stream())
    with pytest.raises(ValueError, match=r"rec.npz: flip_y must be true or false, got 'yes'"):
        read_events(path, flip_y="yes")


def test_edat24_davis240c_recording_reads_top_left(real_events_dir: Path) -> None:
    path = real_events_dir / "edat24_place_davis240c" / "place_example_events.npy"
    raw = np.load(path)  # (4, N) int32 rows x, y, t, p with y = 0 the bottom row (jAER)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        stream = read_events(path, width=240, height=180, flip_y=True)
    assert len(stream) == raw.shape[1] == 221_217
    np.testing.assert_array_equal(stream.y, 179 - raw[1])  # row = 179 - y, as the recording's README says
    np.testing.assert_array_equal(stream.x, raw[0])


def test_predict_input_flip_y_reaches_the_reader() -> None:
    from ev2hands.predict.cli import input_overrides, recording_source

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        default = compose(config_name="predict", overrides=["input=x.npy", "ckpt_path=x"])
        flipped = compose(
            config_name="predict",
            overrides=input_overrides(["input.flip_y=true", "input=x.npy", "ckpt_path=x"]),
        )
    assert recording_source(OmegaConf.to_container(default)["input"]) == ("x.npy", {})
    assert recording_source(OmegaConf.to_container(flipped)["input"]) == ("x.npy", {"flip_y": True})
    assert input_overrides(["input=a b.npy", "ckpt_path=x"]) == ["input=a b.npy", "ckpt_path=x"]


def test_predict_run_hands_flip_y_and_the_path_to_track_recording(monkeypatch: pytest.MonkeyPatch) -> None:
    import ev2hands.predict.api as api
    from ev2hands.predict.cli import input_overrides, run

    calls: list[tuple[str, dict]] = []

    class _Result:
        def summary(self) -> str:
            return "ok"

    def fake_track(path: str, *args: object, read_options: dict, **kwargs: object) -> _Result:
        calls.append((path, read_options))
        return _Result()

    monkeypatch.setattr(api, "track_recording", fake_track)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        for overrides in (["input=r.npy"], ["input=r.npy", "input.flip_y=true"]):
            run(compose(config_name="predict", overrides=input_overrides([*overrides, "ckpt_path=c"])))
    assert calls == [("r.npy", {}), ("r.npy", {"flip_y": True})]
