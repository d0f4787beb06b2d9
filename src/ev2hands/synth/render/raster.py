"""CPU software rasterizer (numba): z-buffer, exact perspective-correct barycentrics, near-plane clipping.

Conventions (see :mod:`ev2hands.synth.render.camera`): vertices are in the OpenCV camera frame (metres), pixel
``(row j, col i)`` is sampled at its centre ``(i + 0.5, j + 0.5)``. ``depth`` is the camera-frame ``z`` of
the visible surface (not the ray length).

* **Near plane**: triangles are clipped against ``z = near`` (Sutherland–Hodgman, a triangle becomes one
  or two), so a long forearm cylinder that reaches behind the camera keeps its visible part; the parts at
  ``z < near`` are dropped. Barycentrics always refer to the *original* triangle.
* **Faces**: the front side of face ``(a, b, c)`` is the side its normal ``(b − a) × (c − a)`` points to
  (counter-clockwise when seen from outside, the trimesh convention). ``front_facing`` tells per pixel which
  side was seen; ``cull_backfaces=True`` drops faces seen from the back. Edge-on faces are never drawn.
* **Coverage**: a pixel centre on a triangle edge belongs to the triangle (inclusive test); between faces
  the z-test decides, ties keep the face drawn first (lower face index).
* Barycentrics and depth come from intersecting the pixel ray with the winning face's plane, so they are
  exact (perspective-correct) and independent of the clipping.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from ev2hands.synth.render.camera import PinholeCamera

__all__ = [
    "DEFAULT_NEAR",
    "Fragments",
    "empty_fragments",
    "face_values",
    "interpolate",
    "merge_meshes",
    "rasterize",
]

DEFAULT_NEAR = 1e-3
"""Near clipping plane in metres."""

_SPAN_MIN_WIDTH = 16
"""Triangles whose bounding box is at least this many columns wide are scanned per row span only."""


@dataclass(frozen=True, eq=False)
class Fragments:
    """Per-pixel result of :func:`rasterize` for an ``H × W`` camera.

    Attributes:
        depth: ``(H, W)`` float64 camera-frame z in metres, ``inf`` where no face is visible.
        face_id: ``(H, W)`` int32 index of the visible face, ``-1`` where empty.
        bary: ``(H, W, 3)`` float64 perspective-correct barycentrics of the face's vertices, 0 if empty.
        front_facing: ``(H, W)`` bool, True where the front side of the face was seen (False where empty).
    """

    depth: np.ndarray
    face_id: np.ndarray
    bary: np.ndarray
    front_facing: np.ndarray

    @property
    def mask(self) -> np.ndarray:
        """``(H, W)`` bool: pixels covered by any face."""
        return self.face_id >= 0


@njit(cache=True, inline="always")
def _raster_projected(
    u0: float,
    v0: float,
    w0: float,
    u1: float,
    v1: float,
    w1: float,
    u2: float,
    v2: float,
    w2: float,
    face: int,
    inv_depth: np.ndarray,
    face_id: np.ndarray,
) -> None:
    """Z-buffer one projected triangle (pixel coords ``u, v``, ``w = 1/z``); scans each row's span only."""
    height, width = inv_depth.shape
    area = (u1 - u0) * (v2 - v0) - (u2 - u0) * (v1 - v0)
    if area == 0.0 or not math.isfinite(area):
        return
    # clamp in float first: vertices just in front of the near plane can project far outside int64
    col_lo = math.ceil(max(min(u0, min(u1, u2)), 0.0) - 0.5)
    col_hi = math.floor(min(max(u0, max(u1, u2)), float(width)) - 0.5)
    row_lo = math.ceil(max(min(v0, min(v1, v2)), 0.0) - 0.5)
    row_hi = math.floor(min(max(v0, max(v1, v2)), float(height)) - 0.5)
    if col_lo > col_hi or row_lo > row_hi:
        return
    inv_area = 1.0 / area
    # Edge functions e_k(u, v) = a_k * u + b_k * v + c_k, normalised so that e0 + e1 + e2 = 1 inside.
    a0 = (v1 - v2) * inv_area
    b0 = (u2 - u1) * inv_area
    c0 = (u1 * v2 - u2 * v1) * inv_area
    a1 = (v2 - v0) * inv_area
    b1 = (u0 - u2) * inv_area
    c1 = (u2 * v0 - u0 * v2) * inv_area
    a2 = (v0 - v1) * inv_area
    b2 = (u1 - u0) * inv_area
    c2 = (u0 * v1 - u1 * v0) * inv_area
    # Per row, the u-interval where every e_k >= 0 is bounded by u = p_k + q_k * v (edges with a_k != 0);
    # a one-pixel margin absorbs its rounding, the exact per-pixel test below decides.
    # (nearly horizontal edges, |q_k| > 1e6, are left to the exact test: their p_k + q_k v loses precision)
    narrow = col_hi - col_lo < _SPAN_MIN_WIDTH
    p0 = q0 = p1 = q1 = p2 = q2 = 0.0
    side0 = side1 = side2 = 0
    if not narrow:
        if a0 != 0.0:
            q0 = -b0 / a0
            p0 = -c0 / a0
            side0 = (1 if a0 > 0.0 else -1) if abs(q0) <= 1e6 and math.isfinite(p0) else 0
        if a1 != 0.0:
            q1 = -b1 / a1
            p1 = -c1 / a1
            side1 = (1 if a1 > 0.0 else -1) if abs(q1) <= 1e6 and math.isfinite(p1) else 0
        if a2 != 0.0:
            q2 = -b2 / a2
            p2 = -c2 / a2
            side2 = (1 if a2 > 0.0 else -1) if abs(q2) <= 1e6 and math.isfinite(p2) else 0
    span_lo = float(col_lo)
    span_hi = float(col_hi + 1)
    for row in range(row_lo, row_hi + 1):
        v = row + 0.5
        r0 = b0 * v + c0
        r1 = b1 * v + c1
        r2 = b2 * v + c2
        start = col_lo
        stop = col_hi
        if not narrow:
            lo = span_lo
            hi = span_hi
            if side0 > 0:
                lo = max(lo, p0 + q0 * v)
            elif side0 < 0:
                hi = min(hi, p0 + q0 * v)
            if side1 > 0:
                lo = max(lo, p1 + q1 * v)
            elif side1 < 0:
                hi = min(hi, p1 + q1 * v)
            if side2 > 0:
                lo = max(lo, p2 + q2 * v)
            elif side2 < 0:
                hi = min(hi, p2 + q2 * v)
            if lo > span_lo:
                start = max(col_lo, math.ceil(min(lo, span_hi) - 0.5) - 1)
            if hi < span_hi:
                stop = min(col_hi, math.floor(max(hi, span_lo) - 0.5) + 1)
        for col in range(start, stop + 1):
            u = col + 0.5
            l0 = a0 * u + r0
            l1 = a1 * u + r1
            l2 = a2 * u + r2
            if l0 >= 0.0 and l1 >= 0.0 and l2 >= 0.0:
                inv_z = l0 * w0 + l1 * w1 + l2 * w2
                if inv_z > inv_depth[row, col]:
                    inv_depth[row, col] = inv_z
                    face_id[row, col] = face


@njit(cache=True, inline="always")
def _raster_subtriangle(
    x0: float,
    y0: float,
    z0: float,
    x1: float,
    y1: float,
    z1: float,
    x2: float,
    y2: float,
    z2: float,
    face: int,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    inv_depth: np.ndarray,
    face_id: np.ndarray,
) -> None:
    w0 = 1.0 / z0
    w1 = 1.0 / z1
    w2 = 1.0 / z2
    _raster_projected(
        fx * x0 * w0 + cx,
        fy * y0 * w0 + cy,
        w0,
        fx * x1 * w1 + cx,
        fy * y1 * w1 + cy,
        w1,
        fx * x2 * w2 + cx,
        fy * y2 * w2 + cy,
        w2,
        face,
        inv_depth,
        face_id,
    )


@njit(cache=True)
def _rasterize_kernel(
    vertices: np.ndarray,
    faces: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    near: float,
    cull_backfaces: bool,
    inv_depth: np.ndarray,
    face_id: np.ndarray,
    face_front: np.ndarray,
) -> None:
    num_verts = vertices.shape[0]
    proj_u = np.empty(num_verts)
    proj_v = np.empty(num_verts)
    proj_w = np.empty(num_verts)
    for i in range(num_verts):
        z = vertices[i, 2]
        w = 1.0 / z if z != 0.0 else 0.0  # only read for triangles entirely at z >= near > 0
        proj_w[i] = w
        proj_u[i] = fx * vertices[i, 0] * w + cx
        proj_v[i] = fy * vertices[i, 1] * w + cy
    px = np.empty(4)
    py = np.empty(4)
    pz = np.empty(4)
    for f in range(faces.shape[0]):
        ia = faces[f, 0]
        ib = faces[f, 1]
        ic = faces[f, 2]
        ax = vertices[ia, 0]
        ay = vertices[ia, 1]
        az = vertices[ia, 2]
        bx = vertices[ib, 0]
        by = vertices[ib, 1]
        bz = vertices[ib, 2]
        qx = vertices[ic, 0]
        qy = vertices[ic, 1]
        qz = vertices[ic, 2]
        e1x = bx - ax
        e1y = by - ay
        e1z = bz - az
        e2x = qx - ax
        e2y = qy - ay
        e2z = qz - az
        nx = e1y * e2z - e1z * e2y
        ny = e1z * e2x - e1x * e2z
        nz = e1x * e2y - e1y * e2x
        facing = nx * ax + ny * ay + nz * az
        if facing == 0.0 or not math.isfinite(facing):
            continue
        front = facing < 0.0
        face_front[f] = front
        if cull_backfaces and not front:
            continue
        inside_a = az >= near
        inside_b = bz >= near
        inside_c = qz >= near
        if inside_a and inside_b and inside_c:
            _raster_projected(
                proj_u[ia],
                proj_v[ia],
                proj_w[ia],
                proj_u[ib],
                proj_v[ib],
                proj_w[ib],
                proj_u[ic],
                proj_v[ic],
                proj_w[ic],
                f,
                inv_depth,
                face_id,
            )
            continue
        if not (inside_a or inside_b or inside_c):
            continue
        # Sutherland–Hodgman against z >= near: a triangle becomes a triangle or a quad.
        count = 0
        for k in range(3):
            if k == 0:
                sx, sy, sz, ex, ey, ez = ax, ay, az, bx, by, bz
            elif k == 1:
                sx, sy, sz, ex, ey, ez = bx, by, bz, qx, qy, qz
            else:
                sx, sy, sz, ex, ey, ez = qx, qy, qz, ax, ay, az
            s_in = sz >= near
            e_in = ez >= near
            if s_in:
                px[count] = sx
                py[count] = sy
                pz[count] = sz
                count += 1
            if s_in != e_in:
                s = (near - sz) / (ez - sz)
                px[count] = sx + s * (ex - sx)
                py[count] = sy + s * (ey - sy)
                pz[count] = near
                count += 1
        for k in range(1, count - 1):
            _raster_subtriangle(
                px[0],
                py[0],
                pz[0],
                px[k],
                py[k],
                pz[k],
                px[k + 1],
                py[k + 1],
                pz[k + 1],
                f,
                fx,
                fy,
                cx,
                cy,
                inv_depth,
                face_id,
            )


@njit(cache=True)
def _resolve_kernel(
    vertices: np.ndarray,
    faces: np.ndarray,
    fx: float,
    fy: float,
    cx: float,
    cy: float,
    face_id: np.ndarray,
    face_front: np.ndarray,
    depth: np.ndarray,
    bary: np.ndarray,
    front_facing: np.ndarray,
    fill_empty: bool,
) -> None:
    """Exact depth and barycentrics per covered pixel; with ``fill_empty`` also resets empty pixels."""
    height, width = face_id.shape
    last = -1
    ax = ay = az = e1x = e1y = e1z = e2x = e2y = e2z = nx = ny = nz = na = nn = 0.0
    front = False
    for row in range(height):
        dy = (row + 0.5 - cy) / fy
        for col in range(width):
            f = face_id[row, col]
            if f < 0:
                if fill_empty:
                    depth[row, col] = np.inf
                    bary[row, col, 0] = 0.0
                    bary[row, col, 1] = 0.0
                    bary[row, col, 2] = 0.0
                    front_facing[row, col] = False
                continue
            if f != last:
                # the face's plane, reused while neighbouring pixels show the same face
                last = f
                ia = faces[f, 0]
                ib = faces[f, 1]
                ic = faces[f, 2]
                ax = vertices[ia, 0]
                ay = vertices[ia, 1]
                az = vertices[ia, 2]
                e1x = vertices[ib, 0] - ax
                e1y = vertices[ib, 1] - ay
                e1z = vertices[ib, 2] - az
                e2x = vertices[ic, 0] - ax
                e2y = vertices[ic, 1] - ay
                e2z = vertices[ic, 2] - az
                nx = e1y * e2z - e1z * e2y
                ny = e1z * e2x - e1x * e2z
                nz = e1x * e2y - e1y * e2x
                na = nx * ax + ny * ay + nz * az
                nn = nx * nx + ny * ny + nz * nz
                front = face_front[f]
            dx = (col + 0.5 - cx) / fx
            # ray p = s * (dx, dy, 1) meets the plane n . (p - a) = 0 at s = (n . a) / (n . d); z = s.
            s = na / (nx * dx + ny * dy + nz)
            rx = s * dx - ax
            ry = s * dy - ay
            rz = s - az
            # lambda_b = n . (r x e2) / |n|^2, lambda_c = n . (e1 x r) / |n|^2
            lb = (nx * (ry * e2z - rz * e2y) + ny * (rz * e2x - rx * e2z) + nz * (rx * e2y - ry * e2x)) / nn
            lc = (nx * (e1y * rz - e1z * ry) + ny * (e1z * rx - e1x * rz) + nz * (e1x * ry - e1y * rx)) / nn
            depth[row, col] = s
            bary[row, col, 0] = 1.0 - lb - lc
            bary[row, col, 1] = lb
            bary[row, col, 2] = lc
            front_facing[row, col] = front


def _check_mesh(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    verts = np.ascontiguousarray(vertices, dtype=np.float64)
    if verts.ndim != 2 or verts.shape[1] != 3:
        raise ValueError(f"rasterize: 'vertices_cam' must have shape (V, 3), got {verts.shape}")
    tris = np.asarray(faces)
    if tris.ndim != 2 or tris.shape[1] != 3:
        raise ValueError(f"rasterize: 'faces' must have shape (F, 3), got {tris.shape}")
    if tris.size and not np.issubdtype(tris.dtype, np.integer):
        raise ValueError(f"rasterize: 'faces' must be integer vertex indices, got dtype {tris.dtype}")
    tris = np.ascontiguousarray(tris, dtype=np.int64)
    if tris.size and (tris.min() < 0 or tris.max() >= len(verts)):
        raise ValueError(
            f"rasterize: 'faces' indices must lie in [0, {len(verts)}), got [{tris.min()}, {tris.max()}]"
        )
    return verts, tris


def rasterize(
    vertices_cam: np.ndarray,
    faces: np.ndarray,
    camera: PinholeCamera,
    cull_backfaces: bool = False,
    near: float = DEFAULT_NEAR,
    out: Fragments | None = None,
) -> Fragments:
    """Rasterize a triangle mesh given in the camera frame.

    Args:
        vertices_cam: ``(V, 3)`` vertex positions in metres, OpenCV camera frame.
        faces: ``(F, 3)`` integer vertex indices. Several meshes: see :func:`merge_meshes`.
        camera: the pinhole camera (image size and intrinsics).
        cull_backfaces: drop faces whose back side faces the camera.
        near: near clipping plane in metres (> 0).
        out: optional :class:`Fragments` (from :func:`empty_fragments`) whose arrays are overwritten and
            returned, to avoid per-call allocations when rendering many frames.

    Returns:
        :class:`Fragments` with depth, face id, barycentrics and front/back side per pixel.
    """
    verts, tris = _check_mesh(vertices_cam, faces)
    if not isinstance(camera, PinholeCamera):
        raise ValueError(f"rasterize: 'camera' must be a PinholeCamera, got {type(camera).__name__}")
    near = float(near)
    if not near > 0.0:
        raise ValueError(f"rasterize: 'near' must be > 0 metres, got {near}")
    if not np.all(np.isfinite(verts)):
        raise ValueError("rasterize: 'vertices_cam' contains NaN or inf")
    height, width = camera.height, camera.width
    face_front = np.zeros(len(tris), dtype=np.bool_)
    fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy
    if out is None:
        inv_depth = np.zeros((height, width))
        face_id = np.full((height, width), -1, dtype=np.int32)
        _rasterize_kernel(
            verts, tris, fx, fy, cx, cy, near, bool(cull_backfaces), inv_depth, face_id, face_front
        )
        depth = np.full((height, width), np.inf)
        bary = np.zeros((height, width, 3))
        front_facing = np.zeros((height, width), dtype=np.bool_)
        _resolve_kernel(verts, tris, fx, fy, cx, cy, face_id, face_front, depth, bary, front_facing, False)
        return Fragments(depth=depth, face_id=face_id, bary=bary, front_facing=front_facing)
    _check_out(out, height, width)
    out.depth.fill(0.0)  # holds 1/z while rasterizing
    out.face_id.fill(-1)
    _rasterize_kernel(
        verts, tris, fx, fy, cx, cy, near, bool(cull_backfaces), out.depth, out.face_id, face_front
    )
    _resolve_kernel(
        verts, tris, fx, fy, cx, cy, out.face_id, face_front, out.depth, out.bary, out.front_facing, True
    )
    return out


def empty_fragments(camera: PinholeCamera) -> Fragments:
    """Empty :class:`Fragments` for ``camera``, e.g. to reuse across frames with ``rasterize(..., out=)``."""
    height, width = camera.height, camera.width
    return Fragments(
        depth=np.full((height, width), np.inf),
        face_id=np.full((height, width), -1, dtype=np.int32),
        bary=np.zeros((height, width, 3)),
        front_facing=np.zeros((height, width), dtype=np.bool_),
    )


def _check_out(out: Fragments, height: int, width: int) -> None:
    if not isinstance(out, Fragments):
        raise ValueError(
            f"rasterize: 'out' must be Fragments (see empty_fragments), got {type(out).__name__}"
        )
    expected = (
        ("depth", (height, width), np.float64),
        ("face_id", (height, width), np.int32),
        ("bary", (height, width, 3), np.float64),
        ("front_facing", (height, width), np.bool_),
    )
    for name, shape, dtype in expected:
        arr = getattr(out, name)
        if (
            not isinstance(arr, np.ndarray)
            or arr.shape != shape
            or arr.dtype != dtype
            or not arr.flags.c_contiguous
            or not arr.flags.writeable
        ):
            raise ValueError(
                f"rasterize: 'out.{name}' must be a writeable C-contiguous {np.dtype(dtype).name} array "
                f"of shape {shape}, got {getattr(arr, 'dtype', None)} {getattr(arr, 'shape', None)}"
            )


@njit(cache=True)
def _interpolate_kernel(
    face_id: np.ndarray, bary: np.ndarray, faces: np.ndarray, attributes: np.ndarray, out: np.ndarray
) -> None:
    height, width = face_id.shape
    channels = attributes.shape[1]
    for row in range(height):
        for col in range(width):
            f = face_id[row, col]
            if f < 0:
                continue
            ia = faces[f, 0]
            ib = faces[f, 1]
            ic = faces[f, 2]
            la = bary[row, col, 0]
            lb = bary[row, col, 1]
            lc = bary[row, col, 2]
            for ch in range(channels):
                out[row, col, ch] = (
                    la * attributes[ia, ch] + lb * attributes[ib, ch] + lc * attributes[ic, ch]
                )


def interpolate(
    fragments: Fragments, faces: np.ndarray, vertex_attributes: np.ndarray, fill: float = 0.0
) -> np.ndarray:
    """Interpolate per-vertex attributes ``(V, C)`` to the pixels: ``(H, W, C)`` float64 (``fill`` if empty).

    ``faces`` must be the ``(F, 3)`` array that was rasterized. The barycentrics are perspective-correct,
    so interpolating camera-frame vertex positions gives the exact surface point.
    """
    attrs = np.asarray(vertex_attributes, dtype=np.float64)
    if attrs.ndim == 1:
        attrs = attrs[:, None]
    if attrs.ndim != 2:
        raise ValueError(f"interpolate: 'vertex_attributes' must have shape (V, C), got {attrs.shape}")
    tris = np.ascontiguousarray(faces, dtype=np.int64)
    if tris.ndim != 2 or tris.shape[1] != 3:
        raise ValueError(f"interpolate: 'faces' must have shape (F, 3), got {tris.shape}")
    if tris.size and tris.max() >= len(attrs):
        raise ValueError(
            f"interpolate: 'vertex_attributes' has {len(attrs)} rows but 'faces' indexes vertex {tris.max()}"
        )
    if fragments.face_id.size and fragments.face_id.max() >= len(tris):
        raise ValueError("interpolate: 'faces' has fewer faces than the rasterized mesh")
    height, width = fragments.face_id.shape
    out = np.full((height, width, attrs.shape[1]), float(fill))
    _interpolate_kernel(fragments.face_id, fragments.bary, tris, np.ascontiguousarray(attrs), out)
    return out


def face_values(fragments: Fragments, per_face: np.ndarray, fill: float | int = 0) -> np.ndarray:
    """Per-face values ``(F,)`` / ``(F, C)`` looked up per pixel: ``(H, W)`` / ``(H, W, C)`` (fill if empty).

    Typical use: a label map from the ``object_id`` of :func:`merge_meshes`, or flat face colours.
    """
    values = np.asarray(per_face)
    if values.ndim not in (1, 2):
        raise ValueError(f"face_values: 'per_face' must have shape (F,) or (F, C), got {values.shape}")
    face_id = fragments.face_id
    if face_id.size and face_id.max() >= len(values):
        raise ValueError(f"face_values: 'per_face' has {len(values)} rows, face id {face_id.max()} was drawn")
    out = np.full(face_id.shape + values.shape[1:], fill, dtype=values.dtype)
    covered = face_id >= 0
    out[covered] = values[face_id[covered]]
    return out


def merge_meshes(
    meshes: Sequence[tuple[np.ndarray, np.ndarray]],
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate meshes ``[(vertices (V_i, 3), faces (F_i, 3)), ...]`` into one for a single draw call.

    Returns ``(vertices (ΣV, 3) float64, faces (ΣF, 3) int64, object_id (ΣF,) int32)`` where ``object_id``
    is the position of each face's mesh in ``meshes``.
    """
    if len(meshes) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros(0, dtype=np.int32)
    all_verts, all_faces, all_ids = [], [], []
    offset = 0
    for index, (verts, faces) in enumerate(meshes):
        v, f = _check_mesh(verts, faces)
        all_verts.append(v)
        all_faces.append(f + offset)
        all_ids.append(np.full(len(f), index, dtype=np.int32))
        offset += len(v)
    return np.concatenate(all_verts), np.concatenate(all_faces), np.concatenate(all_ids)
