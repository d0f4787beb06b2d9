"""The shipped model on the shared real recordings (slow; skipped without the shared folder).

The one-hand recording (EDAT24 DAVIS240C) is read with ``flip_y=True`` and must get the label-free
agreement in ``summary.json``. Issue 17's goals for the shipped model are asserted as strict xfails while
the shipped model misses them (the numbers it gives are in docs/benchmarks.md, "Real recordings").
"""

from __future__ import annotations

import json

import pytest

from ev2hands.predict import load_predictions, track_recording
from ev2hands.pretrained import pretrained_checkpoint

EDAT24 = ("edat24_place_davis240c", "place_example_events.npy")
HAND_FREE = (
    ("davis346_newtons_cradle", "demo-01.aedat4"),
    ("davis346_traffic", "sample.aedat4"),
    ("dvxplorer_person", "sample.aedat4"),
    ("prophesee_gen4_evt3_driving", "evt3_sample.raw"),
)
GOALS_UNMET = (
    "The shipped model (pretrain_cpu, six pieces, normalised counts since piece 7, synthetic data only; "
    "docs/pretrained.md) on these recordings: a hand present in 71.6 % of the hand-free recordings' valid "
    "steps (Newton's cradle 100 %, DVXplorer person 67.3 %); on EDAT24 one hand present at 29.6 %, both at "
    "1.1 %, lift 1.09x the constant's, 0.0 % wild; its segmentation calls a median 65 % of the EDAT24 points "
    "background. Strict: a model meeting issue 17's goals turns this into a failure; remove the mark then."
)


def _track(path, out, **read_options):
    res = track_recording(path, pretrained_checkpoint(), out, video=None, progress=False,
                          read_options=read_options)  # fmt: skip
    return res, load_predictions(out / "predictions.npz"), json.loads((out / "summary.json").read_text())


@pytest.fixture(scope="module")
def edat24(real_events_dir, tmp_path_factory):
    path = real_events_dir.joinpath(*EDAT24)
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    return _track(path, tmp_path_factory.mktemp("edat24"), flip_y=True)


@pytest.mark.slow
def test_edat24_summary_has_the_agreement(edat24) -> None:
    res, pred, summary = edat24
    a = summary["agreement"]
    assert summary["intrinsics"] == "guessed" and summary["recording_camera"]["width"] == 240
    assert a["present_steps"] == int((pred["valid"] & pred["present"].any(1)).sum()) > 0
    assert a["measured_steps"] == a["present_steps"]  # a 2 s recording: every step measured
    assert 0 <= a["wild_pct"] <= 100 and a["lift_mean"] > 0 and a["constant_lift_mean"] > 0
    assert "the shipped pretrained model" in summary["model"] and res.agreement == a


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=AssertionError, reason=GOALS_UNMET)
def test_edat24_meets_issue_17_goals(edat24) -> None:
    _, pred, summary = edat24
    valid, present = pred["valid"], pred["present"]
    a = summary["agreement"]
    assert present[valid].any(1).mean() >= 0.8 and present[valid].all(1).mean() <= 0.3
    assert a["lift_mean"] >= 1.5 * a["constant_lift_mean"] and a["wild_pct"] <= 1.0


@pytest.mark.slow
@pytest.mark.xfail(strict=True, raises=AssertionError, reason=GOALS_UNMET)
def test_hand_free_recordings_meet_issue_17_goals(real_events_dir, tmp_path) -> None:
    shares, steps = [], []
    for folder, name in HAND_FREE:
        path = real_events_dir / folder / name
        if not path.is_file():
            pytest.skip(f"{path} is absent")
        _, pred, _ = _track(path, tmp_path / folder)
        valid = pred["valid"]
        shares.append(float(pred["present"][valid].any(1).mean()))
        steps.append(int(valid.sum()))
    overall = sum(s * n for s, n in zip(shares, steps, strict=True)) / sum(steps)
    assert overall <= 0.10 and max(shares) <= 0.25
