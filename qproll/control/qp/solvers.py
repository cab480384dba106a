"""Persistent QP solver backends: set up once per task, updated and warm-started each tick.

Every backend solves the :class:`~qproll.control.qp.data.QPData` form and returns a
:class:`~qproll.control.qp.data.SolveResult`. ``daqp`` (dense active set, the default), ``proxqp`` (proxsuite
dense) and ``osqp`` keep their own workspace; any other name is passed to qpsolvers (the portable path:
a new solver each call, warm-started from the previous solution where the solver accepts one).

A backend never raises for a failed solve: exceptions and non-finite solutions become
``SOLVER_ERROR``; the solver's own infeasibility and limit flags become ``INFEASIBLE`` and
``TIME_LIMIT``.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod

import numpy as np

from qproll.control.finite import all_finite
from qproll.control.qp.data import QPData, QPStatus, SolveResult

__all__ = [
    "DaqpBackend",
    "OsqpBackend",
    "ProxqpBackend",
    "QpsolversBackend",
    "SolverBackend",
    "available_solvers",
    "make_backend",
]

# daqp exit flags (daqp/include/constants.h)
_DAQP_OPTIMAL = (1, 2)
_DAQP_INFEASIBLE = (-1,)
_DAQP_LIMIT = (-4, -7)


# OSQP refuses a time limit of 0; its own default (no practical bound) stands for none.
_OSQP_NO_TIME_LIMIT_S = 1e10


class SolverBackend(ABC):
    """A solver bound to one problem size. ``setup`` once, then ``solve`` each tick.

    Args:
        tolerance: primal/dual feasibility tolerance handed to the solver.
        time_limit_s: wall-time limit of one solve where the solver supports one [s]; 0: none.
    """

    name: str = ""

    def __init__(self, tolerance: float = 1e-7, time_limit_s: float = 0.002):
        self.tolerance = tolerance
        self.time_limit_s = time_limit_s
        self._x_prev: np.ndarray | None = None
        self._ready = False

    def solve(self, qp: QPData) -> SolveResult:
        """Solve ``qp`` (whose arrays may have changed since the last call), warm-started."""
        t0 = time.perf_counter()
        try:
            if not self._ready:
                self._setup(qp)
                self._ready = True
            x, status, iters, msg = self._solve(qp)
        except Exception as e:  # the solver's own failure must not escape the control tick
            return SolveResult(
                np.full(qp.n, np.nan), QPStatus.SOLVER_ERROR, time.perf_counter() - t0, 0, repr(e)
            )
        dt = time.perf_counter() - t0
        # a NaN or ±inf entry is not a solution
        if status is QPStatus.OPTIMAL and not all_finite(x):
            status, msg = QPStatus.SOLVER_ERROR, "non-finite solution"
        if status is QPStatus.OPTIMAL:
            self._x_prev = x
        else:
            # a failed solve leaves no usable warm start (proxsuite then reports feasible problems
            # infeasible): the next solve sets up from scratch
            self.reset()
        return SolveResult(x, status, dt, iters, msg)

    def reset(self) -> None:
        """Forget the workspace and the warm start (the next solve sets up again)."""
        self._ready = False
        self._x_prev = None

    @abstractmethod
    def _setup(self, qp: QPData) -> None: ...

    @abstractmethod
    def _solve(self, qp: QPData) -> tuple[np.ndarray, QPStatus, int, str]: ...


class DaqpBackend(SolverBackend):
    """daqp ``Model``: bounds as daqp's simple bounds, equalities as rows with sense 5.

    The stacked bound vectors are preallocated; ``update`` without ``sense`` keeps the previous active
    set, which is daqp's warm start.
    """

    name = "daqp"

    def _setup(self, qp: QPData) -> None:
        import daqp

        n, m_eq, m_in = qp.n, qp.n_eq, qp.n_in
        self._sense = np.zeros(n + m_eq + m_in, dtype=np.intc)
        self._sense[n : n + m_eq] = 5
        self._AC, self._bu, self._bl = qp.AC, qp.upper, qp.lower  # QPData keeps daqp's stacking
        self._fill(qp)
        self._model = daqp.Model()
        self._model.settings = {
            # With the automatic choice a Model set up on the full form (equality rows, singular Hessian)
            # falls back to proximal iterations and stops ~1e-2 rad/s off; with the equalities eliminated
            # it is exact on both forms (docs/solver-benchmark.md).
            "eq_reduction": 1,
            "primal_tol": self.tolerance,
            "iter_limit": 2000,
            "time_limit": self.time_limit_s,
        }
        flag, _ = self._model.setup(qp.H, qp.g, self._AC, self._bu, self._bl, self._sense)
        if flag < 0:
            raise RuntimeError(f"daqp setup failed with exit flag {flag}")
        self._fresh = True

    def _fill(self, qp: QPData) -> None:
        if qp.AC is not self._AC:  # a different QPData of the same size: point at its arrays
            self._AC, self._bu, self._bl = qp.AC, qp.upper, qp.lower
        qp.b_lower[:] = qp.b

    def _solve(self, qp: QPData) -> tuple[np.ndarray, QPStatus, int, str]:
        if not self._fresh:
            self._fill(qp)
            flag = self._model.update(H=qp.H, f=qp.g, A=self._AC, bupper=self._bu, blower=self._bl)
            if flag < 0:
                # A structural failure (e.g. H not positive definite): set up from scratch next time.
                self._ready = False
                return np.full(qp.n, np.nan), QPStatus.SOLVER_ERROR, 0, f"daqp update flag {flag}"
        self._fresh = False
        x, _, flag, info = self._model.solve()
        iters = int(info.get("iterations", 0))
        if flag in _DAQP_OPTIMAL:
            return x, QPStatus.OPTIMAL, iters, ""
        if flag in _DAQP_INFEASIBLE:
            return x, QPStatus.INFEASIBLE, iters, "daqp: infeasible"
        if flag in _DAQP_LIMIT:
            return x, QPStatus.TIME_LIMIT, iters, f"daqp exit flag {flag}"
        return x, QPStatus.SOLVER_ERROR, iters, f"daqp exit flag {flag}"


class ProxqpBackend(SolverBackend):
    """proxsuite dense ``QP`` with box constraints, warm-started with the previous result."""

    name = "proxqp"

    def _setup(self, qp: QPData) -> None:
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._qp = proxqp.dense.QP(qp.n, qp.n_eq, qp.n_in, True)
        s = self._qp.settings
        s.eps_abs = self.tolerance
        s.eps_rel = 0.0
        s.verbose = False
        # On the ill-conditioned per-tick QPs (H eigenvalues down to the joint-rate weight) proxsuite
        # sometimes needs thousands of inner iterations (tens of ms); a tick cannot wait for that, so the
        # caps (outer 100, inner 20: at most ~20 ms) make it a TIME_LIMIT instead.
        s.max_iter = 100
        s.max_iter_in = 20
        # its default infeasibility thresholds flag some feasible per-tick QPs (badly scaled rows)
        s.eps_primal_inf = 1e-12
        s.eps_dual_inf = 1e-12
        s.initial_guess = proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        self._lb = np.zeros(qp.n)
        self._ub = np.zeros(qp.n)
        self._clip_bounds(qp)
        self._qp.init(qp.H, qp.g, qp.A, qp.b, qp.C, qp.l, qp.u, self._lb, self._ub)
        self._fresh = True

    def _clip_bounds(self, qp: QPData) -> None:
        # proxsuite's box constraints want finite numbers
        np.clip(qp.lb, -1e20, 1e20, out=self._lb)
        np.clip(qp.ub, -1e20, 1e20, out=self._ub)

    def _solve(self, qp: QPData) -> tuple[np.ndarray, QPStatus, int, str]:
        if not self._fresh:
            self._clip_bounds(qp)
            self._qp.update(
                H=qp.H, g=qp.g, A=qp.A, b=qp.b, C=qp.C, l=qp.l, u=qp.u, l_box=self._lb, u_box=self._ub
            )
        self._fresh = False
        self._qp.solve()
        res = self._qp.results
        st, P = res.info.status, self._proxqp.QPSolverOutput
        x = res.x
        if st == P.PROXQP_SOLVED:
            return x, QPStatus.OPTIMAL, int(res.info.iter), ""
        if st in (P.PROXQP_PRIMAL_INFEASIBLE, P.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE):
            return x, QPStatus.INFEASIBLE, int(res.info.iter), str(st)
        if st == P.PROXQP_MAX_ITER_REACHED:
            return x, QPStatus.TIME_LIMIT, int(res.info.iter), str(st)
        return x, QPStatus.SOLVER_ERROR, int(res.info.iter), str(st)


class OsqpBackend(SolverBackend):
    """OSQP with a fixed dense sparsity pattern (so ``update`` of all values is allowed).

    Constraint matrix [I; A; C] with bounds [lb, ub; b, b; l, u]; P is the upper triangle of H.
    """

    name = "osqp"

    def _setup(self, qp: QPData) -> None:
        import osqp
        import scipy.sparse as sp

        n, m_eq, m_in = qp.n, qp.n_eq, qp.n_in
        m = n + m_eq + m_in
        ones = np.ones((m, n))
        self._Apat = sp.csc_matrix(ones)
        self._Ppat = sp.triu(sp.csc_matrix(np.ones((n, n))), format="csc")
        # column-major values of the dense pattern
        self._Afull = np.zeros((m, n))
        self._Afull[:n] = np.eye(n)
        self._l = np.zeros(m)
        self._u = np.zeros(m)
        self._triu = np.triu_indices(n)
        self._fill(qp)
        P = sp.csc_matrix((self._Px(qp), self._Ppat.indices, self._Ppat.indptr), shape=(n, n))
        A = sp.csc_matrix((self._Afull.T.ravel(), self._Apat.indices, self._Apat.indptr), shape=(m, n))
        self._solver = osqp.OSQP()
        self._solver.setup(
            P,
            qp.g.copy(),
            A,
            self._l,
            self._u,
            verbose=False,
            eps_abs=self.tolerance,
            eps_rel=self.tolerance,
            polishing=False,  # its "polishing not needed" notice is printed even when not verbose
            warm_starting=True,
            max_iter=20000,
            time_limit=self.time_limit_s or _OSQP_NO_TIME_LIMIT_S,
        )
        self._fresh = True

    def _Px(self, qp: QPData) -> np.ndarray:
        # csc of the upper triangle: column j holds rows 0..j
        return np.concatenate([qp.H[: j + 1, j] for j in range(qp.n)])

    def _fill(self, qp: QPData) -> None:
        n, m_eq = qp.n, qp.n_eq
        self._Afull[n : n + m_eq] = qp.A
        self._Afull[n + m_eq :] = qp.C
        self._l[:n], self._u[:n] = qp.lb, qp.ub
        self._l[n : n + m_eq] = qp.b
        self._u[n : n + m_eq] = qp.b
        self._l[n + m_eq :], self._u[n + m_eq :] = qp.l, qp.u

    def _solve(self, qp: QPData) -> tuple[np.ndarray, QPStatus, int, str]:
        import osqp

        if not self._fresh:
            self._fill(qp)
            self._solver.update(q=qp.g, l=self._l, u=self._u, Px=self._Px(qp), Ax=self._Afull.T.ravel())
        self._fresh = False
        res = self._solver.solve(raise_error=False)
        st = res.info.status_val
        S = osqp.SolverStatus
        iters = int(res.info.iter)
        if st in (S.OSQP_SOLVED, S.OSQP_SOLVED_INACCURATE):
            return res.x, QPStatus.OPTIMAL, iters, ""
        if st in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            return res.x, QPStatus.INFEASIBLE, iters, str(res.info.status)
        if st in (S.OSQP_MAX_ITER_REACHED, S.OSQP_TIME_LIMIT_REACHED):
            return res.x, QPStatus.TIME_LIMIT, iters, str(res.info.status)
        return res.x, QPStatus.SOLVER_ERROR, iters, str(res.info.status)


def _tolerance_kwargs(solver: str, tol: float) -> dict[str, float]:
    """The tolerance settings of the solvers qpsolvers wraps, by their own names."""
    if solver in ("osqp", "scs"):
        return {"eps_abs": tol, "eps_rel": tol}
    if solver == "piqp":
        return {"eps_abs": tol, "eps_rel": 0.0, "eps_duality_gap_abs": tol, "eps_duality_gap_rel": 0.0}
    if solver == "proxqp":
        return {"eps_abs": tol, "eps_rel": 0.0, "check_duality_gap": True, "eps_duality_gap_abs": tol}
    if solver == "clarabel":
        return {"tol_feas": tol, "tol_gap_abs": tol, "tol_gap_rel": tol}
    if solver == "daqp":
        return {"primal_tol": tol}
    return {}


class QpsolversBackend(SolverBackend):
    """Any solver qpsolvers offers, by name: a new solver per call, warm-started where accepted."""

    def __init__(self, name: str, tolerance: float = 1e-7, time_limit_s: float = 0.002):
        super().__init__(tolerance, time_limit_s)
        import qpsolvers

        if name not in qpsolvers.available_solvers:
            raise ValueError(f"qpsolvers has no solver {name!r}; available: {qpsolvers.available_solvers}")
        self.name = f"qpsolvers:{name}"
        self._solver = name
        self._kwargs = _tolerance_kwargs(name, tolerance)

    def _setup(self, qp: QPData) -> None:
        pass  # nothing persists between calls on this path

    def _solve(self, qp: QPData) -> tuple[np.ndarray, QPStatus, int, str]:
        import qpsolvers

        problem = qp.to_qpsolvers()
        sol = qpsolvers.solve_problem(problem, solver=self._solver, initvals=self._x_prev, **self._kwargs)
        if sol.found and sol.x is not None:
            x = np.asarray(sol.x, dtype=float)
            eq, ineq = qp.residuals(x)
            if max(eq, ineq) <= max(1e3 * self.tolerance, 1e-5):
                return x, QPStatus.OPTIMAL, 0, ""
            return x, QPStatus.SOLVER_ERROR, 0, f"residuals eq {eq:.1e}, ineq {ineq:.1e}"
        return np.full(qp.n, np.nan), QPStatus.INFEASIBLE, 0, f"{self._solver}: no solution found"


_NATIVE = {"daqp": DaqpBackend, "proxqp": ProxqpBackend, "osqp": OsqpBackend}


def available_solvers() -> list[str]:
    """Names :func:`make_backend` accepts: the native backends, then ``qpsolvers:<name>`` for each
    solver qpsolvers finds installed."""
    import qpsolvers

    return [*_NATIVE, *(f"qpsolvers:{s}" for s in qpsolvers.available_solvers)]


def make_backend(name: str, tolerance: float = 1e-7, time_limit_s: float = 0.002) -> SolverBackend:
    """A backend by name: ``daqp``, ``proxqp``, ``osqp``, ``qpsolvers:<name>`` or a bare qpsolvers name."""
    if name in _NATIVE:
        return _NATIVE[name](tolerance, time_limit_s)
    return QpsolversBackend(name.removeprefix("qpsolvers:"), tolerance, time_limit_s)
