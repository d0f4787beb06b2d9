"""Collision detection and PenetrationLoss timings on one CPU core.

Scene: the two stand-in hands (right hand and left hand at mean pose, palm to palm, pushed 1 cm past
first contact), fused into one mesh (2 × 1538 faces). Run:
`.venv/bin/python benchmarks/bench_collisions.py [--repeats N] [--depth-mm D]`.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import argparse

import numba
import numpy as np
import torch

from _machine import cpu_model, load_average, median_seconds  # same folder (run as a script)
from ev2hands.hands import PenetrationLoss, find_collisions
from ev2hands.hands.collisions import find_collisions_bruteforce, fuse_meshes
from ev2hands.hands.layer import load_hand_model


def place_in_contact(
    left: torch.Tensor, right: torch.Tensor, faces: torch.Tensor, depth_m: float, axis: int = 0
) -> torch.Tensor:
    """Fused `(1,V,3)` vertices with `right` moved along `axis` to `depth_m` past first contact with `left`.

    Bisection between a separated start (right mesh 0.5 m further along the axis) and the centred position.
    """
    direction = torch.zeros(3, dtype=left.dtype)
    direction[axis] = 1.0
    centred = right - right.mean(0) + left.mean(0)

    def fused(shift: float) -> torch.Tensor:
        return torch.cat([left, centred + shift * direction])[None]

    def collides(shift: float) -> bool:
        return find_collisions(fused(shift), faces)[0].shape[0] > 0

    apart, touching = 0.5, 0.0
    if not collides(touching):
        raise RuntimeError("the two meshes do not overlap when centred")
    for _ in range(40):
        mid = 0.5 * (apart + touching)
        if collides(mid):
            touching = mid
        else:
            apart = mid
    return fused(apart - depth_m)


def hands_scene(depth_m: float) -> tuple[torch.Tensor, torch.Tensor, str]:
    """Fused `(1,3076,3)` vertices and `(3076,3)` faces of the two stand-in hands palm to palm."""
    meshes = []
    # The left model mirrors the right in x; turning it by π about z mirrors it in y: palms face each other.
    for side, orient in (("left", [0.0, 0.0, np.pi]), ("right", [0.0, 0.0, 0.0])):
        model = load_hand_model(side, num_pca_comps=6)
        output = model(
            global_orient=torch.tensor([orient]),
            hand_pose=torch.zeros(1, 6),
            betas=torch.zeros(1, 10),
            transl=torch.zeros(1, 3),
        )
        meshes.append((output.vertices[0].detach().double(), torch.as_tensor(model.faces)))
    (left, left_faces), (right, right_faces) = meshes
    _, faces = fuse_meshes([left[None], right[None]], [left_faces, right_faces])
    vertices = place_in_contact(left, right, faces, depth_m, axis=1)
    return (
        vertices,
        faces,
        (
            f"stand-in hands at mean pose, palm to palm, {len(left_faces)} + "
            f"{len(right_faces)} faces, pushed {depth_m * 1e3:.0f} mm past first contact"
        ),
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--depth-mm", type=float, default=10.0)
    args = parser.parse_args()
    torch.set_num_threads(1)

    vertices, faces, description = hands_scene(args.depth_mm * 1e-3)
    vertices32 = vertices.float()
    rng = np.random.default_rng(0)
    batch = vertices32 + torch.as_tensor(rng.normal(scale=5e-4, size=(16, 1, 3)), dtype=torch.float32)

    pairs = find_collisions(vertices32, faces)[0]
    num_pairs = pairs.shape[0]
    fast = median_seconds(lambda: find_collisions(vertices32, faces), args.repeats)
    sweep = median_seconds(lambda: find_collisions(vertices32, faces, broad_phase="sweep"), args.repeats)
    fast_batch = tuple(
        t / 16 for t in median_seconds(lambda: find_collisions(batch, faces), max(5, args.repeats // 16))
    )
    brute = median_seconds(
        lambda: find_collisions_bruteforce(vertices32, faces), max(5, args.repeats // 20), warmup=1
    )
    assert torch.equal(find_collisions_bruteforce(vertices32, faces)[0], pairs)

    loss_fn = PenetrationLoss()
    loss_rows = []
    for size in (1, 8):
        frames = batch[:size].clone()

        def forward_backward(frames: torch.Tensor = frames) -> None:
            leaf = frames.clone().requires_grad_(True)
            loss_fn(leaf, faces).sum().backward()

        precomputed = find_collisions(frames, faces)

        def loss_only(frames: torch.Tensor = frames, precomputed: list = precomputed) -> None:
            leaf = frames.clone().requires_grad_(True)
            loss_fn(leaf, faces, collision_pairs=precomputed).sum().backward()

        loss_rows.append(
            (
                size,
                median_seconds(forward_backward, max(5, args.repeats // 4)),
                median_seconds(loss_only, max(5, args.repeats // 4)),
            )
        )

    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical cores visible, load {load_average()})")
    print(
        f"threads: torch {torch.get_num_threads()}, numba {numba.get_num_threads()}; "
        f"torch {torch.__version__}, numba {numba.__version__}, numpy {np.__version__}"
    )
    print(
        f"scene: {description}; {num_pairs} colliding pairs "
        f"({num_pairs / faces.shape[0] * 100:.2f} % of {faces.shape[0]} faces), float32 input"
    )
    print()
    print(f"{'what':58s} {'median ms':>10s} {'min ms':>8s} {'vs brute':>9s}")
    rows = [
        ("find_collisions_bruteforce (torch all-pairs AABB + SAT), B=1", brute),
        ("find_collisions (numba grid + SAT), B=1", fast),
        ("find_collisions (numba sort-and-sweep + SAT), B=1", sweep),
        ("find_collisions (numba grid + SAT), B=16, per frame", fast_batch),
    ]
    for name, (median, best) in rows:
        print(f"{name:58s} {median * 1e3:10.3f} {best * 1e3:8.3f} {brute[0] / median:9.1f}")
    goal = "met" if fast[0] <= 5e-3 else "NOT met"
    print(f"goal <= 5 ms/frame on one core (median, B=1): {goal}; ratio = brute median / median")
    print()
    print(
        f"{'PenetrationLoss forward+backward, median (min) ms':50s} {'B':>3s} {'with detection':>16s} "
        f"{'pairs given':>16s}"
    )
    for size, total, only in loss_rows:
        print(
            f"{'':50s} {size:3d} {total[0] * 1e3:8.2f} ({total[1] * 1e3:5.2f}) "
            f"{only[0] * 1e3:8.2f} ({only[1] * 1e3:5.2f})"
        )


if __name__ == "__main__":
    main()
