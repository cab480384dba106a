"""The command path of the plant's position servos: targets checked, clamped to the limits, turned into controls.

Each hand joint is servoed by τ = kp(q_des − q) + kd(dq_des − dq), which is MuJoCo's position actuator
(gain kp, ``kv = kd``) driven at

    ctrl = q_des + (kd/kp)·dq_des.

Every control tick the plant copies the command (q_des; dq_des) into :attr:`ServoCommand.cmd` and calls
the servo. The call

* checks that every entry is finite and not absurd (|x| ≤ 1e150);
* clamps each entry into [lo, hi] and writes the result to :attr:`ServoCommand.des`;
* counts the clamped entries;
* writes the controls of the clamped targets into MuJoCo's ``ctrl``.

It runs as compiled C through casadi's buffer interface (one evaluation on preallocated arrays, a few µs
where the same steps in numpy cost about 20), or in numpy where no C compiler is available. Both give the
same numbers: clamping and ``q + r·dq`` are exactly rounded in either.
"""

from __future__ import annotations

import functools

import numpy as np

from qproll._codegen_cache import bind_buffer, load_compiled

__all__ = ["ServoCommand"]

# Entries beyond this magnitude are treated like NaN and inf: no joint target or rate is that large, and
# the numpy path's check (one max of |x|) must agree with the C path's.
_ABSURD = 1e150
_CFLAGS = ("-O3", "-ffp-contract=off", "-fPIC", "-shared")


def _casadi_function(nj: int):
    """casadi Function ``qproll_servo<nj>``: inputs cmd, lo, hi (2nj each, q then dq) and r = kd/kp; outputs
    des (2nj, cmd clamped), ctrl (nj) and status (2: all finite as 1/0, number of clamped entries)."""
    import casadi as ca

    cmd, lo, hi = (ca.SX.sym(s, 2 * nj) for s in ("cmd", "lo", "hi"))
    r = ca.SX.sym("r")
    des = ca.fmin(ca.fmax(cmd, lo), hi)
    finite = 1.0
    clamped = 0.0
    for k in range(2 * nj):
        # a comparison with NaN is false, so NaN (and ±inf) fail this test
        finite = finite * (ca.fabs(cmd[k]) <= _ABSURD)
        clamped = clamped + (des[k] != cmd[k])
    ctrl = des[:nj] + r * des[nj:]
    return ca.Function(f"qproll_servo{nj}", [cmd, lo, hi, r], [des, ctrl, ca.vertcat(finite, clamped)])


@functools.cache
def _compiled_library(nj: int):
    """(the compiled servo of nj joints as a casadi external, note), or (None, why not)."""
    return load_compiled(_casadi_function(nj), flags=_CFLAGS)


class ServoCommand:
    """Clamp and apply servo targets for nj joints (see the module docstring).

    Args:
        lo, hi: (2, nj) bounds of (q_des; dq_des) [rad, rad/s].
        ratio: kd/kp [s].
        ctrl: MuJoCo's controls of the nj servos, a writable float64 view (kept alive by the caller).
        backend: ``"auto"`` (compiled when a C compiler works), ``"compiled"`` or ``"numpy"``.

    Attributes:
        cmd: (2, nj) input, filled by the caller before each call.
        des: (2, nj) output, the clamped targets; after a call that found a non-finite entry its contents
            (and those of ``ctrl``) are meaningless until the next call.
        name: the backend in use.
    """

    def __init__(self, lo: np.ndarray, hi: np.ndarray, ratio: float, ctrl: np.ndarray, backend: str = "auto"):
        if backend not in ("auto", "compiled", "numpy"):
            raise ValueError(f"servo backend must be 'auto', 'compiled' or 'numpy', got {backend!r}")
        self._lo = np.ascontiguousarray(lo, dtype=float)
        self._hi = np.ascontiguousarray(hi, dtype=float)
        nj = self._lo.shape[1]
        if self._lo.shape != (2, nj) or self._hi.shape != (2, nj) or ctrl.shape != (nj,):
            raise ValueError(f"servo bounds must be (2, {nj}) and ctrl ({nj},)")
        self._ratio = np.array([float(ratio)])
        self._ctrl = ctrl
        self.cmd = np.zeros((2, nj))
        self.des = np.zeros((2, nj))
        self._status = np.zeros(2)
        fun = None
        if backend != "numpy":
            fun, note = _compiled_library(nj)
            if fun is None and backend == "compiled":
                raise RuntimeError(note)
        self.name = "numpy" if fun is None else "compiled"
        self._ev = self._numpy if fun is None else self._bind(fun)

    def _bind(self, fun):
        ev, self._keepalive = bind_buffer(
            fun, (self.cmd, self._lo, self._hi, self._ratio), (self.des, self._ctrl, self._status)
        )
        return ev

    def _numpy(self) -> None:
        cmd, des = self.cmd, self.des
        self._status[0] = float(np.abs(cmd).max() <= _ABSURD)
        np.maximum(cmd, self._lo, out=des)
        np.minimum(des, self._hi, out=des)
        self._status[1] = np.count_nonzero(des != cmd)
        self.controls(des)

    def __call__(self) -> tuple[bool, int]:
        """Check, clamp and apply :attr:`cmd`; returns (all entries finite, number of entries clamped)."""
        self._ev()
        finite, clamped = self._status.tolist()
        return finite == 1.0, int(clamped)

    def controls(self, des: np.ndarray) -> None:
        """Write the controls of targets ``des`` (2, nj) as given, without checks or clamping."""
        np.add(des[0], self._ratio[0] * des[1], out=self._ctrl)
