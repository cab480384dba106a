"""The elastic fallback: the same QP with ℓ1 slacks on its soft rows.

For the soft rows R (tactile, friction and force-regulation limits; never the physics equalities, joint
limits or flexure range) the elastic problem is

.. math::
    \\min_{y, s ≥ 0} \\tfrac12 y^T H y + g^T y + w_s 1^T s + \\tfrac{ε}{2} ‖s‖²
    \\quad\\text{s.t.}\\quad l_R − s ≤ C_R y ≤ u_R + s,\\; \\text{hard rows and bounds unchanged}

which is always feasible when the hard rows are. The ℓ1 penalty is exact for w_s above the largest
multiplier, so rows that can be met are met, and the rows with s > 0 are those that had to be relaxed.
"""

from __future__ import annotations

import numpy as np

from qproll.control.qp.data import Layout, QPData

__all__ = ["ElasticProblem"]

SLACK_WEIGHT = 1e4  # w_s [objective units per row unit]
SLACK_PROX = 1e-6  # ε, keeps the Hessian positive definite for active-set solvers
RELAXED_TOL = 1e-7  # a slack above this [row units] marks its row relaxed


class ElasticProblem:
    """Preallocated elastic twin of a hard QP with a fixed set of soft rows.

    Args:
        hard: the hard QP (its sizes; values are copied in by :meth:`fill`).
        soft_rows: indices of the soft inequality rows of ``hard.C``.
        row_names: names of all inequality rows of ``hard`` (for :meth:`relaxed_rows`).
    """

    def __init__(self, hard: QPData, soft_rows: np.ndarray, row_names: list[str]):
        self.n = hard.n
        self.soft = np.asarray(soft_rows, dtype=np.intp)
        self.hard_rows = np.setdiff1d(np.arange(hard.n_in), self.soft)
        self.row_names = row_names
        ns, nh = len(self.soft), len(self.hard_rows)
        layout = Layout(
            variables=[*hard.layout.variables, ("slack", hard.n, hard.n + ns)],
            eq_rows=list(hard.layout.eq_rows),
            ineq_rows=[("hard", 0, nh), ("soft_upper", nh, nh + ns), ("soft_lower", nh + ns, nh + 2 * ns)],
        )
        self.qp = QPData(hard.n + ns, hard.n_eq, nh + 2 * ns, layout)
        q, n = self.qp, hard.n
        q.H[n:, n:] = SLACK_PROX * np.eye(ns)
        q.g[n:] = SLACK_WEIGHT
        q.lb[n:] = 0.0
        q.ub[n:] = np.inf
        q.C[nh : nh + ns, n:] = -np.eye(ns)
        q.C[nh + ns :, n:] = np.eye(ns)
        q.l[nh : nh + ns] = -np.inf
        q.u[nh + ns :] = np.inf

    def fill(self, hard: QPData) -> QPData:
        """Copy the current hard QP into the elastic one and return it."""
        q, n, nh, ns = self.qp, self.n, len(self.hard_rows), len(self.soft)
        q.H[:n, :n] = hard.H
        q.g[:n] = hard.g
        q.A[:, :n] = hard.A
        q.b[:] = hard.b
        q.C[:nh, :n] = hard.C[self.hard_rows]
        q.l[:nh] = hard.l[self.hard_rows]
        q.u[:nh] = hard.u[self.hard_rows]
        Cs = hard.C[self.soft]
        q.C[nh : nh + ns, :n] = Cs
        q.C[nh + ns :, :n] = Cs
        q.u[nh : nh + ns] = hard.u[self.soft]
        q.l[nh + ns :] = hard.l[self.soft]
        q.lb[:n] = hard.lb
        q.ub[:n] = hard.ub
        return q

    def relaxed_rows(self, x: np.ndarray, tol: float = RELAXED_TOL) -> list[str]:
        """Names of the soft rows whose slack is positive at the elastic solution ``x``."""
        s = x[self.n :]
        return [self.row_names[self.soft[j]] for j in np.flatnonzero(s > tol)]
