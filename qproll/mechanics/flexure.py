"""The 6-dof flexure between a finger's anchor and its fingertip (docs/mechanics.md §3.1).

Spring law in the rest frame {f0} (rigidly attached to the anchor, T_wf0 = T_wa T_af0):
F^f0 = −K X with X = log(T_f0w T_wf)^∨, and in world coordinates F_spr = Ad_{T_f0w}ᵀ F^f0, the wrench the
flexure applies to the fingertip. K (K_spr) is the 6×6 SPD stiffness in {f0} coordinates, MR ordering
(rotational block first) [N·m/rad, N/m].
"""

from __future__ import annotations

import numpy as np

from qproll.mechanics.lie import Ad, inv_pose, left_jacobian_se3_inv, log_se3, wrench_matrix

__all__ = ["deflection", "spring_wrench", "spring_wrench_rate", "world_stiffness"]


def deflection(T_wf0: np.ndarray, T_wf: np.ndarray) -> np.ndarray:
    """X = log(T_f0w T_wf)^∨ = (ω, v): exponential coordinates of the deflection [rad, m]."""
    return log_se3(inv_pose(T_wf0) @ T_wf)


def spring_wrench(T_wf0: np.ndarray, T_wf: np.ndarray, K_spr: np.ndarray) -> np.ndarray:
    """F_spr = Ad_{T_f0w}ᵀ(−K X): world wrench of the flexure on the fingertip [N·m, N] (§3.1)."""
    T_f0w = inv_pose(T_wf0)
    X = log_se3(T_f0w @ T_wf)
    return Ad(T_f0w).T @ (-(K_spr @ X))


def world_stiffness(T_wf0: np.ndarray, T_wf: np.ndarray, K_spr: np.ndarray, exact: bool = True) -> np.ndarray:
    """K_w = Ad_{T_f0w}ᵀ K J_l⁻¹(X) Ad_{T_f0w} (6×6, world) (mechanics.md §3.1 (S)).

    ``exact=False`` replaces J_l⁻¹ by I (the small-deflection congruence; error of order ‖X‖, O2). With
    J_l⁻¹ kept, K_w is not symmetric.
    """
    T_f0w = inv_pose(T_wf0)
    A = Ad(T_f0w)
    if not exact:
        return A.T @ K_spr @ A
    X = log_se3(T_f0w @ T_wf)
    return A.T @ K_spr @ left_jacobian_se3_inv(X) @ A


def spring_wrench_rate(
    T_wf0: np.ndarray,
    T_wf: np.ndarray,
    K_spr: np.ndarray,
    V_a: np.ndarray,
    V_f: np.ndarray,
    exact: bool = True,
) -> np.ndarray:
    """Ḟ_spr = (K_w − W(F_spr))V_a − K_w V_f for spatial twists V_a (anchor) and V_f (tip) (§3.1 (S)).

    The −W(F)V_a term is the transport of a wrench carried along with the anchor, −ad_{V_a}ᵀ F.
    [N·m/s, N/s]
    """
    F = spring_wrench(T_wf0, T_wf, K_spr)
    K_w = world_stiffness(T_wf0, T_wf, K_spr, exact)
    return (K_w - wrench_matrix(F)) @ V_a - K_w @ V_f
