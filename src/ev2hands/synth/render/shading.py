"""Lighting and per-pixel shading: ambient + point lights, Lambertian diffuse and an optional mild specular.

Lights are drawn once per sequence (positions and RGB intensities) and may drift *slowly* (smooth sinusoids
below ~0.5 Hz); there is no per-frame re-randomisation (the official simulator's flicker, §7 step 5).
All colours are linear RGB; positions are metres in the OpenCV camera frame (x right, y down, z forward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["LightRig", "random_light_rig", "shade", "shade_fragments", "vertex_normals"]


@dataclass(frozen=True)
class LightRig:
    """Ambient + L point lights with slow sinusoidal drift.

    ``ambient`` (3,) linear RGB; ``positions`` (L,3) metres; ``intensities`` (L,3) linear RGB at 1 m
    (inverse-square falloff); drift: position offset ``pos_amp (L,3)·sin(2π·freq·t + phase)`` and intensity
    factor ``1 + int_amp (L,)·sin(2π·freq·t + phase)``.
    """

    ambient: np.ndarray
    positions: np.ndarray
    intensities: np.ndarray
    pos_amp: np.ndarray
    int_amp: np.ndarray
    freq_hz: np.ndarray
    phase: np.ndarray

    def at(self, t_us: int | float) -> tuple[np.ndarray, np.ndarray]:
        """Light ``(positions (L,3), intensities (L,3))`` at time ``t_us`` (µs)."""
        arg = 2.0 * np.pi * self.freq_hz * (float(t_us) * 1e-6) + self.phase
        wave = np.sin(arg)
        positions = self.positions + self.pos_amp * wave[:, None]
        intensities = self.intensities * (1.0 + self.int_amp * wave)[:, None]
        return positions, intensities

    def brightness(self, t_us: np.ndarray) -> np.ndarray:
        """Per-light intensity factor (N, L) at times ``t_us`` (N,); used for the brightness bound."""
        t = np.asarray(t_us, dtype=np.float64)[:, None] * 1e-6
        wave = np.sin(2.0 * np.pi * self.freq_hz[None] * t + self.phase[None])
        return 1.0 + self.int_amp[None] * wave


def random_light_rig(
    rng: np.random.Generator,
    num_lights: int = 5,
    ambient_range: tuple[float, float] = (0.08, 0.25),
    intensity_range: tuple[float, float] = (0.15, 0.6),
    drift: bool = True,
    max_drift_hz: float = 0.5,
    max_intensity_drift: float = 0.1,
    max_position_drift_m: float = 0.05,
) -> LightRig:
    """Draw a light rig for one sequence: lights around and in front of the camera, slightly tinted."""
    ambient = rng.uniform(*ambient_range) * rng.uniform(0.9, 1.1, size=3)
    # Lights between the camera and the hands (z up to ~0.6 m), spread ±1.2 m sideways and mostly above.
    positions = np.stack(
        [
            rng.uniform(-1.2, 1.2, num_lights),
            rng.uniform(-1.2, 0.4, num_lights),
            rng.uniform(-0.4, 0.6, num_lights),
        ],
        axis=1,
    )
    intensities = rng.uniform(*intensity_range, size=(num_lights, 1)) * rng.uniform(
        0.85, 1.15, size=(num_lights, 3)
    )
    scale = 1.0 if drift else 0.0
    return LightRig(
        ambient=ambient,
        positions=positions,
        intensities=intensities,
        pos_amp=scale * rng.uniform(-max_position_drift_m, max_position_drift_m, size=(num_lights, 3)),
        int_amp=scale * rng.uniform(0.0, max_intensity_drift, size=num_lights),
        freq_hz=rng.uniform(0.05, max_drift_hz, size=num_lights),
        phase=rng.uniform(0.0, 2.0 * np.pi, size=num_lights),
    )


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (V,3) of a triangle mesh ``vertices (V,3)``, ``faces (F,3)``."""
    tri = vertices[faces]
    face_n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normals = np.zeros_like(vertices)
    flat = faces.reshape(-1)
    rep = np.repeat(face_n, 3, axis=0)
    for axis in range(3):
        normals[:, axis] = np.bincount(flat, weights=rep[:, axis], minlength=vertices.shape[0])
    norm = np.linalg.norm(normals, axis=1, keepdims=True)
    return normals / np.maximum(norm, 1e-12)


def shade(
    points: np.ndarray,
    normals: np.ndarray,
    albedo: np.ndarray,
    light_positions: np.ndarray,
    light_intensities: np.ndarray,
    ambient: np.ndarray,
    specular: float = 0.0,
    shininess: float = 24.0,
) -> np.ndarray:
    """Linear RGB (M,3) of surface samples ``points (M,3)`` with unit ``normals (M,3)`` and ``albedo (M,3)``.

    ``albedo·(ambient + Σ_l I_l·max(0, n·l̂)/d_l²) + specular·Σ_l I_l·max(0, n·ĥ)^shininess/d_l²`` (Blinn-Phong
    highlight, viewer at the camera centre). Normals should already face the camera.
    """
    to_light = light_positions[None, :, :] - points[:, None, :]
    dist2 = np.maximum(np.einsum("mlc,mlc->ml", to_light, to_light), 1e-4)
    l_dir = to_light / np.sqrt(dist2)[..., None]
    n_dot_l = np.maximum(np.einsum("mc,mlc->ml", normals, l_dir), 0.0)
    diffuse = (n_dot_l / dist2) @ light_intensities
    color = albedo * (ambient[None, :] + diffuse)
    if specular > 0.0:
        view = -points / np.maximum(np.linalg.norm(points, axis=1, keepdims=True), 1e-9)
        half = l_dir + view[:, None, :]
        half /= np.maximum(np.linalg.norm(half, axis=-1, keepdims=True), 1e-9)
        n_dot_h = np.maximum(np.einsum("mc,mlc->ml", normals, half), 0.0)
        spec = np.where(n_dot_l > 0, n_dot_h**shininess, 0.0) / dist2
        color = color + specular * (spec @ light_intensities)
    return color


@njit(cache=True, inline="always")
def _int_power(base: float, exponent: int) -> float:
    """``base**exponent`` for a non-negative integer exponent by repeated squaring (no libm ``pow``)."""
    result = 1.0
    while exponent > 0:
        if exponent & 1:
            result *= base
        base *= base
        exponent >>= 1
    return result


@njit(cache=True)
def _shade_fragments_kernel(
    face_id,
    bary,
    faces,
    vertices,
    normals,
    albedo,
    face_label,
    light_pos,
    light_int,
    ambient,
    specular,
    shininess,
    out_rgb,
    out_label,
):  # type: ignore[no-untyped-def]
    height, width = face_id.shape
    num_lights = light_pos.shape[0]
    int_shininess = int(shininess)
    use_int_power = float(int_shininess) == shininess and 0 <= int_shininess <= 1024
    for row in range(height):
        for col in range(width):
            f = face_id[row, col]
            if f < 0:
                continue
            ia, ib, ic = faces[f, 0], faces[f, 1], faces[f, 2]
            la, lb, lc = bary[row, col, 0], bary[row, col, 1], bary[row, col, 2]
            px = la * vertices[ia, 0] + lb * vertices[ib, 0] + lc * vertices[ic, 0]
            py = la * vertices[ia, 1] + lb * vertices[ib, 1] + lc * vertices[ic, 1]
            pz = la * vertices[ia, 2] + lb * vertices[ib, 2] + lc * vertices[ic, 2]
            nx = la * normals[ia, 0] + lb * normals[ib, 0] + lc * normals[ic, 0]
            ny = la * normals[ia, 1] + lb * normals[ib, 1] + lc * normals[ic, 1]
            nz = la * normals[ia, 2] + lb * normals[ib, 2] + lc * normals[ic, 2]
            nn = math.sqrt(nx * nx + ny * ny + nz * nz)
            if nn < 1e-12:
                nn = 1e-12
            nx, ny, nz = nx / nn, ny / nn, nz / nn
            if nx * px + ny * py + nz * pz > 0.0:
                nx, ny, nz = -nx, -ny, -nz
            pn = math.sqrt(px * px + py * py + pz * pz)
            vx, vy, vz = -px / pn, -py / pn, -pz / pn
            diff0, diff1, diff2 = ambient[0], ambient[1], ambient[2]
            spec0, spec1, spec2 = 0.0, 0.0, 0.0
            for k in range(num_lights):
                lx, ly, lz = light_pos[k, 0] - px, light_pos[k, 1] - py, light_pos[k, 2] - pz
                d2 = lx * lx + ly * ly + lz * lz
                if d2 < 1e-4:
                    d2 = 1e-4
                d = math.sqrt(d2)
                lx, ly, lz = lx / d, ly / d, lz / d
                ndl = nx * lx + ny * ly + nz * lz
                if ndl <= 0.0:
                    continue
                w = ndl / d2
                diff0 += w * light_int[k, 0]
                diff1 += w * light_int[k, 1]
                diff2 += w * light_int[k, 2]
                if specular > 0.0:
                    hx, hy, hz = lx + vx, ly + vy, lz + vz
                    hn = math.sqrt(hx * hx + hy * hy + hz * hz)
                    if hn > 1e-9:
                        ndh = (nx * hx + ny * hy + nz * hz) / hn
                        if ndh > 0.0:
                            if use_int_power:
                                s = _int_power(ndh, int_shininess) / d2
                            else:
                                s = ndh**shininess / d2
                            spec0 += s * light_int[k, 0]
                            spec1 += s * light_int[k, 1]
                            spec2 += s * light_int[k, 2]
            a0 = la * albedo[ia, 0] + lb * albedo[ib, 0] + lc * albedo[ic, 0]
            a1 = la * albedo[ia, 1] + lb * albedo[ib, 1] + lc * albedo[ic, 1]
            a2 = la * albedo[ia, 2] + lb * albedo[ib, 2] + lc * albedo[ic, 2]
            out_rgb[row, col, 0] = min(max(a0 * diff0 + specular * spec0, 0.0), 1.0)
            out_rgb[row, col, 1] = min(max(a1 * diff1 + specular * spec1, 0.0), 1.0)
            out_rgb[row, col, 2] = min(max(a2 * diff2 + specular * spec2, 0.0), 1.0)
            out_label[row, col] = face_label[f]


def shade_fragments(
    face_id: np.ndarray,
    bary: np.ndarray,
    faces: np.ndarray,
    vertices: np.ndarray,
    normals: np.ndarray,
    albedo: np.ndarray,
    face_label: np.ndarray,
    light_positions: np.ndarray,
    light_intensities: np.ndarray,
    ambient: np.ndarray,
    background: np.ndarray,
    specular: float = 0.0,
    shininess: float = 24.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Fused per-pixel interpolation + :func:`shade` over rasterizer fragments (numba).

    ``face_id (H,W)`` / ``bary (H,W,3)`` from :func:`ev2hands.synth.render.raster.rasterize`; per-vertex
    ``vertices``, unit ``normals`` and ``albedo`` (V,3); ``face_label (F,)`` uint8. Returns
    ``(rgb (H,W,3) float32 clipped to [0,1] over ``background``, label (H,W) uint8)``. Normals are flipped to
    face the camera. Same formula as :func:`shade`.
    """
    rgb = np.array(background, dtype=np.float32, copy=True)
    label = np.zeros(face_id.shape, dtype=np.uint8)
    _shade_fragments_kernel(
        face_id,
        bary,
        np.ascontiguousarray(faces, dtype=np.int64),
        np.ascontiguousarray(vertices, np.float64),
        np.ascontiguousarray(normals, np.float64),
        np.ascontiguousarray(albedo, np.float64),
        np.ascontiguousarray(face_label, np.uint8),
        np.ascontiguousarray(light_positions, np.float64),
        np.ascontiguousarray(light_intensities, np.float64),
        np.ascontiguousarray(ambient, np.float64),
        float(specular),
        float(shininess),
        rgb,
        label,
    )
    return rgb, label
