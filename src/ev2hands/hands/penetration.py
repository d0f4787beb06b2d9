"""Collision percentage (Coll%) and the conic distance-field penetration loss (Tzionas et al., IJCV 2016).

Units: metres throughout. Faces must be oriented so that `(v1 − v0) × (v2 − v0)` points out of the mesh.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from ev2hands.hands.collisions import ArrayLike, _as_tensor, _validate, find_collisions, fuse_hands

__all__ = [
    "CollisionStats",
    "PenetrationLoss",
    "circumcircles",
    "collision_percentage",
    "conic_distance_field",
    "min_hand_distance",
]


@dataclass(frozen=True)
class CollisionStats:
    """Per-frame collision statistics of two hands fused into one mesh (`F = F_left + F_right` faces).

    Attributes:
        pairs_percent: `(B,)` colliding face pairs / F × 100 (the paper's Coll%, self-intersections included).
        triangles_percent: `(B,)` distinct faces in any colliding pair / F × 100.
        num_pairs: `(B,)` number of colliding pairs.
        hand_distance_m: `(B,)` minimum vertex–vertex distance between the two hands, metres.
        close: `(B,)` bool, `hand_distance_m < max_hand_distance_m`.
        mean_pairs_percent / mean_triangles_percent: means over the close frames (nan when none).
    """

    pairs_percent: np.ndarray
    triangles_percent: np.ndarray
    num_pairs: np.ndarray
    hand_distance_m: np.ndarray
    close: np.ndarray
    mean_pairs_percent: float
    mean_triangles_percent: float


@torch.no_grad()
def min_hand_distance(left_vertices: ArrayLike, right_vertices: ArrayLike, chunk: int = 64) -> torch.Tensor:
    """Minimum vertex–vertex distance between two hands: `(B,V_l,3)`, `(B,V_r,3)` -> `(B,)` (same units)."""
    left = _as_tensor(left_vertices, "left_vertices")
    right = _as_tensor(right_vertices, "right_vertices")
    if (
        left.ndim != 3
        or right.ndim != 3
        or left.shape[0] != right.shape[0]
        or left.shape[-1] != 3
        or right.shape[-1] != 3
    ):
        raise ValueError(
            f"left_vertices and right_vertices must have shapes (B, V, 3) with the same B, got "
            f"{tuple(left.shape)} and {tuple(right.shape)}"
        )
    left, right = left.detach().double(), right.detach().to(left.device).double()
    return torch.cat(
        [
            torch.cdist(left[s : s + chunk], right[s : s + chunk]).flatten(1).amin(1)
            for s in range(0, left.shape[0], chunk)
        ]
    )


def collision_percentage(
    left_vertices: ArrayLike,
    right_vertices: ArrayLike,
    left_faces: ArrayLike,
    right_faces: ArrayLike,
    max_hand_distance_m: float = 0.05,
    *,
    touching_counts_as_collision: bool = False,
    collision_pairs: Sequence[torch.Tensor] | None = None,
) -> CollisionStats:
    """Coll% of two hands per frame, and its mean over frames where the hands are close.

    "Close" means the minimum vertex–vertex distance between the left and right mesh is below
    `max_hand_distance_m` (the paper's 50 mm rule). Both hands are fused into one mesh, so
    self-intersections of either hand count too.

    Args:
        left_vertices, right_vertices: `(B,V,3)` metres.
        left_faces, right_faces: `(F_l,3)`, `(F_r,3)`.
        max_hand_distance_m: frames with hands at least this far apart are left out of the means.
        collision_pairs: precomputed `find_collisions` result on the fused mesh (left faces first).
    """
    if not (isinstance(max_hand_distance_m, int | float) and max_hand_distance_m > 0):
        raise ValueError(f"max_hand_distance_m must be a positive number, got {max_hand_distance_m!r}")
    vertices, faces = fuse_hands(left_vertices, right_vertices, left_faces, right_faces)
    num_faces = faces.shape[0]
    if collision_pairs is None:
        collision_pairs = find_collisions(
            vertices, faces, touching_counts_as_collision=touching_counts_as_collision
        )
    if len(collision_pairs) != vertices.shape[0]:
        raise ValueError(
            f"collision_pairs must hold one (K,2) tensor per frame ({vertices.shape[0]}), got "
            f"{len(collision_pairs)}"
        )
    num_pairs = np.array([p.shape[0] for p in collision_pairs], dtype=np.int64)
    num_triangles = np.array([torch.unique(p).numel() for p in collision_pairs], dtype=np.int64)
    pairs_percent = num_pairs / num_faces * 100.0
    triangles_percent = num_triangles / num_faces * 100.0
    distance = min_hand_distance(left_vertices, right_vertices).cpu().numpy()
    close = distance < max_hand_distance_m
    mean_pairs = float(pairs_percent[close].mean()) if close.any() else math.nan
    mean_triangles = float(triangles_percent[close].mean()) if close.any() else math.nan
    return CollisionStats(
        pairs_percent, triangles_percent, num_pairs, distance, close, mean_pairs, mean_triangles
    )


def circumcircles(triangles: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Unit normal, circumcentre and circumradius of triangles `(...,3,3)`.

    Returns:
        normals `(...,3)` (`(v1−v0)×(v2−v0)` normalised), centres `(...,3)`, radii `(...)`, and a
        `(...)` bool mask of non-degenerate triangles (the other entries are finite but meaningless).
    """
    v0, v1, v2 = triangles.unbind(-2)
    alpha, beta = v0 - v2, v1 - v2
    cross = torch.linalg.cross(alpha, beta)
    cross_norm2 = (cross**2).sum(-1)
    valid = cross_norm2 > torch.finfo(triangles.dtype).tiny * 1e6
    safe_norm2 = torch.where(valid, cross_norm2, torch.ones_like(cross_norm2))
    safe_norm = safe_norm2.sqrt()
    normals = torch.linalg.cross(v1 - v0, v2 - v0) / safe_norm[..., None]
    alpha2 = (alpha**2).sum(-1, keepdim=True)
    beta2 = (beta**2).sum(-1, keepdim=True)
    centres = v2 + torch.linalg.cross(alpha2 * beta - beta2 * alpha, cross) / (2.0 * safe_norm2[..., None])
    side = lambda d: (d**2).sum(-1).clamp_min(0.0).sqrt()  # noqa: E731
    radii = side(alpha - beta) * side(alpha) * side(beta) / (2.0 * safe_norm)
    return normals, centres, radii, valid


def conic_distance_field(
    points: torch.Tensor,
    normals: torch.Tensor,
    centres: torch.Tensor,
    radii: torch.Tensor,
    sigma: float,
    penalize_outside: bool = False,
    linear_max: float = 1.0,
) -> torch.Tensor:
    """`(1 − Φ(x)) Υ(h)` for points `(...,P,3)` in the cones of triangles `(...,3)`/`(...)` (0 outside).

    The cone stands on the triangle's circumcircle, axis along the normal, apex at height `sigma` (metres)
    on the outer side; `h` is the signed height of the point above the triangle plane, `Φ` its distance
    from the axis over the cone radius at that height.
    """
    offset = points - centres[..., None, :]
    height = (offset * normals[..., None, :]).sum(-1)
    upper = sigma if penalize_outside else 0.0
    in_range = (height > -linear_max) & (height < upper)
    h = torch.where(in_range, height, torch.zeros_like(height))
    radial2 = ((offset - h[..., None] * normals[..., None, :]) ** 2).sum(-1)
    radial = radial2.clamp_min(1e-24).sqrt()
    phi = radial / (radii[..., None] * (1.0 - h / sigma) + 1e-6)
    quadratic = -(1.0 - 2.0 * sigma) / (4.0 * sigma**2) * h**2 - h / (2.0 * sigma) + (3.0 - 2.0 * sigma) / 4.0
    upsilon = torch.where(h <= -sigma, -h + 1.0 - sigma, quadratic)
    inside = in_range & (phi < 1.0)
    return torch.where(inside, (1.0 - phi) * upsilon, torch.zeros_like(phi))


class PenetrationLoss(nn.Module):
    """Conic distance-field penetration loss, summed over colliding face pairs, per sample.

    For each colliding pair (receiver r, intruder i), both ways, each vertex v of the intruder adds
    `((1 − Φ_r(v)) Υ_r(v))^exponent`. `exponent=4` is the paper's field squared once more (Tzionas et al.);
    `exponent=8` reproduces torch-mesh-isect's vectorised path (used by the official Ev2Hands code, with
    `sigma=0.5`). Each sample uses its own vertices.

    Args:
        sigma: cone apex height in metres (default 5 mm, of the order of hand triangle sizes).
        penalize_outside: also penalise points up to `sigma` outside the receiver.
        linear_max: points deeper than this (metres) behind the receiver get no penalty.
        exponent: power of `(1 − Φ) Υ`.
        touching_counts_as_collision: passed to `find_collisions`.
    """

    def __init__(
        self,
        sigma: float = 5e-3,
        penalize_outside: bool = False,
        linear_max: float = 1.0,
        exponent: int = 4,
        touching_counts_as_collision: bool = False,
    ) -> None:
        super().__init__()
        if not (math.isfinite(sigma) and sigma > 0):
            raise ValueError(f"sigma must be a finite positive length (metres), got {sigma!r}")
        if not (math.isfinite(linear_max) and linear_max > 0):
            raise ValueError(f"linear_max must be a finite positive length (metres), got {linear_max!r}")
        if exponent not in (2, 4, 8):
            raise ValueError(f"exponent must be 2, 4 or 8, got {exponent!r}")
        self.sigma = float(sigma)
        self.penalize_outside = bool(penalize_outside)
        self.linear_max = float(linear_max)
        self.exponent = int(exponent)
        self.touching_counts_as_collision = bool(touching_counts_as_collision)

    def extra_repr(self) -> str:
        return (
            f"sigma={self.sigma}, penalize_outside={self.penalize_outside}, "
            f"linear_max={self.linear_max}, exponent={self.exponent}"
        )

    def forward(
        self,
        vertices: torch.Tensor,
        faces: ArrayLike,
        collision_pairs: Sequence[torch.Tensor] | None = None,
    ) -> torch.Tensor:
        """Loss `(B,)` for meshes `vertices (B,V,3)` (metres), `faces (F,3)`; differentiable in vertices.

        `collision_pairs` (B tensors `(K_b,2)`) may be given; otherwise `find_collisions` runs under no_grad.
        """
        if not isinstance(vertices, torch.Tensor):
            raise ValueError(
                f"vertices must be a torch.Tensor of shape (B, V, 3), got {type(vertices).__name__}"
            )
        _, faces_t = _validate(vertices.detach(), faces)
        if collision_pairs is None:
            collision_pairs = find_collisions(
                vertices, faces_t, touching_counts_as_collision=self.touching_counts_as_collision
            )
        num_samples = vertices.shape[0]
        if len(collision_pairs) != num_samples:
            raise ValueError(
                f"collision_pairs must hold one (K,2) tensor per sample ({num_samples}), got "
                f"{len(collision_pairs)}"
            )
        num_faces = faces_t.shape[0]
        for pairs_b in collision_pairs:
            if pairs_b.numel() and (
                pairs_b.ndim != 2
                or pairs_b.shape[1] != 2
                or pairs_b.is_floating_point()
                or int(pairs_b.min()) < 0
                or int(pairs_b.max()) >= num_faces
            ):
                raise ValueError(
                    f"collision_pairs must be integer (K,2) face indices in [0, {num_faces}), "
                    f"got shape {tuple(pairs_b.shape)}"
                )
        zero = (vertices * 0.0).sum(dim=(1, 2))
        counts = [int(p.shape[0]) for p in collision_pairs]
        if sum(counts) == 0:
            return zero
        pairs = torch.cat([p.reshape(-1, 2) for p in collision_pairs]).to(vertices.device, torch.int64)
        sample = torch.repeat_interleave(
            torch.arange(num_samples, device=vertices.device), torch.tensor(counts, device=vertices.device)
        )
        # Both directions: receiver = column 0 then column 1.
        receivers = torch.cat([pairs[:, 0], pairs[:, 1]])
        intruders = torch.cat([pairs[:, 1], pairs[:, 0]])
        sample = torch.cat([sample, sample])
        receiver_tris = vertices[sample[:, None], faces_t[receivers]]  # (2K,3,3)
        intruder_tris = vertices[sample[:, None], faces_t[intruders]]
        normals, centres, radii, valid = circumcircles(receiver_tris)
        field = conic_distance_field(
            intruder_tris, normals, centres, radii, self.sigma, self.penalize_outside, self.linear_max
        )
        per_pair = (field**self.exponent).sum(-1) * valid
        return zero.index_add(0, sample, per_pair)
