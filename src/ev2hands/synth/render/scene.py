"""The synthetic scene of one sequence: two hands, forearm cylinders, lights, background and distractors.

Everything random is drawn **once per sequence** from the sequence's generator (vertex noise, lights, their
slow drift, background, distractor shapes and paths), so nothing flickers from frame to frame. Geometry is
in the OpenCV camera frame (metres). A render gives linear RGB (H,W,3), a label map (H,W) uint8 from the
rasterizer's per-face object ids (0 background/forearm/distractor, 1 left hand, 2 right hand) and depth.

* **Hands**: the hand model's mesh (wrist closed with ``closed_faces`` when available) plus a fixed per-vertex
  Gaussian offset (std ``vertex_noise_std_m``, default 3 mm) expressed in the hand's root frame, so the
  bumps move rigidly with the hand instead of flickering.
* **Forearms**: capped cylinders (radius 2.75 cm) starting at the wrist joint and pointing along a blend of
  the hand's wrist→middle-MCP axis (reversed) and a per-sequence elbow direction (away from the camera,
  downwards and outwards). Label 0.
* **Distractors**: large ellipsoids (torso/arm-like) behind the hands moving slowly along smooth
  sinusoidal paths; they create background events (label 0). A sequence without hands always has at least
  one, moving at up to ``hand_free_distractor_speed_mps`` (a passing arm or person), so its windows hold
  events.
* **Small fast objects** (``small_object_probability``, off by default): a row of 2–6 small spheres (radius
  1.2–3.5 cm, like the balls of a Newton's cradle or thrown balls) swinging together, or 1–3 thin rods
  (radius 0.4–1 cm, 10–40 cm long: strings, poles, tool handles), 0.5–1.4 m from the camera, at up to
  ``small_object_speed_mps``. Label 0: hand-sized moving shapes that are not hands, so presence and the
  segmentation cannot take "a small moving thing with many edges" for a hand.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ev2hands.synth.motion.motion import rotvec_to_matrix
from ev2hands.synth.render.backgrounds import PROCEDURAL_KINDS, make_background
from ev2hands.synth.render.camera import PinholeCamera
from ev2hands.synth.render.shading import LightRig, random_light_rig, shade_fragments, vertex_normals

__all__ = ["FrameGeometry", "Render", "Scene", "SceneConfig", "cylinder_mesh", "ellipsoid_mesh"]

WRIST, MIDDLE_MCP = 0, 9
LABEL_BACKGROUND, LABEL_LEFT, LABEL_RIGHT = 0, 1, 2


@dataclass(frozen=True)
class SceneConfig:
    """Scene randomisation settings (all drawn once per sequence)."""

    vertex_noise_std_m: float = 0.003
    forearm: bool = True
    forearm_radius_m: float = 0.0275
    forearm_length_m: float = 0.35
    forearm_segments: int = 24
    forearm_hand_axis_weight: float = 0.6
    num_lights: int = 5
    light_drift: bool = True
    ambient_range: tuple[float, float] = (0.08, 0.25)
    light_intensity_range: tuple[float, float] = (0.08, 0.3)
    specular: float = 0.04
    albedo_vertex_jitter: float = 0.04
    background_kinds: tuple[str, ...] = PROCEDURAL_KINDS
    photo_dir: str | None = None
    photo_probability: float = 0.5
    distractors_max: int = 2
    distractor_probability: float = 0.6
    distractor_max_speed_mps: float = 0.3
    hand_free_distractor_speed_mps: float = 1.0
    small_object_probability: float = 0.0
    """Chance that a sequence also holds small fast objects (module docstring); 0 draws nothing, so the
    scenes of earlier datasets are unchanged."""
    small_object_speed_mps: float = 1.5
    optical_blur_px: float = 0.0
    """σ (px) of a Gaussian lens blur applied to every rendered sub-frame before the colour filter; 0 = off
    (the default). The rasterizer samples pixel centres, so without it an edge switches a pixel within one
    sub-frame interval and the simulator's linear interpolation leaves the start of that interval short of
    events (docs/sim_to_real.md, "Event-rate spectrum"). Not in ``conf/generate.yaml``: set it with
    ``+scene.optical_blur_px=0.7``."""

    @classmethod
    def from_dict(cls, values: dict[str, Any] | None) -> SceneConfig:
        """Build from a (Hydra) mapping; unknown keys → ValueError naming them."""
        values = dict(values or {})
        known = set(cls.__dataclass_fields__)
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"scene config: unknown keys {unknown}; valid keys are {sorted(known)}")
        for key in ("ambient_range", "light_intensity_range", "background_kinds"):
            if key in values and values[key] is not None:
                values[key] = tuple(values[key])
        cfg = cls(**values)
        bad = [k for k in cfg.background_kinds if k not in PROCEDURAL_KINDS]
        if bad:
            raise ValueError(f"scene.background_kinds: unknown kinds {bad}; valid: {PROCEDURAL_KINDS}")
        if not (np.isfinite(cfg.optical_blur_px) and 0.0 <= cfg.optical_blur_px <= 10.0):
            raise ValueError(f"scene.optical_blur_px must be in [0, 10] px, got {cfg.optical_blur_px}")
        if not 0.0 <= cfg.small_object_probability <= 1.0 or cfg.small_object_speed_mps <= 0:
            raise ValueError(
                "scene: small_object_probability must be in [0, 1] and small_object_speed_mps > 0, got "
                f"{cfg.small_object_probability} and {cfg.small_object_speed_mps}"
            )
        if cfg.vertex_noise_std_m < 0 or cfg.forearm_radius_m <= 0 or cfg.num_lights < 0:
            raise ValueError(
                "scene: vertex_noise_std_m ≥ 0, forearm_radius_m > 0 and num_lights ≥ 0 required"
            )
        return cfg


def cylinder_mesh(segments: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unit cylinder template: ``(ring_uv (S,2) cos/sin, faces (F,3), layout)``.

    Vertex layout of a cylinder a → b: ``[S start ring, S end ring, S end-cap ring, end centre]``
    (the start is hidden inside the hand, so it has no cap). Faces wind outwards.
    """
    angle = 2 * np.pi * np.arange(segments) / segments
    ring = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    i = np.arange(segments)
    j = (i + 1) % segments
    side = np.concatenate([np.stack([i, j, segments + j], 1), np.stack([i, segments + j, segments + i], 1)])
    centre = 3 * segments
    cap = np.stack([2 * segments + i, 2 * segments + j, np.full(segments, centre)], 1)
    return ring, np.concatenate([side, cap]).astype(np.int64), np.array([segments, centre + 1])


def _orthonormal_basis(direction: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (...,3) perpendicular to unit ``direction`` (...,3)."""
    helper = np.where(np.abs(direction[..., :1]) < 0.9, np.array([1.0, 0, 0]), np.array([0, 1.0, 0]))
    u = np.cross(direction, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    v = np.cross(direction, u)
    return u, v


def ellipsoid_mesh(n_lat: int = 10, n_lon: int = 18) -> tuple[np.ndarray, np.ndarray]:
    """Unit sphere UV mesh ``(vertices (V,3), faces (F,3))`` with outward winding."""
    lat = np.linspace(0, np.pi, n_lat + 1)[1:-1]
    lon = np.linspace(0, 2 * np.pi, n_lon, endpoint=False)
    ll, oo = np.meshgrid(lat, lon, indexing="ij")
    body = np.stack([np.sin(ll) * np.cos(oo), np.sin(ll) * np.sin(oo), np.cos(ll)], -1).reshape(-1, 3)
    verts = np.concatenate([[[0, 0, 1.0]], body, [[0, 0, -1.0]]])
    faces = []
    top, bottom = 0, len(verts) - 1
    for k in range(n_lon):
        k2 = (k + 1) % n_lon
        faces.append([top, 1 + k2, 1 + k])
        last = 1 + (n_lat - 2) * n_lon
        faces.append([bottom, last + k, last + k2])
    for r in range(n_lat - 2):
        for k in range(n_lon):
            k2 = (k + 1) % n_lon
            a, b = 1 + r * n_lon + k, 1 + r * n_lon + k2
            c, d = a + n_lon, b + n_lon
            faces.extend([[a, b, d], [a, d, c]])
    return verts, np.asarray(faces, dtype=np.int64)


@dataclass(frozen=True)
class _Distractor:
    radii: np.ndarray
    rotation: np.ndarray
    centre: np.ndarray
    amplitude: np.ndarray
    freq_hz: np.ndarray
    phase: np.ndarray
    albedo: np.ndarray

    def vertices(self, unit: np.ndarray, t_us: np.ndarray) -> np.ndarray:
        """(T, V, 3) camera-frame vertices at times ``t_us`` (T,)."""
        t = np.asarray(t_us, dtype=np.float64)[:, None] * 1e-6
        centre = self.centre + self.amplitude * np.sin(2 * np.pi * self.freq_hz * t + self.phase)
        local = (unit * self.radii) @ self.rotation.T
        return local[None] + centre[:, None, :]


@dataclass(frozen=True, eq=False)
class FrameGeometry:
    """Scene geometry at T times (camera frame, metres); absent hands have NaN vertices/joints.

    ``hand_vertices (T,2,V,3)`` with the per-sequence vertex noise, ``joints (T,2,21,3)`` without noise,
    ``present (T,2)``, ``forearm_vertices (T,2,Vf,3)``, ``distractor_vertices (T,D,Vd,3)``.
    """

    t_us: np.ndarray
    hand_vertices: np.ndarray
    joints: np.ndarray
    present: np.ndarray
    forearm_vertices: np.ndarray
    distractor_vertices: np.ndarray
    motion: Any = field(repr=False, default=None)

    def take(self, index: int) -> FrameGeometry:
        """The geometry of one time as a T=1 FrameGeometry."""
        sl = slice(index, index + 1)
        return FrameGeometry(
            self.t_us[sl],
            self.hand_vertices[sl],
            self.joints[sl],
            self.present[sl],
            self.forearm_vertices[sl],
            self.distractor_vertices[sl],
        )


@dataclass(frozen=True, eq=False)
class Render:
    """One rendered sub-frame: ``rgb (H,W,3)`` float32 linear, ``label (H,W)`` uint8, ``depth (H,W)`` m."""

    rgb: np.ndarray
    label: np.ndarray
    depth: np.ndarray


class Scene:
    """All per-sequence scene state; geometry and renders at arbitrary times.

    Args:
        motion: a ``MotionSequence`` (``sample(t_us) -> HandMotion``).
        models: ``(left, right)`` hand models (``ev2hands.hands.load_hand_model``) matching the motion's PCA.
        camera: the pinhole camera.
        config: :class:`SceneConfig`.
        rng: the sequence's generator (drawn from exactly once per sequence, in a fixed order).
        skin_albedo: (3,) linear RGB of the subject's skin.
    """

    def __init__(
        self,
        motion: Any,
        models: Sequence[Any],
        camera: PinholeCamera,
        config: SceneConfig,
        rng: np.random.Generator,
        skin_albedo: np.ndarray,
    ) -> None:
        self.motion = motion
        self.models = tuple(models)
        self.camera = camera
        self.config = config
        self.hand_faces = [
            self._hand_faces(side, model) for side, model in zip(("left", "right"), self.models)
        ]
        num_verts = int(self.models[0].faces.max()) + 1 if hasattr(self.models[0], "faces") else 778
        num_verts = max(num_verts, int(max(f.max() for f in self.hand_faces)) + 1)
        self.num_hand_vertices = num_verts

        self.background, self.background_kind = make_background(
            camera.height,
            camera.width,
            rng,
            config.background_kinds,
            config.photo_dir,
            config.photo_probability,
        )
        self.lights: LightRig = random_light_rig(
            rng,
            num_lights=config.num_lights,
            ambient_range=config.ambient_range,
            intensity_range=config.light_intensity_range,
            drift=config.light_drift,
        )
        self.vertex_noise = rng.normal(0.0, config.vertex_noise_std_m, size=(2, num_verts, 3))
        skin = np.clip(np.asarray(skin_albedo, dtype=np.float64).reshape(3), 0.0, 1.0)
        jitter = 1.0 + config.albedo_vertex_jitter * rng.standard_normal((2, num_verts, 1))
        self.hand_albedo = np.clip(skin[None, None] * jitter, 0.0, 1.0)
        self.forearm_albedo = np.clip(skin * rng.uniform(0.85, 1.05, size=3), 0.0, 1.0)
        sides = self._outward_signs(motion)
        self.elbow_dirs = np.stack(
            [[s * rng.uniform(0.1, 0.5), rng.uniform(0.3, 0.8), rng.uniform(0.4, 0.9)] for s in sides]
        )
        self.elbow_dirs /= np.linalg.norm(self.elbow_dirs, axis=1, keepdims=True)
        self._cyl_ring, self._cyl_faces, _ = cylinder_mesh(config.forearm_segments)
        self._unit_sphere, self._sphere_faces = ellipsoid_mesh()
        self.distractors: list[_Distractor] = []
        # a sequence without hands always has a (faster) distractor: its only moving object
        hand_free = not self._probe(motion).present.any()
        speed = config.hand_free_distractor_speed_mps if hand_free else config.distractor_max_speed_mps
        if config.distractors_max > 0 and (rng.uniform() < config.distractor_probability or hand_free):
            for _ in range(int(rng.integers(1, config.distractors_max + 1))):
                self.distractors.append(self._random_distractor(rng, speed))
        if config.small_object_probability > 0 and rng.uniform() < config.small_object_probability:
            self.distractors.extend(self._small_objects(rng, config.small_object_speed_mps))
        self._face_cache: dict[tuple[bool, bool], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    # -- construction helpers ------------------------------------------------------------------------------
    @staticmethod
    def _hand_faces(side: str, model: Any) -> np.ndarray:
        faces = np.asarray(model.faces.cpu().numpy() if hasattr(model.faces, "cpu") else model.faces)
        try:
            from ev2hands.hands.standin import closed_faces

            closed = np.asarray(closed_faces(side))
            if closed.shape[0] > faces.shape[0] and np.array_equal(closed[: faces.shape[0]], faces):
                return closed.astype(np.int64)
        except (ImportError, ValueError, AttributeError):
            pass
        return faces.astype(np.int64)

    @staticmethod
    def _probe(motion: Any) -> Any:
        """The motion at 5 times spread over the sequence (``HandMotion``)."""
        return motion.sample(np.linspace(0, motion.duration_us, 5).round().astype(np.int64))

    @staticmethod
    def _outward_signs(motion: Any) -> np.ndarray:
        """Per hand ±1: the image side (x sign) its elbow points to, from the hands' mean x positions."""
        probe = Scene._probe(motion)
        x = np.where(probe.present, probe.transl[..., 0], np.nan)
        mean_x = np.array([np.nanmean(x[:, s]) if np.any(probe.present[:, s]) else np.nan for s in (0, 1)])
        if np.all(np.isfinite(mean_x)) and mean_x[0] != mean_x[1]:
            return np.sign(mean_x - mean_x.mean())
        return np.where(np.isfinite(mean_x) & (mean_x != 0), np.sign(np.nan_to_num(mean_x)), [1.0, -1.0])

    def _random_distractor(self, rng: np.random.Generator, max_speed_mps: float) -> _Distractor:
        kind = rng.integers(2)
        if kind == 0:
            radii = np.array([rng.uniform(0.12, 0.22), rng.uniform(0.2, 0.35), rng.uniform(0.08, 0.14)])
        else:
            radii = np.array([rng.uniform(0.04, 0.06), rng.uniform(0.2, 0.35), rng.uniform(0.04, 0.06)])
        rotation = rotvec_to_matrix(rng.normal(0, 0.6, size=3))
        centre = np.array([rng.uniform(-0.35, 0.35), rng.uniform(-0.15, 0.25), rng.uniform(1.0, 1.6)])
        freq = rng.uniform(0.2, 0.8, size=3)
        max_amp = max_speed_mps / (2 * np.pi * freq)
        amplitude = rng.uniform(0.3, 1.0, size=3) * np.minimum(max_amp, np.array([0.12, 0.08, 0.1]))
        return _Distractor(
            radii=radii,
            rotation=rotation,
            centre=centre,
            amplitude=amplitude,
            freq_hz=freq,
            phase=rng.uniform(0, 2 * np.pi, size=3),
            albedo=rng.uniform(0.05, 0.6, size=3),
        )

    @staticmethod
    def _small_objects(rng: np.random.Generator, max_speed_mps: float) -> list[_Distractor]:
        """A swinging row of small spheres or a few thin rods (module docstring), all on one path shape."""
        freq = np.full(3, rng.uniform(0.5, 2.5))
        direction = rng.normal(size=3) * np.array([1.0, 1.0, 0.4])
        direction /= max(np.linalg.norm(direction), 1e-9)
        amplitude = direction * min(rng.uniform(0.3, 1.0) * max_speed_mps / (2 * np.pi * freq[0]), 0.25)
        centre = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2), rng.uniform(0.5, 1.4)])
        phase = rng.uniform(0, 2 * np.pi)
        albedo = rng.uniform(0.05, 0.9, size=3)
        out = []
        if rng.uniform() < 0.5:
            count, radius = int(rng.integers(2, 7)), rng.uniform(0.012, 0.035)
            row = rng.normal(size=3) * np.array([1.0, 0.3, 0.2])
            row /= max(np.linalg.norm(row), 1e-9)
            lag = rng.uniform(0.0, 0.6)  # phase step along the row: a wave, or all together
            for i in range(count):
                out.append(_Distractor(
                    radii=np.full(3, radius), rotation=np.eye(3),
                    centre=centre + (i - (count - 1) / 2) * 2.05 * radius * row, amplitude=amplitude,
                    freq_hz=freq, phase=np.full(3, phase + i * lag), albedo=albedo,
                ))  # fmt: skip
        else:
            for _ in range(int(rng.integers(1, 4))):
                thick = rng.uniform(0.004, 0.01)
                out.append(_Distractor(
                    radii=np.array([thick, rng.uniform(0.05, 0.2), thick]),
                    rotation=rotvec_to_matrix(rng.normal(0, 1.0, size=3)),
                    centre=centre + rng.uniform(-0.12, 0.12, size=3) * np.array([1.0, 1.0, 0.3]),
                    amplitude=amplitude, freq_hz=freq, phase=np.full(3, phase + rng.uniform(0, 1.0)),
                    albedo=albedo,
                ))  # fmt: skip
        return out

    # -- geometry ------------------------------------------------------------------------------------------
    def geometry(self, t_us: np.ndarray) -> FrameGeometry:
        """Geometry of all scene objects at sequence-local times ``t_us`` (T,) int64."""
        from ev2hands.synth.motion.motion import hand_meshes

        t_us = np.asarray(t_us, dtype=np.int64)
        hm = self.motion.sample(t_us)
        for name in ("global_orient", "hand_pose", "betas", "transl"):
            if not np.all(np.isfinite(getattr(hm, name))):
                raise ValueError(f"motion {getattr(self.motion, 'action', '?')}: non-finite {name}")
        verts, joints = hand_meshes(
            self.models, hm.global_orient, hm.hand_pose, hm.betas, hm.transl, hm.present
        )
        rot = rotvec_to_matrix(hm.global_orient)  # (T,2,3,3)
        if self.config.vertex_noise_std_m > 0:
            noise = np.einsum("thij,hvj->thvi", rot, self.vertex_noise[:, : verts.shape[2]])
            verts = verts + noise
        forearm = self._forearm_vertices(joints, hm.present)
        if self.distractors:
            dist = np.stack([d.vertices(self._unit_sphere, t_us) for d in self.distractors], axis=1)
        else:
            dist = np.zeros((len(t_us), 0, len(self._unit_sphere), 3))
        return FrameGeometry(t_us, verts, joints, hm.present.copy(), forearm, dist, motion=hm)

    def _forearm_vertices(self, joints: np.ndarray, present: np.ndarray) -> np.ndarray:
        wrist = joints[:, :, WRIST]
        hand_axis = joints[:, :, MIDDLE_MCP] - wrist
        hand_axis /= np.maximum(np.linalg.norm(hand_axis, axis=-1, keepdims=True), 1e-9)
        w = self.config.forearm_hand_axis_weight
        direction = -w * hand_axis + (1 - w) * self.elbow_dirs[None]
        direction /= np.maximum(np.linalg.norm(direction, axis=-1, keepdims=True), 1e-9)
        direction = np.where(np.isfinite(direction), direction, np.array([0.0, 0.0, 1.0]))
        u, v = _orthonormal_basis(direction)
        radius = self.config.forearm_radius_m
        offsets = radius * (
            self._cyl_ring[:, 0, None] * u[:, :, None] + self._cyl_ring[:, 1, None] * v[:, :, None]
        )
        start = wrist[:, :, None] + offsets
        end_centre = wrist + self.config.forearm_length_m * direction
        end = end_centre[:, :, None] + offsets
        out = np.concatenate([start, end, end, end_centre[:, :, None]], axis=2)
        out[~present] = np.nan
        return out

    def track_pixels(self, t_us: np.ndarray) -> tuple[np.ndarray, FrameGeometry]:
        """Projected positions ``(T, P, 2)`` px of all moving vertices (NaN where absent) + the geometry."""
        geo = self.geometry(t_us)
        pts = [geo.hand_vertices.reshape(len(t_us), -1, 3)]
        if self.config.forearm:
            pts.append(geo.forearm_vertices.reshape(len(t_us), -1, 3))
        pts.append(geo.distractor_vertices.reshape(len(t_us), -1, 3))
        allpts = np.concatenate(pts, axis=1)
        flat = allpts.reshape(-1, 3)
        uv = np.full((flat.shape[0], 2), np.nan)
        finite = np.all(np.isfinite(flat), axis=1)
        uv[finite] = self.camera.project(flat[finite])
        return uv.reshape(len(t_us), -1, 2), geo

    # -- rendering -----------------------------------------------------------------------------------------
    def _merged_topology(self, present: tuple[bool, bool]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Faces (F,3), per-face label (F,), per-vertex albedo (V,3) for a given hand presence."""
        if present in self._face_cache:
            return self._face_cache[present]
        faces, labels, albedo = [], [], []
        offset = 0
        nv = self.num_hand_vertices
        for side in (0, 1):
            if not present[side]:
                continue
            faces.append(self.hand_faces[side] + offset)
            labels.append(np.full(len(self.hand_faces[side]), LABEL_LEFT + side, np.uint8))
            albedo.append(self.hand_albedo[side, :nv])
            offset += nv
        if self.config.forearm:
            nf = len(self._cyl_ring) * 3 + 1
            for side in (0, 1):
                if not present[side]:
                    continue
                faces.append(self._cyl_faces + offset)
                labels.append(np.zeros(len(self._cyl_faces), np.uint8))
                albedo.append(np.broadcast_to(self.forearm_albedo, (nf, 3)))
                offset += nf
        for d in self.distractors:
            faces.append(self._sphere_faces + offset)
            labels.append(np.zeros(len(self._sphere_faces), np.uint8))
            albedo.append(np.broadcast_to(d.albedo, (len(self._unit_sphere), 3)))
            offset += len(self._unit_sphere)
        result = (
            np.concatenate(faces) if faces else np.zeros((0, 3), np.int64),
            np.concatenate(labels) if labels else np.zeros(0, np.uint8),
            np.concatenate(albedo) if albedo else np.zeros((0, 3)),
        )
        self._face_cache[present] = result
        return result

    def frame_vertices(self, geo: FrameGeometry, index: int = 0) -> np.ndarray:
        """Merged camera-frame vertices (V,3) of time ``index`` of ``geo`` (topology order)."""
        present = tuple(bool(p) for p in geo.present[index])
        parts = [geo.hand_vertices[index, s, : self.num_hand_vertices] for s in (0, 1) if present[s]]
        if self.config.forearm:
            parts += [geo.forearm_vertices[index, s] for s in (0, 1) if present[s]]
        parts += list(geo.distractor_vertices[index])
        return np.concatenate(parts) if parts else np.zeros((0, 3))

    def render(self, geo: FrameGeometry, index: int = 0) -> Render:
        """Render time ``index`` of ``geo``: linear RGB, label map and depth."""
        from ev2hands.synth.render.raster import rasterize

        present = tuple(bool(p) for p in geo.present[index])
        faces, face_label, albedo = self._merged_topology(present)
        verts = self.frame_vertices(geo, index)
        height, width = self.camera.height, self.camera.width
        if faces.shape[0] == 0:
            return Render(
                self.background.copy(), np.zeros((height, width), np.uint8), np.full((height, width), np.inf)
            )
        frags = rasterize(verts, faces, self.camera)
        light_pos, light_int = self.lights.at(int(geo.t_us[index]))
        rgb, label = shade_fragments(
            frags.face_id,
            frags.bary,
            faces,
            verts,
            vertex_normals(verts, faces),
            albedo,
            face_label,
            light_pos,
            light_int,
            self.lights.ambient,
            self.background,
            specular=self.config.specular,
        )
        return Render(rgb, label, frags.depth)
