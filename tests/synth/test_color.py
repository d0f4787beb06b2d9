"""Colour model: gamma undo, RGGB mosaic positions, log intensity."""

from __future__ import annotations

import numpy as np
import pytest

from ev2hands.synth.render.color import (
    bayer_channel_index,
    bayer_mosaic_rggb,
    log_intensity,
    rgb_to_log_bayer,
    srgb_to_linear,
)


def test_bayer_pattern_positions() -> None:
    img = np.empty((4, 6, 3))
    img[..., 0], img[..., 1], img[..., 2] = 10.0, 20.0, 30.0
    mosaic = bayer_mosaic_rggb(img)
    assert mosaic.shape == (4, 6)
    assert (mosaic[0::2, 0::2] == 10.0).all()  # R at (even row, even col)
    assert (mosaic[0::2, 1::2] == 20.0).all()  # G at (even, odd)
    assert (mosaic[1::2, 0::2] == 20.0).all()  # G at (odd, even)
    assert (mosaic[1::2, 1::2] == 30.0).all()  # B at (odd, odd)
    np.testing.assert_array_equal(bayer_channel_index(4, 6), (mosaic / 10 - 1).astype(np.int8))


def test_bayer_samples_the_pixel_itself_and_supports_batches_and_odd_sizes() -> None:
    rng = np.random.default_rng(1)
    img = rng.random((2, 5, 7, 3))
    mosaic = bayer_mosaic_rggb(img)
    channel = bayer_channel_index(5, 7)
    rows, cols = np.indices((5, 7))
    np.testing.assert_array_equal(mosaic, img[:, rows, cols, channel])


def test_srgb_to_linear_gamma() -> None:
    values = np.array([0.0, 0.25, 0.5, 1.0, 1.5, -0.1])
    np.testing.assert_allclose(srgb_to_linear(values), [0.0, 0.25**2.2, 0.5**2.2, 1.0, 1.0, 0.0])
    np.testing.assert_allclose(
        srgb_to_linear(np.array([0, 128, 255], np.uint8)), (np.array([0, 128, 255]) / 255) ** 2.2, rtol=1e-6
    )
    assert srgb_to_linear(np.zeros(3, np.float32)).dtype == np.float32
    with pytest.raises(ValueError, match="rgb"):
        srgb_to_linear(np.array([1, 2]))


def test_log_intensity_and_pipeline() -> None:
    lin = np.array([0.0, 1e-4, 1.0])
    np.testing.assert_allclose(log_intensity(lin), np.log(lin + 1e-4))
    np.testing.assert_allclose(log_intensity(lin, eps=1e-3), np.log(lin + 1e-3))
    rgb = np.random.default_rng(2).random((6, 8, 3))
    expected = np.log(bayer_mosaic_rggb(rgb**2.2) + 1e-4)
    np.testing.assert_allclose(rgb_to_log_bayer(rgb), expected, rtol=1e-12)
    with pytest.raises(ValueError, match="eps"):
        log_intensity(lin, eps=0.0)
    with pytest.raises(ValueError, match="linear_rgb"):
        bayer_mosaic_rggb(np.zeros((4, 4)))
