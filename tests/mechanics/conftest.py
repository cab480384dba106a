"""Shared helpers for the mechanics tests: random rotations, poses, twists and SPD stiffnesses."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.mechanics import lie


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


R_TIP = 0.0127
K_DIAG = np.diag([2.0, 2.0, 2.0, 2000.0, 2000.0, 2000.0])


def random_grasp(seed: int, gravity: bool = True, n: int | None = None, F_ext: bool = True):
    """A random grasp in exact static equilibrium (random surface, stiffnesses, loads, object pose)."""
    from qproll.mechanics.equilibrium import anchors_for_grip
    from qproll.mechanics.surfaces import Cylinder, Ellipsoid, Fingertip, Sphere

    rng = np.random.default_rng(seed)
    surface = [Sphere(0.04), Cylinder(0.03), Ellipsoid([0.05, 0.04, 0.03])][seed % 3]
    n = int(rng.integers(3, 5)) if n is None else n
    angles = np.sort(rng.uniform(0, 2 * np.pi, n)) + 0.3 * np.arange(n)
    qs = [np.array([np.cos(a), np.sin(a), rng.uniform(-0.4, 0.4)]) * 0.05 for a in angles]
    T_wo = random_pose(rng, 0.05)
    tips = [Fingertip(R_TIP, dome_axis_f=tuple(rng.normal(size=3))) for _ in range(n)]
    Ks = [random_spd(rng) for _ in range(n)]
    T_af0 = [random_pose(rng, 0.02) for _ in range(n)]
    return anchors_for_grip(
        T_wo,
        surface,
        qs,
        tips,
        Ks,
        T_af0,
        rng.uniform(0.5, 4.0, n),
        mass_kg=0.1 if gravity else 0.0,
        com_o=rng.normal(size=3) * 0.005,
        gravity_w=np.array([0.0, 0.0, -9.81]) if gravity else np.zeros(3),
        F_ext=np.concatenate([rng.normal(size=3) * 0.02, rng.normal(size=3) * 0.3]) if F_ext else None,
    )
