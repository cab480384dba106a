"""Synthetic QP sequences with the structure of the controller's per-tick QP (docs/mechanics.md §4).

They stand in for recordings where the plant is not wanted (unit tests, a solver check on a machine
without the simulator) and are regenerated bit-for-bit from a seed. A sphere of radius R held by n_f
hemispherical fingertips (radius r) on 3-joint fingers; decision variables z = (θ̇, V_f,i, V_o, Ḟ_i):

* equalities E2 Ḟ_i = (K_i − W_i) J_i θ̇_i − K_i V_f,i, E3 P_iḞ_i + [f_i](G_iV_o + C_i(ω_f,i − ω_o)) = 0,
  E4 G_i(V_f,i − V_o) = 0, E5 ΣḞ_i + W_g V_o = 0 — square in (V_f, V_o, Ḟ) for given θ̇;
* objective w_V‖V_o − V_o*‖² + w_f Σ(λ̇_N,i − k_f(f* − λ_N,i))² + ρ‖θ̇‖² + ε‖z‖²;
* inequalities: 4-facet friction pyramid and normal-force band on the predicted force f + Δt ḟ, a
  sensing-cap row per finger; joint-rate box from rate limits and position limits.

Every state quantity drifts smoothly (sums of sines with seeded phases), so the constraint matrices
change every tick and some rows switch between active and inactive; ``infeasible_ticks`` receive a
normal-force band with f_min > f_max (infeasible by construction, flagged ``infeasible``).
"""

from __future__ import annotations

import numpy as np

from qproll.apps.bench_solvers.qpset import QPSet
from qproll.mechanics.grasp import GRAVITY_W
from qproll.mechanics.lie import Ad, make_pose, skew, wrench_matrix

__all__ = ["synthetic_sequence"]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def synthetic_sequence(
    ticks: int = 300,
    fingers: int = 3,
    seed: int = 0,
    dt_s: float = 1e-3,
    infeasible_ticks: tuple[int, ...] = (),
    name: str | None = None,
    with_x_prev: bool = True,
) -> QPSet:
    """A deterministic QP sequence (see the module docstring); ``x_prev`` from the reference solutions."""
    rng = np.random.default_rng(seed)
    nf, nq = fingers, 3 * fingers
    n = nq + 6 * nf + 6 + 6 * nf
    i_th, i_vf, i_vo, i_fd = 0, nq, nq + 6 * nf, nq + 6 * nf + 6
    m_eq = 12 * nf + 6
    m_in = 6 * nf
    R, r, mu, m_obj = 0.04, 0.01, 0.5, 0.1
    kt, kr = 2000.0, 5.0
    rho_c = 1.0 / (1.0 / R + 1.0 / r)
    mu_c = mu * np.cos(np.pi / 4)
    w_V, w_f, k_f, f_star, rho, eps = 1.0, 1e-4, 20.0, 3.0, 1e-3, 1e-6
    thd_max, f_min, f_max, cos_cap = 2.0, 0.5, 8.0, np.cos(np.deg2rad(40.0))
    K0 = np.diag([kr, kr, kr, kt, kt, kt])
    az0 = 2 * np.pi * np.arange(nf) / nf + rng.uniform(-0.2, 0.2, nf)
    el0 = rng.uniform(-0.3, 0.3, nf)
    ph = rng.uniform(0, 2 * np.pi, (8, nf))
    fr = rng.uniform(0.3, 1.2, (8, nf))  # [Hz]
    axes0 = rng.normal(size=(nf, 3, 3))
    lever = rng.uniform(0.02, 0.06, (nf, 3))
    th_lim = 1.2

    shape = (ticks,)
    P = np.zeros((*shape, n, n))
    q = np.zeros((*shape, n))
    A = np.zeros((*shape, m_eq, n))
    b = np.zeros((*shape, m_eq))
    C = np.zeros((*shape, m_in, n))
    l = np.full((*shape, m_in), -np.inf)
    u = np.full((*shape, m_in), np.inf)
    lb = np.full((*shape, n), -np.inf)
    ub = np.full((*shape, n), np.inf)
    for k in range(ticks):
        t = k * dt_s
        drift = np.sin(2 * np.pi * fr * t + ph)  # (8, nf): one drift signal per finger and quantity
        Pk = np.full(n, eps)
        Pk[i_th : i_th + nq] += rho
        Pk = np.diag(Pk)
        qk = np.zeros(n)
        # object twist target: spin about z with a slow wobble [rad/s], small translation [m/s]
        V_star = np.array(
            [0.2 * np.sin(3 * t), 0.2 * np.cos(2 * t), 2.0 * np.sin(4 * t + 0.3), 0.0, 0.0, 0.005]
        )
        Pk[i_vo : i_vo + 6, i_vo : i_vo + 6] += 2 * w_V * np.eye(6)
        qk[i_vo : i_vo + 6] -= 2 * w_V * V_star
        c_com = np.array([0.002 * np.sin(t), 0.0, 0.003])
        mg = m_obj * GRAVITY_W
        W_g = np.zeros((6, 6))
        W_g[:3, :3] = skew(mg) @ skew(c_com)
        W_g[:3, 3:] = -skew(mg)
        Ak = np.zeros((m_eq, n))
        Ck = np.zeros((m_in, n))
        lk, uk = np.full(m_in, -np.inf), np.full(m_in, np.inf)
        lbk, ubk = np.full(n, -np.inf), np.full(n, np.inf)
        row = 0
        for i in range(nf):
            az, el = az0[i] + 0.1 * drift[0, i], el0[i] + 0.1 * drift[1, i]
            nrm = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
            p = R * nrm
            t1 = _unit(np.cross([0.0, 0.0, 1.0], nrm))
            t2 = np.cross(nrm, t1)
            lam_N = f_star + 1.5 * drift[2, i]
            f = -lam_N * nrm + lam_N * 0.345 * (drift[3, i] * t1 + drift[4, i] * t2)
            F = np.concatenate([np.cross(p, f), f])
            W = wrench_matrix(F)
            c_tip = p + r * nrm
            Ad_tip = Ad(make_pose(np.eye(3), -c_tip))
            K = Ad_tip.T @ K0 @ Ad_tip
            Cm = -rho_c * skew(nrm)
            Pm = np.hstack([np.eye(3), -skew(p)])
            Gm = np.hstack([-skew(p), np.eye(3)])
            # finger Jacobian: hinge axes drifting slowly, at points along the finger towards the tip
            J = np.zeros((6, 3))
            for j in range(3):
                w = _unit(axes0[i, j] + 0.2 * np.array([drift[5, i], drift[6, i], drift[7, i]]))
                qpt = c_tip - lever[i, j] * nrm * (j + 1)
                J[:, j] = np.concatenate([w, -np.cross(w, qpt)])
            th, vf, fd = i_th + 3 * i, i_vf + 6 * i, i_fd + 6 * i
            # E2: Ḟ_i − (K − W) J θ̇_i + K V_f,i = 0
            Ak[row : row + 6, fd : fd + 6] = np.eye(6)
            Ak[row : row + 6, th : th + 3] = -(K - W) @ J
            Ak[row : row + 6, vf : vf + 6] = K
            row += 6
            # E3: P Ḟ + [f](G V_o + C(ω_f − ω_o)) = 0
            Ak[row : row + 3, fd : fd + 6] = Pm
            Ak[row : row + 3, i_vo : i_vo + 6] = skew(f) @ Gm
            Ak[row : row + 3, i_vo : i_vo + 3] -= skew(f) @ Cm
            Ak[row : row + 3, vf : vf + 3] = skew(f) @ Cm
            row += 3
            # E4: G (V_f − V_o) = 0
            Ak[row : row + 3, vf : vf + 6] = Gm
            Ak[row : row + 3, i_vo : i_vo + 6] = -Gm
            row += 3
            # E5 contribution
            Ak[m_eq - 6 : m_eq, fd : fd + 6] = np.eye(6)
            # objective: normal-force regulation, λ̇_N = −n·ḟ
            a = np.zeros(n)
            a[fd + 3 : fd + 6] = -nrm
            target = k_f * (f_star - lam_N)
            Pk += 2 * w_f * np.outer(a, a)
            qk -= 2 * w_f * target * a
            # I1: Δt (d_j + μc n)·ḟ ≤ μc λ_N − d_j·f   (4 facets)
            c0 = 6 * i
            for j in range(4):
                d = np.cos(np.pi * j / 2) * t1 + np.sin(np.pi * j / 2) * t2
                Ck[c0 + j, fd + 3 : fd + 6] = dt_s * (d + mu_c * nrm)
                uk[c0 + j] = mu_c * lam_N - d @ f
            # I2: f_min ≤ λ_N − Δt n·ḟ ≤ f_max
            Ck[c0 + 4, fd + 3 : fd + 6] = -dt_s * nrm
            lo_f = f_min + 0.0
            hi_f = f_min - 0.5 if k in infeasible_ticks and i == 0 else f_max
            lk[c0 + 4], uk[c0 + 4] = lo_f - lam_N, hi_f - lam_N
            # I4: sensing cap, a_f·ν + (Δt/r) a_fᵀ C (ω_f − ω_o) ≥ cos γ
            a_f = _unit(-nrm + 0.4 * np.array([drift[5, i], drift[6, i], 0.3]))
            row_cap = (dt_s / r) * (a_f @ Cm) * 20.0
            Ck[c0 + 5, vf : vf + 3] = row_cap
            Ck[c0 + 5, i_vo : i_vo + 3] = -row_cap
            lk[c0 + 5] = cos_cap - a_f @ (-nrm)
            # I3: joint-rate box from rate and position limits
            theta = th_lim * np.sin(2 * np.pi * 0.4 * t + ph[0, i] + np.arange(3))
            lbk[th : th + 3] = np.maximum(-thd_max, (-th_lim - 0.02 - theta) / dt_s)
            ubk[th : th + 3] = np.minimum(thd_max, (th_lim + 0.02 - theta) / dt_s)
        Ak[m_eq - 6 : m_eq, i_vo : i_vo + 6] = W_g
        P[k], q[k], A[k], b[k], C[k], l[k], u[k], lb[k], ub[k] = (
            Pk,
            qk,
            Ak,
            np.zeros(m_eq),
            Ck,
            lk,
            uk,
            lbk,
            ubk,
        )

    var_names = (
        *(f"theta_dot[{j}]" for j in range(nq)),
        *(f"V_f{i}[{j}]" for i in range(nf) for j in range(6)),
        *(f"V_o[{j}]" for j in range(6)),
        *(f"F_dot{i}[{j}]" for i in range(nf) for j in range(6)),
    )
    eq_names = (
        *(
            f"{blk}{i}[{j}]"
            for i in range(nf)
            for blk, m in (("E2_", 6), ("E3_", 3), ("E4_", 3))
            for j in range(m)
        ),
        *(f"E5[{j}]" for j in range(6)),
    )
    ineq_names = tuple(
        f"{blk}{i}"
        for i in range(nf)
        for blk in ("pyramid0_", "pyramid1_", "pyramid2_", "pyramid3_", "normal_", "cap_")
    )
    infeasible = np.zeros(ticks, dtype=bool)
    infeasible[list(t for t in infeasible_ticks if t < ticks)] = True
    qps = QPSet(
        name=name or f"synthetic_{nf}f_s{seed}",
        P=P,
        q=q,
        A=A,
        b=b,
        C=C,
        l=l,
        u=u,
        lb=lb,
        ub=ub,
        x_prev=np.full((ticks, n), np.nan),
        t_s=np.arange(ticks) * dt_s,
        var_names=var_names,
        joint_rate_idx=np.arange(nq),
        eq_names=eq_names,
        ineq_names=ineq_names,
        flags={"infeasible": infeasible},
        meta={"source": "synthetic", "fingers": nf, "seed": seed, "dt_s": dt_s},
    )
    if with_x_prev:
        from qproll.apps.bench_solvers.reference import RefStatus, solve_reference

        for k in range(1, ticks):
            ref = solve_reference(qps.tick(k - 1))
            if ref.status is RefStatus.OPTIMAL:
                qps.x_prev[k] = ref.x
    return qps
