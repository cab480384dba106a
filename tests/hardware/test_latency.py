"""The latency model around the simulated plant (sim.latency) and the controller's joint prediction over
it (qproll.control.latency), against closed forms; the latency the driver measures, recorded in the
hardware file, is what ``plant.latency: measured`` gives a task."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hardware.bench import record_latency
from hardware.dynamixel import control_table as T
from hardware.dynamixel import packets as D
from hardware.dynamixel.servo_map import load_bus_config
from hardware.dynamixel.servos import wire_time_s
from hardware.fakeplant import FakePlant
from qproll.control.latency import JointPredictor
from qproll.control.plant import Command, JointReading, ObjectPoseReading, Observation
from qproll.mechanics.errors import QprollError
from qproll.task.loading import load_task
from sim.latency import LatentPlant

DT = 0.001
ROOT = Path(__file__).resolve().parents[2]


def test_a_command_takes_effect_command_s_later_and_readings_are_state_s_old() -> None:
    p = LatentPlant(FakePlant(), command_s=0.003, state_s=0.002, timestep_s=DT)
    obs = p.reset(0)
    q0 = obs.joints.q.copy()
    target = q0 + 0.1
    p.write(Command(p.time, target, np.zeros_like(target)))
    for k in range(1, 6):
        p.step(DT)
        applied = np.allclose(p.plant._q_des, target)
        assert applied == (k > 3), k  # written at step 0, in force from step 3 on (applied before it)
        j = p.read().joints
        assert j.t_capture == pytest.approx(max(0.0, p.time - 0.002))
    # Without latency the wrapper is the plant.
    p0 = LatentPlant(FakePlant(), 0.0, 0.0, DT)
    p0.reset(0)
    p0.write(Command(p0.time, target, np.zeros_like(target)))
    assert np.allclose(p0.plant._q_des, target)
    assert p0.read().joints.t_capture == p0.time


def _obs(t: float, t_capture: float, q: np.ndarray) -> Observation:
    j = JointReading(t_capture, 0, q.copy(), np.zeros_like(q))
    return Observation(t, j, [], ObjectPoseReading(t, 0, True, np.eye(4)))


def test_the_prediction_adds_the_commands_in_flight() -> None:
    # Commands ramp at a rad/s, one per tick; readings are state_s old, commands act command_s late.
    a, dt, cmd_s, st_s = 0.5, 0.002, 0.004, 0.002
    pred = JointPredictor(cmd_s, st_s)
    for k in range(20):
        t = k * dt
        q_meas = np.array([0.1, -0.2])
        q_sent = np.full(2, a * (t - dt))  # the command sent at the previous tick
        out = pred(_obs(t, t - st_s, q_meas), q_sent)
    # In force at the capture: the command sent at t_c − command_s; the last one sent at t − dt.
    t_c = t - st_s
    want = q_meas + a * ((t - dt) - (t_c - cmd_s))
    np.testing.assert_allclose(out.joints.q, want, atol=1e-12)
    assert out.joints.t_capture == t_c
    # A new run (the clock restarts): nothing is carried over.
    out = pred(_obs(0.0, 0.0, q_meas), q_sent)
    np.testing.assert_array_equal(out.joints.q, q_meas)


def test_no_latency_passes_the_readings_through() -> None:
    pred = JointPredictor()
    o = _obs(1.0, 0.9, np.array([0.3]))
    assert pred(o, np.array([5.0])) is o and pred(o, np.array([6.0])) is o


def _task_naming(servo_map: Path):
    """cylinder_spin with ``plant.latency: measured`` and the hardware file ``servo_map``."""
    task = load_task(ROOT / "problems" / "cylinder_spin.yaml")
    plant = task.plant.model_copy(update={"latency": "measured", "hardware": {"servo_map": str(servo_map)}})
    return task.model_copy(update={"plant": plant})


def test_a_recorded_latency_is_what_measured_gives_the_task(tmp_path: Path) -> None:
    smap = tmp_path / "hand.yaml"
    shipped = (ROOT / "hardware" / "hands" / "qphand.yaml").read_text()
    smap.write_text(shipped)
    with pytest.raises(QprollError, match="records no latency"):
        _task_naming(smap).plant.hand_latency(Path())
    record_latency(smap, {"command_s": 0.004, "state_s": 0.5})
    record_latency(smap, {"command_s": 0.0015, "state_s": 0.0025})  # replaces the block, keeps the rest
    text = smap.read_text()
    assert text.startswith(shipped) and text.count("latency:") == 1
    assert load_bus_config(smap).latency.command_s == 0.0015
    task = _task_naming(smap)
    lat = task.plant.hand_latency(task._base_dir)
    assert (lat.command_s, lat.state_s) == (0.0015, 0.0025)
    pred = JointPredictor.for_task(task)
    assert (pred.command_s, pred.state_s) == (0.0015, 0.0025)
    # A task that gives numbers keeps them.
    assert load_task(ROOT / "problems" / "cylinder_spin.yaml").plant.hand_latency(Path()).command_s == 0.0


@pytest.mark.slow
def test_the_latency_measured_through_the_emulated_bus_in_lockstep(tmp_path: Path) -> None:
    # In lockstep the closed form is exact: a reading is taken as the hand's clock arrives (age 0) and
    # a goal is on the wire after the sync write's bytes at 4 Mbaud.
    from hardware.bench import measure_latency
    from hardware.fakeplant import fake_task
    from hardware.process import EmulatorProcess
    from hardware.testing import fake_servo_map

    link = tmp_path / "ttyDXL"
    smap = fake_servo_map(tmp_path / "servos.yaml")
    args = ["--fake-plant", "--lockstep", "--bus", "dynamixel", "--link", str(link), "--servo-map", str(smap)]
    with EmulatorProcess(args) as emu:
        hw = {"hand_port": emu.port, "lockstep": True, "bus": "dynamixel", "port": str(link)}
        task = fake_task()
        task = task.model_copy(
            update={"plant": task.plant.model_copy(update={"hardware": {**hw, "servo_map": str(smap)}})}
        )
        lat = measure_latency(task, 200)
    goals = D.sync_write(T.BY_NAME["goal_position"].address, 4, {i: bytes(4) for i in range(1, 10)})
    assert lat["state_s"] == 0.0
    assert lat["command_s"] == pytest.approx(wire_time_s(len(goals), 4_000_000), rel=1e-12)
