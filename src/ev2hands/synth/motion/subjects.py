"""Synthetic subjects (hand shape + skin albedo) and the train / val / test splits they belong to.

Each split owns a disjoint range of subject ids (``SPLIT_ID_BASE[split] ≤ id < base + SPLIT_ID_RANGE``) and
every subject's random draw uses its own seed stream ``SeedSequence((seed, split_code, id))``, so the splits
share neither ids nor random numbers. Both hands of a subject share the same ``betas`` (the Ev2Hands
inter-shape loss assumes equal shapes).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "SPLITS",
    "SPLIT_ID_BASE",
    "SPLIT_ID_RANGE",
    "Subject",
    "make_subject",
    "make_subjects",
    "split_of_subject",
]

SPLITS = ("train", "val", "test")
SPLIT_ID_RANGE = 1_000_000
SPLIT_ID_BASE = {"train": 0, "val": SPLIT_ID_RANGE, "test": 2 * SPLIT_ID_RANGE}
_SPLIT_CODE = {"train": 11, "val": 23, "test": 37}

#: Standard deviation and clip bound of the sampled shape coefficients.
BETA_STD = 0.8
BETA_LIMIT = 2.0

# sRGB skin tones from light to dark (8-bit), interpolated and then linearised.
_SKIN_TONES_SRGB = (
    np.array(
        [
            [255, 224, 196],
            [241, 194, 167],
            [224, 172, 138],
            [198, 134, 103],
            [161, 102, 75],
            [125, 78, 58],
            [94, 57, 43],
            [70, 44, 36],
        ],
        dtype=np.float64,
    )
    / 255.0
)


@dataclass(frozen=True, eq=False)
class Subject:
    """A synthetic person.

    Attributes:
        id: global subject id (its range gives the split).
        split: ``'train'``, ``'val'`` or ``'test'``.
        betas: ``(10,)`` MANO shape, shared by both hands.
        skin_albedo: ``(3,)`` linear RGB in [0, 1].
    """

    id: int
    split: str
    betas: np.ndarray
    skin_albedo: np.ndarray


def _check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {SPLITS}, got {split!r}")
    return split


def split_of_subject(subject_id: int) -> str:
    """The split a subject id belongs to."""
    subject_id = int(subject_id)
    for split in SPLITS:
        if SPLIT_ID_BASE[split] <= subject_id < SPLIT_ID_BASE[split] + SPLIT_ID_RANGE:
            return split
    raise ValueError(f"subject_id: {subject_id} is outside every split range [0, {3 * SPLIT_ID_RANGE})")


def srgb_to_linear(srgb: np.ndarray) -> np.ndarray:
    """sRGB in [0, 1] → linear RGB (IEC 61966-2-1)."""
    srgb = np.asarray(srgb, dtype=np.float64)
    return np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)


def make_subject(subject_id: int, seed: int = 0) -> Subject:
    """The subject with this id (deterministic in ``(seed, split, id)``)."""
    split = split_of_subject(subject_id)
    rng = np.random.default_rng(np.random.SeedSequence((int(seed), _SPLIT_CODE[split], int(subject_id))))
    betas = np.clip(rng.normal(0.0, BETA_STD, size=10), -BETA_LIMIT, BETA_LIMIT)
    tone = rng.uniform(0.0, len(_SKIN_TONES_SRGB) - 1)
    low = int(np.floor(tone))
    high = min(low + 1, len(_SKIN_TONES_SRGB) - 1)
    srgb = (1 - (tone - low)) * _SKIN_TONES_SRGB[low] + (tone - low) * _SKIN_TONES_SRGB[high]
    srgb = np.clip(srgb * rng.uniform(0.95, 1.05, size=3), 0.0, 1.0)
    return Subject(id=int(subject_id), split=split, betas=betas, skin_albedo=srgb_to_linear(srgb))


def make_subjects(split: str, count: int, seed: int = 0, start: int = 0) -> list[Subject]:
    """``count`` subjects of ``split`` with ids ``SPLIT_ID_BASE[split] + start + [0, count)``."""
    _check_split(split)
    if int(count) < 0 or int(start) < 0 or int(start) + int(count) > SPLIT_ID_RANGE:
        raise ValueError(
            f"count/start: need 0 ≤ start, 0 ≤ count and start + count ≤ {SPLIT_ID_RANGE}, "
            f"got start={start}, count={count}"
        )
    base = SPLIT_ID_BASE[split] + int(start)
    return [make_subject(base + i, seed=seed) for i in range(int(count))]
