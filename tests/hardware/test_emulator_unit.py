"""The emulator in-process (no subprocess, no real-time loop): its ticks driven directly."""

from __future__ import annotations

import time

import pytest

from hardware import protocol as P
from hardware.emulator import Emulator, EmulatorConfig, FaultConfig, _Link
from hardware.fakeplant import FakePlant
from hardware.transport import UdpEndpoint


def _collect(ep: UdpEndpoint, timeout_s: float = 0.5) -> list[P.Packet]:
    out, t_end = [], time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if ep.wait_readable(0.02):
            out += [p for p, _ in ep.poll()]
        elif out:
            break
    return out


# against the wall clock: a host stall on a shared VM can exceed the 50 ms margin (see test_emulator.py)
@pytest.mark.flaky(reruns=2, reruns_delay=1)
def test_every_reading_is_stamped_on_one_clock_when_the_plant_lags() -> None:
    """A plant that has fallen 0.5 s behind the wall clock: joint, tactile and object stamps must all
    carry the same lag (otherwise the driver ages one sensor against another's clock)."""
    plant = FakePlant()
    plant.reset(0)
    emu = Emulator(plant, EmulatorConfig(port=0, rate_hz=1000.0), out=lambda s: None)
    with UdpEndpoint() as ctl:
        try:
            emu.begin()
            emu.controller = ctl.address
            emu._t_epoch -= 0.5  # the wall clock is 0.5 s ahead of the plant's
            for _ in range(30):
                emu._tick()
            pkts = _collect(ctl)
        finally:
            emu.ep.close()
    t_wall = time.monotonic() - emu._t_epoch  # the hand clock now
    by_type: dict[type, list[float]] = {}
    for p in pkts:
        by_type.setdefault(type(p.body), []).append(p.header.t_capture)
    assert {P.JointState, P.TactileFrame, P.ObjectPose} <= set(by_type)
    newest_joint = max(by_type[P.JointState])
    for kind, stamps in by_type.items():
        # Each is on the hand clock (≈ wall clock since the epoch), not on the lagging plant clock.
        assert abs(max(stamps) - t_wall) < 0.05, kind
        assert max(stamps) <= newest_joint + 1e-9, kind  # no sensor reading from "the future"
    assert plant.time < t_wall - 0.45


def test_fault_link_counts_and_bounds() -> None:
    import random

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
    from pathlib import Path

    import pytest

    from hardware.emulator import emulator_config_for_task

    task_file = Path(__file__).resolve().parents[2] / "problems" / "cylinder_spin.yaml"
    if not task_file.is_file():
        pytest.skip("no cylinder_spin task")
    from qproll.task.loading import load_task

    task = load_task(task_file)
    task.plant.hardware = {"hand_port": 47123, "realtime_priority": 5}
    cfg = emulator_config_for_task(task, command_timeout_s=0.3)
    assert (cfg.host, cfg.port, cfg.key_file) == ("127.0.0.1", 47123, None)
    assert cfg.rate_hz == pytest.approx(1.0 / task.plant.sim.timestep_s)
    assert cfg.realtime_priority == 10 and cfg.command_timeout_s == 0.3
