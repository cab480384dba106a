"""The measurement of one noisy tactile frame, as compiled C: the formation step of
:class:`sim.sensors.TactileSensor`.

Given the true deflection X and contact direction ν of a captured frame and the frame's noise (the bias b
after the frame's random-walk step, its 14 standard normals w: deflection noise w₁…₆, bias step w₇…₁₂,
location angles w₁₃, w₁₄), it forms (docs/sensors.md)

    X̂ = X + (b + σ_X∘w₁…₆),   T̂_af = T_af0 exp(X̂),   F̂^a = M X̂  (M = −Ad_{T_f0a}ᵀ K),
    ν̂ = exp([δ]) ν,  δ = σ_ν (w₁₃ t₁ + w₁₄ t₂)  (t₁, t₂ the tangent pair of sim.sensors._perturb_direction;
    σ_ν = 0 leaves ν unchanged).

In numpy these are some twenty small operations (~60 µs per frame and finger on a slow machine, 3 fingers
at 60 Hz); compiled they are one evaluation on preallocated arrays. The exponential is
:func:`qproll.control.qp.physics_sx.exp_se3` (series, exact to rounding for rotations below 2 rad); results agree
with the numpy formation to rounding (tests/sim/test_sensors_speed.py).
"""

from __future__ import annotations

import functools

import numpy as np

from qproll._codegen_cache import bind_buffer, load_compiled

__all__ = ["TactileForm", "compiled_available"]

_NAME = "qproll_tactile_form"
_CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")


def _casadi_function():
    """Inputs X (6), b (6), w (14), ν (3), σ_ν (1), T_af0 (16, row-major), M (36, column-major), σ_X (6);
    outputs T̂_af (16, row-major), F̂^a (6), ν̂ (3)."""
    import casadi as ca

    from qproll.control.qp.physics_sx import exp_se3

    X, b, w, nu = ca.SX.sym("X", 6), ca.SX.sym("b", 6), ca.SX.sym("w", 14), ca.SX.sym("nu", 3)
    s_nu, T0, M, s_X = (
        ca.SX.sym("sigma_nu"),
        ca.SX.sym("T_af0", 16),
        ca.SX.sym("M", 36),
        ca.SX.sym("sigma_X", 6),
    )
    Xh = X + (b + s_X * w[:6])
    dn = s_nu * w[12:14]
    R, p = exp_se3(np.array([Xh[k] for k in range(6)], dtype=object))
    T_ff = ca.vertcat(
        *[ca.horzcat(*[R[r, k] for k in range(3)], p[r]) for r in range(3)], ca.DM([[0.0, 0.0, 0.0, 1.0]])
    )
    T = ca.mtimes(ca.reshape(T0, 4, 4).T, T_ff)  # T0 is row-major: its column-major reshape is T_af0ᵀ
    F = ca.mtimes(ca.reshape(M, 6, 6), Xh)
    # ν̂: the tangent t₁ = ν × e_k for the axis e_k least aligned with ν, t₂ = ν × t₁; δ × ν = d₁t₂ − d₂t₁
    x, y, z = nu[0], nu[1], nu[2]
    ax, ay, az = ca.fabs(x), ca.fabs(y), ca.fabs(z)
    t1 = ca.if_else(
        ca.logic_and(ax <= ay, ax <= az),
        ca.vertcat(0.0, z, -y),
        ca.if_else(ay <= az, ca.vertcat(-z, 0.0, x), ca.vertcat(y, -x, 0.0)),
    )
    t1 = t1 / ca.sqrt(ca.dot(t1, t1))
    t2 = ca.cross(nu, t1)
    a = ca.sqrt(dn[0] * dn[0] + dn[1] * dn[1])
    a_safe = ca.if_else(a == 0.0, 1.0, a)
    nu_hat = ca.cos(a) * nu + (ca.sin(a_safe) / a_safe) * (dn[0] * t2 - dn[1] * t1)
    nu_hat = ca.if_else(a == 0.0, nu, nu_hat)
    return ca.Function(_NAME, [X, b, w, nu, s_nu, T0, M, s_X], [ca.reshape(T.T, 16, 1), F, nu_hat])


@functools.cache
def _external():
    """(casadi external, note), or (None, why not) where nothing can be compiled."""
    return load_compiled(_casadi_function(), flags=_CFLAGS)


def compiled_available() -> bool:
    """Whether the compiled formation can be used here (builds it, once per process, if needed)."""
    return _external()[0] is not None


class TactileForm:
    """The compiled formation for one sensor (its T_af0, M and σ_X fixed), evaluated on the caller's
    arrays (:meth:`bound`).

    Raises:
        RuntimeError: no C compiler, or the compilation failed.
    """

    def __init__(self, T_af0: np.ndarray, M: np.ndarray, sigma_X: np.ndarray):
        fun, note = _external()
        if fun is None:
            raise RuntimeError(note)
        self._fun = fun
        self._T0 = np.ascontiguousarray(T_af0, dtype=float).reshape(16)
        self._M = np.ascontiguousarray(np.asarray(M, dtype=float).T).reshape(36)  # column-major
        self._s_X = np.array(sigma_X, dtype=float).reshape(6)
        self._T, self._F, self._nu_hat = np.zeros((4, 4)), np.zeros(6), np.zeros(3)

    def bound(self, X: np.ndarray, b: np.ndarray, w: np.ndarray, nu: np.ndarray, sigma_nu: np.ndarray):
        """The formation read straight from the caller's arrays, with no copies in: deflection X (6),
        bias b (6), normals w (14), direction ν (3) and location noise σ_ν [rad] (1; 0 leaves ν
        unchanged), each C-contiguous float64 and kept alive and in place by the caller (e.g. rows of a
        sensor's ring). Returns a zero-argument callable giving (T̂_af (4×4), ν̂ (3), F̂^a (6)) of the
        arrays' current contents as new arrays."""
        ev, keepalive = bind_buffer(
            self._fun,
            (X, b, w, nu, sigma_nu, self._T0, self._M, self._s_X),
            (self._T, self._F, self._nu_hat),
        )
        T, nu_hat, F = self._T, self._nu_hat, self._F

        def form() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
            ev()
            return T.copy(), nu_hat.copy(), F.copy()

        form.keepalive = keepalive
        return form
