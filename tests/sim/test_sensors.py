"""Simulated sensors: exact pass-through, frame timing and latency, reproducibility, noise statistics,
dropouts and staleness.

Statistical checks use N independent frames and a 5σ band on the estimator's own standard deviation, so a
correct implementation fails with probability < 1e-5 per check, while a wrong covariance (a missing K, a
wrong frame, a factor √2) moves the estimate by far more than the band.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from qproll.mechanics import lie
from qproll.mechanics.errors import InvalidInputError
from qproll.mechanics.flexure import spring_wrench
from qproll.task.schema import EncoderConfig, TactileSensorConfig, VisionSensorConfig
from sim.sensors import Encoders, SensorSuite, TactileSensor, VisionSensor

DT = 1e-3
SIGMA_BAND = 5.0


def _stiffness() -> np.ndarray:
    """A full SPD stiffness with coupling, on the scale of the default flexure [N·m/rad, N/m]."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(6, 6)) * 0.3
    D = np.diag(np.sqrt([0.5, 0.6, 0.4, 600.0, 500.0, 700.0]))
    return D @ (np.eye(6) + A @ A.T) @ D


K = _stiffness()
T_AF0 = lie.make_pose(lie.exp_so3(np.array([0.3, -0.2, 0.5])), np.array([0.01, -0.02, 0.04]))
DEFLECTION = np.array([0.05, -0.03, 0.02, 1e-3, -5e-4, 2e-3])  # (ω, v) [rad, m]
T_AF = T_AF0 @ lie.exp_se3(DEFLECTION)
NU = np.array([0.3, -0.4, math.sqrt(1 - 0.25)])


def _flexure_wrench_a(T_af: np.ndarray) -> np.ndarray:
    """Reference spring law in {a}: F^a = −Ad_{T_f0a}ᵀ K log(T_af0⁻¹ T_af), built from qproll.mechanics.lie only."""
    T_f0a = lie.inv_pose(T_AF0)
    return -lie.Ad(T_f0a).T @ K @ lie.log_se3(T_f0a @ T_af)


def _tactile(seed: int = 0, stale_after_s: float | None = None, **cfg) -> TactileSensor:
    return TactileSensor(
        TactileSensorConfig(**cfg), 1, K, T_AF0, 0.0127, np.random.default_rng(seed), stale_after_s
    )


def _frames(sensor: TactileSensor, n: int, T_af=T_AF, nu=NU, in_contact=True):
    """Capture n frames (one per frame period) and return the delivered readings."""
    period = 1.0 / sensor.cfg.rate_hz
    out = []
    for k in range(n):
        t = k * period
        sensor.sample(t, T_af, nu, in_contact)
        out.append(sensor.latest(t + sensor.cfg.latency_s))
    return out


# ---------------------------------------------------------------------------------------------- exactness


def test_noise_off_passes_the_true_state_and_the_flexure_law_through():
    s = _tactile(noise=False, dropout_probability=0.5)
    F_ref = _flexure_wrench_a(T_AF)
    for r in _frames(s, 20):
        assert r.valid and r.in_contact and not r.stale
        assert r.finger == 1
        np.testing.assert_array_equal(r.T_af, T_AF)
        np.testing.assert_array_equal(r.nu_f, NU)
        np.testing.assert_allclose(r.F_con_a, F_ref, rtol=0, atol=1e-12 * np.abs(F_ref).max())
        F_law = spring_wrench(T_AF0, T_AF, K)
        np.testing.assert_allclose(r.F_con_a, F_law, rtol=0, atol=1e-12 * np.abs(F_ref).max())


def test_wrench_is_the_controllers_spring_law_of_the_reported_pose():
    """With noise on, F^a = qproll.mechanics.flexure.spring_wrench(T_af0, T̂_af, K) with T_wa = I, to 1e-12: the
    reported pose and wrench are one measurement."""
    for r in _frames(_tactile(1, deflection_noise_rad=1e-2, deflection_noise_m=1e-3), 50):
        F = spring_wrench(T_AF0, r.T_af, K)
        np.testing.assert_allclose(r.F_con_a, F, rtol=0, atol=1e-12 * np.abs(F).max())
        np.testing.assert_allclose(r.T_af[:3, :3].T @ r.T_af[:3, :3], np.eye(3), atol=1e-12)


def test_wrench_sign_pushes_the_tip_back_to_rest():
    """A pure translational deflection along +x of {f0} (no rotation, T_af0 = I) gives f = −K_tt Δx."""
    K_diag = np.diag([0.5, 0.5, 0.5, 600.0, 600.0, 600.0])
    s = TactileSensor(
        TactileSensorConfig(noise=False), 0, K_diag, np.eye(4), 0.0127, np.random.default_rng(0)
    )
    s.sample(0.0, lie.make_pose(np.eye(3), np.array([1e-3, 0.0, 0.0])), NU, True)
    r = s.latest(1.0)
    np.testing.assert_allclose(r.F_con_a, [0, 0, 0, -0.6, 0, 0], atol=1e-12)


def test_bad_stiffness_or_rest_pose_is_rejected():
    with pytest.raises(InvalidInputError, match="K_spr of finger 2"):
        TactileSensor(TactileSensorConfig(), 2, -K, T_AF0, 0.0127, np.random.default_rng(0))
    with pytest.raises(InvalidInputError, match="T_af0"):
        TactileSensor(TactileSensorConfig(), 2, K, 2.0 * T_AF0, 0.0127, np.random.default_rng(0))


def test_readings_are_read_only_snapshots():
    """Reading arrays cannot be written (readings are shared between calls), are not the caller's arrays,
    and keep their values after the ring buffer has reused their slot many times over."""
    s = _tactile(noise=False, dropout_probability=0.5)
    T_in, nu_in = T_AF.copy(), NU.copy()
    s.sample(0.0, T_in, nu_in, True)
    r = s.latest(1.0)
    for a in (r.T_af, r.nu_f, r.F_con_a):
        assert not a.flags.writeable
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 0.0
    T_in[:] = 0.0  # the caller reuses its buffers
    nu_in[:] = 0.0
    np.testing.assert_array_equal(r.T_af, T_AF)
    np.testing.assert_array_equal(r.nu_f, NU)
    F0 = r.F_con_a.copy()
    period = 1.0 / s.cfg.rate_hz
    for k in range(1, 20):  # many times the ring's capacity, with other states
        s.sample(k * period, T_AF0, -NU, False)
        s.latest(k * period + 1.0)
    np.testing.assert_array_equal(r.T_af, T_AF)
    np.testing.assert_array_equal(r.nu_f, NU)
    np.testing.assert_array_equal(r.F_con_a, F0)
    assert (r.seq, r.in_contact) == (0, True)
    never = _tactile().latest(0.0)
    dropout = _frames(_tactile(2, dropout_probability=1.0), 1)[0]
    v = _vision()
    v.sample(0.0, T_WO)
    for a in (never.T_af, never.F_con_a, dropout.T_af, dropout.nu_f, v.latest(1.0).T_wo, v.latest(0.0).T_wo):
        assert not a.flags.writeable


# -------------------------------------------------------------------------------------- timing, latency


@pytest.mark.parametrize("dt", [1e-3, 2.5e-4, 0.04])
def test_frames_follow_the_rate_grid(dt):
    """A frame is captured at the first physics step at or after each grid time k/rate (one per step at
    most); its capture time is that step's time."""
    s = _tactile(noise=False, latency_s=0.0)
    n_steps = round(1.0 / dt)
    captures = []
    for j in range(n_steps + 1):
        t = j * dt
        s.sample(t, T_AF, NU, True)
        r = s.latest(t)
        if not captures or r.seq != len(captures) - 1:
            assert r.seq == len(captures)
            captures.append(r.t_capture)
    grid = np.arange(61) / 60.0
    expected = sorted({math.ceil(g / dt - 1e-6) * dt for g in grid})
    np.testing.assert_allclose(captures, expected, atol=1e-12)
    if dt < 1.0 / 60.0:
        assert len(captures) == 61


def test_latency_delivers_only_after_capture_plus_latency():
    """At every step the reading is the newest frame with t_capture + latency ≤ t, and it carries the state
    of its capture time (the pose encodes the capture time)."""
    s = _tactile(noise=False, latency_s=0.025)
    captured = []  # (t_capture, seq)
    for j in range(1001):
        t = j * DT
        T = lie.make_pose(np.eye(3), np.array([t * 1e-3, 0.0, 0.0]))
        before = s.next_due_s
        s.sample(t, T, NU, True)
        if t >= before:
            captured.append(t)
        r = s.latest(t)
        deliverable = [c for c in captured if c + 0.025 <= t + 1e-9]
        if not deliverable:
            assert r.seq == -1 and not r.valid and r.stale and r.t_capture == -math.inf
            continue
        assert r.t_capture == deliverable[-1]
        assert r.seq == len(deliverable) - 1
        assert r.T_af[0, 3] == pytest.approx(r.t_capture * 1e-3, abs=1e-15)
        assert 0.025 - 1e-9 <= t - r.t_capture <= 0.025 + 1.0 / 60.0 + DT
        assert not r.stale


def test_stale_flag_after_the_limit():
    s = _tactile(noise=False, stale_after_s=0.05)
    for j in range(101):  # frames up to t = 0.1 s, the last one captured at 0.1
        s.sample(j * DT, T_AF, NU, True)
    t_last = s.latest(0.2).t_capture
    assert t_last == pytest.approx(0.1)
    assert not s.latest(t_last + 0.05 - 1e-6).stale
    assert s.latest(t_last + 0.05 + 1e-6).stale


def test_default_stale_limit_is_latency_plus_three_periods():
    s = _tactile(noise=False, latency_s=0.01, rate_hz=60.0)
    assert s.stale_after_s == pytest.approx(0.01 + 3.0 / 60.0)


# --------------------------------------------------------------------------------------- reproducibility


def test_seeds_reproduce_and_differ():
    cfg = {"dropout_probability": 0.1, "bias_drift_per_sqrt_s": 1e-4}
    a, b, c = (_frames(_tactile(seed, **cfg), 200) for seed in (3, 3, 4))
    for ra, rb in zip(a, b, strict=True):
        assert ra.valid == rb.valid
        np.testing.assert_array_equal(ra.F_con_a, rb.F_con_a)
        np.testing.assert_array_equal(ra.nu_f, rb.nu_f)
    diff = [
        np.abs(ra.F_con_a - rc.F_con_a).max() for ra, rc in zip(a, c, strict=True) if ra.valid and rc.valid
    ]
    assert min(diff) > 0.0


def test_a_deflection_given_by_the_caller_forms_the_same_readings():
    """sample(..., X_true) (the plant passes its flexure law's deflection) skips the logarithm of the
    frame; the readings equal those formed from the pose alone, with noise on and off."""
    for cfg in ({"noise": False}, {"bias_drift_per_sqrt_s": 1e-4}):
        a, b = _tactile(5, **cfg), _tactile(5, **cfg)
        period = 1.0 / a.cfg.rate_hz
        for k in range(30):
            t = k * period
            X = DEFLECTION * (1.0 + 0.1 * k)
            T = T_AF0 @ lie.exp_se3(X)
            a.sample(t, T, NU, True)
            b.sample(t, T, NU, True, X_true=lie.log_se3(lie.inv_pose(T_AF0) @ T))
            ra, rb = a.latest(t + a.cfg.latency_s), b.latest(t + b.cfg.latency_s)
            for x, y in ((ra.T_af, rb.T_af), (ra.F_con_a, rb.F_con_a), (ra.nu_f, rb.nu_f)):
                np.testing.assert_array_equal(x, y)
        # the sensor uses the given X, not a logarithm of its own: a different X changes the wrench
        c = _tactile(5, **cfg)
        c.sample(0.0, T_AF, NU, True, X_true=2.0 * DEFLECTION)
        r = c.latest(c.cfg.latency_s)
        assert np.abs(r.F_con_a - _frames(_tactile(5, **cfg), 1)[0].F_con_a).max() > 1e-3


# -------------------------------------------------------------------------------------- noise statistics


def _sample_cov_band(C: np.ndarray, n: int) -> np.ndarray:
    """Std of the sample-covariance entries of a Gaussian: sqrt((C_ii C_jj + C_ij²) / n)."""
    d = np.diag(C)
    return np.sqrt((np.outer(d, d) + C**2) / n)


def test_wrench_noise_covariance_is_K_sigma_K_in_the_anchor_frame():
    """cov(F^a) = Ad_{T_f0a}ᵀ K Σ_X Kᵀ Ad_{T_f0a} and mean(F^a) = the true flexure wrench, within 5σ of the
    estimators (N = 12000 frames), with drift off."""
    n = 12000
    cfg = {"deflection_noise_rad": 2e-4, "deflection_noise_m": 5e-6, "bias_drift_per_sqrt_s": 0.0}
    F = np.array([r.F_con_a for r in _frames(_tactile(11, **cfg), n)])
    Sigma_X = np.diag([2e-4**2] * 3 + [5e-6**2] * 3)
    A = lie.Ad(lie.inv_pose(T_AF0))
    C = A.T @ K @ Sigma_X @ K.T @ A
    C_hat = np.cov(F.T)
    assert np.all(np.abs(C_hat - C) <= SIGMA_BAND * _sample_cov_band(C, n))
    mean_band = SIGMA_BAND * np.sqrt(np.diag(C) / n)
    assert np.all(np.abs(F.mean(axis=0) - _flexure_wrench_a(T_AF)) <= mean_band)
    # The same test would fail for an uncorrelated (diagonal) wrench noise: K's coupling matters here.
    C_diag = np.diag(np.diag(C))
    assert np.any(np.abs(C_hat - C_diag) > SIGMA_BAND * _sample_cov_band(C_diag, n))


def test_contact_location_noise_is_an_angle_on_the_dome():
    """ν̂ stays a unit vector; the angle α between ν̂ and ν has E[α²] = 2σ² (two tangent components)."""
    n, sigma = 6000, 0.01
    nus = np.array([r.nu_f for r in _frames(_tactile(5, location_noise_rad=sigma), n)])
    np.testing.assert_allclose(np.linalg.norm(nus, axis=1), 1.0, atol=1e-12)
    alpha2 = np.arccos(np.clip(nus @ NU, -1.0, 1.0)) ** 2
    # α²/σ² is χ²₂: mean 2, variance 4.
    assert abs(alpha2.mean() - 2 * sigma**2) <= SIGMA_BAND * 2 * sigma**2 / math.sqrt(n)


def test_no_location_noise_without_contact():
    r = _frames(_tactile(5, location_noise_rad=0.05), 3, in_contact=False)[-1]
    np.testing.assert_array_equal(r.nu_f, NU)
    assert not r.in_contact


def test_bias_is_a_random_walk():
    """After T seconds each bias component has variance σ_b² T (pooled over 6 components × 100 sensors;
    5σ band of a variance estimate: 5·sqrt(2/N))."""
    sigma_b, T, n_sensors = 1e-3, 1.0, 100
    cfg = {"bias_drift_per_sqrt_s": sigma_b, "deflection_noise_rad": 0.0, "deflection_noise_m": 0.0}
    b = []
    for seed in range(n_sensors):
        s = _tactile(seed, **cfg)
        _frames(s, round(T * 60) + 1)
        b.append(s.bias)
    b = np.array(b).ravel()
    ratio = np.mean(b**2) / (sigma_b**2 * T)
    assert abs(ratio - 1.0) <= SIGMA_BAND * math.sqrt(2.0 / b.size)


def test_dropout_rate():
    n, p = 6000, 0.2
    rs = _frames(_tactile(9, dropout_probability=p), n)
    dropped = [r for r in rs if not r.valid]
    assert abs(len(dropped) - n * p) <= SIGMA_BAND * math.sqrt(n * p * (1 - p))
    assert all(np.all(np.isnan(r.F_con_a)) and np.all(np.isnan(r.T_af)) for r in dropped)
    assert all(not r.stale for r in dropped)  # a dropout is delivered on time, just unusable


# -------------------------------------------------------------------------------------------- vision


def _vision(seed=0, **cfg) -> VisionSensor:
    return VisionSensor(VisionSensorConfig(**cfg), np.random.default_rng(seed))


T_WO = lie.make_pose(lie.exp_so3(np.array([0.1, 0.7, -0.3])), np.array([0.05, 0.0, 0.12]))


def test_vision_noise_off_and_latency():
    v = _vision(noise=False)
    assert v.latest(0.0).seq == -1
    for j in range(301):
        t = j * DT
        v.sample(t, T_WO)
        r = v.latest(t)
        if r.seq >= 0:
            np.testing.assert_array_equal(r.T_wo, T_WO)
            assert 0.03 - 1e-9 <= t - r.t_capture <= 0.03 + 1 / 30 + DT
            assert r.valid and not r.stale
    assert v.latest(0.3).seq == 8  # frames at 0, 1/30, …, 9/30 = 0.3 captured; the last not yet delivered


def test_vision_noise_statistics():
    """Position error covariance σ_p² I; world rotation error log(R̂ Rᵀ) covariance σ_R² I (5σ bands)."""
    n, sp, sr = 8000, 3e-4, 3e-3
    v = _vision(2, position_noise_m=sp, rotation_noise_rad=sr)
    dp, dr = [], []
    for k in range(n):
        t = k / 30.0
        v.sample(t, T_WO)
        r = v.latest(t + 0.03)
        dp.append(r.T_wo[:3, 3] - T_WO[:3, 3])
        dr.append(lie.log_so3(r.T_wo[:3, :3] @ T_WO[:3, :3].T))
        lie_R = r.T_wo[:3, :3]
        assert np.abs(lie_R.T @ lie_R - np.eye(3)).max() < 1e-12
    for d, s in ((np.array(dp), sp), (np.array(dr), sr)):
        C = s**2 * np.eye(3)
        assert np.all(np.abs(np.cov(d.T) - C) <= SIGMA_BAND * _sample_cov_band(C, n))


# ------------------------------------------------------------------------------------------ encoders


def test_encoders_sequence_and_noise():
    q, dq = np.array([0.1, -0.2, 0.3]), np.array([1.0, 2.0, 3.0])
    e = Encoders(EncoderConfig(), np.random.default_rng(0))
    r0, r1 = e.read(0.0, q, dq), e.read(0.002, q, dq)
    assert (r0.seq, r1.seq) == (0, 1) and r1.t_capture == 0.002
    np.testing.assert_array_equal(r0.q, q)
    np.testing.assert_array_equal(r0.dq, dq)
    n, s = 4000, 1e-3
    noisy = Encoders(EncoderConfig(noise_rad=s), np.random.default_rng(1))
    err = np.array([noisy.read(0.0, q, dq).q - q for _ in range(n)]).ravel()
    assert abs(err.var() / s**2 - 1.0) <= SIGMA_BAND * math.sqrt(2.0 / err.size)


# ------------------------------------------------------------------------------------------ the suite


def _run_suite(task, seed_override=None):
    rng = None if seed_override is None else np.random.default_rng(seed_override)
    suite = SensorSuite.from_task(task, rng)
    T_af0_1 = task.hand.fingers[1].T_af0.matrix()
    obs = []
    for j in range(200):
        t = j * DT
        suite.sample(t, [T_AF, T_af0_1], [NU, NU], [True, False], T_WO)
        if j % 2 == 0:
            obs.append(suite.observe(t, np.zeros(2), np.zeros(2)))
    return obs


def test_suite_assembles_observations_and_reproduces_from_the_task_seed(sensor_task):
    a = _run_suite(sensor_task)
    b = _run_suite(sensor_task)
    last = a[-1]
    assert [r.finger for r in last.tactile] == [0, 1]
    assert last.t == pytest.approx(0.198)
    assert last.tactile[0].in_contact and not last.tactile[1].in_contact
    assert last.object.valid and last.tactile[0].valid
    assert last.joints.seq == len(a) - 1
    # Finger 1 sits at rest: its wrench is noise only, three orders below finger 0's.
    assert np.abs(last.tactile[1].F_con_a).max() < 1e-2 * np.abs(last.tactile[0].F_con_a).max()
    for oa, ob in zip(a, b, strict=True):
        np.testing.assert_array_equal(oa.tactile[0].F_con_a, ob.tactile[0].F_con_a)
        np.testing.assert_array_equal(oa.object.T_wo, ob.object.T_wo)
    c = _run_suite(sensor_task, seed_override=43)
    assert not np.array_equal(a[-1].object.T_wo, c[-1].object.T_wo)
