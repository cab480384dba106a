"""ruckig command smoothing: limits respected, positions clamped, failures become a hold."""

from __future__ import annotations

import numpy as np

from qproll.control.smoothing import CommandSmoother

DT = 0.002


def _smoother(n=3, **kw) -> CommandSmoother:
    args = dict(v_max=2.0, a_max=40.0, j_max=4000.0, q_min=np.full(n, -1.0), q_max=np.full(n, 1.0))
    args.update(kw)
    s = CommandSmoother(DT, **args)
    s.reset(np.zeros(n))
    return s


def test_tracks_a_constant_rate_within_limits():
    s = _smoother()
    target = np.array([1.0, -0.5, 3.0])  # the last is above v_max
    qs, dqs, ddqs = [], [], []
    for _ in range(200):
        assert s.step(target)
        qs.append(s.q.copy())
        dqs.append(s.dq.copy())
        ddqs.append(s.ddq.copy())
    dqs, ddqs = np.array(dqs), np.array(ddqs)
    np.testing.assert_allclose(dqs[-1], [1.0, -0.5, 2.0], atol=1e-9)
    assert np.abs(dqs).max() <= 2.0 + 1e-9
    assert np.abs(ddqs).max() <= 40.0 + 1e-6
    jerk = np.abs(np.diff(ddqs, axis=0)).max() / DT
    assert jerk <= 4000.0 * 1.001
    # positions are the integral of the rates (trapezoid-consistent to the jerk-limited profile)
    assert abs(qs[-1][0] - np.sum(dqs[:, 0]) * DT) < 0.02


def test_positions_are_clamped_to_the_joint_limits():
    s = _smoother(q_min=np.full(3, -0.05), q_max=np.full(3, 0.05))
    for _ in range(200):
        s.step(np.array([2.0, -2.0, 0.0]))
        assert np.all(s.q <= 0.05) and np.all(s.q >= -0.05)
    assert any("position limit clamp" in r for r in s.interventions) or s.dq[0] == 0.0
    assert s.q[0] == 0.05 and s.q[1] == -0.05


def test_hold_ramps_rates_to_zero_within_the_acceleration_limit():
    s = _smoother()
    for _ in range(100):
        s.step(np.full(3, 1.5))
    q_before = s.q.copy()
    prev = s.dq.copy()
    for _ in range(200):
        assert s.hold()
        assert np.all(np.abs(s.dq - prev) <= 40.0 * DT + 1e-9)
        prev = s.dq.copy()
    np.testing.assert_allclose(s.dq, 0.0, atol=1e-12)
    assert np.all(s.q > q_before)  # it decelerated, it did not jump back


def test_non_finite_target_holds():
    s = _smoother()
    s.step(np.array([np.nan, 1.0, 1.0]))
    assert "non-finite" in s.interventions[0]
    assert np.all(np.isfinite(s.q))


def test_ruckig_error_becomes_a_stop(monkeypatch):
    s = _smoother()
    for _ in range(10):
        s.step(np.ones(3))

    def boom(*_):
        raise RuntimeError("ruckig exploded")

    monkeypatch.setattr(s, "_otg", type("X", (), {"update": boom})())
    q = s.q.copy()
    assert not s.step(np.ones(3))
    assert "smoother failed" in s.interventions[0]
    np.testing.assert_array_equal(s.q, q)
    np.testing.assert_array_equal(s.dq, 0.0)
