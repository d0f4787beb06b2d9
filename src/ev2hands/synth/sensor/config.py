"""Sensor presets (``conf/sensor/*.yaml``) and per-sequence domain randomisation of the sensor model.

A sensor config node has the nominal :class:`~ev2hands.synth.sensor.esim.EventSimulator` parameters
(:data:`SENSOR_KEYS`) plus ``name`` and ``randomize``, a mapping of per-sequence draws:

* ``threshold: [lo, hi]`` — mean contrast threshold ``C`` (log units), uniform; with
  ``asymmetry: [lo, hi]`` — ``C+/C−`` ratio ``a``, log-uniform: ``C± = C · a^(±1/2)``.
* ``threshold_sigma``, ``refractory_us``, ``flicker_depth``, ``cutoff_min_fraction``: ``[lo, hi]``, uniform.
* ``shot_noise_hz``, ``leak_hz``, ``hot_pixel_fraction``, ``hot_pixel_rate_hz``, ``cutoff_hz``:
  ``[lo, hi]``, log-uniform (rates spread over orders of magnitude).
* ``flicker_probability: p`` — the sequence has flicker with probability ``p`` (else ``flicker_depth = 0``);
  ``flicker_hz: [100, 120]`` — a choice among the listed frequencies; the phase is uniform in [0, 2π).

A key not in ``randomize`` keeps its nominal value. The draws come from their own seed stream, so the scene
and the simulator noise of a sequence are the same with or without randomisation.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "RANDOMIZE_KEYS",
    "SENSOR_KEYS",
    "available_sensors",
    "draw_sensor_params",
    "load_sensor_preset",
    "validate_sensor_config",
]

SENSOR_KEYS: dict[str, Any] = {
    "threshold_pos": 0.4,
    "threshold_neg": 0.4,
    "refractory_us": 0,
    "threshold_sigma": 0.0,
    "shot_noise_hz": 0.0,
    "leak_hz": 0.0,
    "cutoff_hz": 0.0,
    "cutoff_min_fraction": 0.05,
    "flicker_hz": 0.0,
    "flicker_depth": 0.0,
    "flicker_phase": 0.0,
    "hot_pixel_fraction": 0.0,
    "hot_pixel_rate_hz": 0.0,
    "refractory_noise": False,
    "noise_label": None,
    "log_eps": 1e-4,
}
"""Every simulator parameter with its ideal (plain ESIM) default."""

_UNIFORM = ("threshold_sigma", "refractory_us", "flicker_depth", "cutoff_min_fraction")
_LOG_UNIFORM = ("shot_noise_hz", "leak_hz", "hot_pixel_fraction", "hot_pixel_rate_hz", "cutoff_hz")
RANDOMIZE_KEYS = ("threshold", "asymmetry", *_UNIFORM, *_LOG_UNIFORM, "flicker_probability", "flicker_hz")


def _conf_dir() -> Path:
    from ev2hands.paths import CONF_DIR

    return Path(CONF_DIR) / "sensor"


def available_sensors() -> list[str]:
    """Names of the presets in ``conf/sensor/``."""
    return sorted(p.stem for p in _conf_dir().glob("*.yaml"))


def load_sensor_preset(name: str) -> dict[str, Any]:
    """The ``conf/sensor/<name>.yaml`` preset as a plain dict; an unknown name lists the known ones."""
    from omegaconf import OmegaConf

    known = available_sensors()
    if name not in known:
        raise ValueError(f"unknown sensor {name!r}; known sensors (conf/sensor/): {known}")
    return OmegaConf.to_container(OmegaConf.load(_conf_dir() / f"{name}.yaml"), resolve=True)  # type: ignore[return-value]


def _range(node: Mapping[str, Any], key: str, positive: bool) -> tuple[float, float]:
    value = node[key]
    if not (isinstance(value, (list, tuple)) and len(value) == 2):
        raise ValueError(f"sensor.randomize.{key}: expected a range [lo, hi], got {value!r}")
    lo, hi = float(value[0]), float(value[1])
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or lo < 0 or (positive and lo <= 0):
        need = "0 < lo <= hi" if positive else "0 <= lo <= hi"
        raise ValueError(f"sensor.randomize.{key}: expected finite {need}, got [{lo}, {hi}]")
    return lo, hi


def validate_sensor_config(sensor: Mapping[str, Any]) -> None:
    """Check keys and ranges of a sensor node (clear errors naming the key); simulator values are checked
    again by :class:`EventSimulator` for every drawn sequence."""
    unknown = sorted(set(sensor) - set(SENSOR_KEYS) - {"name", "randomize"})
    if unknown:
        raise ValueError(f"sensor config: unknown keys {unknown}; valid keys are {sorted(SENSOR_KEYS)}")
    rnd = sensor.get("randomize") or {}
    bad = sorted(set(rnd) - set(RANDOMIZE_KEYS))
    if bad:
        raise ValueError(f"sensor.randomize: unknown keys {bad}; valid keys are {list(RANDOMIZE_KEYS)}")
    for key in rnd:
        if key == "flicker_probability":
            p = float(rnd[key])
            if not 0.0 <= p <= 1.0:
                raise ValueError(f"sensor.randomize.flicker_probability must lie in [0, 1], got {p}")
        elif key == "flicker_hz":
            choices = list(rnd[key])
            if not choices or any(not (math.isfinite(float(f)) and float(f) > 0) for f in choices):
                raise ValueError(
                    f"sensor.randomize.flicker_hz: expected a list of frequencies > 0, got {choices}"
                )
        else:
            _range(rnd, key, positive=key in ("threshold", "asymmetry", *_LOG_UNIFORM))
    from ev2hands.synth.sensor.esim import EventSimulator

    EventSimulator(1, 1, **nominal_params(sensor))  # the nominal values themselves


def nominal_params(sensor: Mapping[str, Any]) -> dict[str, Any]:
    """The simulator keyword arguments of a sensor node without randomisation (defaults filled in)."""
    out = dict(SENSOR_KEYS)
    out.update({k: v for k, v in sensor.items() if k in SENSOR_KEYS})
    out["refractory_us"] = int(out["refractory_us"])
    return out


def draw_sensor_params(
    sensor: Mapping[str, Any] | None, seed: np.random.SeedSequence | int
) -> dict[str, Any]:
    """The simulator parameters of one sequence: the nominal values with the ``randomize`` draws applied.

    Args:
        sensor: a sensor node (``conf/sensor/*.yaml``); None = the ideal sensor.
        seed: the sequence's sensor seed (a SeedSequence or int).

    Returns:
        ``EventSimulator`` keyword arguments (JSON-serialisable: floats, ints, bools, None).
    """
    sensor = dict(sensor or {})
    validate_sensor_config(sensor)
    params = nominal_params(sensor)
    rnd = dict(sensor.get("randomize") or {})
    if not rnd:
        return params
    rng = np.random.default_rng(seed)
    # fixed draw order (one draw per key whether or not it is configured): adding a range never shifts others
    u = rng.random(len(RANDOMIZE_KEYS) + 2)
    draw = dict(zip((*RANDOMIZE_KEYS, "flicker_choice", "flicker_phase"), u.tolist()))

    def uniform(key: str) -> float:
        lo, hi = _range(rnd, key, positive=False)
        return lo + (hi - lo) * draw[key]

    def log_uniform(key: str) -> float:
        lo, hi = _range(rnd, key, positive=True)
        return float(math.exp(math.log(lo) + (math.log(hi) - math.log(lo)) * draw[key]))

    if "threshold" in rnd or "asymmetry" in rnd:
        c = (
            uniform("threshold")
            if "threshold" in rnd
            else 0.5 * (params["threshold_pos"] + params["threshold_neg"])
        )
        a = (
            log_uniform("asymmetry")
            if "asymmetry" in rnd
            else params["threshold_pos"] / params["threshold_neg"]
        )
        params["threshold_pos"], params["threshold_neg"] = c * math.sqrt(a), c / math.sqrt(a)
    for key in _UNIFORM:
        if key in rnd:
            params[key] = uniform(key)
    for key in _LOG_UNIFORM:
        if key in rnd:
            params[key] = log_uniform(key)
    params["refractory_us"] = round(params["refractory_us"])
    if "flicker_probability" in rnd:
        if draw["flicker_probability"] >= float(rnd["flicker_probability"]):
            params["flicker_depth"] = 0.0
    if "flicker_hz" in rnd:
        choices = [float(f) for f in rnd["flicker_hz"]]
        params["flicker_hz"] = choices[min(int(draw["flicker_choice"] * len(choices)), len(choices) - 1)]
    if params["flicker_depth"] > 0.0:
        params["flicker_phase"] = 2.0 * math.pi * draw["flicker_phase"]
    return {k: (float(v) if isinstance(v, float) else v) for k, v in params.items()}
