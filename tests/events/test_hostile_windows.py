"""Non-finite or inverted window bounds are refused with an error that names the argument."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.events.augment import add_noise_events
from ev2hands.events.representations import event_cloud, event_clouds, lnes, raw_points
from ev2hands.events.stream import EventStream

W, H = 32, 24


def _events(n: int = 50) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(0)
    x = rng.integers(0, W, n).astype(np.uint16)
    y = rng.integers(0, H, n).astype(np.uint16)
    t = np.sort(rng.integers(0, 2000, n)).astype(np.int64)
    p = rng.choice(np.array([-1, 1], np.int8), n)
    return x, y, t, p


BAD_WINDOWS = [
    (0, float("nan")),
    (0, float("inf")),
    (float("-inf"), 10),
    (0, 2.5),
    (0, 2.0**70),
    (5, 5),
    (9, 1),
]


@pytest.mark.parametrize("window", BAD_WINDOWS)
def test_event_cloud_and_raw_points_name_t_window(window: tuple) -> None:
    x, y, t, p = _events()
    with pytest.raises(ValueError, match=r"^t_window must "):
        event_cloud(x, y, t, p, W, H, num_points=16, t_window=window)
    with pytest.raises(ValueError, match=r"^t_window must "):
        raw_points(x, y, t, p, W, H, num_points=16, t_window=window)


@pytest.mark.parametrize("window", BAD_WINDOWS)
def test_event_clouds_names_t_windows_and_the_window(window: tuple) -> None:
    x, y, t, p = _events()
    bounds = np.array([[0, 2000], list(window)], dtype=np.float64)
    with pytest.raises(ValueError, match=r"^t_windows must .* for window 1"):
        event_clouds(x, y, t, p, np.array([0, 10]), np.array([10, 50]), W, H, num_points=8, t_windows=bounds)


def test_noise_augmentation_names_t_window() -> None:
    x, y, t, p = _events()
    stream = EventStream(x, y, t, p, W, H)
    with pytest.raises(ValueError, match=r"^t_window must hold finite times in µs, got \(0\.0, nan\)"):
        add_noise_events(stream, np.random.default_rng(0), 5, t_window=(0, float("nan")))
    with pytest.raises(ValueError, match=r"^t_window must satisfy t0 < t1"):
        add_noise_events(stream, np.random.default_rng(0), 5, t_window=(10, 10))


def test_lnes_names_its_time_arguments() -> None:
    x, y, t, p = _events()
    with pytest.raises(ValueError, match=r"^t_now_us must be a finite whole number, got nan"):
        lnes(x, y, t, p, W, H, t_now_us=float("nan"))
    with pytest.raises(ValueError, match=r"^window_us must be a positive integer, got inf"):
        lnes(x, y, t, p, W, H, window_us=float("inf"))


def test_valid_windows_are_unchanged() -> None:
    x, y, t, p = _events()
    a = event_cloud(x, y, t, p, W, H, num_points=16, t_window=(0, 2000))
    b = event_cloud(x, y, t, p, W, H, num_points=16, t_window=(0.0, 2000.0))
    np.testing.assert_array_equal(a, b)
    assert np.all(np.abs(a[:, 2]) <= 1.0)
