"""The emulator in-process (no subprocess, no real-time loop): its ticks driven directly, on an injected
clock, so every timing here is exact."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as P
from hardware.emulator import Emulator, EmulatorConfig, FaultConfig, _Link, emulator_config_for_task
from hardware.fakeplant import FakePlant
from hardware.states import HandState
from hardware.transport import UdpEndpoint
from qproll.task.loading import load_task

TASK_FILE = Path(__file__).resolve().parents[2] / "problems" / "cylinder_spin.yaml"
HAND_TICK = 0.001


class FakeClock:
    """A wall clock that moves only when told to."""

    def __init__(self, t: float = 100.0) -> None:
        self.t = t

    def __call__(self) -> float:
        return self.t


def _collect(ep: UdpEndpoint) -> list[P.Packet]:
    """Everything waiting on ``ep`` (loopback delivers a datagram before its ``sendto`` returns)."""
    out = []
    while ep.wait_readable(0.0):
        out += [p for p, _ in ep.poll()]
    return out


def _emulator(clock: FakeClock, **cfg) -> Emulator:
    plant = FakePlant()
    plant.reset(0)
    emu = Emulator(
        plant, EmulatorConfig(port=0, rate_hz=1.0 / HAND_TICK, **cfg), out=lambda s: None, clock=clock
    )
    emu.begin()
    return emu


def _deliver(emu: Emulator, ctl: UdpEndpoint, body: P.Message, t_capture: float = 0.0) -> None:
    """``body`` from the controller ``ctl``, handed to the emulator as if it had come off its socket."""
    data, _ = ctl.encode_next(body, t_capture)
    emu._receive(data, ctl.address)


def test_every_reading_is_stamped_on_the_hand_clock_when_the_plant_lags() -> None:
    """The machine stalls for 0.5 s, so the plant falls 0.5 s behind the wall clock: joint, tactile and
    object stamps must all carry that lag (otherwise the driver ages one sensor against another's clock)."""
    clock = FakeClock()
    emu = _emulator(clock)
    t0 = clock.t  # the hand clock is 0 here, as is the plant's
    hand_clock = []
    with UdpEndpoint() as ctl:
        try:
            emu.controller = ctl.address
            clock.t += 0.5
            for _ in range(30):
                clock.t += HAND_TICK
                emu._tick(clock())
                hand_clock.append(clock.t - t0)
            pkts = _collect(ctl)
        finally:
            emu.ep.close()
    by_type: dict[type, list[float]] = {}
    for p in pkts:
        by_type.setdefault(type(p.body), []).append(p.header.t_capture)
    assert {P.JointState, P.TactileFrame, P.ObjectPose, P.Heartbeat} <= set(by_type)
    # Each joint state is stamped with the hand clock of its tick, not the lagging plant clock.
    np.testing.assert_allclose(by_type[P.JointState], hand_clock, rtol=0.0, atol=1e-12)
    for kind, stamps in by_type.items():
        assert max(stamps) <= hand_clock[-1] + 1e-12, kind  # no reading from "the future"
        assert min(stamps) >= 0.5, kind  # every one carries the lag
    assert emu.plant.time == pytest.approx(30 * HAND_TICK)


def test_hand_watchdog_holds_and_stops_at_its_first_tick_past_each_timeout() -> None:
    timeout_s, stop_after_s = 0.05, 0.2
    clock = FakeClock()
    emu = _emulator(clock, command_timeout_s=timeout_s, stop_after_s=stop_after_s)
    with UdpEndpoint() as ctl:
        try:
            _deliver(emu, ctl, P.Control(P.ControlAction.HELLO))
            _deliver(emu, ctl, P.Control(P.ControlAction.ACTIVATE))
            q = emu.plant.read().joints.q.copy()
            for k in range(100):  # commands every other tick, then none
                clock.t += HAND_TICK
                if k % 2 == 0:
                    _deliver(emu, ctl, P.JointCommand(q, np.zeros_like(q)))
                    t_last = clock.t
                emu._tick(clock())
            while clock.t - t_last < timeout_s + stop_after_s + 0.05:
                clock.t += HAND_TICK
                emu._tick(clock())
        finally:
            emu.ep.close()
    hold = next(e for e in emu.events if e["event"] == "hold")
    stop = next(e for e in emu.events if e["event"] == "stopped")
    assert hold["reason"] == stop["reason"] == "COMMAND_TIMEOUT"
    # At the first hand tick past each timeout, measured from the last command.
    assert timeout_s < hold["since_last_command_s"] <= timeout_s + HAND_TICK + 1e-9
    assert hold["t_wall"] - t_last == pytest.approx(hold["since_last_command_s"])
    t_hold = hold["since_last_command_s"]
    assert t_hold + stop_after_s < stop["since_last_command_s"] <= t_hold + stop_after_s + HAND_TICK + 1e-9
    assert emu.stats["commands_applied"] == 50


def test_in_lockstep_the_controller_heartbeat_is_the_clock_and_the_link_damages_only_ticks() -> None:
    """A controller heartbeat stamped t runs hand ticks until the plant's clock reaches t and is answered with
    the hand's heartbeat; requests are answered at once with the readings and the clock. With every datagram
    to the controller lost by the emulated link, what is lost is the ticks' readings, nothing else."""
    clock = FakeClock()
    emu = _emulator(clock, lockstep=True, faults=FaultConfig(loss=1.0, direction="to_controller"))
    with UdpEndpoint() as ctl:
        try:
            _deliver(emu, ctl, P.Control(P.ControlAction.HELLO))
            _deliver(emu, ctl, P.Control(P.ControlAction.ACTIVATE))
            answer = _collect(ctl)
            _deliver(emu, ctl, P.Heartbeat(P.Role.CONTROLLER), 0.005)
            ticked = _collect(ctl)
            _deliver(emu, ctl, P.Heartbeat(P.Role.CONTROLLER), 0.002)  # in the past: nothing to run
            again = _collect(ctl)
        finally:
            emu.ep.close()
    assert [type(p.body) for p in answer][:2] == [P.HandInfo, P.Ack]
    assert {P.JointState, P.TactileFrame, P.ObjectPose, P.Heartbeat} <= {type(p.body) for p in answer}
    assert isinstance(answer[-1].body, P.Heartbeat) and answer[-1].body.state is HandState.ACTIVE
    # Five hand ticks, none of their readings through, and the clock.
    assert emu.stats["ticks"] == 5 and emu.plant.time == pytest.approx(0.005)
    assert [type(p.body) for p in ticked] == [P.Heartbeat]
    assert ticked[0].header.t_capture == emu.plant.time
    assert [p.header.t_capture for p in again] == [emu.plant.time] and emu.stats["ticks"] == 5
    assert emu.tx.counts["lost"] > 0
    assert clock.t == 100.0  # the wall clock had no part in it


def test_fault_link_counts_and_bounds() -> None:
    f = FaultConfig(loss=0.2, duplicate=0.1, corrupt=0.1, reorder=0.1, jitter_s=0.002, delay_s=0.001)
    link = _Link(f, True, random.Random(0))
    data = bytes(range(64))
    now = 10.0
    out = [x for _ in range(2000) for x in link.schedule(data, ("127.0.0.1", 1), now)]
    c = link.counts
    assert 300 < c["lost"] < 500 and c["duplicated"] > 100 and c["corrupted"] > 100 and c["reordered"] > 100
    assert all(now + 0.001 <= t <= now + 0.003 + 1e-5 for t, _, _ in out)
    assert sum(d != data for _, d, _ in out) > 100
    off = _Link(f, False, random.Random(0))
    assert off.schedule(data, None, now) == [(now, data, None)]


def test_emulator_listens_where_the_task_says_the_hand_is() -> None:
    task = load_task(TASK_FILE)
    task.plant.hardware = {"hand_port": 47123, "realtime_priority": 5}
    cfg = emulator_config_for_task(task, command_timeout_s=0.3)
    assert (cfg.host, cfg.port, cfg.key_file, cfg.lockstep) == ("127.0.0.1", 47123, None, False)
    assert cfg.rate_hz == pytest.approx(1.0 / task.plant.sim.timestep_s)
    assert cfg.realtime_priority == 10 and cfg.command_timeout_s == 0.3
    task.plant.hardware = {"lockstep": True}
    assert emulator_config_for_task(task).lockstep  # the hand keeps the driver's clock
