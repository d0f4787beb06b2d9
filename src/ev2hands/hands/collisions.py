"""Exact triangle–triangle collision detection for (fused) hand meshes.

`find_collisions` runs a numba broad phase on the triangle AABBs (a uniform grid by default, or
sort-and-sweep) and an exact 17-axis separating-axis test (SAT) on the candidates;
`find_collisions_bruteforce` does all-pairs AABB tests and the same SAT vectorised in torch (baseline and
test reference). Both return, per sample, the pairs `(i, j)`,
`i < j`, of face indices whose triangles intersect, sorted; triangles that share a vertex *index* are never
reported.

Touching. Two closed triangles "touch" when they intersect but some plane weakly separates them: they share
an edge or a vertex position without sharing the vertex index (e.g. faces of two different meshes), a
vertex of one lies on the other, or they are coplanar and overlap. With
`touching_counts_as_collision=False` (default) such pairs are **not** reported, only pairs that cross each
other (no separating plane at all); with `True` they are reported. Projections closer than
`1e-10 × |axis| × (local coordinate scale)` count as touching, so the flag, not float rounding, decides
pairs that touch exactly.

Input: finite vertices with ``|coordinate| <= MAX_COORDINATE`` (1e6; 1000 km for metres), else ``ValueError``;
within that range all three methods (grid, sweep, brute force) report the same pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import torch

from ev2hands.hands import _geometry_kernels as kernels

ArrayLike = torch.Tensor | np.ndarray

__all__ = [
    "MAX_COORDINATE",
    "find_collisions",
    "find_collisions_bruteforce",
    "fuse_hands",
    "fuse_meshes",
    "triangles_intersect",
]


#: Largest |coordinate| accepted (any unit; 1000 km for metres). Beyond it the float tolerances of the exact
#: test stop being meaningful, so methods that agree on real scenes could disagree; such input is refused.
MAX_COORDINATE = 1e6

_BROAD_PHASES = {"grid": kernels.collide_mesh_grid, "sweep": kernels.collide_mesh}


def _as_tensor(value: ArrayLike, name: str) -> torch.Tensor:
    if isinstance(value, np.ndarray):
        return torch.from_numpy(value)
    if isinstance(value, torch.Tensor):
        return value
    raise ValueError(f"{name} must be a torch.Tensor or numpy.ndarray, got {type(value).__name__}")


def _validate(vertices: ArrayLike, faces: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Checked `vertices (B,V,3)` floating tensor and `faces (F,3)` int64 tensor on the vertices' device."""
    vertices_t = _as_tensor(vertices, "vertices")
    faces_t = _as_tensor(faces, "faces")
    if vertices_t.ndim != 3 or vertices_t.shape[-1] != 3:
        raise ValueError(f"vertices must have shape (B, V, 3), got {tuple(vertices_t.shape)}")
    if not vertices_t.is_floating_point():
        raise ValueError(f"vertices must be floating point, got {vertices_t.dtype}")
    if faces_t.ndim != 2 or faces_t.shape[-1] != 3:
        raise ValueError(f"faces must have shape (F, 3), got {tuple(faces_t.shape)}")
    if faces_t.is_floating_point() or faces_t.is_complex() or faces_t.dtype == torch.bool:
        raise ValueError(f"faces must be an integer array, got {faces_t.dtype}")
    num_vertices = vertices_t.shape[1]
    if faces_t.numel() and (int(faces_t.min()) < 0 or int(faces_t.max()) >= num_vertices):
        raise ValueError(
            f"faces must index vertices in [0, {num_vertices}), got range "
            f"[{int(faces_t.min())}, {int(faces_t.max())}]"
        )
    if not bool(torch.isfinite(vertices_t).all()):
        raise ValueError("vertices must be finite (found NaN or Inf)")
    if vertices_t.numel():
        largest = float(vertices_t.detach().abs().max())
        if largest > MAX_COORDINATE:
            raise ValueError(
                f"vertices must satisfy |coordinate| <= {MAX_COORDINATE:g} (1000 km in metres), "
                f"got {largest:g}: far beyond any hand scene; the exact test's float tolerances (and so the "
                "methods' agreement) only hold for coordinates of the scene's order"
            )
    return vertices_t, faces_t.to(device=vertices_t.device, dtype=torch.int64)


def fuse_meshes(
    vertices_list: Sequence[ArrayLike], faces_list: Sequence[ArrayLike]
) -> tuple[torch.Tensor, torch.Tensor]:
    """Concatenate meshes into one: `vertices (B,ΣV,3)`, `faces (ΣF,3)` with each mesh's faces offset.

    Args:
        vertices_list: per mesh `(B,V_m,3)` (same B, dtype and device for all).
        faces_list: per mesh `(F_m,3)` indices into that mesh's vertices.
    """
    if len(vertices_list) != len(faces_list) or not vertices_list:
        raise ValueError(
            f"vertices_list and faces_list must be non-empty and of equal length, got "
            f"{len(vertices_list)} and {len(faces_list)}"
        )
    checked = [_validate(v, f) for v, f in zip(vertices_list, faces_list)]
    batch = {v.shape[0] for v, _ in checked}
    if len(batch) != 1:
        raise ValueError(f"vertices_list entries must share the batch size, got {sorted(batch)}")
    offsets = np.cumsum([0] + [v.shape[1] for v, _ in checked[:-1]])
    device = checked[0][0].device
    vertices = torch.cat([v.to(device) for v, _ in checked], dim=1)
    faces = torch.cat([f.to(device) + int(offset) for (_, f), offset in zip(checked, offsets)], dim=0)
    return vertices, faces


def fuse_hands(
    left_vertices: ArrayLike, right_vertices: ArrayLike, left_faces: ArrayLike, right_faces: ArrayLike
) -> tuple[torch.Tensor, torch.Tensor]:
    """Fuse [left, right] hands into one mesh; the right faces are offset by `V_left`.

    Face ids `< F_left` are left-hand faces, the others are right-hand faces shifted by `F_left`.
    """
    return fuse_meshes([left_vertices, right_vertices], [left_faces, right_faces])


def triangles_intersect(
    triangle_a: ArrayLike, triangle_b: ArrayLike, touching_counts_as_collision: bool = False
) -> bool:
    """Exact test of two triangles given as `(3,3)` vertex arrays (any units)."""
    p = np.asarray(triangle_a, dtype=np.float64)
    q = np.asarray(triangle_b, dtype=np.float64)
    if p.shape != (3, 3) or q.shape != (3, 3):
        raise ValueError(f"triangles must have shape (3, 3), got {p.shape} and {q.shape}")
    return bool(kernels.triangles_intersect(p, q, touching_counts_as_collision))


@torch.no_grad()
def find_collisions(
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    touching_counts_as_collision: bool = False,
    num_threads: int | None = None,
    broad_phase: str = "grid",
) -> list[torch.Tensor]:
    """Intersecting face pairs of each sample's mesh (self- and, for fused meshes, inter-mesh).

    Args:
        vertices: `(B,V,3)` torch (CPU or CUDA) or numpy, any units (hands: metres).
        faces: `(F,3)` integer indices.
        touching_counts_as_collision: also report touching pairs (see module docstring).
        num_threads: samples processed in parallel threads (default `torch.get_num_threads()`; not
            `numba.get_num_threads()`, which starts numba's OpenMP pool, whose spinning threads slowed
            every later torch op ~1000x on a loaded 2-core machine).
        broad_phase: "grid" (uniform grid, default) or "sweep" (sort-and-sweep); same result.

    Returns:
        B int64 tensors `(K_b,2)` on the vertices' device, rows `(i, j)` with `i < j`, sorted.
    """
    if broad_phase not in _BROAD_PHASES:
        raise ValueError(f"broad_phase must be one of {sorted(_BROAD_PHASES)}, got {broad_phase!r}")
    kernel = _BROAD_PHASES[broad_phase]
    vertices_t, faces_t = _validate(vertices, faces)
    device = vertices_t.device
    vertices_np = np.ascontiguousarray(vertices_t.detach().to("cpu", torch.float64).numpy())
    faces_np = np.ascontiguousarray(faces_t.cpu().numpy())
    num_samples = vertices_np.shape[0]
    workers = min(num_samples, num_threads if num_threads is not None else torch.get_num_threads())

    def run(b: int) -> np.ndarray:
        return kernel(vertices_np[b], faces_np, touching_counts_as_collision)

    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            pairs = list(pool.map(run, range(num_samples)))
    else:
        pairs = [run(b) for b in range(num_samples)]
    return [torch.from_numpy(p).to(device) for p in pairs]


def _sat_torch(p: torch.Tensor, q: torch.Tensor, touching_collides: bool) -> torch.Tensor:
    """Vectorised 17-axis SAT for triangles `p (K,3,3)`, `q (K,3,3)` (float64) -> intersect `(K,)` bool."""
    origin = p[:, :1]
    lp, lq = p - origin, q - origin
    scale = torch.maximum(lp.abs().amax(dim=(1, 2)), lq.abs().amax(dim=(1, 2)))
    ep = lp.roll(-1, dims=1) - lp
    eq = lq.roll(-1, dims=1) - lq
    n_p = torch.linalg.cross(ep[:, 0], -ep[:, 2])
    n_q = torch.linalg.cross(eq[:, 0], -eq[:, 2])
    edge_cross = torch.linalg.cross(ep[:, :, None, :], eq[:, None, :, :]).reshape(-1, 9, 3)
    edge_len2 = ((ep**2).sum(-1)[:, :, None] * (eq**2).sum(-1)[:, None, :]).reshape(-1, 9)
    in_plane_p = torch.linalg.cross(n_p[:, None, :].expand(-1, 3, -1), ep)
    in_plane_q = torch.linalg.cross(n_q[:, None, :].expand(-1, 3, -1), eq)
    axes = torch.cat([n_p[:, None], n_q[:, None], edge_cross, in_plane_p, in_plane_q], dim=1)  # (K,17,3)
    norm2 = (axes**2).sum(-1)
    usable = norm2 > 0
    usable[:, 2:11] &= norm2[:, 2:11] > 1e-24 * edge_len2
    proj_p = torch.einsum("kac,kvc->kav", axes, lp)
    proj_q = torch.einsum("kac,kvc->kav", axes, lq)
    pmin, pmax = proj_p.amin(-1), proj_p.amax(-1)
    qmin, qmax = proj_q.amin(-1), proj_q.amax(-1)
    eps = kernels.REL_TOL * norm2.sqrt() * scale[:, None]
    if touching_collides:
        separated = (pmax < qmin - eps) | (qmax < pmin - eps)
    else:
        separated = (pmax <= qmin + eps) | (qmax <= pmin + eps)
    return ~(separated & usable).any(dim=1)


@torch.no_grad()
def find_collisions_bruteforce(
    vertices: ArrayLike,
    faces: ArrayLike,
    *,
    touching_counts_as_collision: bool = False,
    block_rows: int = 512,
) -> list[torch.Tensor]:
    """Same result as `find_collisions`, by all-pairs AABB overlap plus vectorised torch SAT.

    Runs on the vertices' device (CPU or CUDA) in float64; `block_rows` bounds the memory of the
    `(block_rows, F)` AABB test.
    """
    vertices_t, faces_t = _validate(vertices, faces)
    num_faces = faces_t.shape[0]
    results = []
    for sample in vertices_t.detach().to(torch.float64):
        triangles = sample[faces_t]  # (F,3,3)
        lo, hi = triangles.amin(dim=1), triangles.amax(dim=1)
        pad = 1e-9 * torch.maximum(lo.abs().max(), hi.abs().max()) if num_faces else 0.0
        lo, hi = lo - pad, hi + pad
        candidates = []
        for start in range(0, num_faces, block_rows):
            stop = min(start + block_rows, num_faces)
            # All pairs on x first, then y and z on the survivors (same result as all three at once).
            lo_x, hi_x = lo[start:stop, None, 0], hi[start:stop, None, 0]
            overlap = (lo_x <= hi[None, :, 0]) & (lo[None, :, 0] <= hi_x)
            rows = torch.arange(start, stop, device=overlap.device)[:, None]
            overlap &= torch.arange(num_faces, device=overlap.device)[None] > rows
            block = overlap.nonzero() + torch.tensor([start, 0], device=overlap.device)
            a, b = block[:, 0], block[:, 1]
            candidates.append(block[((lo[a, 1:] <= hi[b, 1:]) & (lo[b, 1:] <= hi[a, 1:])).all(-1)])
        pairs = (
            torch.cat(candidates)
            if candidates
            else torch.empty((0, 2), dtype=torch.int64, device=vertices_t.device)
        )
        shared = (faces_t[pairs[:, 0], :, None] == faces_t[pairs[:, 1], None, :]).flatten(1).any(1)
        pairs = pairs[~shared]
        hit = _sat_torch(triangles[pairs[:, 0]], triangles[pairs[:, 1]], touching_counts_as_collision)
        pairs = pairs[hit]
        keys = pairs[:, 0] * num_faces + pairs[:, 1]
        results.append(pairs[torch.argsort(keys)].to(torch.int64))
    return results
