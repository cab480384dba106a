"""Shared helpers for the mechanics tests: random rotations, poses, twists and SPD stiffnesses."""

from __future__ import annotations

import numpy as np
import pytest

from qproll import lie


def random_rotation(rng: np.random.Generator, max_angle: float = np.pi) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return lie.exp_so3(axis * rng.uniform(0.0, max_angle))


def random_pose(rng: np.random.Generator, scale: float = 0.2) -> np.ndarray:
    return lie.make_pose(random_rotation(rng), rng.normal(scale=scale, size=3))


def random_spd(rng: np.random.Generator, kt: float = 2000.0, kr: float = 3.0) -> np.ndarray:
    """A full 6×6 SPD stiffness with rotational scale kr [N·m/rad] and translational kt [N/m]."""
    A = rng.normal(size=(6, 6)) * 0.3
    K = np.diag([kr, kr, kr, kt, kt, kt]) + 0.0
    D = np.diag(np.sqrt([kr, kr, kr, kt, kt, kt]))
    return K + D @ (A @ A.T) @ D


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
