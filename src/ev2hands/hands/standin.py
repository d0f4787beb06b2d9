"""Embedded stand-in hand model in MANO's exact data layout. **This is not MANO.**

The stand-in is generated procedurally and deterministically (no randomness except a fixed-seed completion
of the PCA basis) so that the project runs and is tested without the non-redistributable MANO files. It has
MANO's keys and shapes (778 vertices, 1538 faces open at a 16-vertex wrist loop, 16 joints with MANO's
parents and native joint order, LBS weights, sparse-style ``J_regressor``, 45x45 PCA pose basis,
``hands_mean``, 10 shape directions, 135 pose correctives) and MANO's orientation conventions for the right
hand: wrist near ``(0.096, 0.006, 0.006)`` m, fingers pointing along ``-x``, palm facing ``-y``, thumb toward
``+z``. The left hand is the exact mirror (x negated). Its geometry, joint locations, shape space and pose
space are our own design; any number derived from it says nothing about MANO.

Public API: :func:`standin_params`, :func:`standin_tip_vertex_ids`, :func:`closed_faces`,
:func:`write_standin_pickle`, :data:`MANO_PARENTS`.
"""

from __future__ import annotations

import functools
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np

from ev2hands._atomic import atomic_write_bytes

__all__ = [
    "MANO_PARENTS",
    "NUM_FACES",
    "NUM_JOINTS",
    "NUM_VERTICES",
    "STANDIN_NAME",
    "closed_faces",
    "standin_params",
    "standin_tip_vertex_ids",
    "write_standin_pickle",
]

STANDIN_NAME = "standin-v1"
NUM_VERTICES = 778
NUM_FACES = 1538
NUM_JOINTS = 16
#: MANO kinematic tree, native order: 0 wrist; 1-3 index; 4-6 middle; 7-9 pinky; 10-12 ring; 13-15 thumb.
MANO_PARENTS = np.array([-1, 0, 1, 2, 0, 4, 5, 0, 7, 8, 0, 10, 11, 0, 13, 14], dtype=np.int64)
_ROOT_PARENT_UINT32 = 4294967295

# MANO-like placement of the right wrist joint (metres, world frame of the model).
_WRIST_WORLD = np.array([0.0957, 0.0064, 0.0062])
_RING = 10  # vertices per finger / thumb cross-section ring
_FINGER_NAMES = ("pinky", "ring", "middle", "index")  # palm-column order, ulnar (-z) to radial (+z)
# MANO joint ids (MCP, PIP, DIP) of each finger and of the thumb (CMC, MCP, IP).
_MANO_CHAIN = {
    "index": (1, 2, 3),
    "middle": (4, 5, 6),
    "pinky": (7, 8, 9),
    "ring": (10, 11, 12),
    "thumb": (13, 14, 15),
}

# Design frame (u, w, v): u distal (world -x), w radial / thumb side (world +z), v dorsal (world +y).
# Per finger: MCP (u, w, v) [m], fan angle in the palm plane [rad, + radial], phalanx lengths
# (proximal, middle, distal-to-tip) [m], base half-width [m].
_FINGERS = {
    "index": ((0.090, 0.025, -0.002), 0.10, (0.040, 0.024, 0.022), 0.0095),
    "middle": ((0.094, 0.004, 0.000), 0.02, (0.044, 0.027, 0.023), 0.0098),
    "ring": ((0.088, -0.016, -0.002), -0.07, (0.041, 0.026, 0.022), 0.0092),
    "pinky": ((0.078, -0.035, -0.005), -0.16, (0.032, 0.019, 0.020), 0.0082),
}
_FINGER_DROOP = -0.02  # rad, fingers tilt slightly palmar
_WEB_S = 0.012  # distance MCP -> web (where the fingers separate) [m]
_THUMB_DIRS = ((0.62, 0.74, -0.22), (0.78, 0.55, -0.25), (0.85, 0.45, -0.28))
_THUMB_LENGTHS = (0.036, 0.031, 0.027)  # CMC->MCP, MCP->IP, IP->tip [m]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _ring_angles(n: int) -> np.ndarray:
    """Angles of an ``n``-vertex ring: top (dorsal) from ulnar to radial, then bottom back (rad)."""
    return np.pi - np.pi / n - 2.0 * np.pi * np.arange(n) / n


def _ellipse_ring(
    center: np.ndarray, tangent: np.ndarray, half_w: float, half_v: float, n: int
) -> np.ndarray:
    """Ring of ``n`` points (n,3) around ``center`` in the plane normal to ``tangent`` (design frame)."""
    t = _unit(np.asarray(tangent, dtype=np.float64))
    up = np.array([0.0, 0.0, 1.0]) - t[2] * t
    up = _unit(up)
    side = np.cross(up, t)
    phi = _ring_angles(n)
    return center + half_w * np.cos(phi)[:, None] * side + half_v * np.sin(phi)[:, None] * up


def _palm_ring(u: np.ndarray, w: np.ndarray, v_top: np.ndarray, v_bot: np.ndarray) -> np.ndarray:
    """Palm ring from per-column (T,) arrays: top columns 0..T-1, then bottom columns T-1..0 → (2T,3)."""
    top = np.stack([u, w, v_top], axis=1)
    bot = np.stack([u, w, v_bot], axis=1)[::-1]
    return np.concatenate([top, bot])


def _profile(w: np.ndarray, lo: float, hi: float, power: float = 3.0, floor: float = 0.3) -> np.ndarray:
    s = np.clip(2.0 * (w - lo) / (hi - lo) - 1.0, -1.0, 1.0)
    return np.maximum((1.0 - np.abs(s) ** power) ** (1.0 / power), floor)


class _MeshBuilder:
    """Collects ring vertices and stitches consecutive loops into triangle strips."""

    def __init__(self) -> None:
        self.points: list[np.ndarray] = []
        self.faces: list[np.ndarray] = []
        self.count = 0

    def add(self, pts: np.ndarray) -> np.ndarray:
        pts = np.atleast_2d(pts)
        ids = np.arange(self.count, self.count + len(pts))
        self.points.append(pts)
        self.count += len(pts)
        return ids

    def position(self, ids: np.ndarray) -> np.ndarray:
        allpts = np.concatenate(self.points)
        return allpts[ids]

    def strip(self, loop_a: np.ndarray, loop_b: np.ndarray) -> None:
        """Triangulate between proximal loop ``a`` and distal loop ``b`` (same start and direction)."""
        na, nb = len(loop_a), len(loop_b)
        pa, pb = self.position(loop_a), self.position(loop_b)

        def params(p: np.ndarray) -> np.ndarray:
            seg = np.linalg.norm(np.roll(p, -1, axis=0) - p, axis=1)
            return np.concatenate([[0.0], np.cumsum(seg)]) / seg.sum()

        ta, tb = params(pa), params(pb)
        i = j = 0
        tris = []
        while i < na or j < nb:
            if j >= nb or (i < na and ta[i + 1] <= tb[j + 1]):
                tris.append((loop_a[i % na], loop_a[(i + 1) % na], loop_b[j % nb]))
                i += 1
            else:
                tris.append((loop_a[i % na], loop_b[(j + 1) % nb], loop_b[j % nb]))
                j += 1
        self.faces.append(np.asarray(tris, dtype=np.int64))

    def fan(self, loop: np.ndarray, pole: int) -> None:
        n = len(loop)
        self.faces.append(np.stack([loop, np.roll(loop, -1), np.full(n, pole)], axis=1).astype(np.int64))


def _tube(
    mb: _MeshBuilder,
    base_loop: np.ndarray,
    rings: list[tuple[np.ndarray, np.ndarray, float, float]],
    tip: np.ndarray,
) -> tuple[list[np.ndarray], int]:
    """Sweep rings (center, tangent, half_w, half_v) from ``base_loop`` and close with a pole at ``tip``."""
    prev = base_loop
    ring_ids = []
    for center, tangent, hw, hv in rings:
        ids = mb.add(_ellipse_ring(center, tangent, hw, hv, _RING))
        mb.strip(prev, ids)
        ring_ids.append(ids)
        prev = ids
    pole = int(mb.add(tip[None])[0])
    mb.fan(prev, pole)
    return ring_ids, pole


def _cap_rings(s_start: float, s_tip: float, hw: float, hv: float) -> list[tuple[float, float, float]]:
    """(s, half_w, half_v) of two rings rounding a tube end between ``s_start`` and the pole at ``s_tip``."""
    length = s_tip - s_start
    return [(s_start + length * np.sin(a), hw * np.cos(a), hv * np.cos(a)) for a in np.deg2rad([48.0, 74.0])]


def _finger_geometry(name: str) -> dict[str, np.ndarray | float]:
    (mu, mw, mv), fan, (l1, l2, l3), a0 = _FINGERS[name]
    d = np.array(
        [np.cos(fan) * np.cos(_FINGER_DROOP), np.sin(fan) * np.cos(_FINGER_DROOP), np.sin(_FINGER_DROOP)]
    )
    return {"mcp": np.array([mu, mw, mv]), "dir": d, "lengths": np.array([l1, l2, l3]), "a0": a0}


@functools.lru_cache(maxsize=1)
def _build_right() -> dict[str, np.ndarray]:
    """Build the right-hand mesh, rigging and bases (design frame converted to MANO's world frame)."""
    mb = _MeshBuilder()
    geo = {n: _finger_geometry(n) for n in _FINGER_NAMES}
    cq = np.cos(_ring_angles(_RING)[: _RING // 2])  # local side coords of the 5 top columns
    sq = np.sin(_ring_angles(_RING)[: _RING // 2])

    # Knuckle (web-level) columns: 4 fingers x 5 columns sharing the web columns -> 17 columns.
    k_w, k_top, k_bot, k_u = [], [], [], []
    for j, name in enumerate(_FINGER_NAMES):
        g = geo[name]
        c, vc, a = g["mcp"][1] + _WEB_S * g["dir"][1], g["mcp"][2], g["a0"]
        b = 0.86 * a
        uu = g["mcp"][0] + _WEB_S * g["dir"][0]
        for q in range(5):
            if q == 0 and j > 0:
                continue  # web column shared with the previous finger, set below
            k_w.append(c + a * cq[q])
            k_top.append(vc + b * sq[q])
            k_bot.append(vc - b * sq[q])
            k_u.append(uu)
    k_w, k_top, k_bot, k_u = map(np.array, (k_w, k_top, k_bot, k_u))
    for web in (4, 8, 12):  # webs: midway between neighbouring finger edges, thin
        j = web // 4
        left = geo[_FINGER_NAMES[j - 1]]
        right = geo[_FINGER_NAMES[j]]
        w_left = left["mcp"][1] + _WEB_S * left["dir"][1] + left["a0"] * cq[4]
        w_right = right["mcp"][1] + _WEB_S * right["dir"][1] + right["a0"] * cq[0]
        vmid = 0.5 * (left["mcp"][2] + right["mcp"][2])
        k_w[web] = 0.5 * (w_left + w_right)
        k_top[web], k_bot[web] = vmid + 0.0025, vmid - 0.0025
        k_u[web] = 0.5 * (k_u[web - 1] + k_u[web + 1])
    k_u[0], k_u[16] = k_u[1], k_u[15]
    k_top[[0, 16]] *= 1.1
    k_bot[[0, 16]] *= 1.1

    # Palm rings (design frame), proximal to distal.
    wrist = mb.add(_ellipse_ring(np.array([-0.012, 0.003, 0.0]), [1, 0, 0], 0.029, 0.016, 16))
    n_fingers_thumb = 4 * (11 * _RING + 1) + (11 * _RING + 1)
    n_transition = NUM_VERTICES - (16 + 42 + 42 + 34 + 34 + 34) - n_fingers_thumb
    transition = mb.add(
        _ellipse_ring(np.array([0.004, 0.005, -0.001]), [1, 0, 0], 0.034, 0.0175, n_transition)
    )

    # Split ring S (21 columns): main palm columns 0..16 (col 16 = first web), thumb columns 16..20.
    s_u = 0.045
    main_w = -0.041 + (k_w - k_w[0]) / (k_w[16] - k_w[0]) * (0.031 + 0.041)
    main_prof = _profile(main_w, -0.041, 0.031)
    thumb_c = np.array([s_u, 0.045, -0.006])
    thumb_a, thumb_b = 0.014, 0.012
    s_w = np.concatenate([main_w, thumb_c[1] + thumb_a * cq[1:]])
    s_top = np.concatenate([0.013 * main_prof, thumb_c[2] + thumb_b * sq[1:]])
    s_bot = np.concatenate([-0.013 * main_prof, thumb_c[2] - thumb_b * sq[1:]])
    s_top[16], s_bot[16] = 0.004, -0.008
    p1_w = 0.001 + 0.88 * s_w
    p1_prof = _profile(p1_w, p1_w[0], p1_w[-1])
    s_rad = np.clip((p1_w - 0.01) / 0.04, 0.0, 1.0)
    p1_top = 0.0145 * p1_prof - 0.002 * s_rad
    p1_bot = -(0.0150 + 0.004 * s_rad) * p1_prof
    p1 = mb.add(_palm_ring(np.full(21, 0.020), p1_w, p1_top, p1_bot))
    split = mb.add(_palm_ring(np.full(21, s_u), s_w, s_top, s_bot))
    mb.strip(wrist, transition)
    mb.strip(transition, p1)
    mb.strip(p1, split)
    split_main = np.concatenate([split[:17], split[-17:]])
    split_thumb = split[16:26]

    mid_w = -0.041 + (k_w - k_w[0]) / (k_w[16] - k_w[0]) * (0.036 + 0.041)
    mid_prof = _profile(mid_w, mid_w[0], mid_w[-1], power=4.0)
    mid = mb.add(_palm_ring(np.full(17, 0.062), mid_w, 0.0125 * mid_prof, -0.0135 * mid_prof))
    mcp_w = 0.98 * k_w
    mcp_prof = _profile(mcp_w, mcp_w[0], mcp_w[-1], power=4.0, floor=0.35)
    mcp_u = k_u - _WEB_S
    mcp_ring = mb.add(_palm_ring(mcp_u, mcp_w, 0.0115 * mcp_prof, -0.0125 * mcp_prof))
    knuckle = mb.add(_palm_ring(k_u, k_w, k_top, k_bot))
    mb.strip(split_main, mid)
    mb.strip(mid, mcp_ring)
    mb.strip(mcp_ring, knuckle)

    regress: dict[int, list[tuple[np.ndarray, float]]] = {0: [(wrist, 0.5), (transition, 0.5)]}
    tips: dict[str, int] = {}
    bones_tip: dict[str, np.ndarray] = {}

    # Fingers.
    for j, name in enumerate(_FINGER_NAMES):
        g = geo[name]
        mcp, d, (l1, l2, l3), a0 = g["mcp"], g["dir"], g["lengths"], g["a0"]
        cols = np.arange(4 * j, 4 * j + 5)
        base = np.concatenate([knuckle[cols], knuckle[33 - cols[::-1]]])
        pip, dip, tip_s = l1, l1 + l2, l1 + l2 + l3

        def radius(
            s: float, a0: float = a0, pip: float = pip, dip: float = dip, tip_s: float = tip_s
        ) -> float:
            return a0 * float(np.interp(s, [_WEB_S, pip, dip, tip_s], [0.97, 0.90, 0.82, 0.80]))

        s_list = [
            _WEB_S + 0.009,
            0.5 * (_WEB_S + 0.009 + pip),
            pip - 0.0045,
            pip,
            pip + 0.0045,
            dip - 0.004,
            dip,
            dip + 0.004,
            dip + 0.35 * l3,
        ]
        rings = [(mcp + s * d, d, radius(s), 0.86 * radius(s)) for s in s_list]
        end_a = radius(s_list[-1])
        rings += [
            (mcp + s * d, d, hw, hv) for s, hw, hv in _cap_rings(s_list[-1], tip_s, end_a, 0.86 * end_a)
        ]
        ring_ids, pole = _tube(mb, base, rings, mcp + tip_s * d)
        jm, jp, jd = _MANO_CHAIN[name]
        mcp_cols = np.concatenate([mcp_ring[cols], mcp_ring[33 - cols[::-1]]])
        regress[jm] = [(mcp_cols, 1.0)]
        regress[jp] = [(ring_ids[3], 1.0)]
        regress[jd] = [(ring_ids[6], 1.0)]
        tips[name] = pole

    # Thumb.
    d1, d2, d3 = (_unit(np.array(v)) for v in _THUMB_DIRS)
    p1_thumb = p1[16:26]
    cmc_est = 0.5 * (mb.position(split_thumb).mean(0) + mb.position(p1_thumb).mean(0))
    t_mcp = cmc_est + _THUMB_LENGTHS[0] * d1
    t_ip = t_mcp + _THUMB_LENGTHS[1] * d2
    t_tip = t_ip + _THUMB_LENGTHS[2] * d3
    base_c = mb.position(split_thumb).mean(0)
    ex = np.array([1.0, 0.0, 0.0])
    t_rings = [
        (base_c + 0.30 * (t_mcp - base_c), _unit(ex + d1), 0.0135, 0.0118),
        (base_c + 0.65 * (t_mcp - base_c), d1, 0.0125, 0.0110),
        (t_mcp - 0.005 * d1, d1, 0.0113, 0.0099),
        (t_mcp, _unit(d1 + d2), 0.0110, 0.0096),
        (t_mcp + 0.005 * d2, d2, 0.0106, 0.0093),
        (t_ip - 0.004 * d2, d2, 0.0099, 0.0086),
        (t_ip, _unit(d2 + d3), 0.0097, 0.0084),
        (t_ip + 0.004 * d3, d3, 0.0095, 0.0082),
        (t_ip + 0.35 * _THUMB_LENGTHS[2] * d3, d3, 0.0093, 0.0080),
    ]
    s9 = 0.35 * _THUMB_LENGTHS[2]
    t_rings += [
        (t_ip + s * d3, d3, hw, hv) for s, hw, hv in _cap_rings(s9, _THUMB_LENGTHS[2], 0.0093, 0.0080)
    ]
    t_ring_ids, t_pole = _tube(mb, split_thumb, t_rings, t_tip)
    regress[13] = [(split_thumb, 0.5), (p1_thumb, 0.5)]
    regress[14] = [(t_ring_ids[3], 1.0)]
    regress[15] = [(t_ring_ids[6], 1.0)]
    tips["thumb"] = t_pole

    design = np.concatenate(mb.points)
    faces = np.concatenate(mb.faces)
    assert design.shape == (NUM_VERTICES, 3) and faces.shape == (NUM_FACES, 3), (design.shape, faces.shape)
    wrist_fan = np.stack([np.zeros(14, np.int64), np.arange(2, 16), np.arange(1, 15)], axis=1)
    wrist_fan = wrist[wrist_fan]

    # Design (u, w, v) -> world (x, y, z) = (X0 - u, Y0 + v, Z0 + w); a proper rotation.
    to_world = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    verts = design @ to_world.T + _WRIST_WORLD
    closed = np.concatenate([faces, wrist_fan])
    if _signed_volume(verts, closed) < 0:
        faces = faces[:, ::-1].copy()
        wrist_fan = wrist_fan[:, ::-1].copy()

    j_reg = np.zeros((NUM_JOINTS, NUM_VERTICES))
    for joint, parts in regress.items():
        for ids, weight in parts:
            j_reg[joint, ids] += weight / len(ids)
    joints = j_reg @ verts
    tip_ids = np.array([tips[n] for n in ("thumb", "index", "middle", "ring", "pinky")], dtype=np.int64)
    for name in ("index", "middle", "ring", "pinky", "thumb"):
        bones_tip[name] = verts[tips[name]]
    weights = _skinning_weights(verts, joints, bones_tip, _vertex_regions(mb, tips))
    normals = _vertex_normals(verts, np.concatenate([faces, wrist_fan]))
    return {
        "v_template": verts,
        "f": faces.astype(np.uint32),
        "closed_extra": wrist_fan.astype(np.int64),
        "J_regressor": j_reg,
        "J": joints,
        "weights": weights,
        "tip_ids": tip_ids,
        "normals": normals,
        "to_world": to_world,
    }


def _vertex_regions(mb: _MeshBuilder, tips: dict[str, int]) -> np.ndarray:
    """Region label per vertex: 0 palm, 1..4 index/middle/ring/pinky, 5 thumb (by construction order)."""
    labels = np.zeros(NUM_VERTICES, dtype=np.int64)
    per_finger = 11 * _RING + 1
    codes = {"index": 1, "middle": 2, "ring": 3, "pinky": 4, "thumb": 5}
    for name, pole in tips.items():
        labels[pole - per_finger + 1 : pole + 1] = codes[name]
    return labels


def _point_segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distances (N,) from points (N,3) to the segment a-b."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _skinning_weights(
    verts: np.ndarray,
    joints: np.ndarray,
    tips: dict[str, np.ndarray],
    regions: np.ndarray,
    sigma: float = 0.0075,
) -> np.ndarray:
    """LBS weights (778,16): Gaussian of the distance to each joint's bone, restricted per region."""
    dist = np.full((NUM_VERTICES, NUM_JOINTS), np.inf)
    chains = {"index": 1, "middle": 2, "ring": 3, "pinky": 4, "thumb": 5}
    palm_bones = [_point_segment_distance(verts, joints[0], joints[_MANO_CHAIN[n][0]]) for n in _MANO_CHAIN]
    dist[:, 0] = np.min(palm_bones, axis=0)
    allowed = np.zeros((NUM_VERTICES, NUM_JOINTS), dtype=bool)
    allowed[:, 0] = True
    for name, code in chains.items():
        ids = _MANO_CHAIN[name]
        ends = [joints[ids[1]], joints[ids[2]], tips[name]]
        for k, end in zip(ids, ends):
            dist[:, k] = _point_segment_distance(verts, joints[k], end)
        mask = (regions == code) | (regions == 0)
        allowed[np.ix_(mask, list(ids))] = True
    dist = np.where(allowed, dist, np.inf)
    d2 = dist**2 - np.min(dist, axis=1, keepdims=True) ** 2
    w = np.exp(-d2 / sigma**2)
    w[w < 1e-3] = 0.0
    return w / w.sum(axis=1, keepdims=True)


def _face_normals_areas(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    tri = verts[faces]
    return 0.5 * np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])


def _vertex_normals(verts: np.ndarray, faces: np.ndarray) -> np.ndarray:
    fn = _face_normals_areas(verts, faces)
    vn = np.zeros_like(verts)
    for c in range(3):
        np.add.at(vn, faces[:, c], fn)
    return _unit(vn)


def _signed_volume(verts: np.ndarray, faces: np.ndarray) -> float:
    tri = verts[faces]
    return float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6.0)


# ----------------------------------------------------------------------------------------------------------
# Shape space, pose correctives, PCA pose space.


def _finger_membership(weights: np.ndarray) -> dict[str, np.ndarray]:
    """Per finger (incl. thumb): summed LBS weight of its three joints, (778,)."""
    return {n: weights[:, list(ids)].sum(axis=1) for n, ids in _MANO_CHAIN.items()}


def _radial_offsets(
    verts: np.ndarray, joints: np.ndarray, tips: np.ndarray, weights: np.ndarray
) -> np.ndarray:
    """Offset (778,3) of each vertex from the axis of its dominant bone (palm: wrist->middle MCP line)."""
    ends = np.empty((NUM_JOINTS, 3))
    for name, ids in _MANO_CHAIN.items():
        tip = tips[("thumb", "index", "middle", "ring", "pinky").index(name)]
        ends[list(ids)] = [joints[ids[1]], joints[ids[2]], tip]
    ends[0] = joints[4]
    k = np.argmax(weights, axis=1)
    a, b = joints[k], ends[k]
    ab = b - a
    t = np.einsum("ij,ij->i", verts - a, ab) / np.einsum("ij,ij->i", ab, ab)
    return verts - (a + t[:, None] * ab)


def _shape_dirs(base: dict[str, np.ndarray]) -> np.ndarray:
    """20 shape directions (778,3,20) in metres per unit beta; the first 10 are the model's ``shapedirs``.

    0 overall scale, 1 finger length, 2 palm width, 3 hand thickness, 4 palm length, 5 thumb length,
    6 finger girth, 7 index-vs-ring length, 8 finger spread, 9 palm thickness; 10..19 smooth extra
    components (only stored in the pickle's 20-component array, like MANO's file).
    """
    v, joints, w = base["v_template"], base["J"], base["weights"]
    tips = v[base["tip_ids"]]
    x_dist, y_dorsal, z_radial = np.array([-1.0, 0, 0]), np.array([0, 1.0, 0]), np.array([0, 0, 1.0])
    member = _finger_membership(w)
    palm = w[:, 0]
    radial = _radial_offsets(v, joints, tips, w)
    dirs = np.zeros((NUM_VERTICES, 3, 20))

    def stretch(name: str) -> np.ndarray:
        mcp = joints[_MANO_CHAIN[name][0]]
        tip = tips[("thumb", "index", "middle", "ring", "pinky").index(name)]
        axis = _unit(tip - mcp)
        s = np.clip((v - mcp) @ axis, 0.0, None)
        return member[name][:, None] * s[:, None] * axis

    four = ("index", "middle", "ring", "pinky")
    centre_z = joints[4, 2]
    dirs[:, :, 0] = 0.06 * (v - joints[0])
    dirs[:, :, 1] = 0.10 * sum(stretch(n) for n in four)
    mcp_shift = sum(member[n][:, None] * (joints[_MANO_CHAIN[n][0], 2] - centre_z) for n in _MANO_CHAIN)
    dirs[:, 2, 2] = 0.08 * (palm * (v[:, 2] - centre_z) + mcp_shift[:, 0])
    dirs[:, :, 3] = 0.10 * (radial @ np.outer(y_dorsal, y_dorsal))
    along = np.clip((v - joints[0]) @ x_dist, 0.0, None)
    mcp_along = sum(member[n] * ((joints[_MANO_CHAIN[n][0]] - joints[0]) @ x_dist) for n in _MANO_CHAIN)
    dirs[:, :, 4] = 0.08 * ((palm * along + mcp_along)[:, None] * x_dist)
    dirs[:, :, 5] = 0.12 * stretch("thumb")
    fingers_all = sum(member[n] for n in _MANO_CHAIN)
    dirs[:, :, 6] = 0.12 * fingers_all[:, None] * radial
    dirs[:, :, 7] = 0.08 * (stretch("index") - stretch("ring") - 0.5 * stretch("pinky"))
    for name, angle in zip(four, (0.05, 0.01, -0.025, -0.05)):
        mcp = joints[_MANO_CHAIN[name][0]]
        dirs[:, :, 8] += angle * member[name][:, None] * np.cross(y_dorsal, v - mcp)
    dirs[:, :, 9] = 0.12 * palm[:, None] * (radial @ np.outer(y_dorsal, y_dorsal))
    # Extra components: smooth low-frequency fields (fixed, deterministic).
    rel = (v - joints[0]) / 0.1
    for k in range(10):
        freq = 1.0 + 0.5 * k
        phase = np.array([0.3, 1.1, 2.0]) * (k + 1)
        field = np.sin(freq * rel + phase) * 0.002
        dirs[:, :, 10 + k] = field * (z_radial if k % 2 else y_dorsal)
    return dirs


def _pose_dirs(base: dict[str, np.ndarray], amplitude: float = 0.003) -> np.ndarray:
    """Pose correctives (778,3,135): a normal bulge of ``amplitude`` m per unit ``1 - cos(angle)`` at each
    joint, on the vertices blended between the joint and its parent (offsets LBS's volume loss)."""
    w, n = base["weights"], base["normals"]
    dirs = np.zeros((NUM_VERTICES, 3, 135))
    for k in range(1, NUM_JOINTS):
        g = np.clip(4.0 * w[:, k] * w[:, MANO_PARENTS[k]], 0.0, 1.0)
        for diag in (0, 4, 8):
            dirs[:, :, 9 * (k - 1) + diag] = -0.5 * amplitude * g[:, None] * n
    return dirs


def _joint_axes(base: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Rotation axes (world, rest frame) used to design the PCA basis."""
    joints, tips = base["J"], base["v_template"][base["tip_ids"]]
    palm_normal = np.array([0.0, -1.0, 0.0])
    axes: dict[str, np.ndarray] = {}
    for name, ids in _MANO_CHAIN.items():
        tip = tips[("thumb", "index", "middle", "ring", "pinky").index(name)]
        d = _unit(tip - joints[ids[0]])
        if name == "thumb":
            target = _unit(palm_normal + np.array([0.0, 0.0, -0.6]))
            axes["thumb_curl"] = _unit(np.cross(d, target))
        else:
            axes[f"{name}_flex"] = _unit(np.cross(d, palm_normal))
    axes["spread"] = np.array([0.0, 1.0, 0.0])
    axes["thumb_oppose"] = _unit(np.array([1.0, 0.0, 0.0]) + 0.3 * axes["thumb_curl"])
    axes["thumb_adduct"] = np.array([0.0, -1.0, 0.0])
    return axes


def _pca_basis(base: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Orthonormal PCA basis (45,45) (rows) with interpretable leading components, and ``hands_mean`` (45,).

    0 curl all fingers, 1 spread, 2 thumb opposition, 3-6 index/middle/ring/pinky curl, 7 thumb curl,
    8 knuckle (MCP) bend vs. PIP/DIP, 9 thumb adduction; the rest completes the basis (fixed seed).
    """
    ax = _joint_axes(base)
    four = ("index", "middle", "ring", "pinky")

    def vec(entries: list[tuple[int, np.ndarray]]) -> np.ndarray:
        out = np.zeros(45)
        for joint, aa in entries:
            out[3 * (joint - 1) : 3 * joint] += aa
        return out

    def curl(name: str, gains: tuple[float, float, float] = (1.0, 1.2, 0.8)) -> list[tuple[int, np.ndarray]]:
        return [(j, g * ax[f"{name}_flex"]) for j, g in zip(_MANO_CHAIN[name], gains)]

    thumb = _MANO_CHAIN["thumb"]
    design = [
        vec(
            [
                *(e for n in four for e in curl(n)),
                (thumb[1], 0.5 * ax["thumb_curl"]),
                (thumb[2], 0.5 * ax["thumb_curl"]),
            ]
        ),
        vec(
            [(_MANO_CHAIN[n][0], s * ax["spread"]) for n, s in zip(four, (1.0, 0.2, -0.5, -1.0))]
            + [(thumb[0], -0.8 * ax["thumb_adduct"])]
        ),
        vec(
            [
                (thumb[0], ax["thumb_oppose"]),
                (thumb[1], 0.4 * ax["thumb_curl"]),
                (thumb[2], 0.3 * ax["thumb_curl"]),
            ]
        ),
        *(vec(curl(n)) for n in four),
        vec([(thumb[1], ax["thumb_curl"]), (thumb[2], ax["thumb_curl"])]),
        vec([e for n in four for e in curl(n, (1.0, -0.7, -0.7))]),
        vec([(thumb[0], ax["thumb_adduct"])]),
    ]
    rng = np.random.default_rng(20240302)
    mat = np.concatenate([np.stack(design), rng.standard_normal((45 - len(design), 45))])
    q, r = np.linalg.qr(mat.T)
    q = q * np.sign(np.diag(r))[None, :]
    components = q.T.copy()
    mean = vec(
        [(j, g * ax[f"{n}_flex"]) for n in four for j, g in zip(_MANO_CHAIN[n], (0.12, 0.22, 0.10))]
        + [(thumb[0], 0.15 * ax["thumb_oppose"]), (thumb[1], 0.10 * ax["thumb_curl"])]
    )
    return components, mean


def _mirror_axis_angle(pose45: np.ndarray) -> np.ndarray:
    """Mirror axis-angles (..., 45) across x: (a_x, -a_y, -a_z) per joint."""
    return pose45 * np.tile([1.0, -1.0, -1.0], 15)


@functools.lru_cache(maxsize=2)
def _standin_full(side: str) -> dict[str, np.ndarray]:
    base = _build_right()
    shape20 = _shape_dirs(base)
    posedirs = _pose_dirs(base)
    components, mean = _pca_basis(base)
    params = {
        "v_template": base["v_template"].copy(),
        "f": base["f"].copy(),
        "J_regressor": base["J_regressor"].copy(),
        "J": base["J"].copy(),
        "weights": base["weights"].copy(),
        "kintree_table": np.stack(
            [np.where(MANO_PARENTS < 0, _ROOT_PARENT_UINT32, MANO_PARENTS), np.arange(NUM_JOINTS)]
        ).astype(np.int64),
        "shapedirs": shape20[:, :, :10].copy(),
        "posedirs": posedirs,
        "hands_components": components,
        "hands_mean": mean,
        "hands_coeffs": np.zeros((1554, 45)),
        "bs_style": "lbs",
        "bs_type": "lrotmin",
        "_shapedirs20": shape20,
        "_closed_extra": base["closed_extra"].copy(),
        "_tip_ids": base["tip_ids"].copy(),
    }
    if side == "left":
        mx = np.array([-1.0, 1.0, 1.0])
        params["v_template"] = params["v_template"] * mx
        params["J"] = params["J"] * mx
        params["f"] = params["f"][:, ::-1].copy()
        params["_closed_extra"] = params["_closed_extra"][:, ::-1].copy()
        params["shapedirs"] = params["shapedirs"] * mx[None, :, None]
        params["_shapedirs20"] = params["_shapedirs20"] * mx[None, :, None]
        # (R_L - I) = M (R_R - I) M with M = diag(-1,1,1): entry (a,b) flips when exactly one of a,b is 0.
        entry_sign = np.outer(mx, mx).ravel()
        params["posedirs"] = params["posedirs"] * mx[None, :, None] * np.tile(entry_sign, 15)[None, None, :]
        params["hands_components"] = _mirror_axis_angle(params["hands_components"])
        params["hands_mean"] = _mirror_axis_angle(params["hands_mean"])
    for value in params.values():
        if isinstance(value, np.ndarray):
            value.setflags(write=False)
    return params


def check_side(side: str) -> str:
    """``side`` if it is 'left' or 'right', else ``ValueError``."""
    if side not in ("left", "right"):
        raise ValueError(f"side must be 'left' or 'right', got {side!r}")
    return side


def standin_params(side: str) -> dict[str, np.ndarray]:
    """The stand-in model of ``side`` as a dict in MANO's pkl key layout (plain numpy; **not MANO**).

    Keys and shapes: ``v_template`` (778,3) m, ``f`` (1538,3) uint32, ``J_regressor`` (16,778) dense,
    ``J`` (16,3), ``weights`` (778,16), ``kintree_table`` (2,16) int64, ``shapedirs`` (778,3,10),
    ``posedirs`` (778,3,135), ``hands_components`` (45,45), ``hands_mean`` (45,), ``hands_coeffs`` (1554,45),
    ``bs_style``, ``bs_type``. Returns fresh copies.
    """
    full = _standin_full(check_side(side))
    return {
        k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in full.items() if not k.startswith("_")
    }


def standin_tip_vertex_ids(side: str = "right") -> np.ndarray:
    """Fingertip vertex ids (5,) of the stand-in: thumb, index, middle, ring, pinky (same on both sides)."""
    return _standin_full(check_side(side))["_tip_ids"].copy()


def closed_faces(side: str, faces: np.ndarray | None = None) -> np.ndarray:
    """Faces (1552,3) int64: the open faces (default: the stand-in's) plus 14 wrist faces closing the mesh.

    The 14 faces fan the 16-vertex wrist loop of the stand-in, wound so that normals stay outward.
    """
    full = _standin_full(check_side(side))
    open_faces = full["f"] if faces is None else np.asarray(faces)
    return np.concatenate([open_faces.astype(np.int64), full["_closed_extra"]])


# ----------------------------------------------------------------------------------------------------------
# Writing the stand-in as a MANO-format pickle.


class _ChumpyCh:
    """Stand-in for ``chumpy.ch.Ch`` (pickled under that name; value in ``x``)."""

    _pickle_as = ("chumpy.ch", "Ch")

    def __init__(self, x: np.ndarray) -> None:
        self.x = np.asarray(x)


class _ChumpySelect:
    """Stand-in for ``chumpy.reordering.Select``: value ``a.ravel()[idxs].reshape(preferred_shape)``."""

    _pickle_as = ("chumpy.reordering", "Select")

    def __init__(self, a: _ChumpyCh, idxs: np.ndarray, preferred_shape: tuple[int, ...]) -> None:
        self.a = a
        self.idxs = idxs
        self.preferred_shape = preferred_shape


class _MANOStylePickler(pickle._Pickler):  # type: ignore[name-defined,misc]
    """Pure-Python pickler that writes our stub classes under chumpy's names and csc_matrix under the old
    ``scipy.sparse.csc`` module path, as in the MANO v1.2 files."""

    def save_global(self, obj: Any, name: str | None = None) -> None:
        import scipy.sparse

        spec = getattr(obj, "_pickle_as", None) if isinstance(obj, type) else None
        if obj is scipy.sparse.csc_matrix:
            spec = ("scipy.sparse.csc", "csc_matrix")
        if spec is None:
            super().save_global(obj, name)
            return
        self.write(pickle.GLOBAL + f"{spec[0]}\n{spec[1]}\n".encode("ascii"))
        self.memoize(obj)


def write_standin_pickle(
    path: str | os.PathLike[str], side: str, chumpy_style: bool = True, left_shapedirs_bug: bool = True
) -> Path:
    """Write the stand-in of ``side`` as a pickle in MANO v1.2's layout; returns the path.

    ``chumpy_style=True``: like the released files — ``v_template``, ``J``, ``weights``, ``posedirs`` as
    ``chumpy.ch.Ch`` objects, ``shapedirs`` as a ``chumpy.reordering.Select`` of 10 out of 20 stored
    components, ``J_regressor`` as ``scipy.sparse.csc.csc_matrix`` (old module path), protocol 2; and for
    the left hand with ``left_shapedirs_bug`` the right hand's ``shapedirs`` (MANO's known bug). Reading it
    needs our chumpy-free loader (or chumpy). ``chumpy_style=False``: plain numpy arrays (what smplx reads).
    If ``path`` is a folder, the file is ``MANO_RIGHT.pkl`` / ``MANO_LEFT.pkl`` inside it.
    """
    import scipy.sparse

    side = check_side(side)
    out = Path(path)
    if out.is_dir() or out.suffix != ".pkl":
        out = out / f"MANO_{side.upper()}.pkl"
    full = _standin_full(side)
    data: dict[str, Any] = standin_params(side)
    if not chumpy_style:
        payload = pickle.dumps(data, protocol=2)
    else:
        shape20 = np.array(full["_shapedirs20"])
        if side == "left" and left_shapedirs_bug:
            shape20 = np.array(_standin_full("right")["_shapedirs20"])
        idxs = np.arange(shape20.size).reshape(shape20.shape)[:, :, :10].ravel()
        data["shapedirs"] = _ChumpySelect(_ChumpyCh(shape20), idxs, (NUM_VERTICES, 3, 10))
        for key in ("v_template", "J", "weights", "posedirs"):
            data[key] = _ChumpyCh(data[key])
        data["J_regressor"] = scipy.sparse.csc_matrix(data["J_regressor"])
        import io

        buffer = io.BytesIO()
        _MANOStylePickler(buffer, protocol=2).dump(data)
        payload = buffer.getvalue()
    atomic_write_bytes(out, payload)
    return out
