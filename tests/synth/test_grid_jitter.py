"""Jittered sub-frame grid (``sampling.grid_jitter``): no 5 ms lattice, bounds kept, 0 = as before."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.dataset.pipeline import load_hand_models, simulate_sequence
from ev2hands.synth.motion.actions import make_action
from ev2hands.synth.motion.subjects import make_subjects
from ev2hands.synth.render.camera import PinholeCamera
from ev2hands.synth.render.sampling import adaptive_sample_times, jittered_grid


def test_zero_jitter_is_the_uniform_grid() -> None:
    assert np.array_equal(jittered_grid(0, 20_000, 5000, 0.0, None), np.arange(0, 20_001, 5000))
    assert np.array_equal(jittered_grid(7, 10_007, 3000, 0.0, None), np.linspace(7, 10_007, 5).round())


def test_jittered_grid_keeps_the_ends_and_the_max_step_and_has_no_common_period() -> None:
    rng = np.random.default_rng(0)
    phases = []
    for _ in range(300):
        grid = jittered_grid(0, 20_000, 5000, 1.0, rng)
        assert grid[0] == 0 and grid[-1] == 20_000
        assert np.all(np.diff(grid) > 0) and np.diff(grid).max() <= 5000
        phases.append(grid[1:-1] % 5000)
    # the inner points fall anywhere in the 5 ms period (a lattice would put them all at phase 0)
    share = np.histogram(np.concatenate(phases), bins=5, range=(0, 5000))[0] / sum(map(len, phases))
    assert share.min() > 0.12 and share.max() < 0.28


def test_jitter_needs_a_generator_and_a_fraction() -> None:
    with pytest.raises(ValueError, match="rng"):
        jittered_grid(0, 20_000, 5000, 0.5, None)
    with pytest.raises(ValueError, match=r"grid_jitter must be in \[0, 1\]"):
        jittered_grid(0, 20_000, 5000, 1.5, np.random.default_rng(0))


def test_adaptive_sampling_with_jitter_still_certifies_the_motion_bound() -> None:
    def track(t_us: np.ndarray) -> np.ndarray:  # a point moving 2000 px/s along x
        return np.stack([2e-3 * t_us, np.zeros_like(t_us, dtype=float)], axis=-1)[:, None, :]

    res = adaptive_sample_times(track, 0, 40_000, max_px=0.5, grid_jitter=1.0, rng=np.random.default_rng(1))
    assert res.num_unresolved == 0 and res.max_disp_px.max() <= 0.5 + 1e-9
    static = adaptive_sample_times(
        lambda t: np.zeros((t.size, 1, 2)), 0, 40_000, grid_jitter=1.0, rng=np.random.default_rng(1)
    )
    assert np.diff(static.t_us).max() <= 5000 and len(np.unique(np.diff(static.t_us))) > 3


def test_sequence_with_jitter_leaves_the_lattice_and_keeps_the_scene() -> None:
    models = load_hand_models(6, False)
    subject = make_subjects("train", 1, seed=0)[0]
    motion = make_action("palm_wave", 0.06, subject, seed=2, models=models)
    cam = PinholeCamera.davis346()
    plain = simulate_sequence(motion, subject, None, cam, None, 7, models=models)
    again = simulate_sequence(
        motion, subject, None, cam, None, 7, models=models, sampling_cfg={"grid_jitter": 0.0}
    )
    jitter = simulate_sequence(
        motion, subject, None, cam, None, 7, models=models, sampling_cfg={"grid_jitter": 1.0}
    )
    assert np.array_equal(plain.events, again.events)  # 0 is the default: the same bytes
    # without jitter every 5 ms grid point is a sub-frame; with it almost none is
    lattice = np.arange(0, 60_001, 5000)
    assert np.isin(lattice, plain.subframe_t).all()
    assert np.isin(lattice[1:-1], jitter.subframe_t).mean() < 0.5
    # the same scene and motion: the event counts agree within a few %, the GT is identical
    assert abs(jitter.events.size - plain.events.size) < 0.05 * plain.events.size
    # the same GT up to float32 rounding: the hand layer's batch holds other sub-frame times, and with
    # 2 torch threads its reductions run in another order (6e-8 m measured)
    np.testing.assert_allclose(jitter.gt["joints"], plain.gt["joints"], rtol=0, atol=1e-6)


def _fifths(events: np.ndarray, subframe_t: np.ndarray) -> np.ndarray:
    """Share of events in each fifth of the sub-frame interval that holds them."""
    t = events["t"]
    k = np.clip(np.searchsorted(subframe_t, t, side="left") - 1, 0, len(subframe_t) - 2)
    u = (t - subframe_t[k]) / (subframe_t[k + 1] - subframe_t[k])
    return np.histogram(u, bins=5, range=(0.0, 1.0))[0] / len(u)


def test_optical_blur_refills_the_start_of_each_subframe_interval() -> None:
    """Point-sampled edges switch a pixel within one sub-frame interval; from a reference at the pixel's
    own level the first event then waits for C / jump of the interval. A lens blur turns the switch into a
    ramp over several sub-frames: the first fifth of the intervals gets its share of events back."""
    from ev2hands.synth.render.scene import SceneConfig

    models = load_hand_models(6, False)
    subject = make_subjects("train", 1, seed=0)[0]
    motion = make_action("dorsal_wave", 0.06, subject, seed=2, models=models)
    cam = PinholeCamera.davis346()
    sharp = simulate_sequence(motion, subject, None, cam, None, 7, models=models)
    blurred = simulate_sequence(motion, subject, {"optical_blur_px": 0.7}, cam, None, 7, models=models)
    first_sharp = _fifths(sharp.events, sharp.subframe_t)[0]
    first_blurred = _fifths(blurred.events, blurred.subframe_t)[0]
    assert first_sharp < 0.13 and first_blurred > first_sharp + 0.04
    assert np.array_equal(blurred.gt["joints"], sharp.gt["joints"])
    with pytest.raises(ValueError, match="optical_blur_px"):
        SceneConfig.from_dict({"optical_blur_px": -1.0})
