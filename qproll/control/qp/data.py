"""One QP in the solvers' common form, its variable/row layout, and the status of a solve.

.. math::
    \\min_x \\tfrac12 x^T H x + g^T x \\quad\\text{s.t.}\\quad A x = b,\\; l ≤ C x ≤ u,\\; lb ≤ x ≤ ub

Infinite entries of l, u, lb, ub mean "no bound". Arrays are preallocated once per task and overwritten
each tick, so a solver backend can keep pointers to them.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Layout", "QPData", "QPStatus", "SolveResult"]


class QPStatus(enum.Enum):
    """Outcome of one control tick's QP (TSID-style)."""

    OPTIMAL = "optimal"  # the hard problem was solved
    RELAXED = "relaxed"  # the hard problem was infeasible; the elastic problem was solved
    INFEASIBLE = "infeasible"  # the solver reports the problem infeasible
    SOLVER_ERROR = "solver_error"  # the solver failed, raised, or returned non-finite values
    TIME_LIMIT = "time_limit"  # the solver stopped at its time or iteration limit
    SAFE_HOLD = "safe_hold"  # no usable solution: the safe action was commanded


@dataclass
class Layout:
    """Names of the decision variables and of the rows, as (name, start, stop) blocks.

    ``variables`` partitions x; ``eq_rows`` the rows of A; ``ineq_rows`` the rows of C. Per-row names
    (``row_names``) are built once for reporting which rows an elastic solve relaxed.
    """

    variables: list[tuple[str, int, int]] = field(default_factory=list)
    eq_rows: list[tuple[str, int, int]] = field(default_factory=list)
    ineq_rows: list[tuple[str, int, int]] = field(default_factory=list)

    @staticmethod
    def _slices(blocks: list[tuple[str, int, int]]) -> dict[str, slice]:
        return {name: slice(a, b) for name, a, b in blocks}

    def var(self, name: str) -> slice:
        """Slice of variable block ``name``."""
        return self._slices(self.variables)[name]

    def ineq(self, name: str) -> slice:
        """Slice of inequality block ``name``."""
        return self._slices(self.ineq_rows)[name]

    def to_dict(self) -> dict[str, np.ndarray]:
        """An npz-compatible description: names and (start, stop) pairs per kind."""
        out: dict[str, np.ndarray] = {}
        for kind in ("variables", "eq_rows", "ineq_rows"):
            blocks = getattr(self, kind)
            out[f"layout_{kind}_names"] = np.array([b[0] for b in blocks], dtype=str)
            out[f"layout_{kind}_ranges"] = np.array([b[1:] for b in blocks], dtype=np.int64).reshape(-1, 2)
        return out


class QPData:
    """The arrays of one QP, allocated once (see the module docstring for the form)."""

    def __init__(self, n: int, n_eq: int, n_in: int, layout: Layout | None = None):
        self.n, self.n_eq, self.n_in = n, n_eq, n_in
        self.H = np.zeros((n, n))
        self.g = np.zeros(n)
        # A and C, and the bounds, are views of stacked arrays in the order daqp takes them
        # ([A; C], [ub; b; u], [lb; b; l]), so that backend reads them without copying.
        self.AC = np.zeros((n_eq + n_in, n))
        self.A, self.C = self.AC[:n_eq], self.AC[n_eq:]
        self.upper = np.full(n + n_eq + n_in, np.inf)
        self.lower = np.full(n + n_eq + n_in, -np.inf)
        self.ub, self.b, self.u = self.upper[:n], self.upper[n : n + n_eq], self.upper[n + n_eq :]
        self.lb, self.b_lower, self.l = self.lower[:n], self.lower[n : n + n_eq], self.lower[n + n_eq :]
        self.b[:] = 0.0
        self.b_lower[:] = 0.0
        self.layout = layout if layout is not None else Layout()

    def copy(self) -> QPData:
        out = QPData(self.n, self.n_eq, self.n_in, self.layout)
        for k in ("H", "g", "A", "b", "C", "l", "u", "lb", "ub"):
            getattr(out, k)[...] = getattr(self, k)
        return out

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays by name (copies), npz-compatible."""
        return {k: getattr(self, k).copy() for k in ("H", "g", "A", "b", "C", "l", "u", "lb", "ub")}

    @classmethod
    def from_arrays(cls, d: dict[str, np.ndarray]) -> QPData:
        H = np.asarray(d["H"])
        qp = cls(H.shape[0], np.asarray(d["A"]).shape[0], np.asarray(d["C"]).shape[0])
        for k in ("H", "g", "A", "b", "C", "l", "u", "lb", "ub"):
            getattr(qp, k)[...] = d[k]
        return qp

    def residuals(self, x: np.ndarray) -> tuple[float, float]:
        """(max equality violation, max inequality/bound violation) at ``x`` [the rows' units]."""
        eq = float(np.abs(self.A @ x - self.b).max(initial=0.0))
        Cx = self.C @ x
        ineq = max(
            float(np.max(self.l - Cx, initial=0.0)),
            float(np.max(Cx - self.u, initial=0.0)),
            float(np.max(self.lb - x, initial=0.0)),
            float(np.max(x - self.ub, initial=0.0)),
        )
        return eq, ineq

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def to_qpsolvers(self):
        """A :class:`qpsolvers.Problem` (P, q, G, h, A, b, lb, ub) equal to this QP.

        Two-sided rows become G = [C; −C] restricted to the finite sides.
        """
        import qpsolvers

        up, lo = np.isfinite(self.u), np.isfinite(self.l)
        G = np.vstack([self.C[up], -self.C[lo]])
        h = np.concatenate([self.u[up], -self.l[lo]])
        has_bounds = np.isfinite(self.lb).any() or np.isfinite(self.ub).any()
        return qpsolvers.Problem(
            self.H.copy(),
            self.g.copy(),
            G if G.shape[0] else None,
            h if G.shape[0] else None,
            self.A.copy() if self.n_eq else None,
            self.b.copy() if self.n_eq else None,
            self.lb.copy() if has_bounds else None,
            self.ub.copy() if has_bounds else None,
        )


@dataclass
class SolveResult:
    """What a backend returns: the solution (a view the backend reuses), status and timing."""

    x: np.ndarray
    status: QPStatus
    solve_time_s: float
    iterations: int = 0
    message: str = ""
