"""Geometry inputs (issue 10 §5): non-finite sigma, coordinates far beyond any scene."""

from __future__ import annotations

import math

import pytest
import torch

from ev2hands.hands.collisions import MAX_COORDINATE, find_collisions, find_collisions_bruteforce
from ev2hands.hands.penetration import PenetrationLoss


@pytest.mark.parametrize("sigma", [math.inf, -math.inf, math.nan, 0.0, -1e-3])
def test_penetration_loss_refuses_non_finite_or_non_positive_sigma(sigma):
    with pytest.raises(ValueError, match="sigma must be a finite positive length"):
        PenetrationLoss(sigma=sigma)


@pytest.mark.parametrize("linear_max", [math.inf, math.nan, 0.0])
def test_penetration_loss_refuses_bad_linear_max(linear_max):
    with pytest.raises(ValueError, match="linear_max must be a finite positive length"):
        PenetrationLoss(linear_max=linear_max)


def _two_crossing_triangles(scale: float = 1.0) -> tuple[torch.Tensor, torch.Tensor]:
    v = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0],
                      [0.2, 0.2, -0.5], [0.2, 0.2, 0.5], [0.9, 0.9, 0.0]], dtype=torch.float64)  # fmt: skip
    return (v * scale)[None], torch.tensor([[0, 1, 2], [3, 4, 5]])


@pytest.mark.parametrize("magnitude", [1e16, -1e7, MAX_COORDINATE * 1.01])
def test_coordinates_beyond_the_documented_magnitude_are_refused(magnitude):
    vertices, faces = _two_crossing_triangles()
    vertices[0, 5, 0] = magnitude
    for method in (
        lambda: find_collisions(vertices, faces),
        lambda: find_collisions(vertices, faces, broad_phase="sweep"),
        lambda: find_collisions_bruteforce(vertices, faces),
        lambda: PenetrationLoss()(vertices, faces),
    ):
        with pytest.raises(ValueError, match=r"\|coordinate\| <= 1e\+06"):
            method()


def test_methods_agree_up_to_the_limit():
    vertices, faces = _two_crossing_triangles(MAX_COORDINATE / 2)
    expected = [[0, 1]]
    assert find_collisions(vertices, faces)[0].tolist() == expected
    assert find_collisions(vertices, faces, broad_phase="sweep")[0].tolist() == expected
    assert find_collisions_bruteforce(vertices, faces)[0].tolist() == expected
