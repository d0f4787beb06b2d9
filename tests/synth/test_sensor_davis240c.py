"""The davis240c sensor preset (calibrated on the real EDAT24 DAVIS240C clip, docs/sim_to_real.md)."""

from __future__ import annotations

import numpy as np
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from ev2hands.paths import CONF_DIR
from ev2hands.synth.dataset.dataset import build_camera
from ev2hands.synth.sensor.config import available_sensors, draw_sensor_params, load_sensor_preset


def test_davis240c_composes_with_the_240x180_camera_and_the_jitter_switch() -> None:
    assert "davis240c" in available_sensors()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(
            "generate", overrides=["sensor=davis240c", "camera.preset=davis240", "+sampling.grid_jitter=1"]
        )
    cfg = OmegaConf.to_container(cfg, resolve=True)
    assert cfg["sensor"]["name"] == "davis240c" and cfg["sampling"]["grid_jitter"] == 1
    camera = build_camera(cfg)
    assert (camera.width, camera.height) == (240, 180)


def test_davis240c_draws_more_background_more_on_events_and_100hz_flicker_than_davis346() -> None:
    d240, d346 = load_sensor_preset("davis240c"), load_sensor_preset("davis346")
    draws = [draw_sensor_params(d240, np.random.SeedSequence([5, k])) for k in range(400)]
    base = [draw_sensor_params(d346, np.random.SeedSequence([5, k])) for k in range(400)]
    shot = np.array([d["shot_noise_hz"] for d in draws])
    assert shot.min() >= 0.05 and shot.max() <= 0.2
    assert np.median(shot) > 2 * np.median([d["shot_noise_hz"] for d in base])
    # C+ below C- in every sequence (the real clip's ON fraction is 0.64)
    assert all(d["threshold_pos"] < d["threshold_neg"] for d in draws)
    flicker = np.array([d["flicker_depth"] > 0 for d in draws])
    assert 0.4 < flicker.mean() < 0.6
    assert {d["flicker_hz"] for d, f in zip(draws, flicker) if f} == {100.0}
    rates = np.array([d["hot_pixel_rate_hz"] for d in draws])
    assert rates.min() >= 60 and rates.max() <= 150
