"""Sensor presets (conf/sensor), per-sequence randomisation, and its record in shards and manifest."""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np
import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import MissingConfigException
from omegaconf import OmegaConf

from ev2hands.paths import CONF_DIR
from ev2hands.synth.dataset.dataset import generate_dataset, plan_dataset, sequence_sensor_params
from ev2hands.synth.dataset.pipeline import EsimConfig
from ev2hands.synth.sensor.config import (
    available_sensors,
    draw_sensor_params,
    load_sensor_preset,
    validate_sensor_config,
)

MICRO = [
    "size=tiny",
    "size.sequences_per_shard=2",
    "size.splits.train.num_sequences=2",
    "size.splits.train.duration_s=0.02",
    "size.splits.val.num_sequences=0",
    "size.splits.test.num_sequences=0",
    "scene.distractors_max=0",
    "progress=false",
]


def _cfg(*overrides: str) -> dict:
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose("generate", overrides=list(overrides))
    return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]


def test_presets_and_default() -> None:
    assert {"ideal", "davis346"} <= set(available_sensors())
    assert _cfg("output_dir=/x")["sensor"]["name"] == "davis346"  # the default
    assert _cfg("output_dir=/x", "sensor=ideal")["sensor"]["name"] == "ideal"
    with pytest.raises(MissingConfigException, match="sensor"):
        _cfg("output_dir=/x", "sensor=davis999")
    with pytest.raises(ValueError, match=r"unknown sensor 'davis999'.*davis346"):
        load_sensor_preset("davis999")


def test_ideal_preset_is_the_plain_esim() -> None:
    ideal = load_sensor_preset("ideal")
    params = draw_sensor_params(ideal, np.random.SeedSequence(3))
    assert params == EsimConfig().simulator_kwargs()


def test_davis346_draws_within_documented_ranges_and_deterministic() -> None:
    preset = load_sensor_preset("davis346")
    rnd = preset["randomize"]
    draws = [draw_sensor_params(preset, np.random.SeedSequence(s)) for s in range(400)]
    assert draws[7] == draw_sensor_params(preset, np.random.SeedSequence(7))
    assert draws[7] != draws[8]
    for key in (
        "threshold_sigma",
        "refractory_us",
        "shot_noise_hz",
        "leak_hz",
        "hot_pixel_fraction",
        "cutoff_hz",
    ):
        lo, hi = rnd[key]
        values = np.array([d[key] for d in draws])
        assert values.min() >= lo - 1 and values.max() <= hi + 1, key
        assert values.max() - values.min() > 0.5 * (hi - lo), key  # spread over the range
    c = np.array([(d["threshold_pos"] * d["threshold_neg"]) ** 0.5 for d in draws])  # = C
    a = np.array([d["threshold_pos"] / d["threshold_neg"] for d in draws])
    assert c.min() >= rnd["threshold"][0] - 1e-9 and c.max() <= rnd["threshold"][1] + 1e-9
    assert a.min() >= rnd["asymmetry"][0] - 1e-9 and a.max() <= rnd["asymmetry"][1] + 1e-9
    flicker = np.array([d["flicker_depth"] > 0 for d in draws])
    assert flicker.mean() == pytest.approx(rnd["flicker_probability"], abs=0.05)
    assert {d["flicker_hz"] for d in draws} == {100.0, 120.0}
    assert all(isinstance(d["refractory_us"], int) for d in draws)


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        ({"shot_noise_hz": float("nan")}, "shot_noise_hz"),
        ({"leak_hz": -0.1}, "leak_hz"),
        ({"threshold_pos": 0.0}, "threshold_pos"),
        ({"refractory_us": 500_000}, "refractory_us"),
        ({"bogus": 1}, r"unknown keys \['bogus'\]"),
        ({"randomize": {"threshold": [0.3, 0.1]}}, r"randomize\.threshold"),
        ({"randomize": {"shot_noise_hz": [0.0, 1.0]}}, r"randomize\.shot_noise_hz"),
        ({"randomize": {"flicker_probability": 2.0}}, "flicker_probability"),
        ({"randomize": {"speed": [1, 2]}}, r"unknown keys \['speed'\]"),
    ],
)
def test_bad_sensor_configs_name_the_key(edit: dict, match: str) -> None:
    preset = load_sensor_preset("davis346")
    preset.update(edit)
    with pytest.raises(ValueError, match=match):
        validate_sensor_config(preset)


def test_bad_sensor_fails_before_any_shard(tmp_path: Path) -> None:
    cfg = _cfg(*MICRO, f"output_dir={tmp_path}", "sensor.leak_hz=-1")
    with pytest.raises(ValueError, match="leak_hz"):
        plan_dataset(cfg)


def test_per_sequence_parameters_recorded_in_shard_and_manifest(tmp_path: Path) -> None:
    cfg = _cfg(*MICRO, f"output_dir={tmp_path}")
    generate_dataset(cfg)
    manifest = json.loads((tmp_path / "manifest.json").read_text())
    (shard,) = manifest["shards"]
    recorded = shard["sensor"]
    plan = plan_dataset(cfg)
    expected = [sequence_sensor_params(cfg, seq) for seq in plan[0].sequences]
    assert recorded == json.loads(json.dumps(expected))
    assert recorded[0] != recorded[1]  # randomised per sequence
    with h5py.File(tmp_path / shard["file"]) as f:
        for key in ("threshold_pos", "refractory_us", "shot_noise_hz", "hot_pixel_fraction", "cutoff_hz"):
            np.testing.assert_allclose(f[f"sequences/sensor/{key}"][()], [e[key] for e in expected])
        assert np.all(f["sequences/sensor/noise_label"][()] == 3)
        label = f["events/label"][()]
    assert np.any(label == 3)  # noise events carry the "no class" label
    assert shard["num_events_by_label"][3] == int(np.count_nonzero(label == 3))
    assert not math.isnan(recorded[0]["threshold_pos"])
