"""Quasistatic rate equations of a compliant rolling grasp (docs/mechanics.md §3, §5).

Ω_f&o z = D Ω_a V_a + β_ext, with unknowns z = (V_f1 … V_fn, ζ, λ̇) and, per finger i (mechanics.md §3.6):

    pure force (3):  (−P_i K_i + [f_i][C_i 0]) V_fi + [f_i][−[p_i] − C_i, I] S ζ = −P_i (K_i − W_i) V_ai
    rolling (3):     G_i V_fi − G_i S ζ = 0
    object (6):      Σ K_i V_fi − W_g S ζ − N λ̇ = Σ (K_i − W_i) V_ai + Ḟ

V_o = Sζ; for a free object S = I₆, there is no λ̇ and Ḟ = Ḟ_ext; with an environment joint
Ḟ_ext = Nλ̇ + Ḟ_axis and Ḟ = Ḟ_axis (§5). β_ext = [0_{6n}; Ḟ]. All twists are spatial, MR ordering.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qproll.mechanics.contact import (
    contact_point_rate,
    fingertip_location_rate,
    normal_rate,
    object_location_rate,
    rolling_map,
)
from qproll.mechanics.errors import InvalidInputError, SingularGraspError, require_finite
from qproll.mechanics.grasp import GraspState
from qproll.mechanics.lie import Ad, inv_pose, left_jacobian_se3_inv, log_se3, skew, wrench_matrix

__all__ = [
    "SINGULAR_RCOND",
    "FingerTerms",
    "RateSystem",
    "Rates",
    "assemble",
    "feedforward",
    "finger_terms",
    "forward_rates",
    "gravity_matrix",
    "object_map",
    "sigma_min",
]

SINGULAR_RCOND = 1e-11
"""Ω_f&o is treated as singular when σ_min < SINGULAR_RCOND · σ_max (its entries mix N/m, N and m)."""

_I3 = np.eye(3)


@dataclass
class FingerTerms:
    """Per-finger coefficients of the rate equations, world frame (mechanics.md §3).

    K: K_w = Ad_{T_f0w}ᵀ K J_l⁻¹(X) Ad_{T_f0w}; W: W(F_con); P = [I, −[p]] (3×6); G = [−[p], I] (3×6);
    C: rolling map [m]; S_o, S_f: shape operators [1/m]; p [m], n; f: force of F_con [N];
    X: flexure deflection [rad, m]; Ad_f0w: Ad_{T_f0w}.
    """

    K: np.ndarray
    W: np.ndarray
    P: np.ndarray
    G: np.ndarray
    C: np.ndarray
    S_o: np.ndarray
    S_f: np.ndarray
    p: np.ndarray
    n: np.ndarray
    f: np.ndarray
    X: np.ndarray
    Ad_f0w: np.ndarray


def finger_terms(state: GraspState, exact: bool = True) -> list[FingerTerms]:
    """The per-finger coefficients at ``state``; ``exact=False`` uses J_l⁻¹ := I in K_w (§3.1).

    S_o is evaluated at the state's contact point p_w (mapped to {o}); F_con is the state's (sensed)
    contact wrench, not recomputed from the flexure law.

    Raises:
        ContactError: a conforming contact (no rolling map), naming the finger.
    """
    R_o, t_o = state.T_wo[:3, :3], state.T_wo[:3, 3]
    out = []
    for i, fs in enumerate(state.fingers):
        T_f0w = inv_pose(fs.T_wa @ fs.T_af0)
        X = log_se3(T_f0w @ fs.T_wf)
        A = Ad(T_f0w)
        KA = fs.K_spr @ (left_jacobian_se3_inv(X) @ A if exact else A)
        p, n, F = fs.p_w, fs.n_w, fs.F_con
        P, G = _moment_and_velocity_selectors(p)
        S_o = R_o @ state.surface.shape_operator(R_o.T @ (p - t_o)) @ R_o.T
        S_f = fs.fingertip.shape_operator_world(n)
        C = rolling_map(S_o, S_f, n, finger=i)
        out.append(FingerTerms(A.T @ KA, wrench_matrix(F), P, G, C, S_o, S_f, p, n, F[3:], X, A))
    return out


def _moment_and_velocity_selectors(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """P = [I, −[p]] and G = [−[p], I] (3×6), written out (np.hstack costs more than the entries)."""
    a, b, c = p.tolist() if isinstance(p, np.ndarray) and p.shape == (3,) else (p[0], p[1], p[2])
    P = np.array([[1.0, 0.0, 0.0, 0.0, c, -b], [0.0, 1.0, 0.0, -c, 0.0, a], [0.0, 0.0, 1.0, b, -a, 0.0]])
    G = np.array([[0.0, c, -b, 1.0, 0.0, 0.0], [-c, 0.0, a, 0.0, 1.0, 0.0], [b, -a, 0.0, 0.0, 0.0, 1.0]])
    return P, G


def gravity_matrix(state: GraspState) -> np.ndarray:
    """W_g = [[[mg][c], −[mg]], [0, 0]]: Ḟ_g = W_g V_o for gravity at the COM c (mechanics.md §3.5)."""
    mg = skew(state.mass_kg * state.gravity_w)
    W_g = np.zeros((6, 6))
    W_g[:3, :3] = mg @ skew(state.com_w)
    W_g[:3, 3:] = -mg
    return W_g


@dataclass
class RateSystem:
    """Ω_f&o z = D Ω_a V_a + β_ext at one state (mechanics.md §3.6, §5).

    Layout: columns z = [V_f1 (6) … V_fn (6), ζ (k), λ̇ (6−k)]; rows per finger i: 3 pure-force rows then
    3 rolling rows, then 6 object rows. Use the slice helpers rather than raw offsets.

    Attributes:
        Omega_fo: 6(n+1) × 6(n+1). Omega_a: 6(n+1) × 6n, [blockdiag(K_i − W_i); (K_1 − W_1 … K_n − W_n)].
        D: 6(n+1) × 6(n+1), blockdiag([−P_1; 0], …, [−P_n; 0], I₆).
        S, N: environment twist and wrench bases. W_g: gravity matrix. terms: per-finger coefficients.
    """

    Omega_fo: np.ndarray
    Omega_a: np.ndarray
    D: np.ndarray
    S: np.ndarray
    N: np.ndarray
    W_g: np.ndarray
    terms: list[FingerTerms]

    @property
    def n_fingers(self) -> int:
        return len(self.terms)

    @property
    def k(self) -> int:
        """Object degrees of freedom (6 for a free object)."""
        return self.S.shape[1]

    @property
    def zeta_cols(self) -> slice:
        """Columns of ζ (V_o = Sζ)."""
        return slice(6 * self.n_fingers, 6 * self.n_fingers + self.k)

    @property
    def lambda_cols(self) -> slice:
        """Columns of λ̇ (support-wrench rate coordinates)."""
        return slice(6 * self.n_fingers + self.k, 6 * self.n_fingers + 6)

    @property
    def object_rows(self) -> slice:
        return slice(6 * self.n_fingers, 6 * self.n_fingers + 6)

    def rhs(self, V_a: np.ndarray, Fdot: np.ndarray | None = None) -> np.ndarray:
        """D Ω_a V_a + β_ext for stacked anchor twists V_a (6n) and Ḟ (Ḟ_ext or Ḟ_axis, 6)."""
        b = self.D @ (self.Omega_a @ V_a)
        if Fdot is not None:
            b[self.object_rows] += Fdot
        return b

    def singular_values(self) -> np.ndarray:
        return np.linalg.svd(self.Omega_fo, compute_uv=False)

    def solve(
        self, b: np.ndarray, least_squares: bool = False, rcond: float = SINGULAR_RCOND
    ) -> tuple[np.ndarray, float, bool]:
        """Solve Ω_f&o z = b; return (z, σ_min, singular).

        Raises:
            SingularGraspError: σ_min < rcond·σ_max, unless ``least_squares`` (then z is the min-norm
                least-squares solution).
        """
        U, s, Vt = np.linalg.svd(self.Omega_fo)
        smin = float(s[-1])
        if smin < rcond * s[0]:
            if not least_squares:
                raise SingularGraspError(
                    f"Ω_f&o is singular at this grasp: σ_min = {smin:.3e}, σ_min/σ_max = {smin / s[0]:.3e}; "
                    "e.g. all contacts collinear, a critical squeeze, or loads cancelling stiffness "
                    "(mechanics.md §3.6)",
                    sigma_min=smin,
                )
            keep = s >= rcond * s[0]
            return Vt[keep].T @ ((U[:, keep].T @ b) / s[keep]), smin, True
        return Vt.T @ ((U.T @ b) / s), smin, False

    @property
    def Pi(self) -> np.ndarray:
        """The seed's Π = [0 S] Ω_f&o⁻¹ (D): V_o = Π(Ω_a V_a + β_ext) (6 × 6(n+1)).

        The seed writes V_o = Π(Ω_a V_a − β_ext) with its Ḟ_ext = −(ours) (mechanics.md §3.6).
        """
        Z = np.linalg.solve(self.Omega_fo, self.D)
        return self.S @ Z[self.zeta_cols]


def assemble(state: GraspState, exact: bool = True, terms: list[FingerTerms] | None = None) -> RateSystem:
    """Build Ω_f&o, Ω_a and D at ``state`` (mechanics.md §3.6, with the environment columns of §5)."""
    if terms is None:
        terms = finger_terms(state, exact)
    n = len(terms)
    S, N = state.env.S, state.env.N
    k = S.shape[1]
    m = 6 * (n + 1)
    Om = np.zeros((m, m))
    Oa = np.zeros((m, 6 * n))
    D = np.zeros((m, m))
    W_g = gravity_matrix(state)
    zc = slice(6 * n, 6 * n + k)
    obj = slice(6 * n, m)
    for i, t in enumerate(terms):
        r, c = 6 * i, 6 * i
        fx = skew(t.f)
        # pure-force rows: P Ḟ + [f] ṗ = 0 with ṗ = G V_o + C(ω_f − ω_o)
        Om[r : r + 3, c : c + 6] = -t.P @ t.K
        Om[r : r + 3, c : c + 3] += fx @ t.C
        Vo_coef = np.empty((3, 6))
        Vo_coef[:, :3] = -fx @ (skew(t.p) + t.C)
        Vo_coef[:, 3:] = fx
        Om[r : r + 3, zc] = Vo_coef @ S
        # rolling rows: G (V_f − V_o) = 0
        Om[r + 3 : r + 6, c : c + 6] = t.G
        Om[r + 3 : r + 6, zc] = -t.G @ S
        # object rows
        Om[obj, c : c + 6] = t.K
        KW = t.K - t.W
        Oa[r : r + 6, c : c + 6] = KW
        Oa[obj, c : c + 6] = KW
        D[r : r + 3, r : r + 6] = -t.P
    Om[obj, zc] = -W_g @ S
    Om[obj, 6 * n + k :] = -N
    D[obj, obj] = np.eye(6)
    return RateSystem(Om, Oa, D, S, N, W_g, terms)


@dataclass
class Rates:
    """Solution of the rate equations for given anchor twists (the paper's Eq. 1).

    V_o: object twist (6); zeta: joint rate ζ (k); V_f: fingertip twists (n×6); Fdot: rates of the contact
    wrenches F_con (n×6); lambda_dot: support-wrench rate coordinates (6−k); Fdot_sup = Nλ̇;
    Fdot_ext = Nλ̇ + Ḟ_axis (free object: the given Ḟ_ext); p_dot, n_dot: contact point and normal rates
    (n×3); q_o_dot, q_f_dot: contact-location rates on the object {o} and the fingertip {f} (n×3);
    sigma_min: σ_min(Ω_f&o); singular: the least-squares branch was taken.
    """

    V_o: np.ndarray
    zeta: np.ndarray
    V_f: np.ndarray
    Fdot: np.ndarray
    lambda_dot: np.ndarray
    Fdot_sup: np.ndarray
    Fdot_ext: np.ndarray
    p_dot: np.ndarray
    n_dot: np.ndarray
    q_o_dot: np.ndarray
    q_f_dot: np.ndarray
    sigma_min: float
    singular: bool


def _stack_anchor_twists(V_a: np.ndarray, n: int) -> np.ndarray:
    V = require_finite(V_a, "anchor twists V_a").reshape(-1)
    if V.shape != (6 * n,):
        raise InvalidInputError(f"anchor twists V_a must have 6·{n} entries (n×6 or 6n), got {np.shape(V_a)}")
    return V


def forward_rates(
    state: GraspState,
    V_a: np.ndarray,
    Fdot: np.ndarray | None = None,
    exact: bool = True,
    least_squares: bool = False,
    rcond: float = SINGULAR_RCOND,
    system: RateSystem | None = None,
) -> Rates:
    """Predict every rate from the anchor twists V_a (n×6 or 6n, spatial) (mechanics.md §3.6, §5).

    Args:
        Fdot: for a free object Ḟ_ext (rate of the environment's wrench on the object); with an
            environment joint Ḟ_axis (rate of the joint-axis wrench). Default 0 [N·m/s, N/s].
        least_squares: on a singular Ω return the min-norm least-squares solution flagged
            ``singular=True`` instead of raising.

    Raises:
        SingularGraspError: Ω_f&o singular (σ_min attached).
    """
    sys_ = assemble(state, exact) if system is None else system
    n = sys_.n_fingers
    Va = _stack_anchor_twists(V_a, n)
    Fd = np.zeros(6) if Fdot is None else require_finite(Fdot, "Ḟ_ext / Ḟ_axis").reshape(6)
    z, smin, singular = sys_.solve(sys_.rhs(Va, Fd), least_squares, rcond)
    zeta = z[sys_.zeta_cols]
    lam = z[sys_.lambda_cols]
    V_o = sys_.S @ zeta
    V_f = z[: 6 * n].reshape(n, 6)
    Va2 = Va.reshape(n, 6)
    Fdots, pd, nd, qo, qf = (np.empty((n, k)) for k in (6, 3, 3, 3, 3))
    R_o = state.T_wo[:3, :3]
    for i, t in enumerate(sys_.terms):
        Fdots[i] = (t.K - t.W) @ Va2[i] - t.K @ V_f[i]
        omega_f = V_f[i, :3]
        pd[i] = contact_point_rate(t.p, t.C, V_o, omega_f)
        nd[i] = normal_rate(t.n, t.S_o, t.C, V_o, omega_f)
        qo[i] = object_location_rate(R_o, t.C, omega_f - V_o[:3])
        qf[i] = fingertip_location_rate(state.fingers[i].T_wf[:3, :3], t.C, omega_f - V_o[:3])
    Fsup = sys_.N @ lam
    Fext = Fsup + Fd if sys_.k < 6 else Fd
    return Rates(V_o, zeta, V_f, Fdots, lam, Fsup, Fext, pd, nd, qo, qf, smin, singular)


def _maps_to_zeta(sys_: RateSystem, rcond: float) -> tuple[np.ndarray, np.ndarray, float]:
    """(M, E, σ_min) with ζ = M V_a + E Ḟ: M = [0 I 0] Ω⁻¹ D Ω_a (k × 6n), E = [0 I 0] Ω⁻¹ [0; I₆]."""
    s = sys_.singular_values()
    if s[-1] < rcond * s[0]:
        raise SingularGraspError(
            f"Ω_f&o is singular at this grasp (σ_min = {s[-1]:.3e}); the object map does not exist",
            sigma_min=float(s[-1]),
        )
    n = sys_.n_fingers
    rhs = np.zeros((6 * (n + 1), 6 * n + 6))
    rhs[:, : 6 * n] = sys_.D @ sys_.Omega_a
    rhs[sys_.object_rows, 6 * n :] = np.eye(6)
    Z = np.linalg.solve(sys_.Omega_fo, rhs)[sys_.zeta_cols]
    return Z[:, : 6 * n], Z[:, 6 * n :], float(s[-1])


def object_map(state: GraspState, exact: bool = True, rcond: float = SINGULAR_RCOND) -> np.ndarray:
    """The 6×6n map from stacked anchor twists to the object twist at Ḟ = 0: V_o = object_map · V_a.

    Equals the seed's Π Ω_a (mechanics.md §3.6); with an environment joint its range is range(S).
    """
    sys_ = assemble(state, exact)
    return sys_.S @ _maps_to_zeta(sys_, rcond)[0]


def feedforward(
    state: GraspState | None,
    V_o_des: np.ndarray,
    J: np.ndarray | None = None,
    Fdot_ext: np.ndarray | None = None,
    exact: bool = True,
    rcond: float = SINGULAR_RCOND,
    system: RateSystem | None = None,
) -> np.ndarray:
    """The paper's minimum-norm feedforward (mechanics.md §4).

    With ``J=None`` return stacked anchor twists V_a (6n) of least ‖V_a‖ whose forward prediction is
    V_o_des. With J (6n × n_q, stacked spatial anchor Jacobians, V_a = Jθ̇) return joint rates
    θ̇ = (M J)⁺(ζ_des − E Ḟ), where ζ = M V_a + E Ḟ is the forward map and ζ_des = S⁺ V_o_des (for a
    free object ζ = V_o; this is θ̇ = (ΠΩ_aJ)⁺(V_o* + Πβ_ext) in the seed's sign of Ḟ_ext).

    Args:
        Fdot_ext: Ḟ_ext for a free object, Ḟ_axis with an environment joint (default 0).
        system: the rate system at the state if already built (:func:`assemble`); then ``state`` and
            ``exact`` are unused.
    """
    if system is None:
        if state is None:
            raise InvalidInputError("feedforward needs the grasp state or its rate system")
        system = assemble(state, exact)
    sys_ = system
    M, E, _ = _maps_to_zeta(sys_, rcond)
    Vd = require_finite(V_o_des, "desired object twist V_o_des").reshape(6)
    zeta_des = np.linalg.lstsq(sys_.S, Vd, rcond=None)[0] if sys_.k < 6 else Vd
    if Fdot_ext is not None:
        zeta_des = zeta_des - E @ require_finite(Fdot_ext, "Ḟ_ext").reshape(6)
    if J is None:
        return np.linalg.pinv(M) @ zeta_des
    Jm = require_finite(J, "anchor Jacobian J")
    if Jm.ndim != 2 or Jm.shape[0] != M.shape[1]:
        raise InvalidInputError(f"anchor Jacobian J must be {M.shape[1]} × n_q, got {Jm.shape}")
    return np.linalg.pinv(M @ Jm) @ zeta_des


def sigma_min(state: GraspState, exact: bool = True) -> float:
    """Smallest singular value of Ω_f&o at ``state`` (for monitoring near-singular grasps, §3.6)."""
    return float(assemble(state, exact).singular_values()[-1])
