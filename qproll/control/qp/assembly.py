"""Assembly of the per-tick QP from its tasks and limits (mechanics.md §4).

Physics. The equalities E1–E6 are linear in x = (θ̇, V_f, ζ, λ̇, Ḟ) (see :mod:`qproll.control.qp.params`):

.. math::
    Ω_{f\\&o} z − D Ω_a J θ̇ = β_{ext}  \\quad (E1, E3–E6, with E2 substituted),\\qquad
    Ḟ_i − (K_i − W_i) J_i θ̇ + K_i V_{f_i} = 0 \\quad (E2)

with z = (V_f, ζ, λ̇). Where Ω_f&o is invertible they fix every physics variable as an affine function of
the joint rates, x = M θ̇ + m₀ (:func:`condensation_map`).

Two formulations:

* **condensed** (the fast path): decision variable θ̇ only; each task residual A x − b becomes
  (A M) θ̇ − (b − A m₀) and each limit row G x becomes (G M) θ̇ + G m₀. :func:`condensed` is written for
  numeric and symbolic parameters alike; its compiled twin is generated from this very function
  (:mod:`qproll.control.qp.codegen`).
* **full** (the reference, and the fallback where Ω is near-singular): decision variable x with E1–E6 as
  equality rows (:func:`full`).

Objective convention: ½ yᵀ H y + gᵀ y with H = Σ w (AM)ᵀ(AM), g = Σ w (AM)ᵀ(A m₀ − b), i.e. ½ Σ w ‖·‖².
"""

from __future__ import annotations

import numpy as np

from qproll.control.qp.data import QPData
from qproll.control.qp.limits import Limit
from qproll.control.qp.params import Params
from qproll.control.qp.tasks import Task
from qproll.mechanics.rates import RateSystem

__all__ = ["condensation_map", "condensed", "full", "init_condensation_map", "physics_equalities"]


def condensation_map(P: Params, system: RateSystem) -> None:
    """Fill ``P.Mmap`` and ``P.m0`` so that x = Mmap θ̇ + m0 solves E1–E6 at this state.

    M = [I; Ω⁻¹ D Ω_a J; (K_i − W_i) J_i − K_i M_{V_fi}] and m₀ = [0; Ω⁻¹ β; −K_i m₀_{V_fi}], β = (0, Ḟ).

    Raises:
        numpy.linalg.LinAlgError: Ω_f&o is exactly singular (near-singularity is the caller's check,
            via σ_min).
    """
    s = P.sizes
    n, nq = s.n, s.nq
    M, m0 = P.Mmap, P.m0
    rhs = np.empty((6 * n + 6, nq + 1))
    np.matmul(system.D, system.Omega_a @ P.J, out=rhs[:, :nq])
    rhs[:, nq] = 0.0
    rhs[6 * n :, nq] = P.Fdot_axis
    sol = np.linalg.solve(system.Omega_fo, rhs)
    M[s.z] = sol[:, :nq]
    m0[s.z] = sol[:, nq]
    for i, t in enumerate(system.terms):
        Ji = P.J[6 * i : 6 * i + 6]
        np.subtract((t.K - t.W) @ Ji, t.K @ M[s.vf(i)], out=M[s.fdot(i)])
        np.matmul(t.K, m0[s.vf(i)], out=m0[s.fdot(i)])
        m0[s.fdot(i)] *= -1.0


def init_condensation_map(P: Params) -> None:
    """The constant part of the map: θ̇ maps to itself."""
    nq = P.sizes.nq
    P.Mmap[:] = 0.0
    P.Mmap[:nq, :nq] = np.eye(nq)
    P.m0[:] = 0.0


def condensed(P: Params, tasks: list[Task], limits: list[Limit]):
    """(H, g, C, l, u) of the condensed QP in θ̇ (numeric or symbolic, see the module docstring)."""
    s = P.sizes
    M, m0 = P.Mmap, P.m0
    H = np.zeros((s.nq, s.nq), dtype=P.flat.dtype)
    g = np.zeros(s.nq, dtype=P.flat.dtype)
    for t in tasks:
        A, b = t.residual(P)
        AM = A @ M
        w = t.weight(P)
        H = H + w * (AM.T @ AM)
        g = g + w * (AM.T @ (A @ m0 - b))
    Cs, ls, us = [], [], []
    for lim in limits:
        G, lo, hi = lim.rows(P)
        Gm0 = G @ m0
        Cs.append(G @ M)
        ls.append(lo - Gm0)
        us.append(hi - Gm0)
    return H, g, np.vstack(Cs), np.concatenate(ls), np.concatenate(us)


def physics_equalities(P: Params, system: RateSystem) -> tuple[np.ndarray, np.ndarray]:
    """(A_eq, b_eq) of E1–E6 over x: Ω z − DΩ_aJ θ̇ = β and Ḟ_i − (K_i − W_i)J_i θ̇ + K_i V_fi = 0."""
    s = P.sizes
    n = s.n
    A = np.zeros((12 * n + 6, s.nx))
    b = np.zeros(12 * n + 6)
    m = 6 * n + 6
    A[:m, s.dtheta] = -(system.D @ (system.Omega_a @ P.J))
    A[:m, s.z] = system.Omega_fo
    b[6 * n : m] = P.Fdot_axis
    for i, t in enumerate(system.terms):
        r = slice(m + 6 * i, m + 6 * i + 6)
        A[r, s.fdot(i)] = np.eye(6)
        A[r, s.dtheta] = -((t.K - t.W) @ P.J[6 * i : 6 * i + 6])
        A[r, s.vf(i)] = t.K
    return A, b


def full(P: Params, system: RateSystem, tasks: list[Task], limits: list[Limit], qp: QPData) -> None:
    """Fill ``qp`` (n_x variables, 12n+6 equalities) with the full formulation; bounds on θ̇ are left to
    the caller. A tiny proximal weight on the non-θ̇ variables keeps H positive definite for solvers that
    need it; it does not move the solution (those variables are fixed by the equalities)."""
    s = P.sizes
    qp.H[:] = 0.0
    qp.g[:] = 0.0
    for t in tasks:
        A, b = t.residual(P)
        w = float(t.weight(P))
        qp.H += w * (A.T @ A)
        qp.g -= w * (A.T @ b)
    qp.H[np.arange(s.nq, s.nx), np.arange(s.nq, s.nx)] += 1e-12
    qp.A[:], qp.b[:] = physics_equalities(P, system)
    r = 0
    for lim in limits:
        G, lo, hi = lim.rows(P)
        qp.C[r : r + lim.n_rows] = G
        qp.l[r : r + lim.n_rows] = lo
        qp.u[r : r + lim.n_rows] = hi
        r += lim.n_rows
