"""Which scene seeds train, which test and which validate: the one place that splits them.

Demonstrations are collected on even seeds and evaluation runs on odd seeds below
``VALIDATION_FIRST_SEED``, so no test scene is ever seen in training whatever the counts and
offsets chosen on the command lines. Validation episodes (held-out layouts to compare trained
models on without running the whole graph) use the odd seeds from ``VALIDATION_FIRST_SEED``: a
model chosen on them has not been chosen on the test scenes either.
"""

from __future__ import annotations

SPLITS = ("train", "test", "validation")
VALIDATION_FIRST_SEED = 1001
TEST_SEEDS = (VALIDATION_FIRST_SEED - 1) // 2  # odd seeds 1 .. VALIDATION_FIRST_SEED - 2


def split_seed(split: str, index: int) -> int:
    """The ``index``-th (0-based) seed of a split: train 0, 2, 4, ...; test 1, 3, 5, ..., 999;
    validation 1001, 1003, ..."""
    if split not in SPLITS:
        raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
    if index < 0:
        raise ValueError(f"seed index must be >= 0, got {index}")
    if split == "train":
        return 2 * index
    if split == "test":
        if index >= TEST_SEEDS:
            raise ValueError(f"there are {TEST_SEEDS} test seeds (odd, below {VALIDATION_FIRST_SEED}); index {index}")
        return 2 * index + 1
    return VALIDATION_FIRST_SEED + 2 * index


def training_seed(index: int) -> int:
    return split_seed("train", index)


def evaluation_seed(index: int) -> int:
    return split_seed("test", index)


def validation_seed(index: int) -> int:
    return split_seed("validation", index)


def seed_split(seed: int) -> str:
    if seed % 2 == 0:
        return "train"
    return "test" if seed < VALIDATION_FIRST_SEED else "validation"


def check_seed(seed: int, split: str) -> None:
    """Raises ValueError when ``seed`` belongs to another split."""
    if seed_split(seed) != split:
        raise ValueError(
            f"seed {seed} is a {seed_split(seed)} seed, not a {split} seed "
            f"(even train, odd test below {VALIDATION_FIRST_SEED}, odd validation from it)"
        )
