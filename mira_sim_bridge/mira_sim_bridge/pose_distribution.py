"""The paper's object-pose distributions: tilts (roll, pitch) and yaw of a part."""

from __future__ import annotations

import numpy as np

IN_DISTRIBUTION = "in-distribution"
OUT_OF_DISTRIBUTION = "out-of-distribution"
DISTRIBUTIONS: tuple[str, ...] = (IN_DISTRIBUTION, OUT_OF_DISTRIBUTION)

IN_DISTRIBUTION_MAX_TILT_RAD = np.radians(30.0)
OUT_OF_DISTRIBUTION_MAX_TILT_RAD = np.radians(45.0)


def check_distribution(distribution: str) -> str:
    if distribution not in DISTRIBUTIONS:
        raise ValueError(f"unknown pose distribution {distribution!r}; valid values: {', '.join(DISTRIBUTIONS)}")
    return distribution


def _sample_one_tilt(rng: np.random.Generator, distribution: str) -> float:
    if distribution == IN_DISTRIBUTION:
        return float(rng.uniform(-IN_DISTRIBUTION_MAX_TILT_RAD, IN_DISTRIBUTION_MAX_TILT_RAD))
    # |angle| uniform in [30, 45] deg with a random sign: uniform over [-45,-30] U [30,45].
    magnitude = rng.uniform(IN_DISTRIBUTION_MAX_TILT_RAD, OUT_OF_DISTRIBUTION_MAX_TILT_RAD)
    return float(magnitude if rng.uniform() < 0.5 else -magnitude)


def sample_tilt(rng: np.random.Generator, distribution: str) -> tuple[float, float, float]:
    """(roll, pitch, yaw) in radians: roll and pitch from the distribution, yaw uniform in [-pi, pi]."""
    check_distribution(distribution)
    roll = _sample_one_tilt(rng, distribution)
    pitch = _sample_one_tilt(rng, distribution)
    yaw = float(rng.uniform(-np.pi, np.pi))
    return roll, pitch, yaw
