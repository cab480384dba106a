"""The solvers' own persistent Python APIs: daqp, proxsuite (dense), OSQP, PIQP (dense), Clarabel.

Each class converts the set once into the layout its solver takes (see each docstring), so that a timed
call is the solver's API and nothing else.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qproll.apps.bench_solvers.backends.base import Backend, RawSolution, csc_pattern, union_pattern
from qproll.apps.bench_solvers.qpset import QPSet
from qproll.apps.bench_solvers.settings import solver_settings

__all__ = ["ClarabelBackend", "DaqpBackend", "OsqpBackend", "PiqpBackend", "ProxqpBackend"]

_BIG = 1e20  # stands for an infinite bound where a solver needs finite numbers


class DaqpBackend(Backend):
    """daqp ``Model``: bounds as daqp's simple bounds, then [A; C] with sense 5 on the equality rows.

    ``update`` without ``sense`` keeps the previous working set (daqp's warm start).
    """

    solver = "daqp"

    def __init__(self, qps: QPSet, eps: float):
        super().__init__(qps, eps)
        import daqp

        self._daqp = daqp
        self._s = solver_settings("daqp", eps)
        n, me = self.n, self.m_eq
        self.H = [np.ascontiguousarray(P) for P in qps.P]
        self.f = [np.ascontiguousarray(q) for q in qps.q]
        self.M = [np.ascontiguousarray(np.vstack([A, C])) for A, C in zip(qps.A, qps.C, strict=True)]
        self.bu = [np.concatenate([ub, b, u]) for ub, b, u in zip(qps.ub, qps.b, qps.u, strict=True)]
        self.bl = [np.concatenate([lb, b, l]) for lb, b, l in zip(qps.lb, qps.b, qps.l, strict=True)]
        self.sense = np.zeros(n + me + self.m_in, dtype=np.intc)
        self.sense[n : n + me] = 5

    def settings(self) -> dict[str, Any]:
        return dict(self._s)

    def _new(self, k: int):
        m = self._daqp.Model()
        m.settings = self._s
        flag, _ = m.setup(self.H[k], self.f[k], self.M[k], self.bu[k], self.bl[k], self.sense)
        return m, flag

    def cold(self, k: int) -> Any:
        m, flag = self._new(k)
        # daqp's setup already fails (flag < 0) on some infeasible data; solve() would then raise
        return m.solve() if flag >= 0 else ("setup", flag)

    def setup(self, k: int) -> Any:
        self.model, flag = self._new(k)
        self._broken = flag < 0
        return self.model.solve() if flag >= 0 else ("setup", flag)

    def warm(self, k: int) -> Any:
        if self._broken:  # a failed update leaves no usable workspace: set up again, as a controller must
            self.model, flag = self._new(k)
        else:
            flag = self.model.update(
                H=self.H[k], f=self.f[k], A=self.M[k], bupper=self.bu[k], blower=self.bl[k]
            )
        self._broken = flag < 0
        return self.model.solve() if flag >= 0 else ("update", flag)

    def fixed(self, k: int) -> Any:
        if self._broken:
            self.model, flag = self._new(k)
        else:
            flag = self.model.update(f=self.f[k], bupper=self.bu[k], blower=self.bl[k])
        self._broken = flag < 0
        return self.model.solve() if flag >= 0 else ("update", flag)

    def read(self, out: Any) -> RawSolution:
        if isinstance(out[0], str):  # ("setup" | "update", flag) from a failed call
            return self.failed(f"{out[0]} exitflag {out[1]}")
        x, _, flag, info = out
        lam = np.asarray(info["lam"], dtype=float)
        n, me = self.n, self.m_eq
        return RawSolution(
            np.array(x, dtype=float),
            lam[n : n + me].copy(),
            lam[n + me :].copy(),
            lam[:n].copy(),
            flag in (1, 2),
            f"exitflag {flag}",
            int(info.get("iterations", -1)),
        )


class ProxqpBackend(Backend):
    """proxsuite ``proxqp.dense.QP`` with box constraints (infinite bounds as ±1e20).

    Cold: the default initial guess (equality-constrained); warm/fixed: the previous result.
    """

    solver = "proxqp"

    def __init__(self, qps: QPSet, eps: float):
        super().__init__(qps, eps)
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._s = solver_settings("proxqp", eps)
        self.data = [
            {
                "H": qps.P[k],
                "g": qps.q[k],
                "A": qps.A[k] if self.m_eq else None,
                "b": qps.b[k] if self.m_eq else None,
                "C": qps.C[k] if self.m_in else None,
                "l": qps.l[k] if self.m_in else None,
                "u": qps.u[k] if self.m_in else None,
                "l_box": np.clip(qps.lb[k], -_BIG, _BIG),
                "u_box": np.clip(qps.ub[k], -_BIG, _BIG),
            }
            for k in range(len(qps))
        ]
        self.vectors = [{key: d[key] for key in ("g", "b", "l", "u", "l_box", "u_box")} for d in self.data]

    def settings(self) -> dict[str, Any]:
        return dict(self._s)

    def _new(self, k: int, warm: bool):
        qp = self._proxqp.dense.QP(self.n, self.m_eq, self.m_in, True)
        for key, v in self._s.items():
            setattr(qp.settings, key, v)
        if warm:
            qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        qp.init(**self.data[k])
        return qp

    def cold(self, k: int) -> Any:
        qp = self._new(k, warm=False)
        qp.solve()
        return qp.results

    def setup(self, k: int) -> Any:
        # (proxsuite 0.8 segfaults on an update() before the first solve(): the task-start solve is needed)
        self.qp = self._new(k, warm=True)
        self.qp.solve()
        return self.qp.results

    def warm(self, k: int) -> Any:
        self.qp.update(**self.data[k])
        self.qp.solve()
        return self.qp.results

    def fixed(self, k: int) -> Any:
        self.qp.update(**self.vectors[k])
        self.qp.solve()
        return self.qp.results

    def read(self, out: Any) -> RawSolution:
        z = np.array(out.z, dtype=float)
        st = out.info.status
        return RawSolution(
            np.array(out.x, dtype=float),
            np.array(out.y, dtype=float),
            z[: self.m_in],
            z[self.m_in :],
            st == self._proxqp.QPSolverOutput.PROXQP_SOLVED,
            str(st).rsplit(".", 1)[-1],
            int(out.info.iter),
        )


class _SparseBackend(Backend):
    """A solver that takes P as its upper triangle and one constraint matrix M, both CSC: the values of
    every tick are laid out on the set's union sparsity pattern, so that a workspace update may replace
    them (OSQP and Clarabel accept new values only on an unchanged pattern)."""

    def _set_sparse(self, qps: QPSet, M: np.ndarray) -> None:
        """CSC patterns and per-tick values of P and of M (N, m, n); q per tick."""
        import scipy.sparse as sp

        self._sp = sp
        n = self.n
        Pt = np.triu(np.ones((n, n), dtype=bool)) & (union_pattern(qps.P) | np.eye(n, dtype=bool))
        self.P_ptr, self.P_idx, pr, pc = csc_pattern(Pt)
        self.M_ptr, self.M_idx, mr, mc = csc_pattern(union_pattern(M))
        self.Px = [np.ascontiguousarray(P[pr, pc]) for P in qps.P]
        self.Mx = [np.ascontiguousarray(Mk[mr, mc]) for Mk in M]
        self.q = [np.ascontiguousarray(q) for q in qps.q]
        self._m = M.shape[1]

    def _matrices(self, k: int) -> tuple[Any, Any]:
        """P (upper triangle) and M of tick k as scipy CSC matrices."""
        sp = self._sp
        P = sp.csc_matrix((self.Px[k], self.P_idx, self.P_ptr), shape=(self.n, self.n))
        M = sp.csc_matrix((self.Mx[k], self.M_idx, self.M_ptr), shape=(self._m, self.n))
        return P, M


class OsqpBackend(_SparseBackend):
    """OSQP 1.x: constraint matrix [A; C; I_b] (I_b: the variables with a finite bound somewhere in the
    set), P as its upper triangle, both CSC on the set's union sparsity pattern so that ``update(Px, Ax)``
    is allowed."""

    solver = "osqp"

    def __init__(self, qps: QPSet, eps: float):
        super().__init__(qps, eps)
        import osqp

        self._osqp = osqp
        self._s = solver_settings("osqp", eps)
        self.ib = np.flatnonzero(np.isfinite(qps.lb).any(axis=0) | np.isfinite(qps.ub).any(axis=0))
        I_b = np.eye(self.n)[self.ib]
        self._set_sparse(
            qps, np.concatenate([qps.A, qps.C, np.broadcast_to(I_b, (len(qps), *I_b.shape))], axis=1)
        )
        self.lo = [np.concatenate([b, l, lb[self.ib]]) for b, l, lb in zip(qps.b, qps.l, qps.lb, strict=True)]
        self.hi = [np.concatenate([b, u, ub[self.ib]]) for b, u, ub in zip(qps.b, qps.u, qps.ub, strict=True)]

    def settings(self) -> dict[str, Any]:
        return dict(self._s) | {"warm_starting": "off in cold mode, on otherwise"}

    def _new(self, k: int, warm: bool):
        P, M = self._matrices(k)
        s = self._osqp.OSQP()
        s.setup(P, self.q[k], M, self.lo[k], self.hi[k], warm_starting=warm, **self._s)
        return s

    def cold(self, k: int) -> Any:
        return self._new(k, warm=False).solve(raise_error=False)

    def setup(self, k: int) -> Any:
        self.s = self._new(k, warm=True)
        return self.s.solve(raise_error=False)

    def warm(self, k: int) -> Any:
        self.s.update(q=self.q[k], l=self.lo[k], u=self.hi[k], Px=self.Px[k], Ax=self.Mx[k])
        return self.s.solve(raise_error=False)

    def fixed(self, k: int) -> Any:
        self.s.update(q=self.q[k], l=self.lo[k], u=self.hi[k])
        return self.s.solve(raise_error=False)

    def read(self, out: Any) -> RawSolution:
        y = np.array(out.y, dtype=float)
        me, mi = self.m_eq, self.m_in
        z_box = np.zeros(self.n)
        z_box[self.ib] = y[me + mi :]
        return RawSolution(
            np.array(out.x, dtype=float),
            y[:me],
            y[me : me + mi],
            z_box,
            out.info.status_val == self._osqp.SolverStatus.OSQP_SOLVED,
            str(out.info.status),
            int(out.info.iter),
        )


class PiqpBackend(Backend):
    """PIQP ``DenseSolver`` (column-major matrices): A x = b, l ≤ C x ≤ u, lb ≤ x ≤ ub natively."""

    solver = "piqp"

    def __init__(self, qps: QPSet, eps: float):
        super().__init__(qps, eps)
        import piqp

        self._piqp = piqp
        self._s = solver_settings("piqp", eps)
        F = np.asfortranarray
        self.data = [
            {
                "P": F(qps.P[k]),
                "c": qps.q[k].copy(),
                "A": F(qps.A[k]) if self.m_eq else None,
                "b": qps.b[k].copy() if self.m_eq else None,
                "G": F(qps.C[k]) if self.m_in else None,
                "h_l": qps.l[k].copy() if self.m_in else None,
                "h_u": qps.u[k].copy() if self.m_in else None,
                "x_l": qps.lb[k].copy(),
                "x_u": qps.ub[k].copy(),
            }
            for k in range(len(qps))
        ]
        self.vectors = [
            {key: d[key] for key in ("c", "b", "h_l", "h_u", "x_l", "x_u") if d[key] is not None}
            for d in self.data
        ]
        self.matrices_and_vectors = [{key: v for key, v in d.items() if v is not None} for d in self.data]

    def settings(self) -> dict[str, Any]:
        return dict(self._s)

    def _new(self, k: int):
        s = self._piqp.DenseSolver()
        for key, v in self._s.items():
            setattr(s.settings, key, v)
        s.setup(**self.data[k])
        return s

    def cold(self, k: int) -> Any:
        s = self._new(k)
        return s.solve(), s.result

    def setup(self, k: int) -> Any:
        self.s = self._new(k)
        return self.s.solve(), self.s.result

    def warm(self, k: int) -> Any:
        self.s.update(**self.matrices_and_vectors[k])
        return self.s.solve(), self.s.result

    def fixed(self, k: int) -> Any:
        self.s.update(**self.vectors[k])
        return self.s.solve(), self.s.result

    def read(self, out: Any) -> RawSolution:
        status, r = out
        return RawSolution(
            np.array(r.x, dtype=float),
            np.array(r.y, dtype=float),
            np.array(r.z_u, dtype=float) - np.array(r.z_l, dtype=float),
            np.array(r.z_bu, dtype=float) - np.array(r.z_bl, dtype=float),
            status == self._piqp.PIQP_SOLVED,
            str(status).rsplit(".", 1)[-1],
            int(r.info.iter),
        )


class ClarabelBackend(_SparseBackend):
    """Clarabel ``DefaultSolver`` (presolve off, so ``update`` is allowed): rows [A; C_u; −C_l; I_u; −I_l]
    on a zero cone and a nonnegative cone. A side that is infinite at every tick is dropped; a side finite
    at some ticks only is kept, with ±1e20 where it is infinite."""

    solver = "clarabel"

    def __init__(self, qps: QPSet, eps: float):
        super().__init__(qps, eps)
        import clarabel

        self._clarabel = clarabel
        self._s = solver_settings("clarabel", eps)
        n, N = self.n, len(qps)
        self.iu = np.flatnonzero(np.isfinite(qps.u).any(axis=0))
        self.il = np.flatnonzero(np.isfinite(qps.l).any(axis=0))
        self.bu = np.flatnonzero(np.isfinite(qps.ub).any(axis=0))
        self.bl = np.flatnonzero(np.isfinite(qps.lb).any(axis=0))
        eye = np.eye(n)
        M = np.concatenate(
            [
                qps.A,
                qps.C[:, self.iu],
                -qps.C[:, self.il],
                np.broadcast_to(eye[self.bu], (N, self.bu.size, n)),
                np.broadcast_to(-eye[self.bl], (N, self.bl.size, n)),
            ],
            axis=1,
        )
        rhs = np.concatenate(
            [qps.b, qps.u[:, self.iu], -qps.l[:, self.il], qps.ub[:, self.bu], -qps.lb[:, self.bl]], axis=1
        )
        self.rhs = [np.ascontiguousarray(r) for r in np.clip(rhs, -_BIG, _BIG)]
        self._set_sparse(qps, M)
        self.cones = []
        if self.m_eq:
            self.cones.append(clarabel.ZeroConeT(self.m_eq))
        if self._m > self.m_eq:
            self.cones.append(clarabel.NonnegativeConeT(self._m - self.m_eq))
        self._settings = clarabel.DefaultSettings()
        for key, v in self._s.items():
            setattr(self._settings, key, v)

    def settings(self) -> dict[str, Any]:
        return dict(self._s)

    def _new(self, k: int):
        P, M = self._matrices(k)
        return self._clarabel.DefaultSolver(P, self.q[k], M, self.rhs[k], self.cones, self._settings)

    def cold(self, k: int) -> Any:
        return self._new(k).solve()

    def setup(self, k: int) -> Any:
        self.s = self._new(k)
        return self.s.solve()

    def warm(self, k: int) -> Any:
        self.s.update(P=self.Px[k], q=self.q[k], A=self.Mx[k], b=self.rhs[k])
        return self.s.solve()

    def fixed(self, k: int) -> Any:
        self.s.update(q=self.q[k], b=self.rhs[k])
        return self.s.solve()

    def read(self, out: Any) -> RawSolution:
        w = np.asarray(out.z, dtype=float)
        k = self.m_eq
        z = np.zeros(self.m_in)
        z[self.iu] += w[k : k + self.iu.size]
        k += self.iu.size
        z[self.il] -= w[k : k + self.il.size]
        k += self.il.size
        z_box = np.zeros(self.n)
        z_box[self.bu] += w[k : k + self.bu.size]
        k += self.bu.size
        z_box[self.bl] -= w[k : k + self.bl.size]
        status = str(out.status)
        return RawSolution(
            np.asarray(out.x, dtype=float),
            w[: self.m_eq].copy(),
            z,
            z_box,
            status == "Solved",
            status,
            int(out.iterations),
        )
