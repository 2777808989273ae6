"""Which scene seeds train and which test: the one place that splits them (even train, odd test).

Demonstrations are collected on even seeds and evaluation runs on odd seeds, so no test scene is
ever seen in training whatever the counts and offsets chosen on the command lines.
"""

from __future__ import annotations

SPLITS = ("train", "test")


def split_seed(split: str, index: int) -> int:
    """The ``index``-th (0-based) seed of a split: train 0, 2, 4, ...; test 1, 3, 5, ..."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if index < 0:
        raise ValueError(f"seed index must be >= 0, got {index}")
    return 2 * index + (0 if split == "train" else 1)


def training_seed(index: int) -> int:
    return split_seed("train", index)


def evaluation_seed(index: int) -> int:
    return split_seed("test", index)


def seed_split(seed: int) -> str:
    return "train" if seed % 2 == 0 else "test"


def check_seed(seed: int, split: str) -> None:
    """Raises ValueError when ``seed`` belongs to the other split."""
    if seed_split(seed) != split:
        raise ValueError(f"seed {seed} is a {seed_split(seed)} seed, not a {split} seed (even train, odd test)")
