"""Exceptions and input checks shared by every part of qproll.

Every check names the quantity (and the finger, where there is one) so that a bad input is reported at the
boundary where it entered, never as a silent NaN further down.
"""

from __future__ import annotations

import numpy as np


class QprollError(Exception):
    """Base class of qproll's own errors."""


class InvalidInputError(QprollError, ValueError):
    """A quantity handed to qproll is malformed (NaN, wrong shape, not a rotation, not SPD, ...)."""


class SingularGraspError(QprollError, np.linalg.LinAlgError):
    """The quasistatic rate equations have no unique solution at this grasp (σ_min(Ω) too small)."""

    def __init__(self, message: str, sigma_min: float = 0.0):
        super().__init__(message)
        self.sigma_min = sigma_min


class ContactError(QprollError, ValueError):
    """A fingertip is not in contact with the object where the model needs it to be."""


def _where(finger: int | None) -> str:
    return "" if finger is None else f" of finger {finger}"


def require_finite(x: np.ndarray, name: str, finger: int | None = None) -> np.ndarray:
    """Return ``x`` as a float array, raising :class:`InvalidInputError` on NaN or inf."""
    a = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(a)):
        raise InvalidInputError(f"{name}{_where(finger)} contains NaN or inf: {a!r}")
    return a


def require_shape(x: np.ndarray, shape: tuple[int, ...], name: str, finger: int | None = None):
    """Return ``x`` as a finite float array of the given shape."""
    a = require_finite(x, name, finger)
    if a.shape != shape:
        raise InvalidInputError(f"{name}{_where(finger)} has shape {a.shape}, expected {shape}")
    return a


def require_rotation(R: np.ndarray, name: str, finger: int | None = None, tol: float = 1e-6):
    """Check that ``R`` is a proper rotation matrix (orthonormal, det = +1) to ``tol``."""
    R = require_shape(R, (3, 3), name, finger)
    err = np.abs(R.T @ R - np.eye(3)).max()
    if err > tol or np.linalg.det(R) < 0.0:
        raise InvalidInputError(
            f"{name}{_where(finger)} is not a rotation matrix (|RᵀR − I| = {err:.2e}, "
            f"det = {np.linalg.det(R):.6f})"
        )
    return R


def require_pose(T: np.ndarray, name: str, finger: int | None = None, tol: float = 1e-6):
    """Check that ``T`` is a homogeneous transform in SE(3)."""
    T = require_shape(T, (4, 4), name, finger)
    require_rotation(T[:3, :3], f"rotation of {name}", finger, tol)
    if np.abs(T[3] - np.array([0.0, 0.0, 0.0, 1.0])).max() > tol:
        raise InvalidInputError(f"{name}{_where(finger)} has last row {T[3]}, expected [0 0 0 1]")
    return T


def require_spd(K: np.ndarray, name: str, finger: int | None = None, rtol: float = 1e-12):
    """Check that ``K`` is symmetric positive definite."""
    K = require_finite(K, name, finger)
    if K.ndim != 2 or K.shape[0] != K.shape[1]:
        raise InvalidInputError(f"{name}{_where(finger)} must be square, has shape {K.shape}")
    scale = max(np.abs(K).max(), 1e-300)
    if np.abs(K - K.T).max() > 1e-9 * scale:
        raise InvalidInputError(f"{name}{_where(finger)} is not symmetric")
    w = np.linalg.eigvalsh(0.5 * (K + K.T))
    if w.min() <= rtol * w.max():
        raise InvalidInputError(
            f"{name}{_where(finger)} is not positive definite (eigenvalues {np.round(w, 9)})"
        )
    return K
