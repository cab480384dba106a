"""Driver ↔ emulator on loopback (fake plant, separate emulator process): closed loop, faults, watchdogs,
e-stop latch across a controller restart, rejection of malformed and forged packets.

Every emulator is started with ``--max-duration-s`` so it stops by itself, and stopped in ``finally``.

These tests run two processes against the wall clock. On a shared 2-core VM the host now and then takes
the CPU away for 10–25 ms (seen as "no fresh command for 0.0257 s" with both processes under
SCHED_FIFO), which no priority inside the VM prevents; such a test is run again, at most twice
(``flaky``). A real regression fails every attempt.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as P
from hardware.bench import SineController, run_loop
from hardware.driver import EStopLatched, HandDriver
from hardware.fakeplant import FakePlant
from hardware.process import EmulatorProcess
from hardware.states import HandState, SupervisorState, TerminationReason, WireMode
from hardware.transport import UdpEndpoint
from qproll.control.plant import Command

# wall-clock tests: see the module docstring for the reruns
pytestmark = [pytest.mark.slow, pytest.mark.flaky(reruns=2, reruns_delay=1)]
RATE = 500.0
DT = 1.0 / RATE


def emulator(*args: str, faults: dict | None = None) -> EmulatorProcess:
    # SCHED_FIFO for the emulated hand (a separate process that sleeps between ticks and stops by
    # itself), as a real hand's firmware would have: the tests then measure the driver, not how
    # other processes on a shared machine delay the hand. Ignored where not permitted.
    a = ["--fake-plant", "--realtime-priority", "10", *args]
    if faults:
        a += ["--faults", json.dumps(faults)]
    return EmulatorProcess(a, max_duration_s=30.0)


def driver(port: int, **kw) -> HandDriver:
    return HandDriver({"hand_port": port, "rate_hz": RATE, **kw})


def hold_still(d: HandDriver, seconds: float, q: np.ndarray | None = None) -> None:
    """Stream a constant target for ``seconds`` [s]."""
    q = d.read().joints.q.copy() if q is None else q
    for _ in range(round(seconds * RATE)):
        d.read()
        d.write(Command(d.time, q, np.zeros_like(q)))
        d.step(DT)


class RawController:
    """A bare protocol client (no supervisor), to act as a controller that just stops, or as an attacker."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.ep = UdpEndpoint(peer=("127.0.0.1", port), key=key)
        self.states: list[tuple[float, P.Packet]] = []

    def pump(self, seconds: float) -> None:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            if self.ep.wait_readable(t_end - time.monotonic()):
                now = time.monotonic()
                self.states += [(now, p) for p, _ in self.ep.poll()]

    def request(self, body: P.Message) -> P.Ack | None:
        seq = self.ep.send(body, 0.0)
        t_end = time.monotonic() + 2.0
        while time.monotonic() < t_end:
            self.pump(0.01)
            for _, p in self.states:
                if isinstance(p.body, P.Ack) and p.body.acked_seq == seq and p.body.acked_type == body.TYPE:
                    return p.body
        return None

    def last_q(self) -> np.ndarray:
        return next(p.body.q for _, p in reversed(self.states) if isinstance(p.body, P.JointState))

    def close(self) -> None:
        self.ep.close()


def assert_no_hold_during_the_run(d: HandDriver) -> None:
    """Up to the controller's last command nothing held or stopped (REPEATs are allowed: a loaded machine
    makes some ticks late). After it the watchdog rightly takes over, so the state is not checked then."""
    rows = d.command_log
    last = max(i for i, r in enumerate(rows) if r.desired_q is not None)
    bad = {r.state for r in rows[: last + 1]} - {SupervisorState.TRACK, SupervisorState.REPEAT}
    assert not bad, f"the supervisor went to {bad} during the run: {d.interventions}"


# What the supervisor says when the controller's own commands come late (its watchdog), as opposed to
# anything a packet could cause.
_LATENESS = ("command late", "no fresh command", "fresh command after")


def assert_only_lateness_interventions(d: HandDriver) -> None:
    """Every intervention up to the controller's last command was the watchdog handling late commands of
    the controller itself (a slow or stalled machine), never anything else."""
    other = [i for i in d.interventions if not i.reason.startswith(_LATENESS)]
    assert not other, f"interventions other than late commands: {other}"


def controller_process(port: int, duration_s: float = 1.5) -> dict:
    """The stand-in controller loop through a driver, in its own process under SCHED_FIFO (below the
    hand's priority), as on a real rig: other processes on a shared machine then cannot make its ticks
    late. Returns :func:`hardware.bench.closed_loop_through_emulator`'s summary."""
    cmd = [sys.executable, "-m", "hardware.bench", "loop", str(port), str(RATE), str(duration_s), "5"]
    p = subprocess.run(
        cmd, capture_output=True, text=True, timeout=60, env=dict(os.environ, OMP_NUM_THREADS="1")
    )
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


# -- closed loop -------------------------------------------------------------------------------------------


def test_closed_loop_500hz_matches_pure_sim() -> None:
    """Same controller, same fake plant: stepped in simulated time vs through emulator + driver at 500 Hz.

    Tolerances: tracking RMS within 2 mrad of the sim run's; final joint angles and final object yaw
    within 0.02 rad (the distal joints move at up to 1.9 rad/s: 0.02 rad is ~10 ms, i.e. a few ms of link
    and servo delay plus one 10 ms vision frame).
    """
    sim = run_loop(FakePlant(), RATE, 1.5, SineController())
    emu = emulator().start()
    try:
        hw = controller_process(emu.port)
    finally:
        emu.stop()
    print(
        f"\nfake plant 500 Hz: sim tracking RMS {sim['tracking_rms_rad'] * 1e3:.3f} mrad, through the "
        f"emulator {hw['tracking_rms_rad'] * 1e3:.3f} mrad; final yaw {sim['final_object_yaw_rad']:.4f} / "
        f"{hw['final_object_yaw_rad']:.4f} rad; rtt p50 {hw['stats']['rtt_s']['p50'] * 1e3:.2f} ms"
    )
    assert set(hw["states_during_run"]) <= {"track", "repeat"} and hw["termination_reason"] == "NONE"
    assert hw["hold_ticks"] == 0 and hw["stale_readings"] == 0
    assert abs(hw["tracking_rms_rad"] - sim["tracking_rms_rad"]) < 0.002
    assert np.abs(np.subtract(hw["final_q_rad"], sim["final_q_rad"])).max() < 0.02
    assert abs(hw["final_object_yaw_rad"] - sim["final_object_yaw_rad"]) < 0.02
    # It really ran in real time: never faster (step() waits for the wall clock).
    assert 1.5 - 2 * DT <= hw["wall_s"] < 3.0
    st = hw["stats"]
    assert st["rtt_s"]["n"] > 0.9 * hw["ticks"] and st["rtt_s"]["p50"] < 0.005


def test_closed_loop_with_5pct_loss_and_2ms_jitter() -> None:
    sim = run_loop(FakePlant(), RATE, 1.5, SineController())
    emu = emulator(faults={"loss": 0.05, "jitter_s": 0.002, "seed": 3}).start()
    try:
        hw = controller_process(emu.port)
    finally:
        summary = emu.stop()
    print(
        f"\nfake plant 500 Hz, 5 % loss + 2 ms jitter: tracking RMS {hw['tracking_rms_rad'] * 1e3:.3f} mrad "
        f"(sim {sim['tracking_rms_rad'] * 1e3:.3f}); driver rejected {hw['stats']['transport']['rejected_by_reason']}"
    )
    assert set(hw["states_during_run"]) <= {"track", "repeat"}, hw["interventions"]
    assert hw["termination_reason"] == "NONE"
    rej = hw["stats"]["transport"]["rejected_by_reason"]
    assert rej.get("out_of_order", 0) > 0  # 2 ms of jitter at a 1 ms hand tick reorders readings
    assert summary["faults_tx"]["lost"] > 0 and summary["faults_rx"]["lost"] > 0
    assert hw["hold_ticks"] == 0
    assert hw["tracking_rms_rad"] < sim["tracking_rms_rad"] + 0.005
    assert np.abs(np.subtract(hw["final_q_rad"], sim["final_q_rad"])).max() < 0.03


def test_duplicated_reordered_and_corrupted_datagrams_are_counted_not_used() -> None:
    faults = {"duplicate": 0.05, "reorder": 0.05, "corrupt": 0.02, "seed": 5}
    emu = emulator(faults=faults).start()
    try:
        hw = controller_process(emu.port, 1.0)
    finally:
        s = emu.stop()
    assert set(hw["states_during_run"]) <= {"track", "repeat"}
    rej = hw["stats"]["transport"]["rejected_by_reason"]
    assert rej.get("duplicate", 0) > 0 and rej.get("out_of_order", 0) > 0 and rej.get("bad_crc", 0) > 0
    r = s["transport"]["rejected_by_reason"]
    assert r.get("bad_crc", 0) > 0 and r.get("duplicate", 0) > 0  # the hand side rejects them too
    assert s["faults_tx"]["corrupted"] > 0 and s["faults_rx"]["reordered"] > 0
    assert hw["hold_ticks"] == 0 and hw["tracking_rms_rad"] < 0.01


# -- watchdogs ---------------------------------------------------------------------------------------------

_CONTROLLER = """
import sys, numpy as np
from hardware.driver import HandDriver
from qproll.control.plant import Command
d = HandDriver({"hand_port": int(sys.argv[1]), "rate_hz": 500.0})
obs = d.reset(0)
q = obs.joints.q.copy()
print("TRACKING", flush=True)
while True:
    d.read(); d.write(Command(d.time, q, np.zeros_like(q))); d.step(0.002)
"""


def test_hand_holds_then_stops_when_the_controller_process_dies() -> None:
    timeout_s, stop_after_s = 0.05, 0.2
    emu = emulator("--command-timeout-s", str(timeout_s), "--stop-after-s", str(stop_after_s)).start()
    ctl = None
    try:
        ctl = subprocess.Popen(
            [sys.executable, "-c", _CONTROLLER, str(emu.port)],
            stdout=subprocess.PIPE,
            text=True,
            env=dict(os.environ, OMP_NUM_THREADS="1"),
        )
        assert ctl.stdout is not None
        line = ctl.stdout.readline()
        assert line.strip() == "TRACKING"
        time.sleep(0.3)
        n0 = len(emu.events)
        t_kill = time.monotonic()
        ctl.send_signal(signal.SIGKILL)  # no shutdown, no goodbye: the packets just stop
        ctl.wait(timeout=5)
        hold = emu.wait_event("hold", 2.0, after=n0)
        stop = emu.wait_event("stopped", 2.0, after=n0)
    finally:
        if ctl is not None and ctl.poll() is None:
            ctl.kill()
            ctl.wait(timeout=5)
        emu.stop()
    assert hold is not None and stop is not None
    print(
        f"\nhand watchdog: hold {hold['since_last_command_s'] * 1e3:.2f} ms after the last command "
        f"({(hold['t_wall'] - t_kill) * 1e3:.2f} ms after the kill), stop {stop['since_last_command_s'] * 1e3:.2f} ms "
        f"({(stop['t_wall'] - t_kill) * 1e3:.2f} ms); configured {timeout_s * 1e3:.0f} / {(timeout_s + stop_after_s) * 1e3:.0f} ms"
    )
    assert hold["reason"] == "COMMAND_TIMEOUT" and stop["reason"] == "COMMAND_TIMEOUT"
    # Measured by the hand from its last command: never early; late by at most one hand tick plus
    # scheduling (10 ms of slack for a loaded 2-core machine; typically ~1 ms, see the report).
    assert timeout_s <= hold["since_last_command_s"] < timeout_s + 0.01
    assert timeout_s + stop_after_s <= stop["since_last_command_s"] < timeout_s + stop_after_s + 0.01
    # And from the kill, on the shared monotonic clock: within the configured timeouts.
    assert hold["t_wall"] - t_kill < timeout_s + 0.01
    assert stop["t_wall"] - t_kill < timeout_s + stop_after_s + 0.01


def test_driver_watchdog_repeats_holds_then_stops_a_late_controller() -> None:
    """The controller thread stalls (no write) while the driver lives: its watchdog takes over."""
    emu = emulator("--command-timeout-s", "1.0").start()  # the hand's own watchdog stays out of the way
    try:
        d = driver(emu.port, max_repeats=5, hold_before_stop_s=0.1)
        try:
            d.reset(0)
            hold_still(d, 0.2)
            t_last = d.command_log[-1].t_local
            time.sleep(0.4)  # the stall
            rows = [r for r in d.command_log if r.t_local > t_last]
            first = {}
            for r in rows:
                first.setdefault(r.state, r.t_local - t_last)
            repeats = [r for r in rows if any(i.startswith("repeat") for i in r.interventions)]
            assert len(repeats) == 5 and all(r.desired_q is None for r in rows)
            # One repeat per I/O tick. Never early; late by at most 15 ms (a loaded machine delays the
            # I/O thread; on an idle one the figures are within ~0.2 ms, see the report).
            late = d.cfg.late_after_s
            print(
                f"\ndriver watchdog after the last fresh command: repeat {first[SupervisorState.REPEAT] * 1e3:.2f} ms, "
                f"hold {first[SupervisorState.HOLD] * 1e3:.2f} ms, stop {first[SupervisorState.STOP] * 1e3:.2f} ms "
                f"(configured {late * 1e3:.1f}, +5 x {DT * 1e3:.0f}, +100 ms)"
            )
            assert late <= first[SupervisorState.REPEAT] < late + DT + 0.015
            assert 4 * DT <= first[SupervisorState.HOLD] - first[SupervisorState.REPEAT] < 5 * DT + 0.015
            # (the log stamps each row just after the supervisor decided: 1 ms of allowance below)
            assert 0.099 <= first[SupervisorState.STOP] - first[SupervisorState.HOLD] < 0.1 + 0.015
            assert d.termination_reason is TerminationReason.COMMAND_TIMEOUT
            assert d.read().hold_reason.startswith("stop: command_timeout")
            assert {r.wire_mode for r in rows} == {WireMode.TRACK, WireMode.HOLD, WireMode.STOP}
            t_end = time.monotonic() + 1.0
            while d.hand_state is not HandState.STOPPED and time.monotonic() < t_end:
                time.sleep(0.01)
            assert d.hand_state is HandState.STOPPED and d.hand_reason is TerminationReason.COMMAND_TIMEOUT
        finally:
            d.close()
    finally:
        emu.stop()


# -- e-stop ------------------------------------------------------------------------------------------------


def test_estop_latch_survives_a_controller_restart() -> None:
    emu = emulator().start()
    try:
        d1 = driver(emu.port)
        try:
            d1.reset(0)
            hold_still(d1, 0.2)
            d1.estop("test: operator pressed the button")
            assert emu.wait_event("estop", 2.0) is not None
            q_latched = d1.read().joints.q.copy()
            applied = d1.write(Command(d1.time, q_latched + 0.3, np.zeros_like(q_latched)))
            assert d1.supervisor_state is SupervisorState.ESTOP
            np.testing.assert_array_equal(applied.q_des, d1.sup.last_applied)
        finally:
            d1.close()  # the controller goes away (no shutdown motion while e-stopped)
        # A new controller (new socket, new session — as after a process restart).
        d2 = driver(emu.port)
        try:
            d2.configure()
            assert d2.supervisor_state is SupervisorState.ESTOP
            with pytest.raises(EStopLatched):
                d2.activate()
            with pytest.raises(EStopLatched):
                d2.reset(0)
        finally:
            d2.close()
        # Even a bare client that goes around the driver cannot move the hand.
        raw = RawController(emu.port)
        try:
            raw.request(P.Control(P.ControlAction.HELLO))
            ack = raw.request(P.Control(P.ControlAction.ACTIVATE))
            assert ack is not None and ack.result is P.AckResult.REFUSED and ack.state is HandState.ESTOP
            for _ in range(50):
                raw.ep.send(P.JointCommand(q_latched + 0.3, np.zeros_like(q_latched)), 0.0)
                raw.pump(0.002)
            np.testing.assert_allclose(raw.last_q(), q_latched, atol=1e-6)
        finally:
            raw.close()
        # Only the explicit reset clears it; then a controller can work again.
        d3 = driver(emu.port)
        try:
            d3.configure()
            assert d3.supervisor_state is SupervisorState.ESTOP
            d3.reset_estop()
            d3.reset(0)
            q0 = d3.read().joints.q
            target = q0 + np.tile([0.0, 0.0, 0.2], 3)
            hold_still(d3, 0.5, target)
            np.testing.assert_allclose(d3.read().joints.q, target, atol=0.01)
        finally:
            d3.close()
    finally:
        summary = emu.stop()
    assert summary["commands_ignored"] >= 50


# -- rejection ---------------------------------------------------------------------------------------------


def _forge_nan_command(n: int) -> bytes:
    """A command with a NaN target and a correct CRC (what a buggy sender could produce)."""
    good = P.encode(P.JointCommand(np.zeros(n), np.zeros(n)), session=1, seq=10**6, t_capture=0.0)
    b = bytearray(good[: -P.CRC_BYTES])
    b[P.HEADER_BYTES + 4 : P.HEADER_BYTES + 12] = np.float64(np.nan).tobytes()
    import zlib

    return bytes(b) + zlib.crc32(bytes(b)).to_bytes(4, "little")


def test_malformed_packets_are_rejected_counted_and_never_applied() -> None:
    emu = emulator("--command-timeout-s", "5.0").start()
    try:
        ctl = RawController(emu.port)
        try:
            assert ctl.request(P.Control(P.ControlAction.HELLO)) is None  # HELLO gets HAND_INFO, not an ACK
            assert ctl.request(P.Control(P.ControlAction.ACTIVATE)).result is P.AckResult.OK
            ctl.pump(0.05)
            q_a = ctl.last_q()
            bad_q = q_a + 0.5
            good = P.encode(
                P.JointCommand(bad_q, np.zeros(9)), session=ctl.ep.session, seq=10**6, t_capture=0.0
            )
            flipped = bytearray(good)
            flipped[40] ^= 0x10
            junk = [
                b"",
                b"hello",
                good[:30],  # truncated
                good + b"\0",  # wrong length
                bytes(flipped),  # corrupted: CRC
                good[:2] + b"\x09" + good[3:],  # wrong version
                b"\0" * 1600,  # oversized
                _forge_nan_command(9),
            ]
            for _ in range(20):
                for j in junk:
                    ctl.ep.send_bytes(j)
                ctl.ep.send(P.JointCommand(q_a, np.zeros(9)), 0.0)  # the legitimate stream
                ctl.pump(0.005)
            ctl.pump(0.1)
            np.testing.assert_allclose(ctl.last_q(), q_a, atol=1e-6)
        finally:
            ctl.close()
    finally:
        s = emu.stop()
    r = s["transport"]["rejected_by_reason"]
    assert r["truncated"] == 60 and r["bad_length"] == 20 and r["bad_crc"] == 20
    assert r["wrong_version"] == 20 and r["oversized"] == 20 and r["malformed_payload"] == 20
    assert s["commands_applied"] == 20


def test_forged_packets_on_an_authenticated_link(key_file: Path, tmp_path: Path) -> None:
    key = P.read_key_file(str(key_file))
    emu = emulator("--key-file", str(key_file)).start()
    try:
        d = driver(emu.port, key_file=str(key_file))
        attacker_plain = RawController(emu.port)
        attacker_forged = RawController(emu.port, key=os.urandom(32))
        try:
            d.reset(0)
            q = d.read().joints.q.copy()
            for k in range(250):
                d.read()
                d.write(Command(d.time, q, np.zeros_like(q)))
                if k % 5 == 0:
                    for a in (attacker_plain, attacker_forged):
                        a.ep.send(P.JointCommand(q + 0.4, np.zeros_like(q)), 0.0)
                        a.ep.send(P.EStop(P.EStopAction.TRIGGER), 0.0)
                        a.ep.send(P.Control(P.ControlAction.HELLO), 0.0)  # cannot take over the hand
                d.step(DT)
            np.testing.assert_allclose(d.read().joints.q, q, atol=1e-6)
            # The forged traffic caused nothing: the only interventions (if any) are the watchdog's for
            # this in-process loop's own late ticks, which a slow shared machine produces.
            assert_only_lateness_interventions(d)
            assert d.hand_state in (HandState.ACTIVE, HandState.HOLD)  # never taken over or e-stopped
            assert d.ep.counters.rx_rejected == 0 or set(d.ep.counters.rejected) <= {"wrong_session"}
        finally:
            attacker_plain.close()
            attacker_forged.close()
            d.close()
    finally:
        s = emu.stop()
    r = s["transport"]["rejected_by_reason"]
    assert r["unauthenticated"] == 150 and r["bad_hmac"] == 150
    assert s["state"] == "IDLE"  # never e-stopped by the forged ESTOPs
    assert len(key) >= 32


# -- stale sensors and hand faults -------------------------------------------------------------------------


@pytest.mark.parametrize("policy", ["hold", "stop"])
def test_tactile_dropout_of_one_finger(policy: str) -> None:
    emu = emulator(faults={"dropout_fingers": [1], "dropout_after_s": 0.6, "dropout_duration_s": 0.3}).start()
    try:
        d = driver(emu.port, stale_policy=policy, stale_limit_tactile_s=0.05)
        try:
            d.reset(0)
            seen_stale, holds = set(), []
            t_end = time.monotonic() + 1.5
            q = d.read().joints.q.copy()
            while time.monotonic() < t_end:
                obs = d.read()
                seen_stale |= {r.finger for r in obs.tactile if r.stale}
                holds.append(obs.hold_reason)
                d.write(Command(d.time, q, np.zeros_like(q)))
                d.step(DT)
            assert seen_stale == {1}
            reasons = {h for h in holds if h}
            if policy == "hold":
                assert "hold: stale tactile[1]" in reasons
                assert holds[-1] is None  # back to tracking after the dropout
                assert d.supervisor_state in (SupervisorState.TRACK, SupervisorState.REPEAT)
            else:
                assert d.supervisor_state is SupervisorState.STOP
                assert d.termination_reason is TerminationReason.STALE_SENSOR
        finally:
            d.close()
    finally:
        emu.stop()


@pytest.mark.parametrize("fault", ["frozen", "dead"])
def test_frozen_or_dead_hand_is_detected(fault: str) -> None:
    emu = emulator(faults={f"{fault}_after_s": 0.8}).start()
    try:
        d = driver(emu.port, hand_lost_after_s=0.2)
        try:
            d.reset(0)
            t_end = time.monotonic() + 1.6
            q = d.read().joints.q.copy()
            t_stale = None
            while time.monotonic() < t_end:
                obs = d.read()
                if obs.joints.stale and t_stale is None:
                    t_stale = time.monotonic()
                d.write(Command(d.time, q, np.zeros_like(q)))
                d.step(DT)
            assert t_stale is not None
            assert d.supervisor_state is SupervisorState.STOP
            assert d.termination_reason is TerminationReason.HAND_LOST
            if fault == "frozen":
                assert d.ep.counters.duplicates > 100  # the same datagrams, again and again
        finally:
            d.close()
    finally:
        emu.stop()


def test_close_moves_to_the_safe_posture_within_the_limits() -> None:
    emu = emulator().start()
    try:
        d = driver(emu.port, shutdown_speed_fraction=0.5)
        try:
            q_safe = d.reset(0).joints.q.copy()  # the initial grasp posture is the default safe posture
            target = q_safe + np.tile([0.3, -0.2, 0.4], 3)
            hold_still(d, 0.6, target)
            np.testing.assert_allclose(d.read().joints.q, target, atol=0.02)
            n0 = len(d.command_log)
        finally:
            d.close()
        rows = [r for r in d.command_log[n0:] if r.wire_mode is WireMode.TRACK]
        q = np.array([r.applied_q for r in rows])
        t = np.array([r.t_applied for r in rows])
        # The planned trajectory keeps to shutdown_speed_fraction of the limits (unit-tested); what was
        # applied keeps to the limits themselves whatever the loop's timing (the supervisor bounds dt to
        # at least half a period, so steps closer than that are compared at half a period).
        v = np.diff(q, axis=0) / np.maximum(np.diff(t), 0.5 * DT)[:, None]
        assert np.abs(v).max() <= d.cfg.max_velocity_rad_s * (1 + 1e-9)
        assert len(rows) >= 0.9 * 0.4 / (0.5 * 4.0) / DT  # the largest move (0.4 rad) at half speed took time
        np.testing.assert_allclose(q[-1], q_safe, atol=1e-9)
        assert (
            d.command_log[-1].wire_mode is WireMode.STOP
            and d.termination_reason is TerminationReason.SHUTDOWN
        )
        assert emu.wait_event("idle", 2.0, after=0) is not None
    finally:
        s = emu.stop()
    assert s["state"] == "IDLE"
