"""Desired object motion: waypoints reached, V_ff is the derivative of T_des, twist profiles, wrench ramp."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.control.trajectory import DesiredMotion, WrenchGoal, min_jerk
from qproll.mechanics import lie
from qproll.mechanics.errors import InvalidInputError
from qproll.task.schema import MotionConfig

T0 = lie.make_pose(lie.exp_so3(np.array([0.2, -0.1, 0.3])), np.array([0.01, 0.02, 0.1]))
HINGE = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
HINGE_OFF = np.concatenate([[0, 0, 1.0], np.cross([0.01, 0.02, 0.0], [0, 0, 1.0])])  # through (0.01, 0.02)


def _fd_twist(m: DesiredMotion, t: float, h: float = 1e-6) -> np.ndarray:
    Tp, _ = m.sample(t + h)
    Tm, _ = m.sample(t - h)
    return lie.log_se3(Tp @ lie.inv_pose(Tm)) / (2 * h)


def test_min_jerk_profile():
    assert min_jerk(0.0) == (0.0, 0.0) and min_jerk(1.0) == (1.0, 0.0)
    s, ds = min_jerk(0.5)
    assert s == pytest.approx(0.5) and ds == pytest.approx(1.875)


def test_free_waypoints_reached_and_twist_is_the_derivative():
    motion = MotionConfig(
        waypoints=[
            {"t_s": 1.0, "rotation_rad": [0.0, 0.0, 0.5], "translation_m": [0.01, 0.0, 0.0]},
            {"t_s": 2.5, "rotation_rad": [0.3, 0.0, 0.0]},
        ]
    )
    m = DesiredMotion(motion, T0)
    T1, V1 = m.sample(1.0)
    np.testing.assert_allclose(T1[:3, :3], lie.exp_so3(np.array([0, 0, 0.5])) @ T0[:3, :3], atol=1e-12)
    np.testing.assert_allclose(T1[:3, 3], T0[:3, 3] + [0.01, 0, 0], atol=1e-12)
    np.testing.assert_allclose(V1, 0.0, atol=1e-12)  # min-jerk: at rest at a waypoint
    for t in (0.3, 0.77, 1.6, 2.2):
        _, V = m.sample(t)
        np.testing.assert_allclose(V, _fd_twist(m, t), atol=1e-7)
    T_end, V_end = m.sample(10.0)
    np.testing.assert_allclose(T_end[:3, 3], T0[:3, 3], atol=1e-12)
    np.testing.assert_allclose(V_end, 0.0)
    np.testing.assert_allclose(m.pose_error(2.5, T_end), 0.0, atol=1e-12)


def test_hinge_angle_waypoints_turn_about_the_joint_axis():
    motion = MotionConfig(waypoints=[{"t_s": 0.0, "angle_rad": 0.0}, {"t_s": 2.0, "angle_rad": 1.0}])
    m = DesiredMotion(motion, T0, HINGE_OFF)
    for t in (0.5, 1.0, 1.7):
        T, V = m.sample(t)
        s, ds = min_jerk(t / 2.0)
        np.testing.assert_allclose(V, HINGE_OFF * ds / 2.0, atol=1e-12)  # stays on the joint axis
        np.testing.assert_allclose(T, lie.exp_se3(HINGE_OFF * s) @ T0, atol=1e-12)
    with pytest.raises(InvalidInputError, match="angle_rad"):
        DesiredMotion(motion, T0, None)


def test_twist_profile_integrates_constant_twists():
    V1 = np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0])
    V2 = np.array([0.1, 0.0, 0.0, 0.0, 0.01, 0.0])
    m = DesiredMotion(
        MotionConfig(twist_profile=[{"duration_s": 1.0, "twist": V1}, {"duration_s": 0.5, "twist": V2}]), T0
    )
    T, V = m.sample(1.25)
    np.testing.assert_allclose(V, V2)
    np.testing.assert_allclose(T, lie.exp_se3(V2 * 0.25) @ lie.exp_se3(V1) @ T0, atol=1e-12)
    np.testing.assert_allclose(_fd_twist(m, 0.4), V1, atol=1e-7)
    assert m.duration_s == 1.5


def test_wrench_goal_ramps_to_the_target():
    g = WrenchGoal(target_n=2.0, rate_n_per_s=4.0, f_start_n=0.0)
    assert g.sample(0.25) == pytest.approx((1.0, 4.0))
    assert g.sample(1.0) == (2.0, 0.0)
    down = WrenchGoal(target_n=-1.0, rate_n_per_s=2.0, f_start_n=1.0)
    assert down.sample(0.5) == pytest.approx((0.0, -2.0))
    assert WrenchGoal(3.0, 0.0).sample(0.0) == (3.0, 0.0)


def test_screw_coefficients_are_the_mechanics_series_and_closed_forms():
    """The desired pose's f1, f2, f3 (one Horner loop below the switch point) are bit-for-bit those of
    qproll.mechanics.lie, on both sides of the switch."""
    from qproll.control.trajectory import _exp_coefficients

    for x in np.concatenate([np.linspace(0.0, 3.0, 301), [lie.SERIES_BELOW * (1 - 1e-12), 1e-9]]):
        expect = tuple(lie._coef(name, float(x)) for name in ("f1", "f2", "f3"))
        assert _exp_coefficients(float(x)) == expect, x
