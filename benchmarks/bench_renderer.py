"""Rasterizer throughput at 346×260 for two hand-sized meshes + two forearm cylinders (one core).

Run: ``.venv/bin/python benchmarks/bench_renderer.py [--frames N]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import trimesh

from _machine import cpu_model, load_average  # same folder (run as a script)
from ev2hands.synth.render.camera import PinholeCamera
from ev2hands.synth.render.raster import empty_fragments, face_values, interpolate, merge_meshes, rasterize

GOAL_FPS = 500.0


def _hand_meshes() -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    """Two hands [left, right] in the camera frame: the project's hand model if present, else stand-ins."""
    try:
        import torch

        from ev2hands.hands import load_hand_model

        meshes = []
        for side, x in (("left", -0.07), ("right", 0.07)):
            model = load_hand_model(side)
            zeros = torch.zeros(1, 3)
            out = model(
                zeros,
                torch.zeros(1, model.num_pca_comps if hasattr(model, "num_pca_comps") else 6),
                torch.zeros(1, 10),
                torch.tensor([[x, 0.0, 0.5]]),
            )
            meshes.append((out.vertices[0].double().numpy(), model.faces.numpy()))
        return meshes, "ev2hands.hands.load_hand_model (778 vertices, 1538 faces each)"
    except Exception:
        rng = np.random.default_rng(0)
        points = rng.normal(size=(771, 3))
        points /= np.linalg.norm(points, axis=1, keepdims=True)
        hull = trimesh.convex.convex_hull(points * [0.045, 0.09, 0.02])
        assert len(hull.faces) == 1538
        meshes = [(hull.vertices + np.array([x, 0.0, 0.5]), hull.faces) for x in (-0.07, 0.07)]
        return (
            meshes,
            "stand-in ellipsoids (convex hull of 771 points, 1538 faces each; hand model not available)",
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--frames", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3, help="interleaved repeats; best is reported")
    args = parser.parse_args()
    camera = PinholeCamera.davis346()
    hands, hand_source = _hand_meshes()
    forearm = trimesh.creation.cylinder(radius=0.0275, height=0.35, sections=36)
    forearm.apply_transform(trimesh.transformations.rotation_matrix(0.6, [1.0, 0.0, 0.0]))
    meshes = [*hands] + [(forearm.vertices + np.array([x, 0.2, 0.6]), forearm.faces) for x in (-0.07, 0.07)]
    verts, faces, object_id = merge_meshes(meshes)
    labels_per_face = np.array([1, 2, 0, 0], dtype=np.uint8)[object_id]
    normals = np.random.default_rng(1).normal(size=verts.shape)
    rng = np.random.default_rng(2)
    offsets = np.cumsum(rng.normal(0.0, 5e-4, (args.frames, 1, 3)), axis=0)  # small motion per frame
    frames = [verts + off for off in offsets]

    reuse = empty_fragments(camera)
    cases = {
        "rasterize (both sides)": lambda v: rasterize(v, faces, camera),
        "rasterize (both sides, reused out=)": lambda v: rasterize(v, faces, camera, out=reuse),
        "rasterize (cull back faces)": lambda v: rasterize(v, faces, camera, cull_backfaces=True),
        "rasterize + label map + 3-ch interpolate": lambda v: (
            lambda fr: (face_values(fr, labels_per_face), interpolate(fr, faces, normals))
        )(rasterize(v, faces, camera)),
    }
    # interleaved repeats, best of each: load on a shared machine then biases all cases alike
    best = dict.fromkeys(cases, 0.0)
    best_cpu = dict.fromkeys(cases, 0.0)
    for _ in range(args.repeats):
        for label, fn in cases.items():
            fn(frames[0])
            start, start_cpu = time.perf_counter(), time.thread_time()
            for frame in frames:
                fn(frame)
            best[label] = max(best[label], args.frames / (time.perf_counter() - start))
            best_cpu[label] = max(best_cpu[label], args.frames / (time.thread_time() - start_cpu))
    coverage = rasterize(frames[0], faces, camera).mask.mean()
    print(
        f"CPU: {cpu_model()} (load {load_average()})"
        f" | numba kernels single-threaded | os.cpu_count()={os.cpu_count()}"
    )
    print(
        f"scene: {hand_source}; + 2 forearm cylinders (36 sections); {len(faces)} faces; "
        f"{camera.width}x{camera.height}; coverage {coverage:.1%}; {args.frames} frames, best of "
        f"{args.repeats} interleaved runs"
    )
    print("frames/s: wall clock; cpu frames/s: this thread's CPU time (less sensitive to a loaded machine)")
    head = f"{'what':45s} {'frames/s':>9s} {'ms/frame':>9s} {'vs goal':>8s}"
    print(f"{head} {'cpu frames/s':>13s} {'vs goal':>8s}")
    for label, fps in best.items():
        cpu = best_cpu[label]
        wall = f"{label:45s} {fps:9.0f} {1e3 / fps:9.3f} {fps / GOAL_FPS:7.2f}x"
        print(f"{wall} {cpu:13.0f} {cpu / GOAL_FPS:7.2f}x")


if __name__ == "__main__":
    main()
