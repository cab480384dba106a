"""The sensor captures inside the engine plugin (sim/native/flexure_plugin.c): the plant that steps a whole
control tick in one ``mj_step`` call gives the observations of the reference plant that stops MuJoCo at
every frame time and captures from Python, bit for bit; and the encoders' block noise draws the same
numbers as one draw per read."""

from pathlib import Path

import numpy as np
import pytest

from qproll.control.plant import Command
from qproll.task.loading import load_task
from qproll.task.schema import EncoderConfig
from sim.bench import RollingScript
from sim.flexure_plugin import CAPTURE_RING
from sim.plant import SimPlant
from sim.sensors import Encoders

from ..optional import needs_compiler

PROBLEMS = Path(__file__).resolve().parents[2] / "problems"
TASKS = sorted(p.stem for p in PROBLEMS.glob("*.yaml"))


def _assert_same(x, y, tol: float = 0.0, path: str = "obs") -> None:
    """x and y equal field by field (NaN equal to NaN); arrays to ``tol`` (0: bit for bit)."""
    if hasattr(x, "__dataclass_fields__"):
        assert type(x) is type(y), path
        for f in x.__dataclass_fields__:
            _assert_same(getattr(x, f), getattr(y, f), tol, f"{path}.{f}")
    elif isinstance(x, list):
        assert len(x) == len(y), path
        for i, (u, v) in enumerate(zip(x, y, strict=True)):
            _assert_same(u, v, tol, f"{path}[{i}]")
    elif isinstance(x, np.ndarray):
        if tol == 0.0:
            assert np.array_equal(x, y, equal_nan=True), f"{path}: {x} != {y}"
        else:
            np.testing.assert_allclose(x, y, rtol=0.0, atol=tol, equal_nan=True, err_msg=path)
    elif isinstance(x, float) and x != x:
        assert y != y, path
    else:
        assert x == y, f"{path}: {x} != {y}"


def _lockstep(task, ticks: int, tol: float = 0.0, long_step_s: float = 0.0) -> SimPlant:
    """Both plants under the rolling script, observations compared every tick; with ``long_step_s`` one
    step that long in the middle (many frames within one step call). Returns the plugin-capture plant."""
    fast, ref = SimPlant(task, capture="plugin"), SimPlant(task, capture="python")
    assert (fast.capture_mode, ref.capture_mode) == ("plugin", "python")
    _assert_same(fast.reset(), ref.reset(), tol)
    script = RollingScript(fast, n_grid=11)
    tick = 1.0 / task.loop.rate_hz
    dq = np.zeros(len(fast.joint_names))
    for k in range(ticks):
        q = script(k * tick)
        duration = long_step_s if long_step_s and k == ticks // 2 else tick
        for p in (fast, ref):
            applied = p.write(Command(t=p.time, q_des=q, dq_des=dq))
            p.step(duration)
        _assert_same(fast.read(), ref.read(), tol)
        assert fast.time == ref.time
    np.testing.assert_array_equal(fast.data.qpos, ref.data.qpos)
    np.testing.assert_array_equal(applied.q_des, fast._des[0])
    return fast


@needs_compiler
@pytest.mark.parametrize("name", TASKS)
def test_plugin_captures_give_the_reference_observations_bit_for_bit(name):
    """Every shipped task, noise on: 0.6 s of ticks, frames of all sensors, the same readings."""
    task = load_task(PROBLEMS / f"{name}.yaml")
    fast = _lockstep(task, 300)
    # the plugin's clocks are the sensors' own (captures made = frames the sensors hold)
    sensors = fast.sensors
    clocks = [s.clock for s in sensors.tactile] + [sensors.vision.clock]
    for row, c in zip(fast._cap.clocks, clocks, strict=True):
        assert (row[2], row[3]) == (c.k, c.next_due_s)
    assert fast._cap.header[1] > 0


@needs_compiler
def test_a_step_of_many_frames_is_split_so_no_ring_overflows():
    """A 0.9 s step holds 54 tactile frames per finger, more than a ring's slots: the plant splits it, and
    the readings are still the reference's."""
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    assert 0.9 * task.plant.sim.tactile.rate_hz > CAPTURE_RING
    _lockstep(task, 40, long_step_s=0.9)


@needs_compiler
def test_noise_off_captures_pass_the_true_state_through():
    """Noise off: the true pose T_af0·T_f0f is formed in Python from the plugin's T_f0f (the reference
    forms it for all fingers in one batched product, so the last bits may differ)."""
    task = load_task(PROBLEMS / "sphere_reorient.yaml")
    sim = task.plant.sim
    sim.tactile.noise = sim.vision.noise = False
    sim.encoders.noise_rad = 0.0
    _lockstep(task, 120, tol=1e-15)


@needs_compiler
def test_without_sensors_the_plugin_captures_nothing():
    task = load_task(PROBLEMS / "cylinder_spin.yaml")
    plant = SimPlant(task, sensors=False)
    plant.reset()
    plant.step(0.1)
    assert plant.capture_mode == "plugin" and plant._cap.header.tolist() == [0.0, 0.0]


def test_block_draws_are_the_draws_one_read_at_a_time():
    """A Generator's normal(0, σ, (k, n)) is the k draws of normal(0, σ, n) in order, so the encoders' block
    noise is the per-read noise; and the readings are those of per-read draws from the same stream."""
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    block = a.normal(0.0, 0.01, (5, 9))
    assert np.array_equal(block, np.array([b.normal(0.0, 0.01, 9) for _ in range(5)]))
    q, dq = np.linspace(-1.0, 1.0, 4), np.zeros(4)
    enc = Encoders(EncoderConfig(noise_rad=2e-3), np.random.default_rng(3))
    ref = np.random.default_rng(3)
    for k in range(150):  # across block boundaries
        r = enc.read(0.002 * k, q, dq)
        assert np.array_equal(r.q, q + ref.normal(0.0, 2e-3, q.shape))
