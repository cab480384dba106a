"""The start pose the desired motion is anchored on, averaged over the first vision frames of a run.

A pose feedback drives the *measured* pose onto T_des(t) = Φ(t) T_anchor, so a noisy anchor (one frame,
rotation noise σ per axis) shifts the whole trajectory by that frame's error: the steady tracking error
is the first frame's noise. Averaging N frames brings it to σ/√N.

The object moves while the frames come, so each frame k is carried back to the start with the object
displacement the controller predicted since then (D(t) = Π exp([V̂_o] Δt), spatial, D(t₀) = I):

.. math::  A_k = D(t_k)^{-1} T_{wo,k}, \\qquad D(t_k) \\approx \\exp(-[\\hat V_o]\\,(t - t_k))\\, D(t)

(t_k the frame's capture time, clamped to the start t₀: frames captured before the start need no
correction, the grasp was settling at rest). The anchor is the mean on SE(3) about the first frame,
T_anchor = exp((1/N) Σ_k log(A_k A_1⁻¹)^∧) A_1 — one Gauss–Newton step of the Karcher mean, exact to
O(σ²) for deviations of size σ.
"""

from __future__ import annotations

import math

import numpy as np

from qproll.mechanics import lie

__all__ = ["ANCHOR_FRAMES", "PoseAnchor"]

# Frames averaged: at 30 Hz and 30 ms latency the tenth arrives ~0.27 s into the run (on cylinder_spin and
# screw, 10 frames gave a tracking RMS of 1.1–1.5 mrad where 5 gave 1.1–3.2 and one 1.3–5.4).
ANCHOR_FRAMES = 10


class PoseAnchor:
    """Running SE(3) mean of the first ``n_frames`` vision poses, carried back to the start (module
    docstring). :meth:`reset` with the start frame, then :meth:`advance` every tick and :meth:`add` for
    each new frame until :attr:`active` is False."""

    def __init__(self, n_frames: int = ANCHOR_FRAMES):
        self.n_frames = n_frames
        self.count = 0
        self.t0 = 0.0
        self.t_frame = -math.inf  # capture time of the last frame taken [s]
        self._t = 0.0
        self._A1 = np.eye(4)
        self._D = np.eye(4)
        self._sum = np.zeros(6)

    @property
    def active(self) -> bool:
        return self.count < self.n_frames

    def reset(self, T_wo: np.ndarray, t_capture: float, t0: float) -> np.ndarray:
        """Start at time ``t0`` [s] with the frame ``T_wo`` captured at ``t_capture`` [s]; returns it."""
        self._A1 = np.array(T_wo, dtype=float)
        self._D = np.eye(4)
        self._sum[:] = 0.0
        self.count = 1
        self.t0 = self._t = t0
        self.t_frame = t_capture
        return self._A1.copy()

    def advance(self, V_o: np.ndarray, t: float) -> None:
        """The object moved with twist ``V_o`` [rad/s, m/s] (spatial) from the last call to time ``t``."""
        self._D = lie.exp_se3(V_o * (t - self._t)) @ self._D
        self._t = t

    def add(self, T_wo: np.ndarray, t_capture: float, V_o: np.ndarray) -> np.ndarray:
        """Take a new frame (captured at ``t_capture`` [s]; ``V_o`` the object's twist now); returns the
        anchor T_anchor averaged over the frames so far."""
        back = self._t - max(t_capture, self.t0)
        D_k = lie.exp_se3(-V_o * back) @ self._D
        A_k = lie.inv_pose(D_k) @ T_wo
        self._sum += lie.log_se3(A_k @ lie.inv_pose(self._A1))
        self.count += 1
        self.t_frame = t_capture
        return lie.exp_se3(self._sum / self.count) @ self._A1
