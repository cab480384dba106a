"""The Dynamixel joint backend against the servo-bus emulator (fake plant, lockstep, a separate process):
start-up limits written and read back, torque only near the measured posture, every bus fault counted and
named with its servo and joint and answered by the supervisor's policy, and a clean deactivation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hardware.bench import run_stand_in
from hardware.driver import HardwareError
from hardware.dynamixel import control_table as T
from hardware.dynamixel.driver import BusFault, DynamixelDriver
from hardware.dynamixel.servo_map import load_bus_config
from hardware.fakeplant import fake_task
from hardware.process import EmulatorProcess
from hardware.states import TerminationReason
from hardware.testing import fake_servo_map

pytestmark = pytest.mark.slow  # emulator processes and closed-loop runs, seconds each


class Bus:
    """The emulator with its servo bus, and a backend configured on it."""

    def __init__(self, tmp: Path, faults: dict | None = None, bus: dict | None = None) -> None:
        self.link = tmp / "ttyDXL"
        self.map = fake_servo_map(tmp / "servos.yaml", **(bus or {}))
        args = ["--fake-plant", "--lockstep", "--bus", "dynamixel", "--link", str(self.link)]
        args += ["--servo-map", str(self.map), "--bus-faults", json.dumps(faults or {})]
        self.emu = EmulatorProcess(args).start()
        self.driver = DynamixelDriver(
            {"hand_port": self.emu.port, "lockstep": True, "bus": "dynamixel", "port": str(self.link)},
            bus=load_bus_config(self.map),
        )

    def close(self) -> None:
        try:
            self.driver.close()
        finally:
            self.emu.stop()


@pytest.fixture
def bus(tmp_path: Path, request: pytest.FixtureRequest):
    b = Bus(tmp_path, *getattr(request, "param", ()))
    yield b
    b.close()


@pytest.mark.parametrize("bus", [(None, {"read": "sync"}), (None, {"read": "fast_sync"})], indirect=True)
def test_limits_are_written_and_read_back_and_the_run_ends_cleanly(bus: Bus) -> None:
    d = bus.driver
    result, log = run_stand_in(d, fake_task(), 250, deactivate=True)
    assert result.end_reason.value == "completed", result.message
    # The hand's hard limits are ±1.5 rad: in ticks, rounded inwards.
    lo, hi = 2048 + np.ceil(-1.5 / T.RAD_PER_TICK), 2048 + np.floor(1.5 / T.RAD_PER_TICK)
    for i in range(1, 10):
        assert d._read(i, "min_position_limit") == lo and d._read(i, "max_position_limit") == hi
        assert d._read(i, "operating_mode") == T.OperatingMode.CURRENT_BASED_POSITION
        assert d._read(i, "return_delay_time") == 0
    # The loop deactivated the hand as soon as the last tick was done (not a watchdog stop).
    assert d.phase == "inactive" and d.termination_reason is TerminationReason.SHUTDOWN
    # The readings followed the commands (the stand-in moves the distal joints by ±0.3 rad).
    assert np.abs(log["q"] - log["q_applied"]).max() < 0.05
    assert np.ptp(log["q"][:, 2]) > 0.3
    assert not d.bus_faults
    assert (
        bus.emu.stop()["bus"]["counts"]["FAST_SYNC_READ" if d.bus_cfg.read == "fast_sync" else "SYNC_READ"]
        > 250
    )


def test_torque_is_never_enabled_far_from_the_measured_posture(bus: Bus) -> None:
    d = bus.driver
    d.configure()
    with d._lock:
        d._bus_cycle()
    q = d._servo_q.copy()
    far = q.copy()
    far[4] += 0.2
    with pytest.raises(HardwareError, match=r"servo 5 \(finger1_joint1\)"):
        d.enable_torque(far)
    assert [d._read(i, "torque_enable") for i in range(1, 10)] == [0] * 9
    assert not d.torque_on
    d.enable_torque(q + 0.01)
    assert [d._read(i, "torque_enable") for i in range(1, 10)] == [1] * 9


@pytest.mark.parametrize(
    "bus", [({"hardware_error": {"5": 0x20}, "hardware_error_after_s": 0.2},)], indirect=True
)
def test_a_servo_error_bit_stops_the_hand(bus: Bus) -> None:
    d = bus.driver
    result, _ = run_stand_in(d, fake_task(), 500)
    assert result.end_reason.value == "safe_stop", result.message
    assert d.termination_reason is TerminationReason.SERVO_FAULT
    ev = [e for e in d.fault_log if e["kind"] == "hardware_error"]
    assert ev and ev[0]["servo"] == 5 and ev[0]["joint"] == "finger1_joint1" and "overload" in ev[0]["detail"]
    assert any("servo 5 (finger1_joint1) hardware error: overload" in i.reason for i in d.interventions)


@pytest.mark.parametrize("bus", [({"silent_ids": [7], "silent_after_s": 0.2}, {"retries": 0})], indirect=True)
def test_a_servo_that_stops_answering_makes_the_joints_stale_then_stops(bus: Bus) -> None:
    d = bus.driver
    result, log = run_stand_in(d, fake_task(), 500)
    assert result.end_reason.value == "safe_stop", result.message
    assert d.termination_reason in (TerminationReason.STALE_SENSOR, TerminationReason.HAND_LOST)
    assert d.bus_faults["timeout:7"] > 0 and set(d.bus_faults) == {"timeout", "timeout:7"}
    assert any(e["servo"] == 7 and e["joint"] == "finger2_joint0" for e in d.fault_log)
    # Every tick after the servo went silent was seen stale by the supervisor (held), none silently fresh.
    k0 = int(np.argmax(log["hold"]))
    assert k0 > 0 and log["hold"][k0:].all()


@pytest.mark.parametrize("bus", [({"corrupt": 0.1, "wrong_id": 0.05, "seed": 4},)], indirect=True)
def test_corrupted_and_wrong_id_replies_are_counted_and_never_read(bus: Bus) -> None:
    d = bus.driver
    result, log = run_stand_in(d, fake_task(), 300)
    assert result.end_reason.value == "completed", result.message
    f = d.bus_faults
    assert f["crc"] > 0 and f["wrong_id"] > 0
    # Nothing from a damaged reply was taken: every reading is where the (smooth) commands put the joints.
    assert np.abs(log["q"] - log["q_applied"]).max() < 0.05
    assert np.all(np.abs(log["q"]) <= 1.5)


@pytest.mark.parametrize("bus", [({"input_voltage_v": 7.0},)], indirect=True)
def test_a_voltage_out_of_range_refuses_the_start(bus: Bus) -> None:
    with pytest.raises(BusFault, match=r"servo 1 \(finger0_joint0\): input voltage 7.0 V"):
        bus.driver.configure()


def _torque_enable_read_by_the_sdk(link: Path) -> list[int]:
    """Torque Enable (64) of servos 1-9, read by ``dynamixel_sdk`` (an independent client) on ``link``."""
    import dynamixel_sdk as sdk

    port = sdk.PortHandler(str(link))
    assert port.openPort() and port.setBaudRate(4_000_000)
    ph = sdk.PacketHandler(2.0)
    try:
        got = [ph.read1ByteTxRx(port, i, T.BY_NAME["torque_enable"].address) for i in range(1, 10)]
    finally:
        port.closePort()
    assert all(r[1:] == (sdk.COMM_SUCCESS, 0) for r in got), got
    return [r[0] for r in got]


@pytest.mark.parametrize(
    ("bus", "torque_after"),
    [((None, {"on_stop": "torque_off"}), 0), ((None, {"on_stop": "hold"}), 1)],
    indirect=["bus"],
)
def test_on_stop_leaves_the_torque_as_configured(bus: Bus, torque_after: int) -> None:
    d = bus.driver
    result, _ = run_stand_in(d, fake_task(), 100, deactivate=True)
    assert result.end_reason.value == "completed", result.message
    d.close()  # the backend lets go of the port; the servos keep what it left them with
    assert _torque_enable_read_by_the_sdk(bus.link) == [torque_after] * 9
