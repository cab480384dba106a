"""The rate equations condensed to the joint rates, in casadi symbols: the compiled twin of
:mod:`qproll.mechanics.rates` (``finger_terms`` + ``assemble`` + the solve of Ω_f&o), for code generation.

It reads the raw per-tick quantities (anchor poses, tactile T_af/ν/F^a, object pose, Jacobians, the shape
operator at each contact) and fills the physics fields of a symbolic :class:`~qproll.control.qp.params.Params`:
K_w, W, C, p, n, f, R_f, B, J_l⁻¹Ad, X and the condensation map x = M θ̇ + m₀. Every formula is the one of
mechanics.md §2–§5; tests/controller/test_codegen.py checks the result against :mod:`qproll.mechanics.rates`
to 1e-12 on random states.

Ω_f&o is not formed. Per finger the rolling rows give V_f = T ω_f + U V_o with T = [I; [p]],
U = [[0, 0], [−[p], I]]; the pure-force rows (3×3, A_r = Q_f T) then give ω_f = a V_a + b V_o; the six
object rows become L [ζ; λ̇] = Σ E_i V_ai + Ḟ with L = [(Σ K(Tb + U) − W_g) S, −N] (6×6), solved
symbolically. The exponential-map coefficients, the tangent-basis rule and W(F) are those of
:mod:`qproll.mechanics` (the coefficients by lie's one set of series tables and one switch point to the
closed forms), so both paths are exact to rounding at any flexure rotation.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from qproll.control.qp.params import Params
from qproll.control.qp.symbols import Sym, atan2, cos, fabs, fmax, fmin, if_else, sin, sqrt, to_sx
from qproll.mechanics.contact import TANGENT_SEED_SWITCH, basis_from_seed
from qproll.mechanics.lie import SERIES_BELOW, closed_form, series, skew, vee3, wrench_matrix
from qproll.mechanics.surfaces import surface_kind

__all__ = ["fill_physics", "surface_parameters"]


def _coef(name: str, theta, t2):
    """The coefficient ``name`` of :data:`qproll.mechanics.lie.SERIES` at θ (t2 = θ²) by lie's rule: its
    series below :data:`~qproll.mechanics.lie.SERIES_BELOW`, its closed form above."""
    return if_else(to_sx(theta) < SERIES_BELOW, series(name, t2), closed_form(name, theta, sin, cos))


def _eye(n: int) -> np.ndarray:
    out = np.zeros((n, n), dtype=object)
    for i in range(n):
        out[i, i] = 1.0
    return out


def exp_se3(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, p) = exp(X) for a twist X = (ω, v): the formulas of :func:`qproll.mechanics.lie.exp_se3`."""
    W = skew(X[:3])
    W2 = W @ W
    t2 = X[:3] @ X[:3]
    theta = sqrt(t2)
    f1, f2, f3 = _coef("f1", theta, t2), _coef("f2", theta, t2), _coef("f3", theta, t2)
    R = _eye(3) + f1 * W + f2 * W2
    p = (_eye(3) + f2 * W + f3 * W2) @ X[3:]
    return R, p


def desired_twist(P: Params) -> np.ndarray:
    """V_o* = V_ff + k_p log(T_des T̂_wo⁻¹)^∨ with T̂_wo = exp([V_pred] age) T_wo (the vision pose carried
    over its age); the same formula as :meth:`qproll.control.controller.QPController.desired_twist`."""
    Re, pe = exp_se3(P.V_pred * P.pose_age[0])
    R_o = Re @ P.T_wo[:3, :3]
    t_o = Re @ P.T_wo[:3, 3] + pe
    R_d, t_d = P.T_des[:3, :3], P.T_des[:3, 3]
    # T_des T̂⁻¹ = (R_d R̂ᵀ, t_d − R_d R̂ᵀ t̂)
    R_err = R_d @ R_o.T
    return P.V_ff + P.kp[0] * log_se3(R_err, t_d - R_err @ t_o)


def log_se3(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """X = (ω, v) = log(T)^∨ for a rotation R below π/2: ω = vee(R) θ/sinθ, v = J_l(ω)⁻¹ t."""
    s_vec = vee3(R)
    s = sqrt(s_vec @ s_vec)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = atan2(s, c)
    w = s_vec * (1.0 / _coef("f1", theta, theta * theta))
    W = skew(w)
    t2 = w @ w
    Jinv = _eye(3) - 0.5 * W + _coef("e", sqrt(t2), t2) * (W @ W)
    return np.concatenate([w, Jinv @ t])


def left_jacobian_inv(X: np.ndarray) -> np.ndarray:
    """J_l(X)⁻¹ = [[J⁻¹, 0], [−J⁻¹QJ⁻¹, J⁻¹]] (mechanics.md §1.1; the closed forms of
    :func:`qproll.mechanics.lie.left_jacobian_se3_inv`)."""
    w, v = X[:3], X[3:]
    t2 = w @ w
    theta = sqrt(t2)
    W, Vs = skew(w), skew(v)
    WV, VW, WW = W @ Vs, Vs @ W, W @ W
    WVW = WV @ W
    f3, f4, f5 = _coef("f3", theta, t2), _coef("f4", theta, t2), _coef("f5", theta, t2)
    Q = (
        0.5 * Vs
        + f3 * (WV + VW + WVW)
        + f4 * (WW @ Vs + VW @ W - 3.0 * WVW)
        + (0.5 * (f4 - 3.0 * f5)) * (WVW @ W + WW @ VW)
    )
    Ji = _eye(3) - 0.5 * W + _coef("e", theta, t2) * WW
    out = np.zeros((6, 6), dtype=object)
    out[:3, :3] = Ji
    out[3:, 3:] = Ji
    out[3:, :3] = -(Ji @ Q @ Ji)
    return out


def _Ad(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    A = np.zeros((6, 6), dtype=object)
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = skew(p) @ R
    return A


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """[t₁ t₂] ⟂ n with t₁ × t₂ = n: the seed of :func:`qproll.mechanics.contact.tangent_basis`, chosen by
    a symbolic branch, through the same :func:`~qproll.mechanics.contact.basis_from_seed`."""
    pick_x = to_sx(fabs(n[0])) < TANGENT_SEED_SWITCH
    seed = (if_else(pick_x, 1.0, 0.0), if_else(pick_x, 0.0, 1.0), 0.0)
    return basis_from_seed(n, seed, sqrt)


def _inv2(A: np.ndarray) -> np.ndarray:
    det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    return np.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]], dtype=object) * (1.0 / det)


def to_sx_matrix(a: np.ndarray) -> ca.SX:
    """An object array (2-D) of Sym/numbers as an SX matrix."""
    a2 = a.reshape(a.shape[0], -1)
    return ca.vertcat(*[ca.horzcat(*[to_sx(e) for e in row]) for row in a2])


def _from_sx(m: ca.SX) -> np.ndarray:
    out = np.empty(m.shape, dtype=object)
    for i in range(m.shape[0]):
        for j in range(m.shape[1]):
            e = m[i, j]
            out[i, j] = 0 if e.is_zero() else Sym(e)
    return out


def _solve(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A⁻¹B for small symbolic A (casadi's symbolic QR)."""
    return _from_sx(ca.solve(to_sx_matrix(A), to_sx_matrix(B)))


def surface_parameters(surface) -> tuple[float, float, float]:
    """The constants ``P.surf`` that :func:`surface_fields` reads, by
    :func:`~qproll.mechanics.surfaces.surface_kind`: cylinder (R, z_min, z_max), sphere (R, 0, 0),
    ellipsoid (a₁, a₂, a₃) [m]; zeros for a plane and for a given surface (they read none)."""
    kind = surface_kind(surface)
    if kind == "cylinder":
        return (surface.radius_m, surface.z_min_m, surface.z_max_m)
    if kind == "sphere":
        return (surface.radius_m, 0.0, 0.0)
    if kind == "ellipsoid":
        a1, a2, a3 = surface.semi_axes_m.tolist()
        return (a1, a2, a3)
    return (0.0, 0.0, 0.0)


def surface_fields(kind: str, surf: np.ndarray, T_wo: np.ndarray, p: np.ndarray) -> tuple:
    """(S_o (world) [1/m], the usable margin g [m], R_o∇g) at the contact point p, for a surface of
    ``kind`` (:func:`~qproll.mechanics.surfaces.surface_kind`) with the constants ``surf`` of
    :func:`surface_parameters`: the formulas of that class's ``shape_operator`` and ``usable_margin``.

    Raises:
        ValueError: ``kind`` has no closed form here ("given": S_o and g are inputs).
    """
    g, grad_w = math.inf, np.zeros(3, dtype=object)
    if kind == "plane":
        return np.zeros((3, 3), dtype=object), g, grad_w
    R_o, t_o = T_wo[:3, :3], T_wo[:3, 3]
    q = R_o.T @ (p - t_o)
    if kind == "cylinder":
        d = sqrt(q[0] * q[0] + q[1] * q[1])
        n_o = np.array([q[0] / d, q[1] / d, 0], dtype=object)
        S_b = _eye(3) - np.outer(n_o, n_o)
        S_b[2, 2] = 0
        S_b = S_b * (1.0 / surf[0])
        lo, hi = q[2] - surf[1], surf[2] - q[2]
        low_side = to_sx(lo) <= to_sx(hi)
        g = if_else(low_side, lo, hi)
        grad_w = R_o[:, 2] * if_else(low_side, 1.0, -1.0)
    elif kind == "sphere":
        n_o = q * (1.0 / sqrt(q @ q))
        S_b = (_eye(3) - np.outer(n_o, n_o)) * (1.0 / surf[0])
    elif kind == "ellipsoid":
        # φ = Σ q_j²/a_j² − 1: ∇φ = 2q/a², ∇²φ = diag(2/a²), S = P∇²φP/‖∇φ‖ with P = I − nnᵀ
        two_inv2 = [2.0 * (1.0 / (a * a)) for a in surf[:3]]
        grad = np.array([two_inv2[j] * q[j] for j in range(3)], dtype=object)
        gn = sqrt(grad @ grad)
        n_o = grad / gn
        Pm = _eye(3) - np.outer(n_o, n_o)
        H = np.zeros((3, 3), dtype=object)
        for j in range(3):
            H[j, j] = two_inv2[j]
        S_b = Pm @ H @ Pm / gn
    else:
        raise ValueError(f"the compiled assembly has no closed form for the surface kind {kind!r}")
    return R_o @ S_b @ R_o.T, g, grad_w


def joint_bounds(P: Params) -> tuple[np.ndarray, np.ndarray, object]:
    """(lb, ub, conflicts) on θ̇: the rule of :func:`qproll.control.qp.limits.box_bounds`, elementwise."""
    nq = P.sizes.nq
    lb, ub = np.zeros(nq, dtype=object), np.zeros(nq, dtype=object)
    conflicts = 0
    dt = P.dt[0]
    for j in range(nq):
        v, a = P.v_max[j], P.a_max[j] * dt
        lb1 = fmax((P.q_lo[j] - P.q[j]) / dt, -v)
        ub1 = fmin((P.q_hi[j] - P.q[j]) / dt, v)
        lb_a, ub_a = fmax(lb1, P.dq_prev[j] - a), fmin(ub1, P.dq_prev[j] + a)
        bad = to_sx(lb_a) > to_sx(ub_a)
        conflicts = conflicts + if_else(bad, 1.0, 0.0)
        lb2, ub2 = if_else(bad, lb1, lb_a), if_else(bad, ub1, ub_a)
        past = to_sx(lb2) > to_sx(ub2)
        back = if_else(to_sx(ub2) < 0.0, -v, v)
        lb[j], ub[j] = if_else(past, back, lb2), if_else(past, back, ub2)
    return lb, ub, conflicts


def fill_physics(P: Params) -> np.ndarray:
    """Fill the physics fields (and V_o*) of the symbolic ``P`` from its raw fields; returns L (6×6)."""
    s = P.sizes
    n, nq = s.n, s.nq
    S, N = P.S, P.N
    I3 = _eye(3)
    P.V_des[:] = desired_twist(P)
    R_o, t_o = P.T_wo[:3, :3], P.T_wo[:3, 3]
    c = R_o @ P.com_o + t_o
    mg = skew(P.mg)
    W_g = np.zeros((6, 6), dtype=object)
    W_g[:3, :3] = mg @ skew(c)
    W_g[:3, 3:] = -mg
    L_o = -W_g  # Σ K(Tb + U) − W_g, accumulated below
    rhs = np.zeros((6, nq), dtype=object)  # Σ E_i J_i
    per = []
    for i in range(n):
        Ra, pa = P.T_wa[i, :3, :3], P.T_wa[i, :3, 3]
        Rr, tr = P.T_af[i, :3, :3], P.T_af[i, :3, 3]
        R_f, p_f = Ra @ Rr, Ra @ tr + pa
        # flexure: T_f0f = T_af0⁻¹ T_af, T_f0w = (T_wa T_af0)⁻¹
        R0, t0 = P.T_af0[i, :3, :3], P.T_af0[i, :3, 3]
        X = log_se3(R0.T @ Rr, R0.T @ (tr - t0))
        R_wf0, p_wf0 = Ra @ R0, Ra @ t0 + pa
        Ad_f0w = _Ad(R_wf0.T, -(R_wf0.T @ p_wf0))
        JinvAd = left_jacobian_inv(X) @ Ad_f0w
        K = Ad_f0w.T @ (P.K_spr[i] @ JinvAd)
        # contact from the tactile reading
        d = R_f @ P.nu[i]
        nrm = -d
        p = p_f + P.radius[i] * d
        f = Ra @ P.F_a[i, 3:]
        m = Ra @ P.F_a[i, :3] + skew(pa) @ f
        F = np.concatenate([m, f])
        W = wrench_matrix(F)
        # rolling map C = −B A⁻¹ Bᵀ [n], A = Bᵀ(S_o + S_f)B
        if s.surface != "given":
            P.S_o[i], P.g_surf[i], P.gradg_w[i] = surface_fields(s.surface, P.surf, P.T_wo, p)
        B = tangent_basis(nrm)
        S_f = (I3 - np.outer(nrm, nrm)) * (1.0 / P.radius[i])
        A = B.T @ (P.S_o[i] + S_f) @ B
        C = -(B @ _inv2(A) @ B.T @ skew(nrm))
        # condensation of finger i
        px = skew(p)
        Pm = np.concatenate([I3, -px], axis=1)
        T = np.concatenate([I3, px], axis=0)
        U = np.zeros((6, 6), dtype=object)
        U[3:, :3] = -px
        U[3:, 3:] = I3
        fx = skew(f)
        Q_f = -(Pm @ K)
        Q_f[:, :3] = Q_f[:, :3] + fx @ C
        Q_o = np.concatenate([-(fx @ (px + C)), fx], axis=1)
        A_r = Q_f @ T
        KW = K - W
        Ji = P.J[6 * i : 6 * i + 6]
        rhs_f = np.concatenate([-(Pm @ KW), -(Q_f @ U + Q_o)], axis=1)  # [a | b] · A_r
        ab = _solve(A_r, rhs_f)
        a, b = ab[:, :6], ab[:, 6:]
        L_o = L_o + K @ (T @ b + U)
        rhs = rhs + (KW - K @ (T @ a)) @ Ji
        P.K[i], P.W[i], P.C[i], P.p[i], P.nrm[i], P.f[i] = K, W, C, p, nrm, f
        P.R_f[i], P.B[i], P.JinvAd[i], P.X[i] = R_f, B, JinvAd, X
        per.append((T, U, a, b, KW, K, Ji))
    L = np.concatenate([L_o @ S, -N], axis=1)
    sol = _solve(L, np.concatenate([rhs, P.Fdot_axis[:, None]], axis=1))
    M, m0 = P.Mmap, P.m0
    M[:nq] = _eye(nq)
    m0[:nq] = 0.0
    M[s.zeta], m0[s.zeta] = sol[: s.k, :nq], sol[: s.k, nq]
    M[s.lamdot], m0[s.lamdot] = sol[s.k :, :nq], sol[s.k :, nq]
    MVo, mVo = S @ M[s.zeta], S @ m0[s.zeta]
    for i, (T, U, a, b, KW, K, Ji) in enumerate(per):
        TbU = T @ b + U
        Mvf = (T @ a) @ Ji + TbU @ MVo
        mvf = TbU @ mVo
        M[s.vf(i)], m0[s.vf(i)] = Mvf, mvf
        M[s.fdot(i)], m0[s.fdot(i)] = KW @ Ji - K @ Mvf, -(K @ mvf)
    return L
