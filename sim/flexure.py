"""The plant's flexure law: F = −K log(T_f0f) realised exactly on the 6 flexure joint coordinates.

Each fingertip body hangs below its rest frame {f0} on 3 slide + 3 hinge joints, in that order, so
MuJoCo's chart of the deflection is (docs/sim.md §Flexure)

    T_f0f(q) = (R, s),  R = Rx(a) Ry(b) Rz(c),  q = (s₁, s₂, s₃, a, b, c)  [m, rad].

The law is the controller's (mechanics.md §3.1): in {f0} coordinates the flexure applies to the tip

    F^f0 = (m, f) = −K X,  X = log(T_f0f)^∨ = (ω, J_l(ω)⁻¹ s)                         [N·m, N]

and the generalised force on the flexure joints is τ = J_qᵀ F^f0, where J_q maps q̇ to the spatial twist
of T_f0f in {f0}: ω = E θ̇ with E = [x̂, Rx(a) ŷ, Rx(a)Ry(b) ẑ], v = ṡ + [s] ω, hence

    τ_s = f,  τ_θ = Eᵀ (m − s × f).                                                      [N, N·m]

Two implementations compute the same numbers: a casadi expression compiled to C and called through
casadi's zero-copy buffer interface (reading MuJoCo's ``qpos`` and writing ``qfrc_applied`` in place),
and a vectorised numpy version (the fallback when no C compiler is available). The law is valid for
rotational deflections below π/2 (the rotation vector is taken from the skew part of R), far beyond any
flexure's range.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from qproll._codegen_cache import bind_buffer, compile_or_reason
from qproll.mechanics import lie

__all__ = [
    "CompiledFlexure",
    "NumpyFlexure",
    "flexure_coordinates",
    "flexure_pose",
    "flexure_terms",
    "make_flexure_backend",
]

# --------------------------------------------------------------------------------------------------
# Reference (one finger, plain numpy): the definition the fast versions are tested against.


def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i] = R[j, j] = c
    R[i, j], R[j, i] = -s, s
    return R


def flexure_pose(q: np.ndarray) -> np.ndarray:
    """T_f0f (4×4) of the flexure joint coordinates q = (s, a, b, c) [m, rad] (MuJoCo's chart)."""
    T = np.eye(4)
    T[:3, :3] = _rot(0, q[3]) @ _rot(1, q[4]) @ _rot(2, q[5])
    T[:3, 3] = q[:3]
    return T


def flexure_coordinates(T_f0f: np.ndarray) -> np.ndarray:
    """Inverse of :func:`flexure_pose`: q = (s, a, b, c) with R = Rx(a) Ry(b) Rz(c), |b| < π/2."""
    R = T_f0f[:3, :3]
    b = math.asin(max(-1.0, min(1.0, R[0, 2])))
    a = math.atan2(-R[1, 2], R[2, 2])
    c = math.atan2(-R[0, 1], R[0, 0])
    return np.array([*T_f0f[:3, 3], a, b, c])


def flexure_terms(q: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(τ, F^f0) of one flexure at coordinates q: the generalised force [N, N·m] on the 6 joints and the
    wrench (m, f) the flexure applies to the tip, in {f0} [N·m, N]. Uses :mod:`qproll.mechanics.lie`."""
    from qproll.mechanics.lie import log_se3

    T = flexure_pose(q)
    F = -K @ log_se3(T)
    s, a, b = q[:3], q[3], q[4]
    Rx = _rot(0, a)
    E = np.column_stack([[1.0, 0.0, 0.0], Rx[:, 1], (Rx @ _rot(1, b))[:, 2]])
    tau = np.concatenate([F[3:], E.T @ (F[:3] - np.cross(s, F[3:]))])
    return tau, F


# --------------------------------------------------------------------------------------------------
# Vectorised numpy backend


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a × b of (n, 3) arrays (np.cross costs ~15 µs per call at this size)."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class NumpyFlexure:
    """All fingers at once in numpy: reads ``qpos``, writes the flexure entries of ``qfrc_applied``, and per
    finger the wrench ``F_f0`` (n×6, [N·m, N]), the pose ``T_f0f`` (n×4×4, with views ``R_f0f`` (n×3×3) and
    ``s_f0f`` (n×3) [m])) and the deflection ``X_f0f`` = log(T_f0f)^∨ (n×6, (ω, v) [rad, m])."""

    name = "numpy"

    def __init__(self, K: np.ndarray, qpos_adr: np.ndarray, dof_adr: np.ndarray):
        self.K = np.asarray(K, dtype=float)  # (n, 6, 6)
        self.n = self.K.shape[0]
        self._qi = (np.asarray(qpos_adr)[:, None] + np.arange(6)).astype(np.intp)
        self._di = (np.asarray(dof_adr)[:, None] + np.arange(6)).astype(np.intp)
        self.F_f0 = np.zeros((self.n, 6))
        self.T_f0f = np.tile(np.eye(4), (self.n, 1, 1))
        self.R_f0f = self.T_f0f[:, :3, :3]
        self.s_f0f = self.T_f0f[:, :3, 3]
        self.X_f0f = np.zeros((self.n, 6))
        self._qpos: np.ndarray | None = None
        self._qfrc: np.ndarray | None = None

    def bind(self, qpos: np.ndarray, qfrc_applied: np.ndarray) -> None:
        """Use these arrays (MuJoCo's ``data.qpos``, ``data.qfrc_applied``) from now on; zeroes the
        latter (only the flexure entries are written afterwards)."""
        self._qpos, self._qfrc = qpos, qfrc_applied
        qfrc_applied[:] = 0.0

    def __call__(self) -> None:
        q = self._qpos[self._qi]
        s, a, b, c = q[:, :3], q[:, 3], q[:, 4], q[:, 5]
        ca_, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
        R = self.R_f0f
        # R = Rx(a) Ry(b) Rz(c)
        R[:, 0, 0] = cb * cc
        R[:, 0, 1] = -cb * sc
        R[:, 0, 2] = sb
        R[:, 1, 0] = ca_ * sc + sa * sb * cc
        R[:, 1, 1] = ca_ * cc - sa * sb * sc
        R[:, 1, 2] = -sa * cb
        R[:, 2, 0] = sa * sc - ca_ * sb * cc
        R[:, 2, 1] = sa * cc + ca_ * sb * sc
        R[:, 2, 2] = ca_ * cb
        self.s_f0f[:] = s
        sv = 0.5 * np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], 1)
        sn = np.sqrt((sv * sv).sum(1))
        cs = 0.5 * (R[:, 0, 0] + R[:, 1, 1] + R[:, 2, 2] - 1.0)
        th = np.arctan2(sn, cs)
        # the coefficients that cancel at θ = 0 by their series below lie.SERIES_BELOW (the one switch point)
        t2 = th * th
        small = th < lie.SERIES_BELOW
        ts = np.where(small, 1.0, th)
        inv_f1 = np.where(small, 1.0 / lie.series("f1", t2), 1.0 / lie.closed_form("f1", ts, np.sin, np.cos))
        e = np.where(small, lie.series("e", t2), lie.closed_form("e", ts, np.sin, np.cos))
        w = sv * inv_f1[:, None]
        wxs = _cross(w, s)
        v = s - 0.5 * wxs + e[:, None] * _cross(w, wxs)
        X = self.X_f0f
        X[:, :3] = w
        X[:, 3:] = v
        F = -np.einsum("nij,nj->ni", self.K, X)
        self.F_f0[:] = F
        m, f = F[:, :3], F[:, 3:]
        mm = m - _cross(s, f)
        # E columns: x̂, Rx(a)ŷ = (0, cos a, sin a), Rx(a)Ry(b)ẑ = (sin b, −sin a cos b, cos a cos b)
        tau = np.empty((self.n, 6))
        tau[:, :3] = f
        tau[:, 3] = mm[:, 0]
        tau[:, 4] = ca_ * mm[:, 1] + sa * mm[:, 2]
        tau[:, 5] = sb * mm[:, 0] - sa * cb * mm[:, 1] + ca_ * cb * mm[:, 2]
        self._qfrc[self._di] = tau


# --------------------------------------------------------------------------------------------------
# casadi backend, generated C


def _casadi_function(n: int, name: str | None = None):
    """casadi Function of n fingers (named ``name``, default ``qproll_flexure<n>``): inputs q_i (6) for
    each finger and K (36n, column-major per finger); outputs τ_i (6) for each finger, F (6n), the pose
    T_f0f (16n: 4×4 row-major per finger) and the deflection X = log(T_f0f)^∨ (6n)."""
    import casadi as ca

    qs = [ca.SX.sym(f"q{i}", 6) for i in range(n)]
    Ks = ca.SX.sym("K", 36 * n)
    taus, Fs, poses, Xs = [], [], [], []
    for i, q in enumerate(qs):
        s, a, b, c = q[:3], q[3], q[4], q[5]
        ca_, sa, cb, sb, cc, sc = ca.cos(a), ca.sin(a), ca.cos(b), ca.sin(b), ca.cos(c), ca.sin(c)
        R = ca.vertcat(
            ca.horzcat(cb * cc, -cb * sc, sb),
            ca.horzcat(ca_ * sc + sa * sb * cc, ca_ * cc - sa * sb * sc, -sa * cb),
            ca.horzcat(sa * sc - ca_ * sb * cc, sa * cc + ca_ * sb * sc, ca_ * cb),
        )
        sv = 0.5 * ca.vertcat(R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1])
        sn = ca.sqrt(ca.dot(sv, sv))
        cs = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
        th = ca.atan2(sn, cs)
        t2 = th * th
        # the coefficients that cancel at θ = 0 by their series below lie.SERIES_BELOW (the one switch point)
        small = th < lie.SERIES_BELOW
        ts = ca.if_else(small, 1.0, th)
        inv_f1 = ca.if_else(
            small, 1.0 / lie.series("f1", t2), 1.0 / lie.closed_form("f1", ts, ca.sin, ca.cos)
        )
        e = ca.if_else(small, lie.series("e", t2), lie.closed_form("e", ts, ca.sin, ca.cos))
        w = sv * inv_f1
        wxs = ca.cross(w, s)
        v = s - 0.5 * wxs + e * ca.cross(w, wxs)
        K = ca.reshape(Ks[36 * i : 36 * (i + 1)], 6, 6)
        X = ca.vertcat(w, v)
        F = -ca.mtimes(K, X)
        m, f = F[:3], F[3:]
        mm = m - ca.cross(s, f)
        tau = ca.vertcat(
            f,
            mm[0],
            ca_ * mm[1] + sa * mm[2],
            sb * mm[0] - sa * cb * mm[1] + ca_ * cb * mm[2],
        )
        taus.append(tau)
        Fs.append(F)
        rows = [[R[r, k] for k in range(3)] + [s[r]] for r in range(3)] + [[0.0, 0.0, 0.0, 1.0]]
        poses.append(ca.vertcat(*[x for row in rows for x in row]))
        Xs.append(X)
    outputs = [*taus, ca.vertcat(*Fs), ca.vertcat(*poses), ca.vertcat(*Xs)]
    return ca.Function(name or f"qproll_flexure{n}", [*qs, Ks], outputs)


# -O3: the law runs every physics step and compiles in well under a second
_CFLAGS = ("-O3", "-fPIC", "-shared")


@functools.cache
def _compiled_library(n: int) -> tuple[str, Path]:
    """The compiled law for n fingers from the project's compiled-code cache (:mod:`qproll._codegen_cache`):
    (symbol, .so). Memoised: the C source (whose hash keys the library) is generated once per process.

    Raises:
        RuntimeError: no C compiler, or the compilation failed (the message says which).
    """
    fun = _casadi_function(n)
    so, note = compile_or_reason(fun, flags=_CFLAGS)
    if so is None:
        raise RuntimeError(note)
    return fun.name(), so


class CompiledFlexure:
    """The flexure law as compiled C, evaluated in place on MuJoCo's arrays (no copies per call).

    Same outputs as :class:`NumpyFlexure`. The flexure coordinates of each finger are contiguous in
    ``qpos`` and ``qfrc_applied`` (6 joints of one body), so each finger's slice is handed to casadi as a
    memoryview once, in :meth:`bind`; a call is then one C function evaluation (~2 µs for 3 fingers).
    Other entries of ``qfrc_applied`` are zeroed by :meth:`bind` and never written.
    """

    name = "compiled"

    def __init__(self, K: np.ndarray, qpos_adr: np.ndarray, dof_adr: np.ndarray):
        import casadi as ca

        self.K = np.asarray(K, dtype=float)
        self.n = self.K.shape[0]
        self._qadr = [int(x) for x in qpos_adr]
        self._dadr = [int(x) for x in dof_adr]
        fname, so = _compiled_library(self.n)
        self._fun = ca.external(fname, str(so))
        self._K_flat = np.ascontiguousarray(np.concatenate([k.T.ravel() for k in self.K]))  # column-major
        self.F_f0 = np.zeros((self.n, 6))
        self.T_f0f = np.tile(np.eye(4), (self.n, 1, 1))
        self.R_f0f = self.T_f0f[:, :3, :3]
        self.s_f0f = self.T_f0f[:, :3, 3]
        self.X_f0f = np.zeros((self.n, 6))
        self._buf = None
        self._ev = None

    def bind(self, qpos: np.ndarray, qfrc_applied: np.ndarray) -> None:
        """Point the compiled function at MuJoCo's ``qpos`` and ``qfrc_applied`` (kept alive by the caller)."""
        q = [qpos[a : a + 6] for a in self._qadr]
        tau = [qfrc_applied[a : a + 6] for a in self._dadr]
        self._ev, self._keepalive = bind_buffer(
            self._fun, (*q, self._K_flat), (*tau, self.F_f0, self.T_f0f, self.X_f0f)
        )
        qfrc_applied[:] = 0.0

    def __call__(self) -> None:
        self._ev()


def make_flexure_backend(
    K: np.ndarray, qpos_adr: np.ndarray, dof_adr: np.ndarray, backend: str = "auto"
) -> CompiledFlexure | NumpyFlexure:
    """The flexure law for n fingers with stiffnesses ``K`` (n×6×6): ``"compiled"``, ``"numpy"``, or
    ``"auto"`` (compiled when a C compiler works, numpy otherwise)."""
    if backend == "numpy":
        return NumpyFlexure(K, qpos_adr, dof_adr)
    if backend == "compiled":
        return CompiledFlexure(K, qpos_adr, dof_adr)
    if backend != "auto":
        raise ValueError(f"flexure backend must be 'auto', 'compiled' or 'numpy', got {backend!r}")
    try:
        return CompiledFlexure(K, qpos_adr, dof_adr)
    except (RuntimeError, OSError):
        return NumpyFlexure(K, qpos_adr, dof_adr)
