"""The portable paths: qpsolvers' ``solve_problem`` and casadi's ``conic`` plugins.

qpsolvers builds a new solver at every call, so it has no persistent mode: "warm" passes the solver's own
previous solution as ``initvals``. casadi's ``conic`` Function is persistent by construction (made once,
called with new matrices each tick; "warm" passes the previous primal and dual point as x0, lam_a0,
lam_x0); "cold" creates the Function at every tick. Neither has a vector-only update.
"""

from __future__ import annotations

import contextlib
import os
import sys
from typing import Any

import numpy as np

from qproll.apps.bench_solvers.backends.base import Backend, RawSolution, csc_pattern, union_pattern
from qproll.apps.bench_solvers.qpset import QPSet
from qproll.apps.bench_solvers.settings import casadi_options, qpsolvers_settings

__all__ = ["CasadiBackend", "QpsolversBackend"]


@contextlib.contextmanager
def _quiet_stdout():
    """Send the C-level stdout (file descriptor 1) to /dev/null for the duration."""
    sys.stdout.flush()
    saved = os.dup(1)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(null)


class QpsolversBackend(Backend):
    """``qpsolvers.solve_problem(problem, solver, initvals, **settings)`` on each tick's Problem."""

    api = "qpsolvers"
    modes = ("cold", "warm")

    def __init__(self, qps: QPSet, eps: float, solver: str):
        super().__init__(qps, eps)
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"qpsolvers has no solver {solver!r} here; available: {qpsolvers.available_solvers}"
            )
        self._qpsolvers = qpsolvers
        self.solver = solver  # type: ignore[misc]  # one class serves every qpsolvers name
        self._s = qpsolvers_settings(solver, eps)
        self.problems = [qps.to_problem(k) for k in range(len(qps))]
        self.up = [np.isfinite(u) for u in qps.u]
        self.lo = [np.isfinite(l) for l in qps.l]
        self._k = 0
        self._x_prev: np.ndarray | None = None

    def settings(self) -> dict[str, Any]:
        return dict(self._s)

    def cold(self, k: int) -> Any:
        self._k = k
        return self._qpsolvers.solve_problem(self.problems[k], solver=self.solver, **self._s)

    def setup(self, k: int) -> Any:
        self._x_prev = None
        return self.cold(k)

    def warm(self, k: int) -> Any:
        self._k = k
        return self._qpsolvers.solve_problem(
            self.problems[k], solver=self.solver, initvals=self._x_prev, **self._s
        )

    def read(self, out: Any) -> RawSolution:
        k = self._k
        if out.x is None:
            self._x_prev = None
            return self.failed("no solution")
        x = np.array(out.x, dtype=float)
        self._x_prev = x if out.found else None
        y = np.zeros(self.m_eq) if out.y is None else np.array(out.y, dtype=float)
        z = np.zeros(self.m_in)
        if out.z is not None and self.m_in:
            zG = np.array(out.z, dtype=float)
            nu = int(self.up[k].sum())
            z[self.up[k]] += zG[:nu]
            z[self.lo[k]] -= zG[nu:]
        z_box = np.zeros(self.n) if out.z_box is None else np.array(out.z_box, dtype=float)
        return RawSolution(x, y, z, z_box, bool(out.found), "found" if out.found else "not found")


class CasadiBackend(Backend):
    """casadi ``conic(name, plugin, {h, a})`` with constraint rows [A; C] (lba = [b; l], uba = [b; u]) and
    simple bounds lbx, ubx; matrices as DM on the set's union sparsity pattern. casadi's multipliers are
    already signed (positive on an active upper side): stationarity reads H x + g + aᵀ lam_a + lam_x = 0."""

    api = "casadi"
    modes = ("cold", "warm")

    def __init__(self, qps: QPSet, eps: float, plugin: str):
        super().__init__(qps, eps)
        import casadi as ca

        self._ca = ca
        self.solver = plugin  # type: ignore[misc]
        self._opts = casadi_options(plugin, eps)
        n = self.n
        M = np.concatenate([qps.A, qps.C], axis=1)
        if plugin == "hpipm":  # hpipm wants an OCP structure: one stage whose states are all variables
            self._opts |= {"N": 0, "nx": [n], "nu": [0], "ng": [M.shape[1]]}
        Hmask = union_pattern(qps.P) | np.eye(n, dtype=bool)
        Mmask = union_pattern(M)
        h_ptr, h_idx, hr, hc = csc_pattern(Hmask)
        a_ptr, a_idx, ar, ac = csc_pattern(Mmask)
        self.h_sp = ca.Sparsity(n, n, h_ptr.tolist(), h_idx.tolist())
        self.a_sp = ca.Sparsity(M.shape[1], n, a_ptr.tolist(), a_idx.tolist())
        self.args = [
            {
                "h": ca.DM(self.h_sp, qps.P[k][hr, hc]),
                "g": ca.DM(qps.q[k]),
                "a": ca.DM(self.a_sp, M[k][ar, ac]),
                "lba": ca.DM(np.concatenate([qps.b[k], qps.l[k]])),
                "uba": ca.DM(np.concatenate([qps.b[k], qps.u[k]])),
                "lbx": ca.DM(qps.lb[k]),
                "ubx": ca.DM(qps.ub[k]),
            }
            for k in range(len(qps))
        ]
        self._prev: dict[str, Any] = {}
        self.S = None

    def settings(self) -> dict[str, Any]:
        return {k: v for k, v in self._opts.items()}

    def _new(self):
        if self.solver == "qpoases":  # qpOASES prints its licence banner on stdout at every creation
            with _quiet_stdout():
                return self._ca.conic("S", self.solver, {"h": self.h_sp, "a": self.a_sp}, self._opts)
        return self._ca.conic("S", self.solver, {"h": self.h_sp, "a": self.a_sp}, self._opts)

    def cold(self, k: int) -> Any:
        S = self._new()
        return S, S.call(self.args[k])

    def setup(self, k: int) -> Any:
        self.S = self._new()
        self._prev = {}
        return self.warm(k)

    def warm(self, k: int) -> Any:
        return self.S, self.S.call(self.args[k] | self._prev)

    def read(self, out: Any) -> RawSolution:
        S, res = out
        stats = S.stats()
        x = np.array(res["x"], dtype=float).ravel()
        lam_a = np.array(res["lam_a"], dtype=float).ravel()
        lam_x = np.array(res["lam_x"], dtype=float).ravel()
        found = bool(stats.get("success", False))
        self._prev = {"x0": res["x"], "lam_a0": res["lam_a"], "lam_x0": res["lam_x"]} if found else {}
        return RawSolution(
            x,
            lam_a[: self.m_eq],
            lam_a[self.m_eq :],
            lam_x,
            found,
            str(stats.get("return_status", "")),
            int(stats.get("iter_count", -1) or -1),
        )
