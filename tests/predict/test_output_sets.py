"""A run's outputs are one set: a predict killed over an earlier run's folder is refused, never read as a
mix of two runs; stale temporaries of the killed run are cleaned (issue 18 §5)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from ev2hands.events.readers import write_events
from ev2hands.predict import Tracker, load_predictions, track_recording
from ev2hands.predict.outputs import COMPLETION_RECORD, check_output_set, write_predictions_npz

from .conftest import FakeNet, make_stream

REPO = Path(__file__).resolve().parents[2]
EC = {"name": "ec", "num_points": 64, "counts": "raw"}


def _tracker() -> Tracker:
    return Tracker(FakeNet(), EC, batch_size=16)


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("recs")
    a, b = root / "a.h5", root / "b.h5"
    write_events(a, make_stream(duration_us=30_000, rate_per_ms=1000, seed=1))
    write_events(b, make_stream(duration_us=45_000, rate_per_ms=1000, seed=2))
    return a, b


def test_a_complete_run_loads_and_lists_every_file(recordings, tmp_path) -> None:
    out = track_recording(recordings[0], output_dir=tmp_path, tracker=_tracker(), table="csv", progress=False)
    record = check_output_set(tmp_path)
    assert record["run_id"] == out.run_id and out.completion == tmp_path / COMPLETION_RECORD
    assert sorted(record["files"]) == ["predictions.csv", "predictions.npz", "summary.json", "video.gif"]
    assert all(e["size"] == (tmp_path / n).stat().st_size for n, e in record["files"].items())
    pred = load_predictions(out.predictions)
    assert pred["meta"]["run_id"] == out.run_id
    assert json.loads((tmp_path / "summary.json").read_text())["run_id"] == out.run_id


def _killed_predict(recording: Path, output_dir: Path) -> subprocess.CompletedProcess:
    """A predict process that gets SIGKILL while it writes the video (after the table)."""
    script = textwrap.dedent(f"""
        import os, signal
        import ev2hands.predict.video as video
        from ev2hands._atomic import atomic_write
        from ev2hands.predict import Tracker, track_recording
        from tests.predict.conftest import FakeNet

        def killed_while_writing(path, frames, fps=25.0):
            def write(tmp):
                tmp.write_bytes(b"GIF89a half a video")
                os.kill(os.getpid(), signal.SIGKILL)
            atomic_write(path, write)

        video.write_video = killed_while_writing
        tracker = Tracker(FakeNet(), {EC!r}, batch_size=16)
        track_recording({str(recording)!r}, output_dir={str(output_dir)!r}, tracker=tracker, table="csv",
                        progress=False)
    """)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(REPO / "src"), str(REPO)])}
    return subprocess.run([sys.executable, "-c", script], cwd=REPO, env=env, capture_output=True, timeout=120)


def test_predict_killed_over_an_earlier_run_is_refused_then_a_rerun_loads(recordings, tmp_path) -> None:
    first = track_recording(
        recordings[0], output_dir=tmp_path, tracker=_tracker(), video=None, progress=False
    )
    old_npz = (tmp_path / "predictions.npz").read_bytes()
    old_summary = (tmp_path / "summary.json").read_text()
    assert load_predictions(first.predictions)["meta"]["run_id"] == first.run_id

    killed = _killed_predict(recordings[1], tmp_path)
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()[-2000:]
    # the state: a new predictions.csv beside the old predictions.npz and summary.json
    assert (tmp_path / "predictions.csv").is_file()
    assert (tmp_path / "predictions.npz").read_bytes() == old_npz
    assert (tmp_path / "summary.json").read_text() == old_summary
    leftovers = sorted(p.name for p in tmp_path.glob(".video.gif.*.tmp.gif"))
    assert len(leftovers) == 1  # the killed writer's temporary
    assert not (tmp_path / COMPLETION_RECORD).exists()
    with pytest.raises(ValueError, match=r"incomplete output set: no completion\.json.*did not finish"):
        load_predictions(tmp_path / "predictions.npz")
    with pytest.raises(ValueError, match="incomplete output set"):
        check_output_set(tmp_path)

    again = track_recording(
        recordings[1], output_dir=tmp_path, tracker=_tracker(), video=None, progress=False
    )
    pred = load_predictions(again.predictions)
    assert pred["meta"]["run_id"] == again.run_id != first.run_id
    assert pred["meta"]["input"] == str(recordings[1])
    assert not list(tmp_path.glob(".video.gif.*"))  # the dead process's temporary is removed


def test_a_file_of_another_run_in_a_complete_set_is_a_mix(recordings, tmp_path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    track_recording(recordings[0], output_dir=a, tracker=_tracker(), table="csv", video=None, progress=False)
    track_recording(recordings[1], output_dir=b, tracker=_tracker(), table="csv", video=None, progress=False)
    (a / "predictions.csv").write_bytes((b / "predictions.csv").read_bytes())
    with pytest.raises(ValueError, match=r"mix of two runs: predictions\.csv is not the file run"):
        load_predictions(a / "predictions.npz")
    (a / "predictions.npz").write_bytes((b / "predictions.npz").read_bytes())
    with pytest.raises(ValueError, match=r"mix of two runs: predictions\.npz comes from run"):
        load_predictions(a / "predictions.npz")
    assert load_predictions(b / "predictions.npz", check_set=False)["meta"]["run_id"]


def test_outputs_the_new_run_does_not_write_are_removed_with_the_old_set(recordings, tmp_path) -> None:
    track_recording(recordings[0], output_dir=tmp_path, tracker=_tracker(), table="csv", progress=False)
    (tmp_path / "recording_notes.txt").write_text("mine")
    track_recording(recordings[1], output_dir=tmp_path, tracker=_tracker(), video=None, progress=False)
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["completion.json", "predictions.npz", "recording_notes.txt", "summary.json"]
    assert sorted(check_output_set(tmp_path)["files"]) == ["predictions.npz", "summary.json"]


def test_a_lone_predictions_file_without_a_run_id_still_loads(tmp_path) -> None:
    from ev2hands.predict.outputs import PredictionAccumulator

    arrays = PredictionAccumulator().arrays()
    write_predictions_npz(tmp_path / "p.npz", arrays, {"stride_us": 1000})
    pred = load_predictions(tmp_path / "p.npz")
    assert len(pred["t_us"]) == 0 and pred["gap_t_us"].shape == (0,) and pred["meta"] == {"stride_us": 1000}
    assert np.array_equal(pred["gap_steps"], np.zeros(0, np.int64))


def test_a_run_refused_for_a_bad_option_leaves_the_earlier_set_complete(recordings, tmp_path) -> None:
    first = track_recording(
        recordings[0], output_dir=tmp_path, tracker=_tracker(), video=None, progress=False
    )
    for bad in ({"meshes": "stl"}, {"table": "xlsx"}, {"video": "video.avi"}):
        with pytest.raises(ValueError, match=r"stl|xlsx|video\.avi"):
            track_recording(recordings[1], output_dir=tmp_path, tracker=_tracker(), progress=False, **bad)
    assert load_predictions(first.predictions)["meta"]["run_id"] == first.run_id


def test_an_edited_record_never_removes_or_reads_files_outside_the_set(recordings, tmp_path) -> None:
    out = tmp_path / "out"
    track_recording(recordings[0], output_dir=out, tracker=_tracker(), video=None, progress=False)
    (out / "notes.txt").write_text("mine")
    (tmp_path / "secret.txt").write_text("outside")
    record = json.loads((out / COMPLETION_RECORD).read_text())
    record["outputs"] += ["notes.txt", "../secret.txt"]
    record["files"]["../secret.txt"] = {"size": 7, "sha256": "0" * 64}
    (out / COMPLETION_RECORD).write_text(json.dumps(record))
    with pytest.raises(ValueError, match=r"'\.\./secret\.txt' lies outside"):
        check_output_set(out)
    track_recording(recordings[1], output_dir=out, tracker=_tracker(), video=None, progress=False)
    assert (out / "notes.txt").read_text() == "mine" and (tmp_path / "secret.txt").exists()
    assert sorted(check_output_set(out)["files"]) == ["predictions.npz", "summary.json"]
