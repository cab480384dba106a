"""Rolling contact kinematics of a sphere fingertip on a smooth object (docs/mechanics.md §2).

World-vector form (§2.1): with ω_rel = ω_f − ω_o, the velocity of the contact point relative to both bodies
is u = C ω_rel, where (S_o + S_f)u = ω_rel × n, u ⟂ n, so C = −B A⁻¹ Bᵀ [n] with A = Bᵀ(S_o + S_f)B.
Parametrised form (§2.3): contact coordinates (u_o, u_f, ψ) with metric, curvature and torsion forms, in
the sign conventions of mechanics.md §2.3 (which differ from Montana's).
"""

from __future__ import annotations

import math

import numpy as np

from qproll.mechanics.errors import ContactError
from qproll.mechanics.lie import skew

__all__ = [
    "TANGENT_SEED_SWITCH",
    "basis_from_seed",
    "contact_point_rate",
    "fingertip_location_rate",
    "normal_rate",
    "object_location_rate",
    "parametrised_rates",
    "psi_matrix",
    "rolling_map",
    "tangent_basis",
]

# A relative curvature below this fraction of the fingertip curvature is a conforming contact [1].
CONFORMING_RTOL = 1e-9

TANGENT_SEED_SWITCH = 0.9
"""|n_x| from which :func:`tangent_basis` seeds t₁ with e_y instead of e_x (so the seed is never near n)."""


def tangent_basis(n: np.ndarray) -> np.ndarray:
    """A 3×2 orthonormal basis B = [t₁ t₂] of the plane ⟂ n, with t₁ × t₂ = n.

    t₁ is e_x projected onto the plane while |n_x| < :data:`TANGENT_SEED_SWITCH`, else e_y
    (:func:`basis_from_seed`).
    """
    # plain floats: this runs per finger per tick, and numpy's per-call cost dwarfs the arithmetic
    n0, n1, n2 = n.tolist() if isinstance(n, np.ndarray) and n.shape == (3,) else (n[0], n[1], n[2])
    seed = (1.0, 0.0, 0.0) if abs(n0) < TANGENT_SEED_SWITCH else (0.0, 1.0, 0.0)
    return basis_from_seed((n0, n1, n2), seed, math.sqrt)


def basis_from_seed(n, a, sqrt) -> np.ndarray:
    """[t₁ t₂] with t₁ = (a − (a·n)n)/‖a − (a·n)n‖ and t₂ = n × t₁, for a unit n and a seed a not along n.

    Plain arithmetic on the entries, so it serves floats and symbolic scalars alike (with the matching
    ``sqrt``): the compiled assembly picks the seed of :func:`tangent_basis` with its own branch and calls
    this. For a seed e_x or e_y the products with its zeros are exact, so floats give the same numbers as
    the projection written out.
    """
    n0, n1, n2 = n
    a0, a1, a2 = a
    d = a0 * n0 + a1 * n1 + a2 * n2
    x, y, z = a0 - d * n0, a1 - d * n1, a2 - d * n2
    s = sqrt(x * x + y * y + z * z)
    x, y, z = x / s, y / s, z / s
    return np.array([[x, n1 * z - n2 * y], [y, n2 * x - n0 * z], [z, n0 * y - n1 * x]])


def rolling_map(S_o: np.ndarray, S_f: np.ndarray, n: np.ndarray, finger: int | None = None) -> np.ndarray:
    """The rolling map C (3×3, [m]): contact-point velocity u = C(ω_f − ω_o) (mechanics.md §2.1, (K)).

    Args:
        S_o, S_f: shape operators of object and fingertip in world coordinates, each with its own outward
            normal [1/m].
        n: unit outward normal of the object at the contact (world).
        finger: index reported in a :class:`ContactError`.

    Raises:
        ContactError: A = Bᵀ(S_o + S_f)B is singular (a conforming contact).
    """
    B = tangent_basis(n)
    # plain floats for the 2×2 algebra: numpy scalars cost more than the arithmetic
    a00, a01, a10, a11 = (B.T @ (S_o + S_f) @ B).ravel().tolist()
    scale = max(abs(a00) + abs(a11), float(np.abs(S_f).max()), 1e-300)
    det = a00 * a11 - a01 * a10
    if abs(det) <= CONFORMING_RTOL * scale * scale:
        where = "" if finger is None else f" at finger {finger}"
        raise ContactError(
            f"conforming contact{where}: the relative curvature A = Bᵀ(S_o + S_f)B is singular "
            f"(det {det:.3e}); the rolling map C does not exist"
        )
    Ainv = np.array([[a11 / det, -a01 / det], [-a10 / det, a00 / det]])
    return -B @ Ainv @ B.T @ skew(n)


def contact_point_rate(p: np.ndarray, C: np.ndarray, V_o: np.ndarray, omega_f: np.ndarray) -> np.ndarray:
    """ṗ = v_o + ω_o × p + C(ω_f − ω_o) [m/s] (mechanics.md §2.1)."""
    return V_o[3:] + np.cross(V_o[:3], p) + C @ (omega_f - V_o[:3])


def normal_rate(
    n: np.ndarray, S_o: np.ndarray, C: np.ndarray, V_o: np.ndarray, omega_f: np.ndarray
) -> np.ndarray:
    """ṅ = ω_o × n + S_o C(ω_f − ω_o) [1/s] (mechanics.md §2.1)."""
    return np.cross(V_o[:3], n) + S_o @ (C @ (omega_f - V_o[:3]))


def object_location_rate(R_wo: np.ndarray, C: np.ndarray, omega_rel: np.ndarray) -> np.ndarray:
    """q̇_o = R_woᵀ C ω_rel: rate of the contact location in object coordinates [m/s]."""
    return R_wo.T @ (C @ omega_rel)


def fingertip_location_rate(R_wf: np.ndarray, C: np.ndarray, omega_rel: np.ndarray) -> np.ndarray:
    """q̇_f = R_wfᵀ C ω_rel: rate of the contact location in fingertip coordinates [m/s] (tactile)."""
    return R_wf.T @ (C @ omega_rel)


def psi_matrix(psi: float) -> np.ndarray:
    """R_ψ = [[cos ψ, sin ψ], [sin ψ, −cos ψ]]: fingertip-tangent → object-tangent coordinates (§2.3)."""
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, s], [s, -c]])


def parametrised_rates(
    M_o: np.ndarray,
    K_o: np.ndarray,
    T_o: np.ndarray,
    M_f: np.ndarray,
    K_f: np.ndarray,
    T_f: np.ndarray,
    psi: float,
    E_o: np.ndarray,
    n: np.ndarray,
    omega_rel: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Contact-coordinate rates (u̇_o, u̇_f, ψ̇) of the parametrised form (mechanics.md §2.3).

    (K_o + R_ψ K_f R_ψ) M_o u̇_o = E_oᵀ(ω_rel × n),  M_f u̇_f = R_ψ M_o u̇_o,
    ψ̇ = n·ω_rel − T_f M_f u̇_f − T_o M_o u̇_o.

    Args:
        M_o, K_o, T_o: metric [m], curvature form [1/m] and torsion form [1/m] of the object at u_o.
        M_f, K_f, T_f: the same for the fingertip at u_f (with the fingertip's own outward normal).
        psi: contact angle ψ from e₁ of the object to e₁ of the fingertip, about n [rad].
        E_o: 3×2 world-frame [e₁ e₂] of the object's parametrisation at the contact.
        n: object outward normal (world); omega_rel = ω_f − ω_o [rad/s].
    """
    Rpsi = psi_matrix(psi)
    A = K_o + Rpsi @ K_f @ Rpsi
    try:
        w_o = np.linalg.solve(A, E_o.T @ np.cross(omega_rel, n))  # = M_o u̇_o [m/s]
    except np.linalg.LinAlgError as exc:
        raise ContactError("conforming contact: K_o + R_ψ K_f R_ψ is singular") from exc
    w_f = Rpsi @ w_o
    psi_dot = float(n @ omega_rel - T_f @ w_f - T_o @ w_o)
    return np.linalg.solve(M_o, w_o), np.linalg.solve(M_f, w_f), psi_dot
