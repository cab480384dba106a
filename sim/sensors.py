"""Simulated sensors of the plant: Visiflex tactile fingertips, an object-pose tracker, joint encoders.

numpy, except the formation of a noisy tactile frame, which is compiled where a C compiler works
(:mod:`sim.tactile_form`). The plant calls ``sample`` every physics step with the true state; a sensor
keeps a frame only when one is due (fixed rate), adds its noise, and stores it in a preallocated ring
buffer. ``latest(t)`` delivers the newest frame whose capture time plus the sensor's latency has passed:

.. math::  t_\\mathrm{capture} + \\tau_\\mathrm{latency} \\le t.

Every reading carries its **capture** time, never its delivery time, and a ``stale`` flag set when
:math:`t - t_\\mathrm{capture}` exceeds the sensor's limit (``stale_after_s``). Before the first frame is
deliverable a reading with ``seq = -1``, ``valid = False``, ``stale = True`` and ``t_capture = -inf`` is
returned.

Tactile and vision readings are **immutable snapshots**: their arrays are read-only, and ``latest(t)``
returns the very same reading object again while no newer frame has arrived and the ``stale`` flag has not
changed (the controller ticks at 500 Hz, frames come at 60 and 30 Hz, so most calls deliver nothing new).
Do not assign to a reading's fields either; ``copy.deepcopy`` (or ``dataclasses.replace``) gives one to
modify. Joint readings are new objects with their own arrays on every read.

The tactile wrench is computed from the (noisy) measured deflection through the flexure stiffness, with the
same spring law the controller uses (:func:`qproll.mechanics.flexure.spring_wrench`, docs/mechanics.md §3.1), so a
deflection error δX gives the wrench error F^a = −Ad_{T_f0a}ᵀ K δX. Frames, signs and field meanings are
those of :mod:`qproll.control.plant`. docs/sensors.md describes the noise models and their parameters.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from qproll.control.plant import JointReading, ObjectPoseReading, Observation, TactileReading
from qproll.mechanics.errors import require_pose, require_spd
from qproll.mechanics.lie import Ad, exp_se3, exp_so3, inv_pose, log_se3
from qproll.task.schema import EncoderConfig, TactileSensorConfig, TaskConfig, VisionSensorConfig

__all__ = ["Encoders", "SensorSuite", "TactileSensor", "VisionSensor"]

# Physics steps land on the frame grid only up to rounding of t = k·dt; a frame is due within this margin.
_TIME_EPS_S = 1e-9
_DEFAULT_STALE_PERIODS = 3.0
_NO_FRAME = -1
_F8 = np.dtype(np.float64)  # inputs of this dtype are copied without conversion (Encoders)
_NOISE_BLOCK = 64  # encoder reads per noise draw


class _FrameClock:
    """Frame times on the fixed grid t_k = phase + k / rate [s], k = 0, 1, …

    A frame is captured at the first physics step with t ≥ t_k; the grid index (not the step time) sets the
    next due time, so the mean frame rate equals ``rate_hz`` exactly whatever the physics step.
    """

    def __init__(self, rate_hz: float, phase_s: float = 0.0):
        self.period_s = 1.0 / rate_hz
        self.phase_s = phase_s
        self.k = 0  # grid index of the next frame
        self.next_due_s = phase_s

    def advance(self, t: float) -> None:
        """Move the next due time past ``t`` (skips grid points when the physics step is coarser)."""
        self.k = max(self.k + 1, math.floor((t - self.phase_s) / self.period_s + _TIME_EPS_S) + 1)
        self.next_due_s = self.phase_s + self.k * self.period_s - _TIME_EPS_S


class _DelayRing:
    """Capture times of the last ``capacity`` frames, oldest overwritten first; frame ``seq`` sits in slot
    ``seq % capacity``.

    ``capacity`` must cover the frames in flight (captured less than one latency ago) plus the one being
    delivered: ceil(latency · rate) + 2 slots, one more as margin.

    ``deliverable`` is asked every control tick but its answer changes only when a frame arrives, so it
    remembers its last answer together with the range of t + ε over which that answer holds: from the
    answer's own arrival time t_capture + latency up to the earliest arrival of any newer frame. Inside that
    range a call costs two comparisons; outside it (a new frame has arrived, or t went backwards) the ring is
    scanned newest first as before. The range is made of the same sums and compared the same way as the
    scan, so both give the same slot for every t.
    """

    def __init__(self, rate_hz: float, latency_s: float):
        self.capacity = math.ceil(latency_s * rate_hz) + 3
        self.latency_s = latency_s
        # Python lists: reading a list item costs a fraction of a numpy scalar access.
        self.t_capture = [-math.inf] * self.capacity
        self.seq = [_NO_FRAME] * self.capacity
        self._arrival = [math.inf] * self.capacity  # t_capture + latency
        self._head = -1
        self._count = 0
        # The last answer and its range [lo, hi) of t + ε; with no frame yet, every t gives no frame.
        self._slot = _NO_FRAME
        self._lo = -math.inf
        self._hi = math.inf

    def push(self, t: float) -> int:
        """Claim the slot of a new frame captured at ``t`` [s]; returns the slot index."""
        seq = self.seq[self._head] + 1 if self._count else 0
        head = self._head = (self._head + 1) % self.capacity
        if head == self._slot:  # the remembered frame is overwritten: the next call scans
            self._lo, self._hi = math.inf, -math.inf
        t = float(t)
        self.t_capture[head] = t
        self.seq[head] = seq
        arrival = self._arrival[head] = t + self.latency_s
        # The remembered answer now holds only until the new frame arrives.
        if arrival < self._hi:
            self._hi = arrival
        self._count = min(self._count + 1, self.capacity)
        return head

    def deliverable(self, t: float) -> int:
        """Slot of the newest frame with t_capture + latency ≤ t, or −1 if none has arrived yet."""
        te = t + _TIME_EPS_S
        if self._lo <= te < self._hi:
            return self._slot
        # Newest first: the first frame that has arrived is the answer, and the newer ones scanned before it
        # (all still in flight) bound the range over which it stays the answer.
        hi = math.inf
        i = self._head
        for _ in range(self._count):
            arrival = self._arrival[i]
            if arrival <= te:
                self._slot, self._lo, self._hi = i, arrival, hi
                return i
            hi = min(hi, arrival)
            i = (i - 1) % self.capacity
        self._slot, self._lo, self._hi = _NO_FRAME, -math.inf, hi
        return _NO_FRAME


class _LastReading:
    """The reading a sensor's ``latest()`` returned last, and what it was made of (frame ``seq``, ``stale``
    flag): while both hold it is returned again, so reads between frames share one read-only reading."""

    def __init__(self, ring: _DelayRing, no_frame):
        self._ring = ring
        self.no_frame = no_frame  # the reading before any frame has arrived
        self._reading = no_frame
        self._seq = _NO_FRAME
        self._stale = True

    def latest(self, t: float, stale_after_s: float, build):
        """The reading of the newest frame delivered by ``t`` [s]; ``build(slot, t_capture, seq, stale)``
        makes a new one when the frame or its stale flag changed."""
        ring = self._ring
        i = ring.deliverable(t)
        if i == _NO_FRAME:
            return self.no_frame
        t_cap = ring.t_capture[i]
        seq = ring.seq[i]
        stale = t - t_cap > stale_after_s
        if seq == self._seq and stale == self._stale:
            return self._reading
        r = build(i, t_cap, seq, stale)
        self._reading, self._seq, self._stale = r, seq, stale
        return r


def _stale_limit(stale_after_s: float | None, latency_s: float, rate_hz: float) -> float:
    if stale_after_s is None:
        return latency_s + _DEFAULT_STALE_PERIODS / rate_hz
    if not stale_after_s > 0.0:
        raise ValueError(f"stale_after_s must be positive, got {stale_after_s}")
    return float(stale_after_s)


def _frozen(a: np.ndarray) -> np.ndarray:
    """``a`` made read-only (in place) and returned: reading arrays are shared between readings."""
    a.setflags(write=False)  # a third of the cost of ``a.flags.writeable = False``
    return a


def _nan(*shape: int) -> np.ndarray:
    return _frozen(np.full(shape, np.nan))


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
    law (:mod:`qproll.mechanics.flexure`, T_wa = I) applied to the measured deflection; since that law is linear in X,
    its matrix −Ad_{T_f0a}ᵀ K is formed once instead of re-taking log(exp(X̂)) per frame. A frame is a
    dropout (``valid = False``, measured fields NaN) with probability ``dropout_probability``. With
    ``cfg.noise = False`` the true pose and contact direction pass through unchanged and there are no
    dropouts.

    Capturing a frame only copies the true state and draws the frame's random numbers (so the noise does not
    depend on when or whether frames are read); the measurement is formed when the frame is first delivered.
    Readings are read-only snapshots, shared between calls while nothing changes (see the module docstring).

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
        formation: how a noisy frame's measurement is formed: ``"compiled"`` (:mod:`sim.tactile_form`,
            the same formulas as compiled C, equal to rounding), ``"numpy"``, or ``"auto"`` (compiled where
            a C compiler works). ``formation_mode`` says which is used.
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
        formation: str = "auto",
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
        # F^a = M X: the spring law of qproll.mechanics.flexure with T_wa = I, linear in the deflection X.
        self._M = -Ad(self._T_f0a).T @ self.K_spr
        self._sigma_X = np.array([cfg.deflection_noise_rad] * 3 + [cfg.deflection_noise_m] * 3)
        self._compiled_form = (
            _tactile_form(formation, self.T_af0, self._M, self._sigma_X) if cfg.noise else None
        )
        self.formation_mode = "numpy" if self._compiled_form is None else "compiled"
        self._bias = np.zeros(6)
        self._t_last = math.nan
        n = self._ring.capacity
        # Captured: the true state (the pose only where the measurement needs it) and whether X is known.
        self._T_true = np.zeros((n, 4, 4))
        self._nu_true = np.zeros((n, 3))
        self._X_true = np.zeros((n, 6))
        self._X_known = [False] * n
        # The frame's noise: its 14 normals (deflection noise n, bias step, location angles), drawn in place,
        # and the bias b after the frame's step; the offset b + σ∘n is formed with the measurement.
        self._w = np.zeros((n, 14))
        self._bias_at = np.zeros((n, 6))
        self._sigma_nu = np.zeros((n, 1))  # the frame's location noise σ_ν [rad], set at formation
        # the compiled formation of each slot, bound to the slot's rows (no copies in)
        self._slot_form = (
            [
                self._compiled_form.bound(
                    self._X_true[k], self._bias_at[k], self._w[k], self._nu_true[k], self._sigma_nu[k]
                )
                for k in range(n)
            ]
            if self._compiled_form is not None
            else None
        )
        self._valid = [True] * n
        self._in_contact = [False] * n
        # Formed on first delivery: (T_af, nu_f, F_con_a), read-only; None until then.
        self._meas: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = [None] * n
        # A dropout's measurement, and the reading before any frame has arrived (shared: read-only).
        self._nan_meas = (_nan(4, 4), _nan(3), _nan(6))
        no_frame = TactileReading(self.finger, -math.inf, _NO_FRAME, False, False, *self._nan_meas, True)
        self._last = _LastReading(self._ring, no_frame)

    @property
    def next_due_s(self) -> float:
        """Time of the next frame [s]: ``sample`` before it is a no-op."""
        return self._clock.next_due_s

    @property
    def bias(self) -> np.ndarray:
        """Current deflection bias b (ω, v) [rad, m] (a copy; for tests and logs)."""
        return self._bias.copy()

    def sample(
        self,
        t: float,
        T_af_true: np.ndarray,
        nu_f_true: np.ndarray,
        in_contact: bool,
        X_true: np.ndarray | None = None,
    ) -> None:
        """Offer the true state at time ``t`` [s]; a frame is captured only when one is due.

        ``T_af_true`` is the fingertip pose in the anchor frame [m], ``nu_f_true`` the unit contact direction
        from the dome centre in {f}, ``in_contact`` whether the dome touches the object. ``X_true``, if
        given, is the deflection log(T_af0⁻¹ T_af_true)^∨ (ω, v) [rad, m] already known to the caller (the
        plant's flexure law computes it), so the frame need not take the logarithm again.
        """
        if t < self._clock.next_due_s:
            return
        self.capture(t, T_af_true, nu_f_true, in_contact, X_true)

    @property
    def clock(self) -> _FrameClock:
        """The sensor's frame clock (the plant's engine plugin runs a copy of it in C)."""
        return self._clock

    @property
    def needs_pose(self) -> bool:
        """Whether a frame of known deflection X uses ``T_af_true`` (without noise the true pose passes
        through; with noise the measurement is formed from X alone)."""
        return not self.cfg.noise

    def capture(
        self,
        t: float,
        T_af_true: np.ndarray | None,
        nu_f_true: np.ndarray,
        in_contact: bool,
        X_true: np.ndarray | None = None,
    ) -> None:
        """Capture a frame at ``t`` [s], which the caller's clock found due (:meth:`sample` without the
        check: the plant's engine plugin runs the same clock); arguments as in :meth:`sample`.
        ``T_af_true`` may be None when ``X_true`` is given and :attr:`needs_pose` is false."""
        self._clock.advance(t)
        i = self._ring.push(t)
        known = self._X_known[i] = X_true is not None
        if known:
            self._X_true[i] = X_true
        if not known or not self.cfg.noise:  # a noisy frame of known X is formed from X alone
            self._T_true[i] = T_af_true
        self._nu_true[i] = nu_f_true
        self._in_contact[i] = bool(in_contact)
        self._meas[i] = None
        self._valid[i] = True
        if self.cfg.noise:
            self._draw_noise(i, t)

    def _draw_noise(self, i: int, t: float) -> None:
        cfg = self.cfg
        w = self._w[i]
        # One fixed-size draw per frame keeps the stream aligned whatever the branch taken below.
        self._rng.standard_normal(out=w)
        u = self._rng.random()
        if self._t_last == self._t_last:  # not the first frame
            self._bias += (cfg.bias_drift_per_sqrt_s * math.sqrt(t - self._t_last)) * w[6:12]
        self._t_last = t
        self._valid[i] = u >= cfg.dropout_probability
        self._bias_at[i] = self._bias

    def _form(self, i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The measurement (T_af, nu_f, F_con_a) of slot ``i``, formed from its captured true state (once
        per frame) as read-only arrays."""
        meas = self._meas[i]
        if meas is not None:
            return meas
        if not self._valid[i]:
            meas = self._nan_meas
        else:
            cfg = self.cfg
            # location noise only where there is a contact to locate
            sigma_nu = cfg.location_noise_rad if self._in_contact[i] else 0.0
            if self._slot_form is not None:  # compiled (noise on): read from the slot's rows
                if not self._X_known[i]:
                    # X = qproll.mechanics.flexure.deflection(T_af0, T_true), with T_af0⁻¹ formed once
                    self._X_true[i] = log_se3(self._T_f0a @ self._T_true[i])
                self._sigma_nu[i, 0] = sigma_nu
                meas = self._slot_form[i]()
            else:
                T_true, nu = self._T_true[i], self._nu_true[i]
                X = self._X_true[i] if self._X_known[i] else log_se3(self._T_f0a @ T_true)
                if not cfg.noise:
                    meas = (T_true.copy(), nu.copy(), self._M @ X)
                else:
                    w = self._w[i]
                    X = X + (self._bias_at[i] + self._sigma_X * w[:6])
                    # two plain floats (the same products as numpy's)
                    d = (sigma_nu * float(w[12]), sigma_nu * float(w[13]))
                    nu_f = _perturb_direction(nu, d) if sigma_nu != 0.0 else nu.copy()
                    meas = (self.T_af0 @ exp_se3(X), nu_f, self._M @ X)
            for a in meas:
                _frozen(a)
        self._meas[i] = meas
        return meas

    def latest(self, t: float) -> TactileReading:
        """The newest frame delivered by time ``t`` [s] (capture + latency ≤ t), as a read-only reading: the
        same object as the previous call's when the frame and its ``stale`` flag are unchanged."""
        return self._last.latest(t, self.stale_after_s, self._reading)

    def _reading(self, i: int, t_cap: float, seq: int, stale: bool) -> TactileReading:
        # Field order of qproll.control.plant.TactileReading (positional: half the cost of keywords).
        return TactileReading(
            self.finger, t_cap, seq, self._in_contact[i], self._valid[i], *self._form(i), stale
        )


def _tactile_form(formation: str, T_af0: np.ndarray, M: np.ndarray, sigma_X: np.ndarray):
    """The compiled formation of a sensor (:class:`sim.tactile_form.TactileForm`), or None for numpy."""
    if formation not in ("auto", "compiled", "numpy"):
        raise ValueError(f"tactile formation must be 'auto', 'compiled' or 'numpy', got {formation!r}")
    if formation == "numpy":
        return None
    from sim.tactile_form import TactileForm, compiled_available

    if formation == "auto" and not compiled_available():
        return None
    return TactileForm(T_af0, M, sigma_X)


def _perturb_direction(nu: np.ndarray, d: Sequence[float]) -> np.ndarray:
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
    (the simulated tracker never loses the object). Readings are read-only snapshots, shared between calls
    while nothing changes (see the module docstring).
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
        self._w = np.empty(6)
        # One read-only pose per slot, made at capture: it is the frame and the reading's array at once.
        self._T_wo: list[np.ndarray | None] = [None] * self._ring.capacity
        self._last = _LastReading(
            self._ring, ObjectPoseReading(-math.inf, _NO_FRAME, False, _nan(4, 4), True)
        )

    @property
    def next_due_s(self) -> float:
        """Time of the next frame [s]."""
        return self._clock.next_due_s

    def sample(self, t: float, T_wo_true: np.ndarray) -> None:
        """Offer the true object pose at ``t`` [s]; a frame is captured only when one is due."""
        if t < self._clock.next_due_s:
            return
        self.capture(t, T_wo_true)

    @property
    def clock(self) -> _FrameClock:
        """The tracker's frame clock (the plant's engine plugin runs a copy of it in C)."""
        return self._clock

    def capture(self, t: float, T_wo_true: np.ndarray) -> None:
        """Capture a frame at ``t`` [s], which the caller's clock found due (:meth:`sample` without the
        check)."""
        self._clock.advance(t)
        i = self._ring.push(t)
        T = np.array(T_wo_true, dtype=float)
        if self.cfg.noise:
            w = self._rng.standard_normal(out=self._w)
            T[:3, :3] = exp_so3(self.cfg.rotation_noise_rad * w[:3]) @ T_wo_true[:3, :3]
            T[:3, 3] += self.cfg.position_noise_m * w[3:]
        self._T_wo[i] = _frozen(T)

    def latest(self, t: float) -> ObjectPoseReading:
        """The newest pose delivered by time ``t`` [s], as a read-only reading: the same object as the
        previous call's when the frame and its ``stale`` flag are unchanged."""
        return self._last.latest(t, self.stale_after_s, self._reading)

    def _reading(self, i: int, t_cap: float, seq: int, stale: bool) -> ObjectPoseReading:
        # Field order of qproll.control.plant.ObjectPoseReading.
        return ObjectPoseReading(t_cap, seq, True, self._T_wo[i], stale)


class Encoders:
    """Joint encoders, read at the control rate without delay: q̂ = q + σ_q w, w ~ N(0, I) [rad]; q̇ exact."""

    def __init__(self, cfg: EncoderConfig, rng: np.random.Generator):
        self.cfg = cfg
        self._rng = rng
        self._seq = -1
        # The noise is drawn _NOISE_BLOCK reads at a time: a (k, n) draw gives the numbers of k draws of n
        # in the same order (tests/sim/test_sensors.py), and one call instead of k saves its overhead.
        self._block = np.empty((0, 0))
        self._row = 0

    def read(self, t: float, q: np.ndarray, dq: np.ndarray, owned: bool = False) -> JointReading:
        """Joint positions [rad or m] and rates [rad/s or m/s] captured at ``t`` [s]; ``seq`` counts reads.

        The reading owns its arrays (writable): q changes every tick, so there is nothing to share. They are
        copies of ``q`` and ``dq``, unless ``owned`` says those are new float64 arrays that the caller hands
        over (the plant's indexed reads of MuJoCo's state).
        """
        self._seq += 1
        q_hat = q if owned else _float_copy(q)
        if self.cfg.noise_rad > 0.0:
            row = self._row
            if row == len(self._block) or self._block.shape[1] != q_hat.size:
                # normal(0, σ) draws the same numbers as σ·standard_normal, bit for bit
                self._block = self._rng.normal(0.0, self.cfg.noise_rad, (_NOISE_BLOCK, q_hat.size))
                row = 0
            q_hat += self._block[row]
            self._row = row + 1
        # Field order of qproll.control.plant.JointReading (positional: half the cost of keywords).
        return JointReading(float(t), self._seq, q_hat, dq if owned else _float_copy(dq))


def _float_copy(x: np.ndarray) -> np.ndarray:
    """``np.array(x, dtype=float)``; for a 1-D float64 array (the plant's case) through ``ndarray.copy``,
    which costs about half as much here."""
    if type(x) is np.ndarray and x.dtype is _F8 and x.ndim == 1:
        return x.copy()
    return np.array(x, dtype=float)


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
        t = self.vision.next_due_s
        for s in self.tactile:
            t = min(t, s.next_due_s)
        return t

    def sample(
        self,
        t: float,
        T_af_true: Sequence[np.ndarray],
        nu_f_true: Sequence[np.ndarray],
        in_contact: Sequence[bool],
        T_wo_true: np.ndarray,
        X_true: Sequence[np.ndarray] | None = None,
    ) -> None:
        """Offer the true state at ``t`` [s] to every sensor (per finger: T_af, ν_f, contact flag, and
        optionally the deflection X, see :meth:`TactileSensor.sample`)."""
        if t < self._next_due_s:
            return
        Xs = [None] * len(self.tactile) if X_true is None else X_true
        for s, T, nu, c, X in zip(self.tactile, T_af_true, nu_f_true, in_contact, Xs, strict=True):
            s.sample(t, T, nu, c, X)
        self.vision.sample(t, T_wo_true)
        self._next_due_s = self._earliest_due()

    def captured(self) -> None:
        """Bring :attr:`next_due_s` up to date after frames captured through the sensors' own ``capture``
        (the plant's engine plugin runs their clocks)."""
        self._next_due_s = self._earliest_due()

    def observe(self, t: float, q: np.ndarray, dq: np.ndarray, owned: bool = False) -> Observation:
        """The observation at ``t`` [s]: encoders read now (``owned`` as in :meth:`Encoders.read`), the
        newest delivered tactile and vision frames.

        A new Observation and tactile list every call; the tactile and vision readings in it are the
        sensors' shared read-only snapshots (see the module docstring).
        """
        # Field order of qproll.control.plant.Observation.
        return Observation(
            float(t),
            self.encoders.read(t, q, dq, owned),
            [s.latest(t) for s in self.tactile],
            self.vision.latest(t),
        )
