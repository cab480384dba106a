"""Simulated sensors of the plant: Visiflex tactile fingertips, an object-pose tracker, joint encoders.

Pure numpy. The plant calls ``sample`` every physics step with the true state; a sensor keeps a frame only
when one is due (fixed rate), adds its noise, and stores it in a preallocated ring buffer. ``latest(t)``
delivers the newest frame whose capture time plus the sensor's latency has passed:

.. math::  t_\\mathrm{capture} + \\tau_\\mathrm{latency} \\le t.

Every reading carries its **capture** time, never its delivery time, and a ``stale`` flag set when
:math:`t - t_\\mathrm{capture}` exceeds the sensor's limit (``stale_after_s``). Before the first frame is
deliverable a reading with ``seq = -1``, ``valid = False``, ``stale = True`` and ``t_capture = -inf`` is
returned.

The tactile wrench is computed from the (noisy) measured deflection through the flexure stiffness, with the
same spring law the controller uses (:func:`qproll.flexure.spring_wrench`, docs/mechanics.md §3.1), so a
deflection error δX gives the wrench error F^a = −Ad_{T_f0a}ᵀ K δX. Frames, signs and field meanings are
those of :mod:`qproll.plant`. docs/sensors.md describes the noise models and their parameters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qproll.config import EncoderConfig, TactileSensorConfig, TaskConfig, VisionSensorConfig
from qproll.errors import require_pose, require_spd
from qproll.flexure import deflection
from qproll.lie import Ad, exp_se3, exp_so3, inv_pose
from qproll.plant import JointReading, ObjectPoseReading, Observation, TactileReading

__all__ = ["Encoders", "SensorSuite", "TactileSensor", "VisionSensor"]

# Physics steps land on the frame grid only up to rounding of t = k·dt; a frame is due within this margin.
_TIME_EPS_S = 1e-9
_DEFAULT_STALE_PERIODS = 3.0
_NO_FRAME = -1


class _FrameClock:
    """Frame times on the fixed grid t_k = phase + k / rate [s], k = 0, 1, …

    A frame is captured at the first physics step with t ≥ t_k; the grid index (not the step time) sets the
    next due time, so the mean frame rate equals ``rate_hz`` exactly whatever the physics step.
    """

    def __init__(self, rate_hz: float, phase_s: float = 0.0):
        self.period_s = 1.0 / rate_hz
        self.phase_s = phase_s
        self._k = 0
        self.next_due_s = phase_s

    def advance(self, t: float) -> None:
        """Move the next due time past ``t`` (skips grid points when the physics step is coarser)."""
        self._k = max(self._k + 1, math.floor((t - self.phase_s) / self.period_s + _TIME_EPS_S) + 1)
        self.next_due_s = self.phase_s + self._k * self.period_s - _TIME_EPS_S


class _DelayRing:
    """Capture times of the last ``capacity`` frames, oldest overwritten first.

    ``capacity`` must cover the frames in flight (captured less than one latency ago) plus the one being
    delivered: ceil(latency · rate) + 2 slots, one more as margin.
    """

    def __init__(self, rate_hz: float, latency_s: float):
        self.capacity = math.ceil(latency_s * rate_hz) + 3
        self.latency_s = latency_s
        self.t_capture = np.full(self.capacity, -np.inf)
        self.seq = np.full(self.capacity, _NO_FRAME, dtype=np.int64)
        self._head = -1
        self._count = 0

    def push(self, t: float) -> int:
        """Claim the slot of a new frame captured at ``t`` [s]; returns the slot index."""
        self._head = (self._head + 1) % self.capacity
        self.t_capture[self._head] = t
        self.seq[self._head] = self.seq[self._head - 1] + 1 if self._count else 0
        self._count = min(self._count + 1, self.capacity)
        return self._head

    def deliverable(self, t: float) -> int:
        """Slot of the newest frame with t_capture + latency ≤ t, or −1 if none has arrived yet."""
        i = self._head
        for _ in range(self._count):
            if self.t_capture[i] + self.latency_s <= t + _TIME_EPS_S:
                return i
            i = (i - 1) % self.capacity
        return _NO_FRAME


def _stale_limit(stale_after_s: float | None, latency_s: float, rate_hz: float) -> float:
    if stale_after_s is None:
        return latency_s + _DEFAULT_STALE_PERIODS / rate_hz
    if not stale_after_s > 0.0:
        raise ValueError(f"stale_after_s must be positive, got {stale_after_s}")
    return float(stale_after_s)


class TactileSensor:
    """A simulated Visiflex fingertip of finger ``finger``.

    Measurement model per frame (noise on, docs/sensors.md):

    .. math::
        X &= \\log(T_{af0}^{-1} T_{af})^\\vee \\quad\\text{(true deflection, (ω, v) [rad, m])}\\\\
        \\hat X &= X + b + n,\\quad n \\sim \\mathcal N(0, \\Sigma_X),\\quad
            \\Sigma_X = \\mathrm{diag}(σ_r^2 I_3, σ_t^2 I_3)\\\\
        b_{k+1} &= b_k + σ_b \\sqrt{Δt}\\, w_k \\quad\\text{(bias random walk, [rad or m] per √s)}\\\\
        \\hat T_{af} &= T_{af0} \\exp(\\hat X),\\qquad
            \\hat F^a = -\\mathrm{Ad}_{T_{f0a}}^T K \\hat X
            = \\mathrm{spring\\_wrench}(T_{af0}, \\hat T_{af}, K)\\\\
        \\hat ν &= \\exp([δ])\\, ν,\\quad δ = σ_ν (w_1 t_1 + w_2 t_2) \\text{ (tangent to the dome at ν)}

    so the wrench noise covariance is Ad_{T_f0a}ᵀ K Σ_X Kᵀ Ad_{T_f0a}. The wrench is the controller's spring
    law (:mod:`qproll.flexure`, T_wa = I) applied to the measured deflection; since that law is linear in X,
    its matrix −Ad_{T_f0a}ᵀ K is formed once instead of re-taking log(exp(X̂)) per frame. A frame is a
    dropout (``valid = False``, measured fields NaN) with probability ``dropout_probability``. With
    ``cfg.noise = False`` the true pose and contact direction pass through unchanged and there are no
    dropouts.

    Capturing a frame only copies the true state and draws the frame's random numbers (so the noise does not
    depend on when or whether frames are read); the measurement is formed when the frame is first delivered.

    Args:
        cfg: rate [Hz], latency [s] and noise parameters.
        finger: index of the finger (copied into each reading).
        K_spr: 6×6 flexure stiffness in {f0}, MR order [N·m/rad, N/rad; N/rad, N/m].
        T_af0: 4×4 flexure rest pose in the anchor frame [m].
        radius_m: dome radius [m] (kept for users of the contact point r·ν; the model does not use it).
        rng: the sensor's own random stream.
        stale_after_s: age t − t_capture [s] above which a reading is flagged stale; default latency + 3
            frame periods.
        phase_s: time of the first frame on the frame grid [s].
    """

    def __init__(
        self,
        cfg: TactileSensorConfig,
        finger: int,
        K_spr: np.ndarray,
        T_af0: np.ndarray,
        radius_m: float,
        rng: np.random.Generator,
        stale_after_s: float | None = None,
        phase_s: float = 0.0,
    ):
        self.cfg = cfg
        self.finger = int(finger)
        self.K_spr = require_spd(np.array(K_spr, dtype=float), "K_spr", finger)
        self.T_af0 = require_pose(np.array(T_af0, dtype=float), "T_af0", finger)
        self.radius_m = float(radius_m)
        self._rng = rng
        self.stale_after_s = _stale_limit(stale_after_s, cfg.latency_s, cfg.rate_hz)
        self._clock = _FrameClock(cfg.rate_hz, phase_s)
        self._ring = _DelayRing(cfg.rate_hz, cfg.latency_s)
        self._T_f0a = inv_pose(self.T_af0)
        # F^a = M X: the spring law of qproll.flexure with T_wa = I, linear in the deflection X.
        self._M = -Ad(self._T_f0a).T @ self.K_spr
        self._sigma_X = np.array([cfg.deflection_noise_rad] * 3 + [cfg.deflection_noise_m] * 3)
        self._bias = np.zeros(6)
        self._t_last = math.nan
        n = self._ring.capacity
        # Captured: the true state and the frame's noise (deflection offset b + n, location angles).
        self._T_true = np.zeros((n, 4, 4))
        self._nu_true = np.zeros((n, 3))
        self._dX = np.zeros((n, 6))
        self._d_nu = np.zeros((n, 2))
        self._valid = np.zeros(n, dtype=bool)
        self._in_contact = np.zeros(n, dtype=bool)
        self._formed = np.zeros(n, dtype=bool)
        # Formed on first delivery: the measurement.
        self._T_af = np.zeros((n, 4, 4))
        self._nu_f = np.zeros((n, 3))
        self._F_con_a = np.zeros((n, 6))

    @property
    def next_due_s(self) -> float:
        """Time of the next frame [s]: ``sample`` before it is a no-op."""
        return self._clock.next_due_s

    @property
    def bias(self) -> np.ndarray:
        """Current deflection bias b (ω, v) [rad, m] (a copy; for tests and logs)."""
        return self._bias.copy()

    def sample(self, t: float, T_af_true: np.ndarray, nu_f_true: np.ndarray, in_contact: bool) -> None:
        """Offer the true state at time ``t`` [s]; a frame is captured only when one is due.

        ``T_af_true`` is the fingertip pose in the anchor frame [m], ``nu_f_true`` the unit contact direction
        from the dome centre in {f}, ``in_contact`` whether the dome touches the object.
        """
        if t < self._clock.next_due_s:
            return
        self._clock.advance(t)
        i = self._ring.push(t)
        self._T_true[i] = T_af_true
        self._nu_true[i] = nu_f_true
        self._in_contact[i] = in_contact
        self._formed[i] = False
        self._valid[i] = True
        if self.cfg.noise:
            self._draw_noise(i, t)

    def _draw_noise(self, i: int, t: float) -> None:
        cfg = self.cfg
        # One fixed-size draw per frame keeps the stream aligned whatever the branch taken below.
        w = self._rng.standard_normal(14)
        u = self._rng.random()
        if self._t_last == self._t_last:  # not the first frame
            self._bias += (cfg.bias_drift_per_sqrt_s * math.sqrt(t - self._t_last)) * w[6:12]
        self._t_last = t
        self._valid[i] = u >= cfg.dropout_probability
        self._dX[i] = self._bias + self._sigma_X * w[:6]
        self._d_nu[i] = cfg.location_noise_rad * w[12:14]

    def _form(self, i: int) -> None:
        """Turn the captured true state of slot ``i`` into the measurement (once per frame)."""
        self._formed[i] = True
        if not self._valid[i]:
            self._T_af[i] = np.nan
            self._nu_f[i] = np.nan
            self._F_con_a[i] = np.nan
            return
        X = deflection(self.T_af0, self._T_true[i])
        if not self.cfg.noise:
            self._T_af[i] = self._T_true[i]
            self._nu_f[i] = self._nu_true[i]
            self._F_con_a[i] = self._M @ X
            return
        X += self._dX[i]
        self._T_af[i] = self.T_af0 @ exp_se3(X)
        self._F_con_a[i] = self._M @ X
        nu = self._nu_true[i]
        self._nu_f[i] = _perturb_direction(nu, self._d_nu[i]) if self._in_contact[i] else nu

    def latest(self, t: float) -> TactileReading:
        """The newest frame delivered by time ``t`` [s] (capture + latency ≤ t), as a new reading."""
        i = self._ring.deliverable(t)
        if i == _NO_FRAME:
            return TactileReading(
                finger=self.finger,
                t_capture=-math.inf,
                seq=_NO_FRAME,
                in_contact=False,
                valid=False,
                T_af=np.full((4, 4), np.nan),
                nu_f=np.full(3, np.nan),
                F_con_a=np.full(6, np.nan),
                stale=True,
            )
        if not self._formed[i]:
            self._form(i)
        t_cap = float(self._ring.t_capture[i])
        return TactileReading(
            finger=self.finger,
            t_capture=t_cap,
            seq=int(self._ring.seq[i]),
            in_contact=bool(self._in_contact[i]),
            valid=bool(self._valid[i]),
            T_af=self._T_af[i].copy(),
            nu_f=self._nu_f[i].copy(),
            F_con_a=self._F_con_a[i].copy(),
            stale=t - t_cap > self.stale_after_s,
        )


def _perturb_direction(nu: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Rotate the unit vector ν by the angle vector δ = d₁t₁ + d₂t₂ tangent to ν [rad]:
    exp([δ])ν = cos‖δ‖ ν + sin‖δ‖ (δ/‖δ‖) × ν (Rodrigues with δ ⟂ ν)."""
    x, y, z = float(nu[0]), float(nu[1]), float(nu[2])
    # Any orthonormal tangent pair gives the same isotropic distribution. With t₁ = ν × e_k for the axis
    # e_k least aligned with ν the cross product is well conditioned; t₂ = ν × t₁, and then
    # δ × ν = d₁ t₂ − d₂ t₁.
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax <= ay and ax <= az:
        t1 = (0.0, z, -y)
    elif ay <= az:
        t1 = (-z, 0.0, x)
    else:
        t1 = (y, -x, 0.0)
    n1 = math.sqrt(t1[0] ** 2 + t1[1] ** 2 + t1[2] ** 2)
    t1 = (t1[0] / n1, t1[1] / n1, t1[2] / n1)
    t2 = (y * t1[2] - z * t1[1], z * t1[0] - x * t1[2], x * t1[1] - y * t1[0])
    d1, d2 = float(d[0]), float(d[1])
    a = math.hypot(d1, d2)
    if a == 0.0:
        return nu.copy()
    c, k = math.cos(a), math.sin(a) / a
    return np.array([c * v + k * (d1 * q - d2 * p) for v, p, q in zip((x, y, z), t1, t2, strict=True)])


class VisionSensor:
    """A simulated object-pose tracker.

    .. math::  \\hat p = p + n_p,\\ n_p \\sim \\mathcal N(0, σ_p^2 I_3);\\qquad
               \\hat R = \\exp([n_R])\\, R,\\ n_R \\sim \\mathcal N(0, σ_R^2 I_3)

    (the rotation error is a world-frame rotation vector [rad]). ``cfg.noise = False`` passes the true pose
    through. Frames at ``cfg.rate_hz``, delivered ``cfg.latency_s`` after capture; ``valid`` is always true
    (the simulated tracker never loses the object).
    """

    def __init__(
        self,
        cfg: VisionSensorConfig,
        rng: np.random.Generator,
        stale_after_s: float | None = None,
        phase_s: float = 0.0,
    ):
        self.cfg = cfg
        self._rng = rng
        self.stale_after_s = _stale_limit(stale_after_s, cfg.latency_s, cfg.rate_hz)
        self._clock = _FrameClock(cfg.rate_hz, phase_s)
        self._ring = _DelayRing(cfg.rate_hz, cfg.latency_s)
        self._T_wo = np.zeros((self._ring.capacity, 4, 4))

    @property
    def next_due_s(self) -> float:
        """Time of the next frame [s]."""
        return self._clock.next_due_s

    def sample(self, t: float, T_wo_true: np.ndarray) -> None:
        """Offer the true object pose at ``t`` [s]; a frame is captured only when one is due."""
        if t < self._clock.next_due_s:
            return
        self._clock.advance(t)
        i = self._ring.push(t)
        self._T_wo[i] = T_wo_true
        if self.cfg.noise:
            w = self._rng.standard_normal(6)
            self._T_wo[i, :3, :3] = exp_so3(self.cfg.rotation_noise_rad * w[:3]) @ T_wo_true[:3, :3]
            self._T_wo[i, :3, 3] += self.cfg.position_noise_m * w[3:]

    def latest(self, t: float) -> ObjectPoseReading:
        """The newest pose delivered by time ``t`` [s], as a new reading."""
        i = self._ring.deliverable(t)
        if i == _NO_FRAME:
            return ObjectPoseReading(
                t_capture=-math.inf, seq=_NO_FRAME, valid=False, T_wo=np.full((4, 4), np.nan), stale=True
            )
        t_cap = float(self._ring.t_capture[i])
        return ObjectPoseReading(
            t_capture=t_cap,
            seq=int(self._ring.seq[i]),
            valid=True,
            T_wo=self._T_wo[i].copy(),
            stale=t - t_cap > self.stale_after_s,
        )


class Encoders:
    """Joint encoders, read at the control rate without delay: q̂ = q + σ_q w, w ~ N(0, I) [rad]; q̇ exact."""

    def __init__(self, cfg: EncoderConfig, rng: np.random.Generator):
        self.cfg = cfg
        self._rng = rng
        self._seq = -1

    def read(self, t: float, q: np.ndarray, dq: np.ndarray) -> JointReading:
        """Joint positions [rad or m] and rates [rad/s or m/s] captured at ``t`` [s]; ``seq`` counts reads."""
        self._seq += 1
        q_hat = np.array(q, dtype=float)
        if self.cfg.noise_rad > 0.0:
            q_hat += self.cfg.noise_rad * self._rng.standard_normal(q_hat.shape)
        return JointReading(t_capture=float(t), seq=self._seq, q=q_hat, dq=np.array(dq, dtype=float))


class SensorSuite:
    """One tactile sensor per finger, the vision tracker and the encoders, assembling an :class:`Observation`.

    Per physics step call :meth:`sample` (or skip computing the true state while ``t < next_due_s``); per
    control tick call :meth:`observe`.
    """

    def __init__(self, tactile: Sequence[TactileSensor], vision: VisionSensor, encoders: Encoders):
        self.tactile = list(tactile)
        self.vision = vision
        self.encoders = encoders
        self._next_due_s = self._earliest_due()

    @classmethod
    def from_task(
        cls, task: TaskConfig, rng: np.random.Generator | None = None, stale_after_s: float | None = None
    ) -> SensorSuite:
        """Sensors for ``task``'s fingers and ``task.plant.sim`` settings.

        Each sensor gets its own child stream of ``rng`` (default: seeded with ``task.plant.seed``), so the
        noise of one sensor does not depend on how often the others are sampled.
        """
        rng = np.random.default_rng(task.plant.seed) if rng is None else rng
        fingers = task.hand.fingers
        streams = rng.spawn(len(fingers) + 2)
        sim = task.plant.sim
        tactile = [
            TactileSensor(
                sim.tactile,
                i,
                f.flexure.stiffness.K(),
                f.T_af0.matrix(),
                f.fingertip.radius_m,
                streams[i],
                stale_after_s=stale_after_s,
            )
            for i, f in enumerate(fingers)
        ]
        vision = VisionSensor(sim.vision, streams[-2], stale_after_s=stale_after_s)
        return cls(tactile, vision, Encoders(sim.encoders, streams[-1]))

    @property
    def next_due_s(self) -> float:
        """Earliest next frame time over all sensors [s] (sample the sensors through the suite)."""
        return self._next_due_s

    def _earliest_due(self) -> float:
        return min([self.vision.next_due_s, *(s.next_due_s for s in self.tactile)])

    def sample(
        self,
        t: float,
        T_af_true: Sequence[np.ndarray],
        nu_f_true: Sequence[np.ndarray],
        in_contact: Sequence[bool],
        T_wo_true: np.ndarray,
    ) -> None:
        """Offer the true state at ``t`` [s] to every sensor (per finger: T_af, ν_f, contact flag)."""
        if t < self._next_due_s:
            return
        for s, T, nu, c in zip(self.tactile, T_af_true, nu_f_true, in_contact, strict=True):
            s.sample(t, T, nu, c)
        self.vision.sample(t, T_wo_true)
        self._next_due_s = self._earliest_due()

    def observe(self, t: float, q: np.ndarray, dq: np.ndarray) -> Observation:
        """The observation at ``t`` [s]: encoders read now, the newest delivered tactile and vision frames."""
        return Observation(
            t=float(t),
            joints=self.encoders.read(t, q, dq),
            tactile=[s.latest(t) for s in self.tactile],
            object=self.vision.latest(t),
        )
