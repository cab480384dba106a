"""What every benchmarked solver path implements: one cold call, a persistent setup, warm and fixed calls.

A backend is built for one QP set and one tolerance. Its constructor converts every tick into the
solver's native layout (dense row-major or column-major, CSC with the set's union sparsity pattern,
stacked bounds …) — that is the controller's job, done once, and not timed. The runner times exactly the
calls below; ``read`` converts the returned object to a :class:`RawSolution` afterwards (not timed).

* ``cold(k)``: build a new solver object on tick k and solve (the solver's setup is inside the timing).
* ``setup(k)``: build the persistent object on tick k and solve it once — the controller's first tick at
  task start, not timed; it returns that solve's output (``read`` it to seed a path's warm start).
* ``warm(k)``: hand all matrices and vectors of tick k to the persistent object and solve, warm-started
  from its previous solution.
* ``fixed(k)``: hand only the vectors of tick k (q, b, l, u, lb, ub) and solve warm-started; the runner
  uses it on a set whose matrices are frozen (:meth:`QPSet.frozen_matrices`).

Multipliers are returned in the signed two-sided convention of :mod:`~qproll.apps.bench_solvers.residuals`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from qproll.apps.bench_solvers.qpset import QPSet

__all__ = ["MODES", "Backend", "RawSolution"]

MODES = ("cold", "warm", "fixed")


@dataclass
class RawSolution:
    """A solver's answer: primal point, signed multipliers, its own success flag and status text."""

    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    z_box: np.ndarray
    found: bool
    status: str
    iterations: int = -1


class Backend(ABC):
    """One solver path bound to one QP set and one tolerance ``eps`` (see the module docstring).

    Class attributes: ``solver`` (its name), ``api`` ("direct", "qpsolvers" or "casadi"), ``modes``
    (the modes it supports).
    """

    solver: ClassVar[str] = ""
    api: ClassVar[str] = "direct"
    modes: ClassVar[tuple[str, ...]] = MODES

    def __init__(self, qps: QPSet, eps: float):
        self.qps = qps
        self.eps = eps
        self.n, self.m_eq, self.m_in = qps.n, qps.n_eq, qps.n_in

    @property
    def label(self) -> str:
        """``solver`` for the direct API, ``api:solver`` otherwise."""
        return self.solver if self.api == "direct" else f"{self.api}:{self.solver}"

    @abstractmethod
    def settings(self) -> dict[str, Any]:
        """The solver settings in use (for the report)."""

    @abstractmethod
    def cold(self, k: int) -> Any: ...

    @abstractmethod
    def setup(self, k: int) -> Any: ...

    @abstractmethod
    def warm(self, k: int) -> Any: ...

    def fixed(self, k: int) -> Any:
        raise NotImplementedError(f"{self.label} has no vector-only update")

    @abstractmethod
    def read(self, out: Any) -> RawSolution: ...

    # shared by the backends --------------------------------------------------------------------------
    def failed(self, status: str) -> RawSolution:
        """A RawSolution for a call that raised or returned nothing."""
        nan = np.full(self.n, np.nan)
        return RawSolution(nan, np.zeros(self.m_eq), np.zeros(self.m_in), np.zeros(self.n), False, status)


def union_pattern(stack: np.ndarray) -> np.ndarray:
    """Boolean mask of entries that are nonzero at any tick of a (N, m, n) stack."""
    return np.any(stack != 0.0, axis=0)


def csc_pattern(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(indptr, indices, rows, cols) of the CSC layout of a boolean mask (column-major order)."""
    cols, rows = np.nonzero(mask.T)
    indptr = np.zeros(mask.shape[1] + 1, dtype=np.int64)
    np.cumsum(np.bincount(cols, minlength=mask.shape[1]), out=indptr[1:])
    return indptr, rows.astype(np.int64), rows, cols
