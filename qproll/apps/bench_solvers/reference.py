"""High-accuracy reference solutions, certified by their own KKT residuals.

For each tick: an interior-point solve at tight tolerances (clarabel, tol 1e-12) gives a candidate and
its active set; the candidate is then *polished*: the equality-constrained KKT system of the active set

.. math::
    \\begin{bmatrix} P & A_a^T \\\\ A_a & 0 \\end{bmatrix} \\begin{bmatrix} x \\\\ λ_a \\end{bmatrix}
    = \\begin{bmatrix} -q \\\\ b_a \\end{bmatrix}

is solved with a tiny regularisation and iterative refinement, and rows whose multiplier has the wrong
sign or that the new point violates are moved in/out of the active set (a few passes of a primal-dual
active-set method). The point kept is the one with the smaller worst residual, and it is *certified* when
primal residual, dual residual and duality gap are all ≤ ``certify_eps`` — computed by
:mod:`qproll.apps.bench_solvers.residuals`, not taken from any solver.

A tick the interior-point method calls infeasible is confirmed with a feasibility LP (HiGHS through
scipy): minimise t ≥ 0 subject to every row and bound relaxed by t; the tick is infeasible when t* >
``infeasible_tol``.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from qproll.apps.bench_solvers.qpset import QPSet
from qproll.apps.bench_solvers.residuals import Residuals, kkt_residuals

__all__ = ["RefStatus", "Reference", "reference_solutions", "solve_reference"]

CERTIFY_EPS = 1e-10


class RefStatus(enum.Enum):
    OPTIMAL = "optimal"  # certified: all residuals ≤ certify_eps
    INFEASIBLE = "infeasible"  # the feasibility LP needs t* > infeasible_tol
    UNCERTIFIED = "uncertified"  # no point reached certify_eps; excluded from accuracy figures


@dataclass
class Reference:
    """The reference of one tick: status, primal-dual point and its residuals."""

    status: RefStatus
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray
    z_box: np.ndarray
    residuals: Residuals
    infeasibility: float = 0.0  # t* of the feasibility LP, when it was run


def _clarabel(qp: dict[str, np.ndarray]) -> tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Tight clarabel solve; returns (status, x, y, z, z_box) in the signed two-sided convention."""
    import clarabel
    import scipy.sparse as sp

    n = qp["q"].shape[0]
    C, l, u, lb, ub = qp["C"], qp["l"], qp["u"], qp["lb"], qp["ub"]
    iu, il = np.flatnonzero(np.isfinite(u)), np.flatnonzero(np.isfinite(l))
    bu, bl = np.flatnonzero(np.isfinite(ub)), np.flatnonzero(np.isfinite(lb))
    eye = np.eye(n)
    M = np.vstack([qp["A"], C[iu], -C[il], eye[bu], -eye[bl]])
    rhs = np.concatenate([qp["b"], u[iu], -l[il], ub[bu], -lb[bl]])
    m_eq = qp["b"].shape[0]
    cones = []
    if m_eq:
        cones.append(clarabel.ZeroConeT(m_eq))
    if M.shape[0] > m_eq:
        cones.append(clarabel.NonnegativeConeT(M.shape[0] - m_eq))
    s = clarabel.DefaultSettings()
    s.verbose = False
    s.tol_feas = s.tol_gap_abs = 1e-12
    s.tol_gap_rel = 1e-13
    s.tol_ktratio = 1e-10
    s.max_iter = 400
    solver = clarabel.DefaultSolver(sp.csc_matrix(np.triu(qp["P"])), qp["q"], sp.csc_matrix(M), rhs, cones, s)
    sol = solver.solve()
    status = str(sol.status)
    w = np.asarray(sol.z)
    x = np.asarray(sol.x)
    k = m_eq
    y = w[:k]
    z = np.zeros(C.shape[0])
    z[iu] += w[k : k + iu.size]
    k += iu.size
    z[il] -= w[k : k + il.size]
    k += il.size
    z_box = np.zeros(n)
    z_box[bu] += w[k : k + bu.size]
    k += bu.size
    z_box[bl] -= w[k : k + bl.size]
    return status, x, y, z, z_box


def _polish(
    qp: dict[str, np.ndarray], x: np.ndarray, z: np.ndarray, z_box: np.ndarray, passes: int = 10
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Primal-dual active-set passes from the active set of (x, z, z_box); the best point by worst residual.

    A side counts as active at the start when its multiplier exceeds its slack (the usual split of an
    interior point's complementarity pairs).
    """
    P, q, A, b, C = qp["P"], qp["q"], qp["A"], qp["b"], qp["C"]
    l, u, lb, ub = qp["l"], qp["u"], qp["lb"], qp["ub"]
    n, m_eq, m_in = P.shape[0], A.shape[0], C.shape[0]
    Cx = C @ x
    with np.errstate(invalid="ignore"):
        row_side = np.where(z > u - Cx, 1, np.where(-z > Cx - l, -1, 0))
        box_side = np.where(z_box > ub - x, 1, np.where(-z_box > x - lb, -1, 0))
    eye = np.eye(n)
    delta = 1e-12 * max(1.0, float(np.abs(P).max()))
    best, best_worst = None, np.inf
    for _ in range(passes):
        ra, ba = np.flatnonzero(row_side), np.flatnonzero(box_side)
        Ma = np.vstack([A, C[ra], eye[ba]])
        rhs = np.concatenate(
            [b, np.where(row_side[ra] > 0, u[ra], l[ra]), np.where(box_side[ba] > 0, ub[ba], lb[ba])]
        )
        if not np.all(np.isfinite(rhs)):
            break
        k = Ma.shape[0]
        K = np.block([[P + delta * eye, Ma.T], [Ma, -delta * np.eye(k)]])
        K0 = np.block([[P, Ma.T], [Ma, np.zeros((k, k))]])
        r = np.concatenate([-q, rhs])
        try:
            sol = np.linalg.solve(K, r)
            for _ in range(5):  # iterative refinement towards the unregularised system
                sol += np.linalg.solve(K, r - K0 @ sol)
        except np.linalg.LinAlgError:
            break
        xs, lam = sol[:n], sol[n:]
        zs = np.zeros(m_in)
        zs[ra] = lam[m_eq : m_eq + ra.size]
        zb = np.zeros(n)
        zb[ba] = lam[m_eq + ra.size :]
        point = (xs, lam[:m_eq], zs, zb)
        worst = kkt_residuals(qp, *point).worst()
        if worst < best_worst:
            best, best_worst = point, worst
        # wrong-signed multipliers leave the active set; violated rows/bounds enter it
        wrong = (row_side * zs) < 0.0
        wrongb = (box_side * zb) < 0.0
        Cx = C @ xs
        tol = 1e-13 * max(1.0, float(np.max(np.abs(Cx), initial=0.0)), float(np.max(np.abs(xs), initial=0.0)))
        up, lo = (Cx - u > tol) & (row_side == 0), (l - Cx > tol) & (row_side == 0)
        bup, blo = (xs - ub > tol) & (box_side == 0), (lb - xs > tol) & (box_side == 0)
        if not (wrong.any() or wrongb.any() or up.any() or lo.any() or bup.any() or blo.any()):
            break
        row_side[wrong], box_side[wrongb] = 0, 0
        row_side[up], row_side[lo] = 1, -1
        box_side[bup], box_side[blo] = 1, -1
    return best


def infeasibility(qp: dict[str, np.ndarray]) -> float:
    """t* = min t ≥ 0 such that every row and bound holds when relaxed by t [row units]."""
    from scipy.optimize import linprog

    n = qp["q"].shape[0]
    C, l, u, lb, ub, A, b = (qp[k] for k in ("C", "l", "u", "lb", "ub", "A", "b"))
    iu, il = np.isfinite(u), np.isfinite(l)
    bu, bl = np.isfinite(ub), np.isfinite(lb)
    eye = np.eye(n)
    G = np.vstack([C[iu], -C[il], A, -A, eye[bu], -eye[bl]])
    h = np.concatenate([u[iu], -l[il], b, -b, ub[bu], -lb[bl]])
    A_ub = np.hstack([G, -np.ones((G.shape[0], 1))])
    c = np.zeros(n + 1)
    c[-1] = 1.0
    res = linprog(c, A_ub=A_ub, b_ub=h, bounds=[(None, None)] * n + [(0, None)], method="highs")
    return float(res.x[-1]) if res.status == 0 else np.inf


def _no_point(status: RefStatus, n: int, m_eq: int, m_in: int, infeasibility: float = 0.0) -> Reference:
    """A reference without a primal-dual point: x NaN, zero multipliers, infinite residuals."""
    return Reference(
        status,
        np.full(n, np.nan),
        np.zeros(m_eq),
        np.zeros(m_in),
        np.zeros(n),
        Residuals(np.inf, np.inf, np.inf),
        infeasibility,
    )


def solve_reference(
    qp: dict[str, np.ndarray], certify_eps: float = CERTIFY_EPS, infeasible_tol: float = 1e-7
) -> Reference:
    """The reference of one tick (see the module docstring)."""
    n, m_eq, m_in = qp["q"].shape[0], qp["b"].shape[0], qp["l"].shape[0]
    try:
        status, x, y, z, zb = _clarabel(qp)
    except Exception:  # clarabel refusing the data is treated like a failed solve
        status, x, y, z, zb = "error", np.full(n, np.nan), np.zeros(m_eq), np.zeros(m_in), np.zeros(n)
    if "Infeasible" in status or not np.all(np.isfinite(x)):
        t = infeasibility(qp)
        if t > infeasible_tol:
            return _no_point(RefStatus.INFEASIBLE, n, m_eq, m_in, t)
    candidates = []
    if np.all(np.isfinite(x)):
        candidates.append((x, y, z, zb))
        polished = _polish(qp, x, z, zb)
        if polished is not None:
            candidates.append(polished)
    if not candidates:
        return _no_point(RefStatus.UNCERTIFIED, n, m_eq, m_in)
    scored = [(kkt_residuals(qp, *c), c) for c in candidates]
    res, best = min(scored, key=lambda rc: rc[0].worst())
    status_ref = RefStatus.OPTIMAL if res.within(certify_eps) else RefStatus.UNCERTIFIED
    return Reference(status_ref, *best, res)


def reference_solutions(qps: QPSet, certify_eps: float = CERTIFY_EPS) -> list[Reference]:
    """The reference of every tick of ``qps``."""
    return [solve_reference(qps.tick(k), certify_eps) for k in range(len(qps))]
