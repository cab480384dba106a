"""The emulated servo bus on a pseudo-terminal, backed by a plant's joints.

:class:`PtyBus` opens a pseudo-terminal (``os.openpty``), links its path at ``link`` and answers the
instruction packets written to it with the :class:`~hardware.dynamixel.servos.ServoBus`'s replies. A pty
delivers bytes at once whatever baud rate the client sets, so the wire time is modelled: in real time the
replies to an instruction are released when the last of them would have finished arriving at the bus's
baud rate (instruction bytes, then each servo's return delay and reply bytes, in order on the half-duplex
line); in lockstep replies go out at once (time is the plant's and stands still between the controller's
steps).

In real time the servos answer from a process of their own (:meth:`PtyBus.serve`), as servo firmware
answers whatever the rest of the hand is doing: a reply never waits for a physics step, nor for the GIL of
the process that steps the physics (mujoco's ``mj_step`` releases it, but the physics loop's Python does
not, and a thread waiting for the GIL waits for the holder to be scheduled again on a busy machine). The
two sides share only two :class:`DoubleBuffer` s in shared memory: the physics loop publishes the joints'
present state after every step (:meth:`PlantServos.publish`), the servos publish the posture they are
told to hold, which the physics loop takes before its next step (:meth:`PlantServos.apply_goal`).

:class:`PlantServos` ties the servos to a plant: present position and velocity from its joint readings,
goal positions into its commands through the hand emulator (which keeps its own command watchdog and
state: the bus's goal writes are the hand's joint commands). The goal rate is taken from the goal stream
itself (the difference of the last two goals over their interval on the plant clock), as a servo's
velocity feedforward does: a position command over the bus carries no rate.
"""

from __future__ import annotations

import dataclasses
import heapq
import multiprocessing as mp
import os
import select
import signal
import termios
import time
import tty
from collections.abc import Callable
from multiprocessing import shared_memory
from pathlib import Path
from typing import Any

import numpy as np

from hardware.dynamixel import packets as D
from hardware.dynamixel.servo_map import BusConfig, JointMap
from hardware.dynamixel.servos import BusFaults, Reply, ServoBus, wire_time_s
from qproll.control.plant import Plant

JointSink = Callable[[np.ndarray, np.ndarray], None]


class PtyBus:
    """A :class:`ServoBus` served on a pseudo-terminal linked at ``link``; ``clock`` is the bus clock [s]."""

    def __init__(self, bus: ServoBus, link: str | Path, clock: Callable[[], float], lockstep: bool) -> None:
        self.bus = bus
        self.clock = clock
        self.lockstep = lockstep
        self._master, self._slave = os.openpty()
        # Raw, no echo: the client sees only the servos' replies (pyserial sets raw mode too, on open).
        tty.setraw(self._slave, termios.TCSANOW)
        os.set_blocking(self._master, False)
        self.path = os.ttyname(self._slave)
        self.link = Path(link)
        if self.link.is_symlink() or self.link.exists():
            self.link.unlink()
        self.link.symlink_to(self.path)
        self._parser = D.Parser()
        self._queue: list[tuple[float, int, bytes]] = []
        self._n = 0
        self.bus.t0 = clock()

    def fileno(self) -> int:
        return self._master

    def on_readable(self) -> None:
        """Read what the client wrote and answer every complete packet."""
        try:
            data = os.read(self._master, 65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            return  # the client closed its end
        t = self.clock()
        for pkt in self._parser.feed(data):
            # The packet's last byte would arrive its wire time after the bytes got here (after the bytes
            # of the packets before it in the same write).
            t += wire_time_s(len(pkt.raw), self.bus.baud)
            replies = self.bus.handle(pkt, t)
            self._schedule(replies)
        self.release()

    def _schedule(self, replies: list[Reply]) -> None:
        if self.lockstep:
            # All replies of one instruction in one write: the client knows the answer is complete when
            # the burst is (SerialBus.transact, burst), so a silent servo costs no wall-clock wait.
            if replies:
                self._write(b"".join(r.data for r in replies))
            return
        # The replies of one instruction go out together when the last would have finished arriving: a
        # client waits for them all (a sync read is complete only then), none arrives earlier than on a
        # wire, and the servos' process wakes once per instruction instead of once per servo.
        if replies:
            self._n += 1
            heapq.heappush(self._queue, (replies[-1].t_done, self._n, b"".join(r.data for r in replies)))

    def next_release(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def release(self) -> None:
        now = self.clock()
        while self._queue and self._queue[0][0] <= now:
            _, _, data = heapq.heappop(self._queue)
            self._write(data)

    def _write(self, data: bytes) -> None:
        try:
            os.write(self._master, data)
        except OSError:
            pass  # nobody on the line: the bytes are lost, as on a real bus

    def serve(self, done: Callable[[], bool]) -> None:
        """Answer packets and release replies at their wire time until ``done()`` (real time: the loop of
        the servos' own process)."""
        while not done():
            due = self.next_release()
            wait = 0.05 if due is None else max(0.0, due - self.clock())
            try:
                readable = select.select([self._master], [], [], wait)[0]
            except (OSError, ValueError):
                return  # closed under us
            if readable:
                self.on_readable()
            self.release()

    def close(self) -> None:
        if self.link.is_symlink():
            self.link.unlink()
        for fd in (self._master, self._slave):
            try:
                os.close(fd)
            except OSError:
                pass


class DoubleBuffer:
    """One writer hands arrays of ``n`` float64 to readers without a lock: two slots and a counter in
    ``buf`` (``(3 + 2 n) × 8`` bytes; shared memory between processes, or plain memory in one). The
    writer fills the slot the counter does not point at, then advances the counter; a reader copies the
    slot the counter points at and retries if the writer has meanwhile published twice (and so may have
    overwritten it). The counter is stored after the slot (x86 keeps stores in order)."""

    def __init__(self, buf: memoryview | bytearray, n: int) -> None:
        self.n = n
        self._a = np.ndarray((3 + 2 * n,), np.float64, buffer=buf)

    @staticmethod
    def nbytes(n: int) -> int:
        return (3 + 2 * n) * 8

    def publish(self, x: np.ndarray) -> None:
        k = int(self._a[0]) + 1
        self._a[1 + (k % 2) * (self.n + 1) : 1 + (k % 2) * (self.n + 1) + self.n] = x
        self._a[0] = k

    def latest(self) -> tuple[int, np.ndarray]:
        """(how many have been published, the latest array)."""
        while True:
            k = int(self._a[0])
            i = 1 + (k % 2) * (self.n + 1)
            x = self._a[i : i + self.n].copy()
            if int(self._a[0]) - k < 2:
                return k, x


class BusServos:
    """The servos' side: their control tables on a :class:`ServoBus`, present values from the joints'
    published state, the posture they are told to hold published as goals.

    ``state`` carries [reset count, position ticks × n, velocity units × n] from the physics side; a new
    reset count puts every goal at the present position and the torque off before the next instruction.
    ``goals`` carries the joint angles [rad] the servos hold: the goal of a servo with torque on, its
    present position otherwise (the plant's joints cannot go limp)."""

    def __init__(
        self,
        cfg: BusConfig,
        joint_names: tuple[str, ...],
        faults: BusFaults | None,
        state: DoubleBuffer,
        goals: DoubleBuffer,
    ) -> None:
        self.map = JointMap(cfg, joint_names)
        self.state, self.goals = state, goals
        self._resets = -1
        self._refreshed = -1  # the state last copied into the tables (a step's state is copied once)
        self.bus = ServoBus(
            self.map.ids,
            cfg.baud_rate,
            faults,
            refresh=self.refresh,
            on_goal=self._goal,
            on_torque=self._goal,
        )
        self.refresh()

    def refresh(self) -> None:
        """Before each instruction: present values from the latest published state."""
        k, x = self.state.latest()
        if k != self._refreshed:
            self._refreshed = k
            n = len(self.map.ids)
            ticks, vel = x[1 : 1 + n], x[1 + n :]
            for i, p, v in zip(self.map.ids, ticks, vel, strict=True):
                sv = self.bus.servos[i]
                sv.set("present_position", int(p))
                sv.set("present_velocity", int(v))
                sv.set("moving", int(abs(v) > 0))
        if int(x[0]) != self._resets:
            self._resets = int(x[0])
            for sv in self.bus.servos.values():
                sv.set("goal_position", sv.get("present_position"))
                sv.set("torque_enable", 0)

    def _goal(self, ids: list[int]) -> None:
        ticks = np.array(
            [
                sv.get("goal_position") if sv.torque else sv.get("present_position")
                for sv in (self.bus.servos[i] for i in self.map.ids)
            ],
            float,
        )
        self.goals.publish(self.map.q(ticks))


def _serve_servos(
    cfg_json: str,
    joint_names: tuple[str, ...],
    faults_json: str,
    link: str,
    shm_name: str,
    stop: Any,
    conn: Any,
) -> None:
    """The servo process (real time): the servos on the pty at ``link``, their state and goals in the
    shared memory ``shm_name``, until ``stop`` is set or the emulator is gone; sends READY, then the
    bus counters on the pipe ``conn``."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)  # the emulator stops this process (and the pty with it)
    cfg = BusConfig.model_validate_json(cfg_json)
    n = len(joint_names)
    shm = shared_memory.SharedMemory(name=shm_name)
    try:
        state = DoubleBuffer(shm.buf[: DoubleBuffer.nbytes(1 + 2 * n)], 1 + 2 * n)
        goals = DoubleBuffer(shm.buf[DoubleBuffer.nbytes(1 + 2 * n) :], n)
        servos = BusServos(cfg, joint_names, BusFaults.model_validate_json(faults_json), state, goals)
        pty = PtyBus(servos.bus, link, time.monotonic, lockstep=False)
        parent = os.getppid()
        conn.send("READY")
        try:
            pty.serve(lambda: stop.is_set() or os.getppid() != parent)
        finally:
            pty.close()
        conn.send(dataclasses.asdict(servos.bus.stats))
        del state, goals, servos
    finally:
        shm.close()


class PlantServos:
    """The physics side of the servos of ``cfg`` standing for the joints of ``plant``: it publishes the
    joints' state after every step (:meth:`publish`) and takes the posture the servos hold before the
    next (:meth:`apply_goal`), which goes to ``sink(q, dq)``.

    In lockstep (``process=False``) the servos are in this process (:attr:`pty`, served by the
    emulator's loop, which calls :meth:`apply_goal` after each instruction). In real time
    (``process=True``) they run in a process of their own with the pty, so that a reply never waits for
    the physics loop or for its process's GIL; the two sides share only the two double buffers.
    """

    def __init__(
        self,
        plant: Plant,
        cfg: BusConfig,
        sink: JointSink,
        link: str | Path,
        clock: Callable[[], float],
        faults: BusFaults | None = None,
        process: bool = False,
    ) -> None:
        self.plant = plant
        self.map = JointMap(cfg, plant.joint_names)
        self.sink = sink
        n = len(self.map.ids)
        size = DoubleBuffer.nbytes(1 + 2 * n) + DoubleBuffer.nbytes(n)
        self._shm = shared_memory.SharedMemory(create=True, size=size) if process else None
        buf = self._shm.buf if self._shm is not None else memoryview(bytearray(size))
        self._state = DoubleBuffer(buf[: DoubleBuffer.nbytes(1 + 2 * n)], 1 + 2 * n)
        self._goals = DoubleBuffer(buf[DoubleBuffer.nbytes(1 + 2 * n) :], n)
        self._resets = 0
        self._goal_seen = 0
        self._last_goal: tuple[float, np.ndarray] | None = None
        self._final_stats: dict | None = None
        self.pty: PtyBus | None = None
        self._proc: Any = None
        try:
            self.publish()
            self._start(cfg, link, clock, faults)
        except BaseException:
            self.close()
            raise

    def _start(
        self, cfg: BusConfig, link: str | Path, clock: Callable[[], float], faults: BusFaults | None
    ) -> None:
        if self._shm is not None:
            ctx = mp.get_context("spawn")
            self._stop = ctx.Event()
            self._conn, child = ctx.Pipe(duplex=False)
            f = faults or BusFaults()
            args = (cfg.model_dump_json(), tuple(self.plant.joint_names), f.model_dump_json(), str(link))
            self._proc = ctx.Process(
                target=_serve_servos, args=(*args, self._shm.name, self._stop, child), daemon=True
            )
            self._proc.start()
            child.close()
            if not self._conn.poll(60.0) or self._conn.recv() != "READY":
                raise RuntimeError("the servo process did not start")
        else:
            self.servos = BusServos(cfg, tuple(self.plant.joint_names), faults, self._state, self._goals)
            self.pty = PtyBus(self.servos.bus, link, clock, lockstep=True)

    def publish(self) -> None:
        """After each step: the joints' present state, for the servos."""
        j = self.plant.read().joints
        x = np.concatenate(([self._resets], self.map.ticks(j.q), self.map.velocity_units(j.dq)))
        self._state.publish(x)

    def apply_goal(self) -> None:
        """Before a step: the posture the servos were last told to hold, if new, with its rate from the
        goal stream, into the plant's command."""
        k, q = self._goals.latest()
        if k == self._goal_seen:
            return
        self._goal_seen = k
        t = self.plant.time
        dq = np.zeros_like(q)
        if self._last_goal is not None and t > self._last_goal[0]:
            dq = (q - self._last_goal[1]) / (t - self._last_goal[0])
        self._last_goal = (t, q)
        self.sink(q, dq)

    def reset(self) -> None:
        """After the plant's reset: the servos are where the plant's joints are, goals included, torque
        off (from their next instruction on); a goal not yet taken is dropped."""
        self._resets += 1
        self.publish()
        self._goal_seen = self._goals.latest()[0]
        self._last_goal = None

    def stats(self) -> dict:
        """The bus counters (from the servo process once it has stopped)."""
        if self.pty is not None:
            return dataclasses.asdict(self.servos.bus.stats)
        return self._final_stats or {}

    def close(self) -> None:
        if self.pty is not None:
            self.pty.close()
        if self._proc is not None:
            self._stop.set()
            if self._conn.poll(5.0):
                try:
                    self._final_stats = self._conn.recv()
                except EOFError:
                    pass
            self._proc.join(timeout=5.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join()
            self._proc = None
        if self._shm is not None:
            del self._state, self._goals  # views into the block, which cannot close while they exist
            self._shm.close()
            self._shm.unlink()
            self._shm = None


def serve_bus(ids: list[int], baud: int, link: str | Path, duration_s: float) -> None:
    """Serve bare servos (no plant behind them) on a pseudo-terminal in real time, for the bus bench."""
    bus = PtyBus(ServoBus(ids, baud), link, time.monotonic, lockstep=False)
    for s in bus.bus.servos.values():
        s.set("return_delay_time", 0)
    print(f"READY {bus.path}", flush=True)
    t_end = time.monotonic() + duration_s
    try:
        bus.serve(lambda: time.monotonic() >= t_end)
    finally:
        bus.close()


if __name__ == "__main__":
    import sys

    n, baud, link, dur = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
    serve_bus(list(range(1, n + 1)), baud, link, dur)
