"""The physical checks' two formulas: the largest stable time step of a flexure mode (against the
spectral radius of each integrator's one-step map, and against MuJoCo itself) and the largest grip
deflection over the sensing cap (against sampling the cap)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from qproll.control.plant import Command
from qproll.task.loading import load_task
from qproll.task.physical import flexure_step_limit, grip_deflection, max_stable_timestep
from qproll.task.schema import FingerConfig, StiffnessConfig
from sim.bench import RollingScript
from sim.plant import SimPlant

PROBLEMS = Path(__file__).parents[2] / "problems"


def _step_map(integrator: str, implicit: bool, w: float, c: float, h: float) -> np.ndarray:
    """One step of ẍ = −ω²x − cω²ẋ on (x, ẋ), written out per integrator."""
    a, b = h * c * w * w, h * w * w
    if integrator == "RK4":
        hS = h * np.array([[0.0, 1.0], [-w * w, -c * w * w]])
        return sum(np.linalg.matrix_power(hS, k) / math.factorial(k) for k in range(5))
    # semi-implicit Euler: velocity first (damping at the new or the old velocity), then position
    V = np.array([-b, 1.0]) / (1.0 + a) if implicit else np.array([-b, 1.0 - a])
    return np.array([[1.0, 0.0], [0.0, 0.0]]) + np.outer([h, 1.0], V)


def _radius(A: np.ndarray) -> float:
    return float(np.abs(np.linalg.eigvals(A)).max())


@pytest.mark.parametrize(
    "integrator, implicit", [("implicitfast", True), ("Euler", False), ("RK4", False)], ids=str
)
@pytest.mark.parametrize(
    "w, c", [(300.0, 0.0), (1428.0, 0.0), (452.0, 0.01), (4516.0, 0.001), (2000.0, 5e-4)]
)
def test_max_stable_step_is_where_the_step_map_turns_unstable(integrator, implicit, w, c):
    h = max_stable_timestep(w, c, integrator, implicit)
    for s in np.linspace(0.01, 0.999, 40):
        assert _radius(_step_map(integrator, implicit, w, c, s * h)) <= 1.0 + 1e-9
    assert _radius(_step_map(integrator, implicit, w, c, 1.001 * h)) > 1.0 + 1e-6


def test_undamped_limits_are_the_textbook_ones():
    """ω·h < 2 for semi-implicit Euler (docs/sim.md §Stability) and 2√2 for RK4 (its imaginary-axis
    reach); implicit damping with h ≤ 2·damping_s is stable at any stiffness."""
    for w in (10.0, 452.0, 3e4):
        assert max_stable_timestep(w, 0.0, "implicitfast", True) == pytest.approx(2.0 / w, rel=1e-12)
        assert max_stable_timestep(w, 0.0, "RK4", False) == pytest.approx(2.0 * math.sqrt(2.0) / w, rel=1e-9)
    assert max_stable_timestep(1e9, 0.01, "implicit", True) > 0.02


def _finger(K: np.ndarray, axis, cap: float) -> FingerConfig:
    return FingerConfig.model_validate(
        {
            "name": "f",
            "anchor_body": "a",
            "fingertip": {"dome_axis": list(axis), "cap_half_angle_rad": cap},
            "flexure": {"stiffness": {"matrix": K.tolist()}},
        }
    )


def test_grip_deflection_is_the_largest_over_the_cap():
    """A coupled stiffness and a tilted dome axis: the closed form bounds |X| over 20 000 contact
    directions sampled on the cap (boundary included) and is reached to 1e-3."""
    rng = np.random.default_rng(5)
    A = rng.normal(size=(6, 6)) * 0.3
    D = np.diag(np.sqrt([0.5, 0.5, 0.5, 600.0, 600.0, 600.0]))
    K = np.diag([0.5, 0.5, 0.5, 600.0, 600.0, 600.0]) + D @ (A @ A.T) @ D
    K = 0.5 * (K + K.T)
    axis = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    cap = 1.0
    finger = _finger(K, axis, cap)
    f = 2.0
    X = grip_deflection(finger, f)
    # directions on the cap: angle ≤ cap from the axis, the rim included
    u = np.cross(axis, [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    ang = np.concatenate([rng.uniform(0, cap, 15000), np.full(5000, cap)])
    az = rng.uniform(0, 2 * np.pi, ang.size)
    nu = np.cos(ang)[:, None] * axis + np.sin(ang)[:, None] * (
        np.cos(az)[:, None] * u + np.sin(az)[:, None] * v
    )
    F = np.zeros((nu.shape[0], 6))
    F[:, 3:] = -f * nu
    sampled = np.abs(np.linalg.solve(K, F.T)).max(axis=1)
    assert np.all(sampled <= X * (1 + 1e-12))
    np.testing.assert_allclose(sampled, X, rtol=1e-3)


def test_grip_deflection_of_the_default_flexure():
    """Isotropic 600 N/m, no coupling: no rotation, f/k along the dome axis, less across it."""
    finger = _finger(np.diag([0.5, 0.5, 0.5, 600.0, 600.0, 600.0]), [0.0, 0.0, 1.0], 1.2)
    X = grip_deflection(finger, 3.0)
    np.testing.assert_array_equal(X[:3], 0.0)
    assert X[5] == pytest.approx(3.0 / 600.0, rel=1e-15)
    assert X[3] == pytest.approx(3.0 / 600.0 * math.cos(math.pi / 2 - 1.2), rel=1e-12)


def _stiffness(kr: float, coupling: float) -> StiffnessConfig:
    """Isotropic (kr, 600 N/m), with ``coupling`` [N/rad] between rotation about x and translation along y."""
    K = np.diag([kr] * 3 + [600.0] * 3)
    K[0, 4] = K[4, 0] = coupling
    return StiffnessConfig(matrix=K.tolist())


def _mujoco_is_stable(stiffness: StiffnessConfig, damping_s: float, integrator: str, h: float) -> bool:
    """The cylinder grasp on these flexures under the rolling script for 0.3 s at step h (one step per
    tick, contact time constant 2h): finite, no MuJoCo warning, deflection < 0.5 rad / 10 mm."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    for f in task.hand.fingers:
        f.flexure.stiffness = stiffness
        f.flexure.damping_s = damping_s
    sim = task.plant.sim
    sim.integrator, sim.timestep_s, sim.contact_solref_s = integrator, h, max(0.002, 2 * h)
    plant = SimPlant(task, sensors=False, track_slip=False)
    plant.reset()
    script = RollingScript(plant, n_grid=11)
    dq = np.zeros(len(plant.joint_names))
    for k in range(round(0.3 / h)):
        plant.write(Command(t=plant.time, q_des=script(k * h), dq_des=dq))
        plant.step(h)
        if not np.all(np.isfinite(plant.data.qpos)) or plant.warnings():
            return False
    x = np.array([plant.data.qpos[a : a + 6] for a in plant.index.flex_qpos_adr])
    return bool(np.abs(x[:, 3:]).max() < 0.5 and np.abs(x[:, :3]).max() < 0.01)


@pytest.mark.slow
@pytest.mark.parametrize(
    "kr, coupling, damping_s, integrator",
    [
        (5.0, 0.0, 0.0, "implicitfast"),  # undamped: ω·h < 2
        (50.0, 0.0, 0.001, "implicitfast"),  # implicit damping extends the step
        (5.0, 0.0, 5e-4, "RK4"),
        (5.0, 0.3, 0.001, "Euler"),  # tendon damping, explicit under Euler: a shorter step
    ],
)
def test_mujoco_turns_unstable_at_the_derived_step(
    kr, coupling, damping_s, integrator, tmp_path, monkeypatch
):
    """The plant itself: stable 7 % below the derived largest step of its stiffest flexure mode (here
    rotation, I = ball + hinge armature), unstable 7 % above it."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log to the working directory
    finger = load_task(PROBLEMS / "cylinder_spin.yaml").hand.fingers[0]
    finger.flexure.stiffness = _stiffness(kr, coupling)
    finger.flexure.damping_s = damping_s
    h_max, _ = flexure_step_limit(finger, integrator)
    assert _mujoco_is_stable(finger.flexure.stiffness, damping_s, integrator, 0.93 * h_max)
    assert not _mujoco_is_stable(finger.flexure.stiffness, damping_s, integrator, 1.07 * h_max)
