"""Per-hand presence calibration: constructed logits with a known best threshold, storage in checkpoints,
and the tracker reading the calibrated thresholds."""

from __future__ import annotations

import math

import numpy as np
import pytest

from ev2hands.predict.presence import (
    HPARAM_KEY,
    PresenceCalibration,
    calibrate_presence,
    calibration_from_hparams,
)


def _logit(p: float) -> float:
    return math.log(p / (1 - p))


def test_separable_hands_get_the_midpoint_between_the_classes() -> None:
    # left: absent windows at logits -3..-1, present at 2..4 -> the only perfect threshold is midway (0.5)
    # right: an over-confident network (everything > 0): absent at 1..2, present at 5..6 -> midway 3.5
    left = np.r_[np.linspace(-3, -1, 5), np.linspace(2, 4, 20)]
    right = np.r_[np.linspace(1, 2, 5), np.linspace(5, 6, 20)]
    present = np.r_[np.zeros(5, bool), np.ones(20, bool)]
    cal = calibrate_presence(np.stack([left, right], 1), np.stack([present, present], 1))
    assert cal.hands[0]["threshold_logit"] == pytest.approx(0.5)
    assert cal.hands[1]["threshold_logit"] == pytest.approx(3.5)
    assert cal.thresholds[1] == pytest.approx(1 / (1 + math.exp(-3.5)))
    for h in range(2):
        assert cal.hands[h]["balanced_accuracy"] == 1.0 and cal.hands[h]["status"] == "calibrated"
        assert cal.off[h] < cal.thresholds[h] < cal.on[h]
    # the default band: logit +- log(1.5) around the threshold
    assert _logit(cal.on[1]) - 3.5 == pytest.approx(math.log(1.5))


def test_balanced_accuracy_is_not_fooled_by_few_absent_windows() -> None:
    # 95 present windows at logits 1..3 and 5 absent ones at 0..1.2, overlapping the lowest present ones.
    # Plain accuracy is best at "always present" (95 %); balanced accuracy puts the threshold just above
    # the highest absent window: one more absent window costs 0.1, the ~9 present ones below it gain < 0.05.
    present_logits = np.linspace(1.0, 3.0, 95)
    absent_logits = np.linspace(0.0, 1.2, 5)
    logits = np.r_[present_logits, absent_logits]
    present = np.r_[np.ones(95, bool), np.zeros(5, bool)]
    cal = calibrate_presence(np.stack([logits, logits], 1), np.stack([present, present], 1))
    theta = cal.hands[0]["threshold_logit"]
    above = present_logits[present_logits > 1.2]
    assert theta == pytest.approx(0.5 * (1.2 + above.min()))
    tpr, fpr = (present_logits >= theta).mean(), (absent_logits >= theta).mean()
    assert fpr == 0.0 and tpr == pytest.approx(above.size / 95)
    assert cal.hands[0]["balanced_accuracy"] == pytest.approx(0.5 * (tpr + 1.0))
    plain_accuracy = (tpr * 95 + 5) / 100
    assert plain_accuracy < 0.95  # the always-present answer plain accuracy would pick


def test_fpr_rule_keeps_phantom_hands_under_the_bound() -> None:
    rng = np.random.default_rng(0)
    absent = rng.normal(-1.0, 1.0, 400)
    present_l = rng.normal(2.0, 1.0, 400)
    logits = np.r_[absent, present_l]
    labels = np.r_[np.zeros(400, bool), np.ones(400, bool)]
    cal = calibrate_presence(
        np.stack([logits, logits], 1), np.stack([labels, labels], 1), rule="fpr", max_false_positive_rate=0.05
    )
    theta = cal.hands[0]["threshold_logit"]
    assert (absent >= theta).mean() <= 0.05
    # the lowest such threshold: one candidate lower lets in a 21st absent window (> 5 % of 400)
    assert (absent >= theta).sum() == 20
    assert cal.max_false_positive_rate == 0.05 and cal.rule == "fpr"


def test_a_hand_without_absent_windows_keeps_the_default() -> None:
    logits = np.stack([np.linspace(-2, 2, 10), np.linspace(1, 3, 10)], 1)
    present = np.stack([np.r_[np.zeros(5, bool), np.ones(5, bool)], np.ones(10, bool)], 1)
    cal = calibrate_presence(logits, present)
    assert cal.hands[1]["status"].startswith("kept the default 0.5")
    assert cal.thresholds[1] == pytest.approx(0.5)
    assert cal.on[1] == pytest.approx(0.6) and cal.off[1] == pytest.approx(0.4)
    assert cal.hands[0]["status"] == "calibrated"


def test_bad_inputs_are_refused() -> None:
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        calibrate_presence(np.zeros((4, 3)), np.zeros((4, 3), bool))
    with pytest.raises(ValueError, match="rule"):
        calibrate_presence(np.zeros((4, 2)), np.zeros((4, 2), bool), rule="accuracy")
    with pytest.raises(ValueError, match="boolean"):
        calibrate_presence(np.zeros((4, 2)), np.full((4, 2), 2))


def test_round_trip_and_malformed_checkpoint_field() -> None:
    cal = calibrate_presence(np.array([[-1.0, -2.0], [1.0, 2.0]]), np.array([[0, 0], [1, 1]], bool))
    back = calibration_from_hparams({HPARAM_KEY: cal.to_dict()})
    assert back is not None and back.thresholds == pytest.approx(cal.thresholds) and back.on == cal.on
    assert calibration_from_hparams({}) is None
    bad = {**cal.to_dict(), "on": [0.2, 0.9]}  # left on below its off
    field = r"model\.ckpt: field 'hyper_parameters\.presence_calibration'.*left"
    with pytest.raises(ValueError, match=field):
        calibration_from_hparams({HPARAM_KEY: bad}, "model.ckpt")
    with pytest.raises(ValueError, match=r"thresholds: expected two probabilities"):
        PresenceCalibration.from_dict({**cal.to_dict(), "thresholds": [0.5]})


def _tiny_checkpoint(tmp_path, calibration=None):
    from ev2hands.model import build_network
    from ev2hands.training.checkpoint import save_network_checkpoint

    config = {"name": "ev2hands", "size": "small"}
    path = save_network_checkpoint(
        tmp_path / "net.ckpt", build_network(config), {"name": "ec", "num_points": 256}, net_config=config
    )
    if calibration is not None:
        from ev2hands.calibrate_presence import write_calibrated_checkpoint

        path = write_calibrated_checkpoint(path, tmp_path / "calibrated.ckpt", calibration)
    return path


def test_tracker_reads_per_hand_thresholds_from_a_calibrated_checkpoint(tmp_path) -> None:
    from ev2hands.predict import Tracker

    cal = PresenceCalibration((0.3, 0.8), (0.35, 0.85), (0.25, 0.75), "balanced_accuracy")
    plain = Tracker.from_checkpoint(_tiny_checkpoint(tmp_path), presence_on=None, presence_off=None)
    assert (plain.presence_on, plain.presence_off) == (0.6, 0.4)
    tracker = Tracker.from_checkpoint(_tiny_checkpoint(tmp_path, cal.to_dict()))
    assert tracker.presence_on == (0.35, 0.85) and tracker.presence_off == (0.25, 0.75)
    # explicit thresholds win over the checkpoint's
    assert (
        Tracker.from_checkpoint(_tiny_checkpoint(tmp_path, cal.to_dict()), presence_on=0.7).presence_on == 0.7
    )
    # per hand: p = 0.5 turns the left hand on (0.35) but not the right (0.85)
    prob = np.full((3, 2), 0.5)
    state = tracker._hysteresis(prob, np.ones(3, bool))
    assert state[:, 0].all() and not state[:, 1].any()


def test_calibrate_presence_command_on_a_dataset_writes_the_thresholds_the_tracker_uses(tmp_path) -> None:
    """``ev2hands.calibrate_presence`` on a tiny dataset (left hand absent in one validation sequence, right
    always present): JSON and calibrated checkpoint agree with a direct calibration of the same logits."""
    import json

    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from ev2hands.calibrate_presence import OUTPUT_FILE, calibrate, split_presence_logits
    from ev2hands.paths import CONF_DIR
    from ev2hands.predict import Tracker
    from ev2hands.training.run import checkpoint_module_and_data
    from tests.data.conftest import ShardSpec, write_dataset

    root = write_dataset(tmp_path / "data", {
        "train": [ShardSpec(seed=1, duration_us=6000)],
        "val": [ShardSpec(seed=3, duration_us=8000)],
        "test": [ShardSpec(seed=4, duration_us=6000)],
    })  # fmt: skip
    ckpt = _tiny_checkpoint(tmp_path)
    out = tmp_path / "cal"
    GlobalHydra.instance().clear()
    try:
        with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
            cfg = compose("calibrate_presence", overrides=[
                f"ckpt_path={ckpt}", f"data.root={root}", "data.num_workers=0", "data.batch_size=2",
                f"output_dir={out}", f"write_checkpoint={tmp_path / 'calibrated.ckpt'}",
                "min_balanced_accuracy=0",  # an untrained network: calibrate whatever its head separates
            ])  # fmt: skip
    finally:
        GlobalHydra.instance().clear()
    written = calibrate(cfg)
    saved = json.loads((out / OUTPUT_FILE).read_text())
    assert saved == written
    logits, present = split_presence_logits(*checkpoint_module_and_data(cfg), "val")
    assert present[:, 0].any() and not present[:, 0].all() and present[:, 1].all()
    direct = calibrate_presence(logits, present, min_balanced_accuracy=0.0)
    assert saved["thresholds"] == pytest.approx(list(direct.thresholds))
    assert saved["hands"][0]["status"] == "calibrated"
    assert saved["hands"][1]["status"].startswith("kept the default")  # no absent right-hand windows
    assert saved["source"]["split"] == "val" and saved["source"]["num_windows"] == len(logits)
    tracker = Tracker.from_checkpoint(tmp_path / "calibrated.ckpt")
    assert tracker.presence_on == pytest.approx(tuple(saved["on"]))
    assert tracker.presence_off == pytest.approx(tuple(saved["off"]))


def test_an_uninformative_presence_head_keeps_the_default() -> None:
    """Logits that do not depend on presence (a saturated head): the best balanced accuracy is ~0.5, and a
    threshold fitted to that noise would switch the hand off; the default is kept and the status says so."""
    rng = np.random.default_rng(1)
    logits = rng.normal(5.0, 0.3, (400, 2))
    present = rng.random((400, 2)) < 0.5
    cal = calibrate_presence(logits, present)
    for h in range(2):
        assert cal.thresholds[h] == pytest.approx(0.5)
        assert "does not separate" in cal.hands[h]["status"]
        assert cal.hands[h]["balanced_accuracy"] < 0.6
    # the fpr rule still honours its bound (the user asked for it), whatever the head
    fpr_cal = calibrate_presence(logits, present, rule="fpr", max_false_positive_rate=0.1)
    theta = fpr_cal.hands[0]["threshold_logit"]
    assert (logits[~present[:, 0], 0] >= theta).mean() <= 0.1 and fpr_cal.hands[0]["status"] == "calibrated"


def test_predict_config_thresholds_as_hydra_lists_reach_the_tracker() -> None:
    """``presence.on_threshold=[0.55,0.7]`` on the command line: a ListConfig, read as (left, right)."""
    from omegaconf import OmegaConf

    from ev2hands.predict.presence import hysteresis_pair

    node = OmegaConf.create({"on": [0.55, 0.7], "off": 0.3, "none": None})
    assert hysteresis_pair(node.on, 0.6, "presence_on") == (0.55, 0.7)
    assert hysteresis_pair(node.off, 0.4, "presence_off") == 0.3
    assert hysteresis_pair(node.none, 0.4, "presence_off") == 0.4
    with pytest.raises(ValueError, match="presence_on: expected a probability or two"):
        hysteresis_pair([0.1, 0.2, 0.3], 0.6, "presence_on")
