"""Safety supervisor, with an injected clock: clamps, rate limits, watchdog, stale policy, e-stop, shutdown."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from hardware.config import HardwareConfig
from hardware.states import SupervisorState, TerminationReason, WireMode
from hardware.supervisor import Limits, Supervisor, shutdown_trajectory
from qproll.control.plant import Command, CommandMode

N = 3
HARD = (np.full(N, -1.0), np.full(N, 1.0))


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def make(**kw) -> tuple[Supervisor, Clock]:
    cfg = HardwareConfig(
        rate_hz=500.0,
        max_velocity_rad_s=1.0,
        max_acceleration_rad_s2=100.0,
        max_repeats=3,
        hold_before_stop_s=0.1,
        **kw,
    )
    clock = Clock()
    sup = Supervisor(Limits.resolve(cfg, *HARD), cfg, n_fingers=2, clock=clock)
    sup.start(np.zeros(N))
    return sup, clock


def cmd(q, dq=None, mode=CommandMode.TRACK) -> Command:
    q = np.asarray(q, float)
    return Command(0.0, q, np.zeros_like(q) if dq is None else np.asarray(dq, float), mode)


def fresh_sensors(sup: Supervisor) -> None:
    sup.update_sensor_ages(0.0, [0.0, 0.0], 0.0)


def test_soft_limits_inside_hard_limits() -> None:
    sup, _ = make(soft_margin_rad=0.1)
    np.testing.assert_allclose(sup.limits.soft_min, -0.9)
    np.testing.assert_allclose(sup.limits.soft_max, 0.9)
    with pytest.raises(ValueError):
        Limits.resolve(HardwareConfig(hard_min_rad=[-2.0] * N, hard_max_rad=[2.0] * N), *HARD)
    with pytest.raises(ValidationError):
        HardwareConfig(
            hard_min_rad=[-1.0] * N, hard_max_rad=[1.0] * N, soft_min_rad=[-1.1] * N, soft_max_rad=[1.0] * N
        )


def test_position_clamp_to_soft_limits() -> None:
    sup, clock = make(soft_margin_rad=0.1)
    sup._q[:] = 0.89  # already near the limit, at rest
    clock.t += 0.002
    out = sup.filter(cmd([5.0, 0.0, 0.0]))
    assert out.command.q_des[0] <= 0.9 + 1e-12
    assert any(i.kind == "clamp_position" for i in out.interventions)
    assert out.command.interventions  # the reasons travel with the applied command


def test_velocity_and_acceleration_limits() -> None:
    sup, clock = make()
    dt = 0.002
    qs, vs = [0.0], [0.0]
    for _ in range(600):
        clock.t += dt
        out = sup.filter(cmd([0.8, 0.0, 0.0]))
        qs.append(out.command.q_des[0])
        vs.append((qs[-1] - qs[-2]) / dt)
    v, a = np.array(vs), np.diff(vs) / dt
    assert np.abs(v).max() <= 1.0 + 1e-9
    assert np.abs(a).max() <= 100.0 + 1e-6
    assert qs[-1] == pytest.approx(0.8)
    # A step is followed at the limits; it may overshoot by about v²/(2a), never past the soft limits.
    assert max(qs) <= 0.8 + 1.0**2 / (2 * 100.0) + 1.0 * dt


def test_invalid_command_is_never_applied() -> None:
    sup, clock = make()
    clock.t += 0.002
    out = sup.filter(cmd([np.nan, 0.0, 0.0]))
    # Treated as no command at all: the last applied one is repeated (bounded), never the NaN.
    np.testing.assert_array_equal(out.command.q_des, 0.0)
    assert [i.kind for i in out.interventions] == ["invalid", "repeat"]
    clock.t += 0.002
    out = sup.filter(cmd([0.0, 0.0]))  # wrong shape
    assert out.interventions[0].kind == "invalid"


def test_watchdog_repeat_hold_stop_timing() -> None:
    sup, clock = make()
    fresh_sensors(sup)
    dt = 0.002
    for _ in range(5):
        clock.t += dt
        sup.filter(cmd([0.01, 0.0, 0.0]))
    t_last = clock.t
    states, kinds = [], []
    while clock.t - t_last < 0.3:
        clock.t += dt
        out = sup.tick()
        states.append((clock.t - t_last, sup.state))
        if out:
            kinds += [i.kind for i in out.interventions]
    assert kinds.count("repeat") == 3
    first = {s: t for t, s in reversed(states)}
    late = HardwareConfig(rate_hz=500.0).late_after_s
    assert first[SupervisorState.REPEAT] == pytest.approx(late + dt / 2, abs=dt)
    assert first[SupervisorState.HOLD] == pytest.approx(first[SupervisorState.REPEAT] + 3 * dt, abs=dt)
    assert first[SupervisorState.STOP] == pytest.approx(first[SupervisorState.HOLD] + 0.1, abs=1.5 * dt)
    assert sup.reason is TerminationReason.COMMAND_TIMEOUT
    # STOP is terminal: a fresh command does not move the hand any more.
    clock.t += dt
    out = sup.filter(cmd([0.5, 0.0, 0.0]))
    assert out.wire_mode is WireMode.STOP


def test_before_the_first_command_the_stream_holds_without_escalating() -> None:
    sup, clock = make(first_command_timeout_s=1.0)
    fresh_sensors(sup)
    for _ in range(400):  # 0.8 s: the controller is still being built
        clock.t += 0.002
        out = sup.tick()
        assert out is not None and out.wire_mode is WireMode.HOLD and not out.interventions
        assert sup.state is SupervisorState.TRACK and sup.hold_reason is None
    clock.t += 0.002
    assert sup.filter(cmd([0.001, 0.0, 0.0])).wire_mode is WireMode.TRACK
    sup2, clock2 = make(first_command_timeout_s=1.0)
    clock2.t += 1.01
    assert sup2.tick().wire_mode is WireMode.STOP and sup2.reason is TerminationReason.COMMAND_TIMEOUT


def test_watchdog_recovers_from_repeat_and_hold() -> None:
    sup, clock = make()
    fresh_sensors(sup)
    clock.t += 0.002
    sup.filter(cmd([0.0, 0.0, 0.0]))
    clock.t += 0.008
    out = sup.tick()
    assert out is not None and sup.state is SupervisorState.REPEAT
    clock.t += 0.002
    out = sup.filter(cmd([0.0, 0.0, 0.0]))
    assert sup.state is SupervisorState.TRACK and out.interventions[0].kind == "recovered"
    for _ in range(10):  # into HOLD
        clock.t += 0.002
        sup.tick()
    assert sup.state is SupervisorState.HOLD and sup.hold_reason.startswith("hold: command_timeout")
    clock.t += 0.002
    sup.filter(cmd([0.0, 0.0, 0.0]))
    assert sup.state is SupervisorState.TRACK and sup.hold_reason is None


def test_hold_ramps_rates_to_zero() -> None:
    sup, clock = make()
    fresh_sensors(sup)
    dt = 0.002
    for k in range(200):  # moving at ~0.5 rad/s
        clock.t += dt
        sup.filter(cmd([0.5 * (k + 1) * dt, 0.0, 0.0]))
    v = [sup._v[0]]
    for _ in range(20):
        clock.t += dt
        sup.tick()
        v.append(sup._v[0])
    assert v[0] == pytest.approx(0.5, rel=1e-3)
    assert v[-1] == 0.0
    assert np.all(np.abs(np.diff(v)) <= 100.0 * dt + 1e-9)  # decelerates within the acceleration limit


@pytest.mark.parametrize("policy", ["hold", "stop"])
def test_stale_sensor_policy(policy: str) -> None:
    sup, clock = make(stale_policy=policy, stale_limit_tactile_s=[0.05, 0.2], stale_stop_after_s=0.5)
    fresh_sensors(sup)
    ivs = sup.update_sensor_ages(0.0, [0.0, 0.1], 0.0)  # finger 1 is within its own (longer) limit
    assert not ivs and sup.state is SupervisorState.TRACK
    ivs = sup.update_sensor_ages(0.0, [0.06, 0.1], 0.0)
    assert ivs[0].kind == "stale" and "tactile[0]" in ivs[0].reason
    clock.t += 0.002
    out = sup.filter(cmd([0.3, 0.0, 0.0]))
    if policy == "stop":
        assert sup.state is SupervisorState.STOP and sup.reason is TerminationReason.STALE_SENSOR
        assert out.wire_mode is WireMode.STOP
        return
    assert sup.state is SupervisorState.HOLD and out.wire_mode is WireMode.HOLD
    assert sup.hold_reason == "hold: stale tactile[0]"
    np.testing.assert_array_equal(out.command.q_des, 0.0)  # the desired motion was not applied
    fresh_sensors(sup)
    clock.t += 0.002
    out = sup.filter(cmd([0.001, 0.0, 0.0]))
    assert sup.state is SupervisorState.TRACK and out.wire_mode is WireMode.TRACK
    sup.update_sensor_ages(0.0, [0.06, 0.0], 0.0)
    clock.t += 0.6
    sup.update_sensor_ages(0.0, [0.66, 0.0], 0.0)
    assert sup.state is SupervisorState.STOP and sup.reason is TerminationReason.STALE_SENSOR


def test_hand_lost_stops_whatever_the_policy() -> None:
    sup, _ = make(stale_policy="hold", hand_lost_after_s=0.1)
    sup.update_sensor_ages(float("inf"), [0.0, 0.0], 0.0)
    assert sup.state is SupervisorState.STOP and sup.reason is TerminationReason.HAND_LOST


def test_estop_latches_until_explicit_reset() -> None:
    sup, clock = make()
    fresh_sensors(sup)
    sup.estop("operator")
    for _ in range(50):
        clock.t += 0.002
        out = sup.filter(cmd([0.3, 0.0, 0.0]))
        assert out.wire_mode is WireMode.STOP and sup.state is SupervisorState.ESTOP
        sup.clear_stop()  # re-activation does not clear an e-stop
        sup.start(np.zeros(N))
    assert sup.estopped
    sup.reset_estop()
    assert not sup.estopped and sup.state is SupervisorState.HOLD
    clock.t += 0.002
    assert sup.filter(cmd([0.0, 0.0, 0.0])).wire_mode is WireMode.TRACK


def test_shutdown_trajectory_respects_limits_and_ends_at_the_safe_posture() -> None:
    q0, q1 = np.array([0.5, -0.2, 0.0]), np.array([0.0, 0.3, 0.0])
    v, a, dt = np.full(3, 0.5), np.full(3, 5.0), 0.002
    traj = shutdown_trajectory(q0, q1, v, a, dt)
    np.testing.assert_array_equal(traj[-1], q1)
    qd = np.diff(np.vstack([q0, traj]), axis=0) / dt
    assert np.abs(qd).max() <= 0.5 + 1e-9
    assert np.abs(np.diff(qd, axis=0) / dt).max() <= 5.0 + 1e-6
    assert shutdown_trajectory(q1, q1, v, a, dt).shape == (1, 3)
