"""The cheap per-tick paths of sim.sensors, checked against what they replace (no timing here).

``latest`` remembers the slot it delivered and the range of t over which that stays the answer, and returns
the same read-only reading object while neither the frame nor its ``stale`` flag changes. These tests pin
the behaviour that relies on: the same values as an uncached reference (every frame formed at capture,
delivery by a scan over all frames, the original measurement formulas), new frames taken exactly when
t_capture + latency ≤ t (1 ns tolerance), ``stale`` flipping exactly at its limit in both directions, queries
that go back in time, and a ring that overwrites the remembered frame.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qproll.mechanics import lie
from qproll.mechanics.flexure import deflection
from qproll.task.schema import TactileSensorConfig, VisionSensorConfig
from sim.sensors import SensorSuite, TactileSensor, VisionSensor, _perturb_direction

from ..optional import needs_compiler

EPS = 1e-9  # the sensors' tolerance on the frame grid and on delivery


def _stiffness() -> np.ndarray:
    rng = np.random.default_rng(7)
    A = rng.normal(size=(6, 6)) * 0.3
    D = np.diag(np.sqrt([0.5, 0.6, 0.4, 600.0, 500.0, 700.0]))
    return D @ (np.eye(6) + A @ A.T) @ D


K = _stiffness()
T_AF0 = lie.make_pose(lie.exp_so3(np.array([0.3, -0.2, 0.5])), np.array([0.01, -0.02, 0.04]))


class _Frames:
    """Delivery without caching: the newest frame with t_capture + latency ≤ t + ε among the last
    ceil(latency · rate) + 3 captured (the sensors keep that many, docs/sensors.md "Buffers")."""

    def __init__(self, rate_hz: float, latency_s: float, stale_after_s: float):
        self.latency_s, self.stale_after_s = latency_s, stale_after_s
        self.capacity = math.ceil(latency_s * rate_hz) + 3
        self.frames: list[tuple[float, tuple]] = []  # (t_capture, measurement)

    def latest(self, t: float):
        """(seq, t_capture, measurement, stale) or None before the first delivery."""
        for seq in range(len(self.frames) - 1, max(len(self.frames) - self.capacity, 0) - 1, -1):
            t_cap, meas = self.frames[seq]
            if t_cap + self.latency_s <= t + EPS:
                return seq, t_cap, meas, t - t_cap > self.stale_after_s
        return None


class _ReferenceTactile(_Frames):
    """The measurement model of docs/sensors.md, formed eagerly at capture from the sensor's seed."""

    def __init__(self, cfg: TactileSensorConfig, seed: int, stale_after_s: float):
        super().__init__(cfg.rate_hz, cfg.latency_s, stale_after_s)
        self.cfg, self.rng = cfg, np.random.default_rng(seed)
        self.M = -lie.Ad(lie.inv_pose(T_AF0)).T @ K
        self.sigma_X = np.array([cfg.deflection_noise_rad] * 3 + [cfg.deflection_noise_m] * 3)
        self.bias, self.t_last = np.zeros(6), None

    def capture(self, t: float, T_true: np.ndarray, nu: np.ndarray, in_contact: bool) -> None:
        cfg, X = self.cfg, deflection(T_AF0, T_true)
        if not cfg.noise:
            meas = (in_contact, True, T_true.copy(), nu.copy(), self.M @ X)
        else:
            w, u = self.rng.standard_normal(14), self.rng.random()
            if self.t_last is not None:
                self.bias = self.bias + cfg.bias_drift_per_sqrt_s * math.sqrt(t - self.t_last) * w[6:12]
            self.t_last = t
            X = X + (self.bias + self.sigma_X * w[:6])
            nu_f = _perturb_direction(nu, cfg.location_noise_rad * w[12:14]) if in_contact else nu.copy()
            meas = (in_contact, True, T_AF0 @ lie.exp_se3(X), nu_f, self.M @ X)
            if u < cfg.dropout_probability:
                meas = (in_contact, False, np.full((4, 4), np.nan), np.full(3, np.nan), np.full(6, np.nan))
        self.frames.append((t, meas))


class _ReferenceVision(_Frames):
    def __init__(self, cfg: VisionSensorConfig, seed: int, stale_after_s: float):
        super().__init__(cfg.rate_hz, cfg.latency_s, stale_after_s)
        self.cfg, self.rng = cfg, np.random.default_rng(seed)

    def capture(self, t: float, T_true: np.ndarray) -> None:
        T = T_true.copy()
        if self.cfg.noise:
            w = self.rng.standard_normal(6)
            T[:3, :3] = lie.exp_so3(self.cfg.rotation_noise_rad * w[:3]) @ T_true[:3, :3]
            T[:3, 3] += self.cfg.position_noise_m * w[3:]
        self.frames.append((t, (T,)))


def _assert_tactile(r, expected, finger: int, exact: bool = True) -> None:
    if expected is None:
        assert (r.seq, r.valid, r.stale, r.in_contact, r.t_capture) == (-1, False, True, False, -math.inf)
        assert np.all(np.isnan(r.T_af)) and np.all(np.isnan(r.nu_f)) and np.all(np.isnan(r.F_con_a))
        return
    seq, t_cap, (in_contact, valid, T_af, nu_f, F), stale = expected
    assert (r.finger, r.seq, r.t_capture, r.in_contact, r.valid, r.stale) == (
        finger,
        seq,
        t_cap,
        in_contact,
        valid,
        stale,
    )
    for x, y in ((r.T_af, T_af), (r.nu_f, nu_f), (r.F_con_a, F)):
        if exact:  # bit for bit: the same formulas on the same numbers
            np.testing.assert_array_equal(x, y)
        else:  # the same formulas compiled: equal to rounding (NaN where the reference has NaN)
            np.testing.assert_allclose(x, y, rtol=0, atol=2e-15 * max(1.0, np.nanmax(np.abs(y), initial=0)))


def _assert_vision(r, expected) -> None:
    if expected is None:
        assert (r.seq, r.valid, r.stale, r.t_capture) == (-1, False, True, -math.inf)
        assert np.all(np.isnan(r.T_wo))
        return
    seq, t_cap, (T,), stale = expected
    assert (r.seq, r.t_capture, r.valid, r.stale) == (seq, t_cap, True, stale)
    np.testing.assert_array_equal(r.T_wo, T)


def _query_times(rng: np.random.Generator, j: int, t: float) -> list[float]:
    """A control tick every other step, repeated reads, reads back in time, far ahead and before 0."""
    out = [t] if j % 2 == 0 else []
    if j % 7 == 0:
        out += [t, t - rng.uniform(0.0, 0.15), t]
    if j % 31 == 0:
        out += [t + 10.0, -1.0, t]
    return out


@pytest.mark.parametrize(
    ("cfg", "stale_after_s", "dt"),
    [
        ({"dropout_probability": 0.3, "bias_drift_per_sqrt_s": 1e-3}, 0.03, 1e-3),
        ({"noise": False, "latency_s": 0.0}, None, 1e-3),
        ({"rate_hz": 100.0, "latency_s": 0.1}, 0.02, 2.5e-4),
        ({"latency_s": 0.025}, None, 0.04),
    ],
)
@pytest.mark.parametrize("formation", ["numpy", pytest.param("compiled", marks=needs_compiler)])
def test_tactile_readings_equal_the_uncached_reference(cfg, stale_after_s, dt, formation):
    """Both formations against the reference: numpy bit for bit, the compiled one to rounding. Without
    noise there is nothing to form (the true state passes through), whichever formation is asked for."""
    rng = np.random.default_rng(1)
    c = TactileSensorConfig(**cfg)
    s = TactileSensor(
        c, 2, K, T_AF0, 0.0127, np.random.default_rng(5), stale_after_s, phase_s=0.003, formation=formation
    )
    assert s.formation_mode == (formation if c.noise else "numpy")
    exact = s.formation_mode == "numpy"
    ref = _ReferenceTactile(c, 5, s.stale_after_s)
    vc = VisionSensorConfig(**{k: cfg[k] for k in ("noise", "latency_s", "rate_hz") if k in cfg})
    v = VisionSensor(vc, np.random.default_rng(6), stale_after_s, phase_s=0.003)
    ref_v = _ReferenceVision(v.cfg, 6, v.stale_after_s)
    for j in range(round(0.8 / dt)):
        t = j * dt
        if not 0.2 <= t < 0.35:  # the plant stops feeding the sensors for a while: readings go stale
            X = np.concatenate([rng.normal(scale=0.05, size=3), rng.normal(scale=1e-3, size=3)])
            T, nu = T_AF0 @ lie.exp_se3(X), rng.normal(size=3)
            nu /= np.linalg.norm(nu)
            in_contact = bool(rng.random() < 0.7)
            T_wo = lie.make_pose(lie.exp_so3(rng.normal(size=3)), rng.normal(size=3))
            if t >= s.next_due_s:
                ref.capture(t, T, nu, in_contact)
            if t >= v.next_due_s:
                ref_v.capture(t, T_wo)
            s.sample(t, T, nu, in_contact)
            v.sample(t, T_wo)
        for tq in _query_times(rng, j, t):
            _assert_tactile(s.latest(tq), ref.latest(tq), 2, exact)
            _assert_vision(v.latest(tq), ref_v.latest(tq))
    assert len(ref.frames) > 10 and len(ref_v.frames) > 5


def _first_delivery(arrival: float) -> float:
    """The smallest float t with t + ε ≥ arrival: the first read time that delivers the frame."""
    t = arrival - EPS
    while t + EPS < arrival:
        t = float(np.nextafter(t, math.inf))
    while float(np.nextafter(t, -math.inf)) + EPS >= arrival:
        t = float(np.nextafter(t, -math.inf))
    return t


def test_a_new_frame_is_taken_exactly_when_capture_plus_latency_is_reached():
    """Around each arrival t_capture + latency, reads just before (by more than ε) keep the previous frame
    (the same object), reads within ε after give the new one, in increasing and decreasing order."""
    latency = 0.01
    s = TactileSensor(
        TactileSensorConfig(noise=False, latency_s=latency), 0, K, T_AF0, 0.0127, np.random.default_rng(0)
    )
    ref = _Frames(s.cfg.rate_hz, latency, s.stale_after_s)
    offsets = [-5e-9, -1.5e-9, -0.5e-9, 0.0, 1e-12, 3e-9]
    T = T_AF0.copy()
    dt, probed, ties = 1e-3, 0, 0
    for j in range(200):
        t = j * dt
        T[0, 3] = t  # the pose records the capture time
        if t >= s.next_due_s:
            ref.frames.append((t, None))
        s.sample(t, T, np.array([0.0, 0.0, 1.0]), True)
        # probe the arrivals before the next sample (their frames are all still in the ring)
        while probed < len(ref.frames) and ref.frames[probed][0] + latency + 3e-9 < t + dt:
            seq, arrival = probed, ref.frames[probed][0] + latency
            for order in (offsets, offsets[::-1]):
                for d in order:
                    r = s.latest(arrival + d)
                    expected = ref.latest(arrival + d)
                    assert r.seq == (-1 if expected is None else expected[0])
                    if r.seq >= 0:
                        assert r.T_af[0, 3] == r.t_capture
            # ε of 1 ns each way: the new frame from 1 ns before its arrival on
            assert s.latest(arrival - 1.5e-9).seq == seq - 1
            assert s.latest(arrival - 0.5e-9).seq == seq
            # to the last float: the frame comes at the first t with t + ε ≥ arrival (often a tie)
            t1 = _first_delivery(arrival)
            t0 = float(np.nextafter(t1, -math.inf))
            ties += t1 + EPS == arrival
            assert [s.latest(t).seq for t in (t0, t1, t0, t1)] == [seq - 1, seq, seq - 1, seq]
            probed += 1
    assert probed >= 11 and ties >= 5
    # while nothing changes, reads return the very same reading
    r = s.latest(ref.frames[-2][0] + latency)
    assert s.latest(ref.frames[-2][0] + latency + 1e-3) is r
    assert s.latest(ref.frames[-1][0] + latency) is not r


def test_stale_flips_at_its_limit_both_ways():
    """With the frame unchanged, the reading is re-made exactly when ``stale`` changes, also when t goes
    back below the limit."""
    limit = 0.05
    s = TactileSensor(TactileSensorConfig(), 1, K, T_AF0, 0.0127, np.random.default_rng(3), limit)
    v = VisionSensor(VisionSensorConfig(), np.random.default_rng(4), limit)
    for j in range(101):
        s.sample(j * 1e-3, T_AF0, np.array([0.0, 0.0, 1.0]), True)
        v.sample(j * 1e-3, np.eye(4))
    for sensor in (s, v):
        fresh = sensor.latest(0.2 - 0.06)
        t_cap = fresh.t_capture
        assert not fresh.stale and sensor.latest(t_cap + limit - 1e-6) is fresh
        ts = np.linspace(t_cap + limit - 1e-6, t_cap + limit + 1e-6, 41)
        readings = [sensor.latest(t) for t in ts]
        assert [r.stale for r in readings] == [t - t_cap > limit for t in ts]
        flip = next(k for k, r in enumerate(readings) if r.stale)
        assert all(r is fresh for r in readings[:flip])
        assert all(r is readings[flip] for r in readings[flip:])
        assert readings[flip].seq == fresh.seq and readings[flip].t_capture == t_cap
        back = sensor.latest(t_cap + limit - 1e-6)
        assert not back.stale and back.seq == fresh.seq
        # the frame's arrays are shared, not formed again
        if sensor is s:
            assert back.F_con_a is fresh.F_con_a
        else:
            assert np.shares_memory(back.T_wo, fresh.T_wo)


def test_overwriting_the_remembered_frame_is_noticed():
    """Sampling far ahead of the reads makes the ring overwrite the frame last delivered; an old read time
    then finds no stored frame, as a scan would."""
    s = TactileSensor(TactileSensorConfig(noise=False), 0, K, T_AF0, 0.0127, np.random.default_rng(0))
    ref = _Frames(s.cfg.rate_hz, s.cfg.latency_s, math.inf)
    for j in range(2):
        ref.frames.append((j / 60.0, None))
        s.sample(j / 60.0, T_AF0, np.array([0.0, 0.0, 1.0]), True)
    t_read = 1 / 60.0 + 0.011
    assert s.latest(t_read).seq == 1
    for j in range(2, 12):
        s.sample(j / 60.0, T_AF0, np.array([0.0, 0.0, 1.0]), True)
    assert ref.latest(t_read)[0] == 1  # the frame exists, but is no longer stored
    r = s.latest(t_read)
    assert (r.seq, r.valid, r.stale) == (-1, False, True)
    assert s.latest(11 / 60.0 + 0.011).seq == 11


def test_observations_share_unchanged_readings_and_nothing_else(sensor_task):
    """observe() at 500 Hz between frames: each call a new Observation, tactile list and joint arrays; the
    tactile and vision readings are the same objects until a frame arrives, then new ones."""
    task = sensor_task
    suite = SensorSuite.from_task(task)
    T_af = [f.T_af0.matrix() for f in task.hand.fingers]
    nu, contact = [np.array([0.0, 0.0, 1.0])] * 2, [True, True]
    q = np.array([0.1, 0.2])
    prev = None
    changes = 0
    for j in range(400):
        t = j * 1e-3
        suite.sample(t, T_af, nu, contact, np.eye(4))
        if j % 2:
            continue
        obs = suite.observe(t, q, -q)
        assert obs.joints.q is not q and obs.joints.q.flags.writeable
        np.testing.assert_array_equal(obs.joints.dq, -q)
        assert [r.finger for r in obs.tactile] == [0, 1]
        for r in obs.tactile:
            assert not (r.T_af.flags.writeable or r.nu_f.flags.writeable or r.F_con_a.flags.writeable)
        assert not obs.object.T_wo.flags.writeable
        if prev is not None:
            assert obs is not prev and obs.tactile is not prev.tactile
            for a, b in [*zip(obs.tactile, prev.tactile, strict=True), (obs.object, prev.object)]:
                same = (a.seq, a.stale) == (b.seq, b.stale)
                assert (a is b) == same
                changes += not same
        prev = obs
    # 60 Hz tactile frames on 2 fingers, 30 Hz vision, and the first deliveries, over 0.4 s
    assert 55 <= changes <= 60
