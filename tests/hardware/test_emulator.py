"""Driver ↔ emulator on loopback in lockstep (fake plant, separate emulator process): the closed loop against
the pure simulation, faults, the driver's watchdog, the e-stop latch across a controller restart, rejection
of malformed and forged packets, stale sensors, the shutdown.

In lockstep the hand's clock moves only when the driver steps it, so nothing here depends on how fast or
how loaded the machine is: times are exact on the hand's clock and bounded by one command period or one
hand tick, and two runs with the same fault seed are the same run. Every emulator is started with
``--max-duration-s`` so it stops by itself, and stopped on leaving its ``with`` block.
"""

from __future__ import annotations

import json
import os
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hardware import protocol as P
from hardware.bench import run_stand_in
from hardware.driver import EStopLatched, HandDriver, HardwareError
from hardware.fakeplant import FakePlant, fake_task
from hardware.process import EmulatorProcess
from hardware.states import HandState, SupervisorState, TerminationReason, WireMode
from hardware.supervisor import shutdown_trajectory
from hardware.testing import HoldController
from hardware.transport import UdpEndpoint
from qproll.apps.loop import EndReason, LoopResult
from qproll.control.plant import Command

pytestmark = pytest.mark.slow
RATE = 500.0
DT = 1.0 / RATE
HAND_TICK = 0.001  # the fake plant's emulator ticks at 1 kHz
N = 750  # 1.5 s of loop
TASK = fake_task(RATE)


def emulator(*args: str, faults: dict | None = None) -> EmulatorProcess:
    a = ["--fake-plant", "--lockstep", *args]
    if faults:
        a += ["--faults", json.dumps(faults)]
    return EmulatorProcess(a, max_duration_s=60.0)


def driver(port: int, **kw) -> HandDriver:
    return HandDriver({"hand_port": port, "rate_hz": RATE, "lockstep": True, **kw})


@dataclass
class Run:
    """A run through the emulator: the loop's result and log, the driver (closed; its logs stay readable),
    its counters at the end of the loop, and the emulator's summary."""

    result: LoopResult
    log: dict
    driver: HandDriver
    stats: dict
    summary: dict


def run_through_emulator(
    n_ticks: int, controller=None, *emulator_args: str, faults: dict | None = None, task=TASK, **hw
) -> Run:
    """:func:`run_stand_in` through a lockstep driver and emulator."""
    with emulator(*emulator_args, faults=faults) as emu:
        d = driver(emu.port, **hw)
        try:
            result, log = run_stand_in(d, task, n_ticks, controller)
            stats = d.stats()
        finally:
            d.close()
        summary = emu.stop()
    return Run(result, log, d, stats, summary)


def tracking_rms(log: dict) -> float:
    """RMS [rad] of the measured joints against the targets issued one tick before, after the first 0.2 s."""
    e = log["q"][1:] - log["q_des"][:-1]
    return float(np.sqrt(np.mean(e[round(0.2 / DT) :] ** 2)))


def states_during_run(d: HandDriver) -> set[SupervisorState]:
    """The supervisor's states up to the controller's last command (the shutdown comes after)."""
    rows = d.command_log
    last = max(i for i, r in enumerate(rows) if r.desired_q is not None)
    return {r.state for r in rows[: last + 1]}


def times_from_start(controller: HoldController) -> np.ndarray:
    return np.array([o.t for o in controller.seen]) - controller.seen[0].t


class RawController:
    """A bare protocol client in lockstep (no supervisor): a controller that only does what it is told,
    or an attacker. ``tick()`` advances the hand's clock as the driver's ``step()`` does."""

    def __init__(self, port: int, key: bytes | None = None) -> None:
        self.ep = UdpEndpoint(peer=("127.0.0.1", port), key=key)
        self.packets: list[P.Packet] = []

    @property
    def t_hand(self) -> float:
        """The hand's clock as its latest heartbeat gave it (0 before any)."""
        return max((p.header.t_capture for p in self.packets if isinstance(p.body, P.Heartbeat)), default=0.0)

    def _until(self, found: Callable[[], object], what: str) -> object:
        t_end = time.monotonic() + 10.0
        while not (got := found()):
            assert time.monotonic() < t_end, f"no {what} from the hand"
            if self.ep.wait_readable(0.05):
                self.packets += [p for p, _ in self.ep.poll()]
        return got

    def hello(self) -> P.HandInfo:
        self.ep.send(P.Control(P.ControlAction.HELLO), self.t_hand)
        return self._until(
            lambda: next((p.body for p in self.packets if isinstance(p.body, P.HandInfo)), None), "HAND_INFO"
        )

    def request(self, body: P.Control | P.EStop) -> P.Ack:
        """Send ``body`` and wait for its ACK and for what follows it in lockstep: the readings and the clock."""
        seq = self.ep.send(body, self.t_hand)

        def answered() -> P.Ack | None:
            i = next(
                (
                    i
                    for i, p in enumerate(self.packets)
                    if isinstance(p.body, P.Ack) and (p.body.acked_type, p.body.acked_seq) == (body.TYPE, seq)
                ),
                None,
            )
            if i is None or not any(isinstance(p.body, P.Heartbeat) for p in self.packets[i:]):
                return None
            return self.packets[i].body

        return self._until(answered, f"answer to {body}")

    def tick(self) -> None:
        target = self.t_hand + DT
        self.ep.send(P.Heartbeat(P.Role.CONTROLLER), target)
        self._until(lambda: self.t_hand >= target - HAND_TICK / 2, "clock heartbeat")

    def last_q(self) -> np.ndarray:
        return next(p.body.q for p in reversed(self.packets) if isinstance(p.body, P.JointState))

    def close(self) -> None:
        self.ep.close()


# -- closed loop -------------------------------------------------------------------------------------------


def test_through_the_emulator_the_loop_is_the_pure_simulation_to_the_last_bit() -> None:
    """Same stand-in controller, same fake plant: stepped in simulated time, and through driver, wire and
    emulator. With rate limits wide enough that the supervisor leaves every command as it is, the two runs
    are the same to the last bit: the link loses nothing, delays nothing, rounds nothing."""
    sim_result, sim = run_stand_in(FakePlant(), TASK, N)
    run = run_through_emulator(N, max_acceleration_rad_s2=1e4)
    result, hw, d, st, summary = run.result, run.log, run.driver, run.stats, run.summary
    print(
        f"\nfake plant 500 Hz lockstep: tracking RMS {tracking_rms(hw) * 1e3:.3f} mrad (sim "
        f"{tracking_rms(sim) * 1e3:.3f}); {N} ticks in {result.wall_time_s:.2f} s of wall time; "
        f"rtt p50 {st['rtt_s']['p50'] * 1e3:.2f} ms"
    )
    assert sim_result.end_reason is result.end_reason is EndReason.COMPLETED and result.ticks == N
    for k in (
        "t_s",
        "q",
        "dq",
        "q_des",
        "dq_des",
        "q_applied",
        "dq_applied",
        "hold",
        "T_wo_obs",
        "F_con_a_obs",
    ):
        np.testing.assert_array_equal(hw[k], sim[k], err_msg=k)
    assert states_during_run(d) == {SupervisorState.TRACK}
    assert [i.kind for i in d.interventions] == ["stop"]  # the shutdown's, nothing before it
    assert st["transport"]["rx_rejected"] == 0 and summary["transport"]["rx_rejected"] == 0
    # The hand applied every command the driver sent (the last one, STOP, stops it).
    assert summary["commands_applied"] == sum(r.wire_mode is not WireMode.STOP for r in d.command_log)


def test_5pct_loss_and_2ms_jitter_make_the_same_run_twice_close_to_the_simulation() -> None:
    faults = {"loss": 0.05, "jitter_s": 0.002, "seed": 3}
    _, sim = run_stand_in(FakePlant(), TASK, N)
    run, again = (run_through_emulator(N, faults=faults) for _ in range(2))
    hw, summary = run.log, run.summary
    rej = run.stats["transport"]["rejected_by_reason"]
    print(
        f"\nfake plant 500 Hz, 5 % loss + 2 ms jitter: tracking RMS {tracking_rms(hw) * 1e3:.3f} mrad "
        f"(sim {tracking_rms(sim) * 1e3:.3f}); driver rejected {rej}; lost {summary['faults_tx']['lost']} "
        f"to the controller, {summary['faults_rx']['lost']} to the hand"
    )
    for k in ("t_s", "q", "q_applied", "T_wo_obs", "F_con_a_obs"):
        np.testing.assert_array_equal(hw[k], again.log[k], err_msg=k)
    assert run.stats["transport"] == again.stats["transport"]
    assert (summary["faults_tx"], summary["faults_rx"]) == (
        again.summary["faults_tx"],
        again.summary["faults_rx"],
    )
    assert run.result.end_reason is EndReason.COMPLETED
    assert states_during_run(run.driver) == {SupervisorState.TRACK}
    assert rej.get("out_of_order", 0) > 0  # 2 ms of jitter at a 1 ms hand tick reorders readings
    assert summary["faults_tx"]["lost"] > 0 and summary["faults_rx"]["lost"] > 0
    assert not hw["hold"].any()
    assert tracking_rms(hw) < tracking_rms(sim) + 0.005
    assert np.abs(hw["q"][-1] - sim["q"][-1]).max() < 0.03


def test_duplicated_reordered_and_corrupted_datagrams_are_counted_not_used() -> None:
    faults = {"duplicate": 0.05, "reorder": 0.05, "corrupt": 0.02, "seed": 5}
    run = run_through_emulator(500, faults=faults)
    hw, s = run.log, run.summary
    assert run.result.end_reason is EndReason.COMPLETED
    assert states_during_run(run.driver) == {SupervisorState.TRACK}
    rej = run.stats["transport"]["rejected_by_reason"]
    assert rej.get("duplicate", 0) > 0 and rej.get("out_of_order", 0) > 0 and rej.get("bad_crc", 0) > 0
    r = s["transport"]["rejected_by_reason"]
    assert r.get("bad_crc", 0) > 0 and r.get("duplicate", 0) > 0  # the hand side rejects them too
    assert s["faults_tx"]["corrupted"] > 0 and s["faults_rx"]["reordered"] > 0
    assert not hw["hold"].any() and tracking_rms(hw) < 0.01


# -- watchdog ----------------------------------------------------------------------------------------------


def test_driver_watchdog_repeats_holds_then_stops_a_controller_that_stops_commanding() -> None:
    """The clock runs on (``step()``) without a command: the watchdog repeats the last command once per
    period up to ``max_repeats``, holds, then stops, each at the first period past its limit."""
    with emulator("--command-timeout-s", "1.0") as emu:  # the hand's own watchdog stays out of the way
        d = driver(emu.port, max_repeats=5, hold_before_stop_s=0.1)
        try:
            assert run_stand_in(d, TASK, 100, HoldController())[0].end_reason is EndReason.COMPLETED
            t_last = d.command_log[-1].t_applied
            for _ in range(round(0.4 / DT)):
                d.step(DT)
            rows = [r for r in d.command_log if r.t_applied > t_last]
            first: dict[SupervisorState, float] = {}
            for r in rows:
                first.setdefault(r.state, r.t_applied - t_last)
            repeats = [
                r.t_applied - t_last for r in rows if any(i.startswith("repeat") for i in r.interventions)
            ]
            late = d.cfg.late_after_s
            assert all(r.desired_q is None for r in rows)
            assert late < repeats[0] <= late + DT + 1e-9 and repeats[0] == first[SupervisorState.REPEAT]
            np.testing.assert_allclose(np.diff(repeats), DT, atol=1e-9)
            assert len(repeats) == 5
            assert first[SupervisorState.HOLD] == pytest.approx(repeats[-1] + DT, abs=1e-9)
            assert 0.1 < first[SupervisorState.STOP] - first[SupervisorState.HOLD] <= 0.1 + DT + 1e-9
            assert d.termination_reason is TerminationReason.COMMAND_TIMEOUT
            assert d.read().hold_reason.startswith("stop: command_timeout")
            assert {r.wire_mode for r in rows} == {WireMode.TRACK, WireMode.HOLD, WireMode.STOP}
            assert d.hand_state is HandState.STOPPED and d.hand_reason is TerminationReason.COMMAND_TIMEOUT
        finally:
            d.close()
        stopped = emu.wait_event("stopped", 10.0)
        assert stopped is not None and stopped["reason"] == "COMMAND_TIMEOUT"
        # The hand was never without a command for its own 1 s: it stopped because it was told to.
        assert "hold" not in [e["event"] for e in emu.events[: emu.events.index(stopped)]]


# -- e-stop ------------------------------------------------------------------------------------------------


def test_estop_latch_survives_a_controller_restart() -> None:
    with emulator() as emu:
        d1 = driver(emu.port)
        try:
            assert run_stand_in(d1, TASK, 100, HoldController())[0].end_reason is EndReason.COMPLETED
            d1.estop("test: operator pressed the button")
            assert emu.wait_event("estop", 10.0) is not None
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
            raw.hello()
            ack = raw.request(P.Control(P.ControlAction.ACTIVATE))
            assert ack.result is P.AckResult.REFUSED and ack.state is HandState.ESTOP
            for _ in range(50):
                raw.ep.send(P.JointCommand(q_latched + 0.3, np.zeros_like(q_latched)), raw.t_hand)
                raw.tick()
            np.testing.assert_array_equal(raw.last_q(), q_latched)
        finally:
            raw.close()
        # Only the explicit reset clears it; then a controller can work again.
        d3 = driver(emu.port)
        try:
            d3.configure()
            assert d3.supervisor_state is SupervisorState.ESTOP
            d3.reset_estop()
            hold = HoldController(np.tile([0.0, 0.0, 0.2], 3))
            result, _ = run_stand_in(d3, TASK, 250, hold)
            assert result.end_reason is EndReason.COMPLETED
            np.testing.assert_allclose(d3.read().joints.q, hold.target, atol=0.01)
        finally:
            d3.close()
        summary = emu.stop()
    assert summary["commands_ignored"] >= 50


# -- rejection ---------------------------------------------------------------------------------------------


def _forge_nan_command(n: int) -> bytes:
    """A command with a NaN target and a correct CRC (what a buggy sender could produce)."""
    good = P.encode(P.JointCommand(np.zeros(n), np.zeros(n)), session=1, seq=10**6, t_capture=0.0)
    b = bytearray(good[: -P.CRC_BYTES])
    b[P.HEADER_BYTES + 4 : P.HEADER_BYTES + 12] = np.float64(np.nan).tobytes()
    return bytes(b) + zlib.crc32(bytes(b)).to_bytes(4, "little")


def test_malformed_packets_are_rejected_counted_and_never_applied() -> None:
    with emulator("--command-timeout-s", "5.0") as emu:
        ctl = RawController(emu.port)
        try:
            ctl.hello()
            assert ctl.request(P.Control(P.ControlAction.ACTIVATE)).result is P.AckResult.OK
            q_a = ctl.last_q()
            good = P.encode(
                P.JointCommand(q_a + 0.5, np.zeros(9)), session=ctl.ep.session, seq=10**6, t_capture=0.0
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
                ctl.ep.send(P.JointCommand(q_a, np.zeros(9)), ctl.t_hand)  # the legitimate stream
                ctl.tick()
            np.testing.assert_array_equal(ctl.last_q(), q_a)
        finally:
            ctl.close()
        s = emu.stop()
    r = s["transport"]["rejected_by_reason"]
    assert r["truncated"] == 60 and r["bad_length"] == 20 and r["bad_crc"] == 20
    assert r["wrong_version"] == 20 and r["oversized"] == 20 and r["malformed_payload"] == 20
    assert s["commands_applied"] == 20


class _HoldUnderAttack(HoldController):
    """Holds, and every fifth tick lets the attackers send a command away from the posture, an e-stop and a
    HELLO (to take the hand over)."""

    def __init__(self, attackers: list[RawController]) -> None:
        super().__init__()
        self.attackers = attackers

    def step(self, obs):
        if len(self.seen) % 5 == 0:
            for a in self.attackers:
                a.ep.send(P.JointCommand(self.target + 0.4, np.zeros_like(self.target)), 0.0)
                a.ep.send(P.EStop(P.EStopAction.TRIGGER), 0.0)
                a.ep.send(P.Control(P.ControlAction.HELLO), 0.0)
        return super().step(obs)


def test_forged_packets_on_an_authenticated_link(key_file: Path) -> None:
    with emulator("--key-file", str(key_file)) as emu:
        d = driver(emu.port, key_file=str(key_file))
        attackers = [RawController(emu.port), RawController(emu.port, key=os.urandom(32))]
        try:
            ctrl = _HoldUnderAttack(attackers)
            result, log = run_stand_in(d, TASK, 250, ctrl)
            assert result.end_reason is EndReason.COMPLETED
            np.testing.assert_array_equal(log["q"], np.broadcast_to(ctrl.target, log["q"].shape))
            # The forged traffic caused nothing at all: no intervention, no rejection on the driver's side.
            assert not d.interventions and d.hand_state is HandState.ACTIVE
            assert d.ep.counters.rx_rejected == 0
        finally:
            for a in attackers:
                a.close()
            d.close()
        s = emu.stop()
    r = s["transport"]["rejected_by_reason"]
    assert r["unauthenticated"] == 150 and r["bad_hmac"] == 150
    assert s["state"] == "IDLE"  # never e-stopped by the forged ESTOPs


# -- stale sensors and hand faults -------------------------------------------------------------------------


@pytest.mark.parametrize("policy", ["hold", "stop"])
def test_tactile_dropout_of_one_finger(policy: str) -> None:
    """Finger 1's frames stop for 0.3 s of hand time: it is stale from one stale limit after its last frame
    on (to the period), and the policy holds (tracking again after the dropout) or stops."""
    start, length, limit = 0.6, 0.3, 0.05
    ctrl = HoldController()
    faults = {"dropout_fingers": [1], "dropout_after_s": start, "dropout_duration_s": length}
    task = fake_task(RATE, hold_timeout_s=1.0)  # the loop rides out the dropout's holds
    run = run_through_emulator(
        N, ctrl, faults=faults, task=task, stale_policy=policy, stale_limit_tactile_s=limit
    )
    d = run.driver
    t0, t = ctrl.seen[0].t, times_from_start(ctrl)
    stale = np.array([[r.stale for r in o.tactile] for o in ctrl.seen])
    holds = [o.hold_reason for o in ctrl.seen]
    assert not stale[:, [0, 2]].any()
    k = int(np.argmax(stale[:, 1]))
    last_frame = ctrl.seen[k].tactile[1].t_capture - t0
    assert start - 0.002 - 1e-9 <= last_frame < start  # within one tactile period before the dropout
    assert limit < t[k] - last_frame <= limit + DT + 1e-9  # stale at the first tick past the limit
    if policy == "hold":
        # Held exactly while the frames were stale, then tracking again once they came back.
        assert [h is not None for h in holds] == list(stale[:, 1])
        assert {h for h in holds if h} == {"hold: stale tactile[1]"}
        back = k + int(np.argmin(stale[k:, 1]))
        assert start + length - 1e-9 <= ctrl.seen[back].tactile[1].t_capture - t0 <= t[back]
        assert t[back] <= start + length + DT + 1e-9
        assert run.result.end_reason is EndReason.COMPLETED and holds[-1] is None
        assert states_during_run(d) == {SupervisorState.TRACK, SupervisorState.HOLD}
    else:
        assert all(h is None for h in holds[:k]) and all(
            h.startswith("stop: stale_sensor") for h in holds[k:]
        )
        assert d.termination_reason is TerminationReason.STALE_SENSOR


@pytest.mark.parametrize("fault", ["frozen", "dead"])
def test_frozen_or_dead_hand_is_detected(fault: str) -> None:
    """From 0.8 s of hand time the hand sends nothing new: its joints are stale one stale limit after the
    last joint state, and the supervisor stops (HAND_LOST) one ``hand_lost_after_s`` after it."""
    at, stale_limit, lost_after = 0.8, 0.05, 0.2
    ctrl = HoldController()
    d = run_through_emulator(
        N,
        ctrl,
        faults={f"{fault}_after_s": at},
        task=fake_task(RATE, hold_timeout_s=2.0),
        stale_limit_joints_s=stale_limit,
        hand_lost_after_s=lost_after,
        connect_timeout_s=0.5,  # the hand will not acknowledge the DEACTIVATE of the shutdown
    ).driver
    t0, t = ctrl.seen[0].t, times_from_start(ctrl)
    joints_stale = np.array([o.joints.stale for o in ctrl.seen])
    k = int(np.argmax(joints_stale))
    assert joints_stale[k:].all()
    last = ctrl.seen[k].joints.t_capture - t0
    assert at - HAND_TICK - 1e-9 <= last < at  # from the hand's last tick before the fault
    assert stale_limit < t[k] - last <= stale_limit + DT + 1e-9  # stale at the first tick past the limit
    stop = next(i for i in d.interventions if i.kind == "stop")
    assert "hand_lost" in stop.reason and d.termination_reason is TerminationReason.HAND_LOST
    assert lost_after < stop.t - t0 - last <= lost_after + DT + 1e-9
    if fault == "frozen":
        assert d.ep.counters.duplicates > 100  # the same datagrams, again and again


def test_close_moves_to_the_safe_posture_along_the_shutdown_trajectory() -> None:
    """The applied shutdown is the planned trajectory itself, one command per period, at the shutdown
    fraction of the limits, ending exactly at the safe posture with a STOP."""
    frac = 0.5
    hold = HoldController(np.tile([0.3, -0.1, 0.4], 3))  # the proximal joints stay in contact (> 0.3 rad)
    with emulator() as emu:
        d = driver(emu.port, shutdown_speed_fraction=frac)
        try:
            assert run_stand_in(d, TASK, 300, hold)[0].end_reason is EndReason.COMPLETED
            np.testing.assert_allclose(d.read().joints.q, hold.target, atol=0.02)
            n0 = len(d.command_log)
            q0 = d.sup.last_applied
        finally:
            d.close()
        assert emu.wait_event("idle", 10.0) is not None
        summary = emu.stop()
    q_safe = hold.seen[0].joints.q  # the initial grasp posture is the default safe posture
    L = d.sup.limits
    rows = [r for r in d.command_log[n0:] if r.wire_mode is WireMode.TRACK]
    np.testing.assert_array_equal(q0, hold.target)
    planned = shutdown_trajectory(q0, q_safe, frac * L.v_max, frac * L.a_max, DT)
    np.testing.assert_array_equal(np.array([r.applied_q for r in rows]), planned)
    np.testing.assert_allclose(np.diff([r.t_applied for r in rows]), DT, atol=1e-9)
    assert len(rows) >= 0.4 / (frac * 4.0) / DT  # the largest move (0.4 rad) at half speed took time
    assert d.command_log[-1].wire_mode is WireMode.STOP
    assert d.termination_reason is TerminationReason.SHUTDOWN and summary["state"] == "IDLE"


def test_a_lockstep_driver_refuses_a_hand_that_keeps_its_own_time() -> None:
    with EmulatorProcess(["--fake-plant"], max_duration_s=60.0) as emu:  # real time
        d = driver(emu.port)
        try:
            d.reset(0)
            with pytest.raises(HardwareError, match="keeps its own time"):
                d.step(DT)
        finally:
            d.close()
