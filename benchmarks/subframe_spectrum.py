"""Where the synthetic event-rate spectrum lines come from: the sub-frame grid (docs/sim_to_real.md).

    .venv/bin/python benchmarks/subframe_spectrum.py [--sequences 8] [--duration 0.5] [overrides ...]
    .venv/bin/python benchmarks/subframe_spectrum.py +sampling.grid_jitter=1
    .venv/bin/python benchmarks/subframe_spectrum.py sensor=ideal
    .venv/bin/python benchmarks/subframe_spectrum.py --jump-test      # the simulator alone, no rendering

Simulates the first ``--sequences`` train sequences of ``size=tiny`` (``--duration`` s each, extra
``python -m ev2hands.generate`` overrides after the options) and prints per sequence: the strongest peak of
the 1 ms-binned event-rate spectrum in 20–500 Hz (and its power over the band's mean), the same for the
sub-frame times, the drawn flicker, and the share of events in each fifth of their sub-frame interval
(uniform = 0.2 each). A measurement, not a timing (the wall time of each sequence is printed too).
``--jump-test``: 10,000 pixels whose log intensity jumps by 0.5–2 within one 2.5 ms interval (a
point-sampled edge), from a reference at their own level vs spread over the threshold C = 0.4: the
fifths of the interval their events fall in.
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def spectrum_peak(t_us: np.ndarray, duration_us: int) -> tuple[float, float]:
    """(peak Hz, peak power / mean power) of the 1 ms-binned count of ``t_us`` in 20–500 Hz."""
    nbins = duration_us // 1000 + 1
    rate = np.bincount(np.asarray(t_us) // 1000, minlength=nbins).astype(float)[:nbins]
    power = np.abs(np.fft.rfft(rate - rate.mean())) ** 2
    freq = np.fft.rfftfreq(nbins, 1e-3)
    band = (freq >= 20) & (freq <= 500)
    k = int(np.argmax(np.where(band, power, -1.0)))
    return float(freq[k]), float(power[k] / power[band].mean())


def interval_phase_shares(t_us: np.ndarray, subframe_t: np.ndarray, parts: int = 5) -> np.ndarray:
    """Share of events in each of ``parts`` equal slices of the sub-frame interval that holds them."""
    k = np.clip(np.searchsorted(subframe_t, t_us, side="left") - 1, 0, len(subframe_t) - 2)
    u = (t_us - subframe_t[k]) / np.maximum(subframe_t[k + 1] - subframe_t[k], 1)
    return np.histogram(u, bins=parts, range=(0.0, 1.0))[0] / max(len(u), 1)


def jump_test(seed: int = 0) -> None:
    """Print the fifths of a within-interval jump's events for a static vs a spread reference."""
    from ev2hands.synth.sensor.esim import EventSimulator

    rng = np.random.default_rng(seed)
    h = w = 100
    c = 0.4
    for name, spread in (
        ("reference at the pixel's level", False),
        ("reference spread over [L0 - C, L0)", True),
    ):
        sim = EventSimulator(h, w, seed=0, threshold_pos=c, threshold_neg=c)
        sim.reset(np.zeros((h, w), np.float32), 0)
        level = rng.uniform(0, c, (h, w)).astype(np.float32) if spread else np.zeros((h, w), np.float32)
        sim.step_many(level[None], np.array([1000]))  # a rise below C: no event, the reference stays at 0
        jump = rng.uniform(0.5, 2.0, (h, w)).astype(np.float32)
        events = sim.step_many((level + jump)[None], np.array([3500]))
        shares = interval_phase_shares(events["t"], np.array([1000, 3500]))
        print(f"{name:<36} {events.size:>6} events, fifths {np.round(shares, 3)}")


def main() -> None:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from ev2hands.paths import CONF_DIR
    from ev2hands.synth.dataset.dataset import (
        _subject_for,
        build_camera,
        build_motion,
        plan_dataset,
        sequence_sensor_params,
    )
    from ev2hands.synth.dataset.pipeline import hand_models_from_config, simulate_sequence
    from ev2hands.synth.render.scene import SceneConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", type=int, default=8)
    parser.add_argument("--duration", type=float, default=0.5)
    parser.add_argument("--jump-test", action="store_true", help="the simulator alone (see the docstring)")
    parser.add_argument("overrides", nargs="*", help="python -m ev2hands.generate overrides")
    args = parser.parse_args()
    if args.jump_test:
        jump_test()
        return
    base = ["size=tiny", f"size.splits.train.num_sequences={args.sequences}",
            f"size.splits.train.duration_s={args.duration}", "size.splits.val.num_sequences=0",
            "size.splits.test.num_sequences=0"]  # fmt: skip
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = OmegaConf.to_container(compose("generate", overrides=[*base, *args.overrides]), resolve=True)
    camera, models = build_camera(cfg), hand_models_from_config(cfg["hand_model"])
    scene_cfg = SceneConfig.from_dict(cfg.get("scene"))
    sequences = [s for shard in plan_dataset(cfg) for s in shard.sequences][: args.sequences]
    print(f"{'sequence':<15} {'events':>8} {'event peak':>17} {'sub-frame peak':>17}  flicker      fifths")
    for seq in sequences:
        start = time.perf_counter()
        motion = build_motion(cfg, seq, models)
        motion_ss, sim_ss = seq.seed_sequences()
        params = sequence_sensor_params(cfg, seq)
        res = simulate_sequence(motion, _subject_for(cfg, seq, motion_ss), scene_cfg, camera, params, sim_ss,
                                sampling_cfg=cfg.get("sampling"), models=models)  # fmt: skip
        duration = int(motion.duration_us)
        ev_f, ev_r = spectrum_peak(res.events["t"], duration)
        sf_f, sf_r = spectrum_peak(res.subframe_t, duration)
        shares = interval_phase_shares(res.events["t"], res.subframe_t)
        depth = float(params.get("flicker_depth") or 0.0)
        flicker = f"{params.get('flicker_hz'):.0f} Hz {depth:.3f}" if depth > 0 else "none"
        peaks = f"{ev_f:>7.1f} Hz ({ev_r:5.1f}) {sf_f:>7.1f} Hz ({sf_r:5.1f})"
        print(f"{seq.action:<15} {res.events.size:>8} {peaks}  {flicker:<12} {np.round(shares, 3)}  "
              f"[{time.perf_counter() - start:.1f} s]")  # fmt: skip


if __name__ == "__main__":
    main()
