"""Static equilibrium of a compliant rolling grasp (docs/mechanics.md §3.7).

Given anchor poses, find fingertip poses (and the object pose along its environment joint, and the support
wrench) such that, for every finger i,

* the dome touches the surface: gap_i = 0 (1 equation);
* the flexure wrench is a pure force at the contact: m_i − p_i × f_i = 0 (3);
* the contact sits at a prescribed place (2): either on the dome (ν_i = ν_i*, tangential part) or, when a
  reference state is given, where rolling without slip from the reference puts it (the tangential
  displacement of the tip's and the object's material points that were at p_i in the reference agree);

and the object is in equilibrium, ΣF_i + F_g + F_ext = 0 (6), with F_ext = Nλ + F_axis (§5). Unknowns:
6 per tip, ζ (k) along the joint and λ (6 − k): the system is square. It is solved by Newton's method with
a central-difference Jacobian (independent of the rate model, so it can check it) and backtracking on a
residual scaled to newtons.

:func:`anchors_for_grip` goes the other way: from contact points and a grip force it builds anchor poses
for which the grasp is in exact equilibrium (a consistent start for a task).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qproll.mechanics.contact import tangent_basis
from qproll.mechanics.errors import InvalidInputError, QprollError, require_pose, require_shape
from qproll.mechanics.flexure import spring_wrench
from qproll.mechanics.grasp import EnvironmentJoint, FingerState, GraspState, ObjectLoad, _per_finger
from qproll.mechanics.lie import Ad, exp_se3, exp_so3, inv_pose, left_jacobian_se3, skew, wrench_matrix
from qproll.mechanics.surfaces import Fingertip, Surface, contact_on_object

__all__ = ["EquilibriumError", "EquilibriumResult", "anchors_for_grip", "static_equilibrium"]

ILL_POSED_RCOND = 1e-12
"""The Newton system is treated as singular (no isolated equilibrium) below this σ_min/σ_max."""

# Newton on the rest pose stops on a step below this fraction of the deflection (in the stiffness norm);
# it converges quadratically, so the step after it would be far below rounding
_REST_POSE_RTOL = 1e-10
_REST_POSE_MAX_ITER = 50


class EquilibriumError(QprollError, RuntimeError):
    """Newton's method did not reach a static equilibrium; carries the last residual norms."""

    def __init__(self, message: str, residuals: dict[str, float]):
        super().__init__(message)
        self.residuals = residuals


@dataclass
class EquilibriumResult:
    """A static equilibrium: the grasp state, the residual norms and the Newton iterations used.

    residuals: "gap" [m], "contact_moment" (max ‖m_i − p_i × f_i‖) [N·m], "location" [m or 1],
    "net_wrench" ‖ΣF + F_g + F_ext‖ [N·m, N].
    """

    state: GraspState
    residuals: dict[str, float]
    iterations: int


def _rotation_taking(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation R with R a = b (unit vectors)."""
    c = float(a @ b)
    w = np.cross(a, b)
    s = float(np.linalg.norm(w))
    if s < 1e-12:
        if c > 0.0:
            return np.eye(3)
        perp = tangent_basis(a)[:, 0]
        return exp_so3(math.pi * perp)
    return exp_so3(w / s * math.atan2(s, c))


def _energy_norm(X: np.ndarray, K: np.ndarray) -> float:
    """√(XᵀKX): a deflection measured by its spring energy, which weighs rotations and translations alike."""
    return math.sqrt(max(float(X @ K @ X), 0.0))


def _anchor_for_wrench(T_wf: np.ndarray, K: np.ndarray, F: np.ndarray, finger: int) -> np.ndarray:
    """T_wf0 whose flexure law gives the world wrench F at the tip pose T_wf (mechanics.md §3.1).

    With T_wf0 = T_wf exp(−X) the law F = Ad_{T_f0w}ᵀ(−K X) reads G(X) = X + K⁻¹ F^f0(X) = 0, with
    F^f0 = Ad_{T_wf0}ᵀ F the wrench in the rest frame. The rest frame turns with X, dF^f0 = −W(F^f0) J_l(X) dX,
    so Newton's step solves (I − K⁻¹ W(F^f0) J_l(X)) ΔX = −G(X). The plain fixed point X ← −K⁻¹ F^f0(X) is
    not used: its map does not contract once the moment terms W(F^f0) are large against the stiffness (a
    firm grip on a soft rotational flexure). The iteration stops on a step below a fraction of the
    deflection, both measured in the stiffness norm √(XᵀKX): an absolute bound is either loose for a small
    deflection or below the rounding of a large one.

    Raises:
        EquilibriumError: no rest pose within a flexure rotation below π gives F.
    """
    Kinv = np.linalg.inv(K)

    def residual(X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        F_f0 = Ad(T_wf @ exp_se3(-X)).T @ F
        return X + Kinv @ F_f0, F_f0

    X = np.zeros(6)
    G, F_f0 = residual(X)
    for _ in range(_REST_POSE_MAX_ITER):
        dX = -np.linalg.solve(np.eye(6) - Kinv @ wrench_matrix(F_f0) @ left_jacobian_se3(X), G)
        if _energy_norm(dX, K) <= _REST_POSE_RTOL * _energy_norm(X + dX, K):
            X = X + dX
            if np.linalg.norm(X[:3]) < math.pi:
                return T_wf @ exp_se3(-X)
            break
        # halve a step that does not reduce the residual (far from the solution only)
        step, g0 = 1.0, float(np.abs(G).max())
        while True:
            G_try, F_try = residual(X + step * dX)
            if float(np.abs(G_try).max()) < g0 or step < 1e-3:
                break
            step *= 0.5
        X, G, F_f0 = X + step * dX, G_try, F_try
    raise EquilibriumError(
        f"finger {finger}: no flexure rest pose gives the requested contact wrench (deflection too large)",
        {"deflection": float(np.abs(X).max()), "residual": float(np.abs(G).max())},
    )


def anchors_for_grip(
    T_wo: np.ndarray,
    surface: Surface,
    q_o_list: Sequence[np.ndarray],
    fingertips: Sequence[Fingertip] | Fingertip,
    K_list: Sequence[np.ndarray] | np.ndarray,
    T_af0_list: Sequence[np.ndarray] | np.ndarray,
    normal_force_N: float | Sequence[float],
    nu_f_list: Sequence[np.ndarray] | None = None,
    **load: float | np.ndarray | EnvironmentJoint | None,
) -> GraspState:
    """Anchor placements for which a grasp with the given contacts and grip force is in equilibrium.

    Each contact is the surface point closest to q_o_list[i] (object frame). The tip touches there with
    the contact at ν_i on the dome (default the pole a_f); its force is −f_N n_i plus the smallest
    correction (min-norm over all fingers, pure forces at the contacts) that balances gravity and the
    environment: for a free object ΣF + F_g + F_ext = 0 with the given F_ext (default 0); with a joint
    only the joint directions Sᵀ(ΣF + F_g + F_axis) = 0 need balancing and the support takes the rest.
    The anchor is then placed so that the flexure law produces exactly that wrench.

    Args:
        load: the object's weight, joint and given wrench, as the fields of :class:`ObjectLoad`
            (mass_kg, com_o, gravity_w, env, F_ext, F_axis).

    Returns the :class:`GraspState` (F_con from the flexure law, F_ext the balancing environment wrench).

    Raises:
        EquilibriumError: no flexure rest pose gives a finger's wrench (deflection too large).
    """
    obj = ObjectLoad(**load)
    env = obj.env
    T_wo = require_pose(T_wo, "object pose T_wo")
    n = len(q_o_list)
    tips = _per_finger(fingertips, n, "fingertips")
    Ks = _per_finger(K_list, n, "K_list")
    T_af0s = _per_finger(T_af0_list, n, "T_af0_list")
    fN = np.broadcast_to(np.asarray(normal_force_N, dtype=float), (n,))
    R_o, t_o = T_wo[:3, :3], T_wo[:3, 3]
    ps, ns = [], []
    for i, q in enumerate(q_o_list):
        qs = surface.closest_point(require_shape(q, (3,), "contact point q_o", i))
        ps.append(R_o @ qs + t_o)
        ns.append(R_o @ surface.normal(qs))
    f = np.array([-fN[i] * ns[i] for i in range(n)])
    G = np.zeros((6, 3 * n))  # grasp map of pure forces at the contacts
    for i in range(n):
        G[:3, 3 * i : 3 * i + 3] = skew(ps[i])
        G[3:, 3 * i : 3 * i + 3] = np.eye(3)
    # only the joint directions need balancing (all six for a free object, S = I₆)
    imbalance = env.S.T @ (G @ f.reshape(-1) + obj.F_g(T_wo) + obj.F_given)
    A = env.S.T @ G
    if A.shape[0]:
        f = f - (np.linalg.pinv(A) @ imbalance).reshape(n, 3)
    T_wa_list, T_wf_list = [], []
    for i in range(n):
        tip = tips[i]
        nu = tip.axis_f if nu_f_list is None else require_shape(nu_f_list[i], (3,), "nu_f", i)
        nu = nu / np.linalg.norm(nu)
        T_wf = np.eye(4)
        T_wf[:3, :3] = _rotation_taking(nu, -ns[i])
        T_wf[:3, 3] = ps[i] + tip.radius_m * ns[i]
        F = np.concatenate([np.cross(ps[i], f[i]), f[i]])
        T_wf0 = _anchor_for_wrench(T_wf, Ks[i], F, i)
        T_wa_list.append(T_wf0 @ inv_pose(T_af0s[i]))
        T_wf_list.append(T_wf)
    fingers = [
        FingerState(
            T_wa_list[i],
            T_af0s[i],
            T_wf_list[i],
            Ks[i],
            tips[i],
            ps[i],
            ns[i],
            spring_wrench(T_wa_list[i] @ T_af0s[i], T_wf_list[i], Ks[i]),
        )
        for i in range(n)
    ]
    return GraspState(T_wo, surface, obj.mass_kg, obj.com_o, obj.gravity_w, env, fingers, F_ext=None)


def static_equilibrium(
    T_wo: np.ndarray,
    surface: Surface,
    T_wa_list: Sequence[np.ndarray],
    T_af0_list: Sequence[np.ndarray] | np.ndarray,
    K_list: Sequence[np.ndarray] | np.ndarray,
    fingertips: Sequence[Fingertip] | Fingertip,
    T_wf_guess: Sequence[np.ndarray] | None = None,
    nu_f_list: Sequence[np.ndarray] | None = None,
    reference: GraspState | None = None,
    tol: float = 1e-11,
    max_iter: int = 40,
    **load: float | np.ndarray | EnvironmentJoint | None,
) -> EquilibriumResult:
    """Fingertip poses, object pose along its joint and support wrench in static equilibrium.

    Args:
        T_wo: object pose; the initial guess when the object can move (``env`` free, hinge, screw,
            prismatic), the given pose when ``env.kind == "fixed"``. The object moves as T_wo ← exp(Sζ)T_wo.
        T_wf_guess: initial fingertip poses (default: the flexure rest poses T_wa T_af0).
        nu_f_list: contact place on each dome, ν_i in {f} (default: where the guess has it).
        reference: a state to roll from without slip; replaces ``nu_f_list``.
        tol: convergence tolerance on the residual scaled to newtons (gaps × k_t, moments / r).
        load: the object's weight, joint and given wrench, as the fields of :class:`ObjectLoad`
            (mass_kg, com_o, gravity_w, env (default free), F_ext (free object), F_axis (with a joint;
            the support adds Nλ)).

    Raises:
        EquilibriumError: no convergence within ``max_iter`` (the residual norms are attached).
    """
    obj = ObjectLoad(**load)
    env, F_given = obj.env, obj.F_given
    T_wo0 = require_pose(T_wo, "object pose T_wo")
    n = len(T_wa_list)
    T_was = [require_pose(T, "anchor pose T_wa", i) for i, T in enumerate(T_wa_list)]
    T_af0s = _per_finger(T_af0_list, n, "T_af0_list")
    Ks = _per_finger(K_list, n, "K_list")
    tips = _per_finger(fingertips, n, "fingertips")
    T_wf0s = [T_was[i] @ T_af0s[i] for i in range(n)]
    T_wf_init = (
        [require_pose(T, "fingertip pose guess T_wf", i) for i, T in enumerate(T_wf_guess)]
        if T_wf_guess is not None
        else [T.copy() for T in T_wf0s]
    )
    S, N, k = env.S, env.N, env.k
    kt = max(float(np.trace(K[3:, 3:])) / 3.0 for K in Ks)
    r_scale = [1.0 / t.radius_m for t in tips]

    # Location targets: per finger a 3×2 basis Bᵢ and a function of the unknown poses.
    if reference is not None:
        if reference.n_fingers != n:
            raise InvalidInputError(f"reference has {reference.n_fingers} fingers, expected {n}")
        ref = [
            (
                fs.p_w.copy(),
                tangent_basis(fs.n_w),
                inv_pose(fs.T_wf),
            )
            for fs in reference.fingers
        ]
        T_ow_ref = inv_pose(reference.T_wo)
    else:
        nus = []
        for i in range(n):
            if nu_f_list is not None:
                nu = require_shape(nu_f_list[i], (3,), "nu_f", i)
            else:
                _, n_w, _ = contact_on_object(surface, T_wo0, T_wf_init[i][:3, 3], tips[i].radius_m)
                nu = tips[i].contact_direction(T_wf_init[i], n_w)
            nu = nu / np.linalg.norm(nu)
            nus.append((nu, tangent_basis(nu)))

    m = 6 * n + 6

    def unpack(x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
        T_o = exp_se3(S @ x[6 * n : 6 * n + k]) @ T_wo0
        T_fs = [exp_se3(x[6 * i : 6 * i + 6]) @ T_wf_init[i] for i in range(n)]
        return T_o, T_fs, x[6 * n + k :]

    def residual(x: np.ndarray) -> tuple[np.ndarray, dict[str, float], list]:
        T_o, T_fs, lam = unpack(x)
        r = np.empty(m)
        net = N @ lam + F_given + obj.F_g(T_o)
        gaps, moments, locs, contacts = [], [], [], []
        for i in range(n):
            p, nn, gap = contact_on_object(surface, T_o, T_fs[i][:3, 3], tips[i].radius_m)
            F = spring_wrench(T_wf0s[i], T_fs[i], Ks[i])
            mom = F[:3] - np.cross(p, F[3:])
            if reference is not None:
                p_ref, B, T_fw_ref = ref[i]
                x_tip = T_fs[i][:3, :3] @ (T_fw_ref[:3, :3] @ p_ref + T_fw_ref[:3, 3]) + T_fs[i][:3, 3]
                x_obj = T_o[:3, :3] @ (T_ow_ref[:3, :3] @ p_ref + T_ow_ref[:3, 3]) + T_o[:3, 3]
                loc = B.T @ (x_tip - x_obj)
                loc_scaled = kt * loc
            else:
                _, B = nus[i]
                loc = B.T @ tips[i].contact_direction(T_fs[i], nn)
                loc_scaled = kt * tips[i].radius_m * loc
            r[6 * i] = kt * gap
            r[6 * i + 1 : 6 * i + 4] = mom * r_scale[i]
            r[6 * i + 4 : 6 * i + 6] = loc_scaled
            net = net + F
            gaps.append(abs(gap))
            moments.append(float(np.linalg.norm(mom)))
            locs.append(float(np.abs(loc).max()))
            contacts.append((p, nn, F))
        r[6 * n : 6 * n + 3] = net[:3] * r_scale[0]
        r[6 * n + 3 :] = net[3:]
        norms = {
            "gap": max(gaps),
            "contact_moment": max(moments),
            "location": max(locs),
            "net_wrench": float(np.linalg.norm(net)),
        }
        return r, norms, contacts

    x = np.zeros(m)
    r, norms, contacts = residual(x)
    h = 1e-7
    iterations = 0
    while np.abs(r).max() >= tol:
        if iterations == max_iter:
            raise EquilibriumError(
                f"static equilibrium did not converge in {max_iter} Newton iterations "
                f"(scaled residual {np.abs(r).max():.3e} N; gap {norms['gap']:.2e} m, contact moment "
                f"{norms['contact_moment']:.2e} N·m, net wrench {norms['net_wrench']:.2e})",
                norms,
            )
        iterations += 1
        Jm = np.empty((m, m))
        for j in range(m):
            e = np.zeros(m)
            e[j] = h
            Jm[:, j] = (residual(x + e)[0] - residual(x - e)[0]) / (2 * h)
        U, sv, Vt = np.linalg.svd(Jm)
        if sv[-1] < ILL_POSED_RCOND * sv[0]:
            raise EquilibriumError(
                "static equilibrium is not isolated: the residual Jacobian is singular "
                f"(σ_min/σ_max = {sv[-1] / sv[0]:.1e}), e.g. a symmetry of the object that neither the "
                "contact places nor the loads pin (a sphere free to turn in place, a cylinder on a screw)",
                norms,
            )
        dx = -(Vt.T @ ((U.T @ r) / sv))
        step, r0 = 1.0, float(np.abs(r).max())
        while step > 1e-4:
            x_try = x + step * dx
            r_try, n_try, c_try = residual(x_try)
            if np.abs(r_try).max() < r0 or step <= 2e-4:
                break
            step *= 0.5
        x, r, norms, contacts = x_try, r_try, n_try, c_try
    T_o, T_fs, lam = unpack(x)
    fingers = [
        FingerState(
            T_was[i], T_af0s[i], T_fs[i], Ks[i], tips[i], contacts[i][0], contacts[i][1], contacts[i][2]
        )
        for i in range(n)
    ]
    state = GraspState(
        T_o, surface, obj.mass_kg, obj.com_o, obj.gravity_w, env, fingers, F_ext=N @ lam + F_given
    )
    return EquilibriumResult(state, norms, iterations)
