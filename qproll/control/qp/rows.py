"""Linear expressions in the physics variables x that several tasks and limits share.

x = (θ̇, V_f1…V_fn, ζ, λ̇, Ḟ_1…Ḟ_n) (see :class:`~qproll.control.qp.params.Sizes`); V_o = Sζ, ω_rel,i = ω_fi − ω_o.
Each function returns the coefficient matrix of the expression (rows × n_x) for :class:`Params` ``P``.
The code is written for numpy arrays of floats *or* of casadi symbols (code generation traces it), so it
only slices, adds and multiplies.
"""

from __future__ import annotations

import numpy as np

from qproll.control.qp.params import Params
from qproll.mechanics.lie import skew

__all__ = ["fdot_force", "lambda_n", "lambda_n_rate", "normal_rate", "omega_rel", "zeros"]


def zeros(P: Params, shape: tuple[int, ...]) -> np.ndarray:
    """A zero array of the parameters' element type."""
    return np.zeros(shape, dtype=P.flat.dtype)


def omega_rel(P: Params, i: int, coef: np.ndarray) -> np.ndarray:
    """coef · (ω_fi − ω_o) as rows over x, for a coefficient matrix ``coef`` (r × 3)."""
    s = P.sizes
    out = zeros(P, (coef.shape[0], s.nx))
    out[:, s.wf(i)] = coef
    out[:, s.zeta] = -(coef @ P.S[:3])
    return out


def omega_o(P: Params, coef: np.ndarray) -> np.ndarray:
    """coef · ω_o = coef · (Sζ)_ω as rows over x."""
    s = P.sizes
    out = zeros(P, (coef.shape[0], s.nx))
    out[:, s.zeta] = coef @ P.S[:3]
    return out


def fdot_force(P: Params, i: int, coef: np.ndarray) -> np.ndarray:
    """coef · ḟ_i (force part of Ḟ_i) as rows over x."""
    out = zeros(P, (coef.shape[0], P.sizes.nx))
    out[:, P.sizes.fdot_force(i)] = coef
    return out


def normal_rate(P: Params, i: int) -> np.ndarray:
    """ṅ_i = ω_o × n_i + S_o,i C_i ω_rel,i (3 × n_x) (mechanics.md §2.1)."""
    return omega_o(P, -skew(P.nrm[i])) + omega_rel(P, i, P.S_o[i] @ P.C[i])


def lambda_n(P: Params, i: int):
    """λ_N,i = −n_i·f_i, the normal force pressing on the object [N]."""
    return -(P.nrm[i] @ P.f[i])


def lambda_n_rate(P: Params, i: int) -> np.ndarray:
    """λ̇_N,i = −(n·ḟ + f·ṅ) (1 × n_x) [N/s]: the normal itself turns (mechanics.md §4)."""
    return -(fdot_force(P, i, P.nrm[i][None, :]) + P.f[i][None, :] @ normal_rate(P, i))
