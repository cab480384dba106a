"""Checks that a task is physically possible, made before anything runs (no hand model needed).

* **The grip.** ``initial_grasp.grip_force_n`` must lie inside the controller's normal-force bounds, and
  the flexure deflection it causes, for a contact anywhere on the sensing cap, inside the flexure's range
  (the controller's deflection bound: ``max_rotation_rad``, ``max_translation_m`` per coordinate).
* **The simulated plant's time step.** Under the sim plant each control tick advances the plant by a whole
  number of steps, so the step can be no longer than the control period and must divide it. Whichever
  plant runs, the step must keep the flexures stable (below).
* **The contact softness.** MuJoCo replaces a contact time constant below two steps by two steps (its
  ``refsafe`` rule), so ``contact_solref_s`` must be at least 2·``timestep_s`` to mean what it says.

Stability of a flexure (docs/sim.md §Stability): the stiffness is an applied force, integrated explicitly;
the damping D = damping_s·K is integrated implicitly by ``implicitfast`` and ``implicit`` (and by ``Euler``
when it is joint damping, i.e. K diagonal), explicitly otherwise. D ∝ K, so each mode of the tip on its
flexure (anchor held) is an oscillator ẍ = −ω²x − damping_s·ω²ẋ with ω² an eigenvalue of M⁻¹K,
M = diag(I, I, I, m, m, m) the tip's inertia (:func:`qproll.task.model.tip_inertia`). One step of
semi-implicit Euler (velocity first, then position with the new velocity) is stable when

.. math::  ω²(h² − 2 c h) < 4 \\ \\text{(implicit damping)},\\qquad ω²(h² + 2 c h) < 4 \\ \\text{(explicit)},

c = damping_s, h = the step; undamped both are docs/sim.md's ω·h < 2. For ``RK4`` the step is stable when
|R(λh)| ≤ 1 for both roots λ of s² + cω²s + ω², R the method's amplification polynomial. The largest
stable step follows in closed form for Euler and by bisection for RK4.
"""

from __future__ import annotations

import math

import numpy as np

from qproll.task.model import tip_inertia
from qproll.task.schema import FingerConfig, TaskConfig

__all__ = ["check_physical", "flexure_step_limit", "grip_deflection", "max_stable_timestep"]

# Relative slack of the comparisons (a period of 1/500 s is not exactly 2 × 0.001 s in floating point).
_REL_TOL = 1e-9


def grip_deflection(finger: FingerConfig, force_n: float) -> np.ndarray:
    """The largest |deflection| per flexure coordinate (ω, v) [rad, m] under a normal force ``force_n``
    [N] at a contact anywhere on the sensing cap.

    A normal force f along −ν through the dome centre (ν the contact direction in {f0}) is the wrench
    (0, −fν), so X = −f (K⁻¹)₍:,v₎ ν. Over the cap (angle(ν, a) ≤ θ about the dome axis a) the largest
    |b·ν| of a row b is ‖b‖ cos(max(0, min(φ, π − φ) − θ)), φ = angle(b, a).
    """
    B = np.linalg.inv(finger.flexure.stiffness.K())[:, 3:]
    a = np.array(finger.fingertip.dome_axis)
    theta = finger.fingertip.cap_half_angle_rad
    out = np.zeros(6)
    for j, b in enumerate(B):
        norm = float(np.linalg.norm(b))
        if norm == 0.0:
            continue
        phi = math.acos(max(-1.0, min(1.0, float(b @ a) / norm)))
        out[j] = force_n * norm * math.cos(max(0.0, min(phi, math.pi - phi) - theta))
    return out


def _rk4_stable(lam: np.ndarray, h: float) -> bool:
    z = lam * h
    return bool(np.all(np.abs(1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24) <= 1.0 + 1e-12))


def max_stable_timestep(
    omega_rad_s: float, damping_s: float, integrator: str, implicit_damping: bool
) -> float:
    """The largest stable step [s] of the oscillator ẍ = −ω²x − damping_s·ω²ẋ under MuJoCo's
    ``integrator`` (``Euler``, ``implicitfast`` and ``implicit`` are semi-implicit Euler, with the damping
    implicit when ``implicit_damping``; ``RK4`` is explicit). See the module docstring."""
    w2, c = omega_rad_s**2, damping_s
    if integrator != "RK4":
        sign = 1.0 if implicit_damping else -1.0
        return sign * c + math.sqrt(c * c + 4.0 / w2)
    lam = np.roots([1.0, c * w2, w2]).astype(complex)
    lo, hi = 0.0, 2.0 / omega_rad_s
    while _rk4_stable(lam, hi):
        lo, hi = hi, 2.0 * hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _rk4_stable(lam, mid) else (lo, mid)
    return lo


def flexure_step_limit(finger: FingerConfig, integrator: str) -> tuple[float, float]:
    """(largest stable step [s], ω of the mode that sets it [rad/s]) of one finger's flexure."""
    K = finger.flexure.stiffness.K()
    # Euler integrates joint damping implicitly; a coupled K is damped by tendons, which it does not.
    implicit = integrator in ("implicitfast", "implicit") or (
        integrator == "Euler" and not np.any(K - np.diag(np.diag(K)))
    )
    s = 1.0 / np.sqrt(tip_inertia(finger.fingertip))
    omegas = np.sqrt(np.linalg.eigvalsh(s[:, None] * K * s[None, :]))
    limits = [max_stable_timestep(w, finger.flexure.damping_s, integrator, implicit) for w in omegas]
    k = int(np.argmin(limits))
    return limits[k], float(omegas[k])


def _grip_problems(task: TaskConfig) -> list[tuple[tuple, str]]:
    f = task.initial_grasp.grip_force_n
    loc = ("initial_grasp", "grip_force_n")
    nf = task.controller.normal_force
    problems = []
    if not nf.min_n <= f <= nf.max_n:
        problems.append(
            (
                loc,
                f"{f:g} N is outside the controller's normal-force bounds "
                f"[controller.normal_force.min_n, max_n] = [{nf.min_n:g}, {nf.max_n:g}] N",
            )
        )
    for i, finger in enumerate(task.hand.fingers):
        fx = finger.flexure
        limits = np.array([fx.max_rotation_rad] * 3 + [fx.max_translation_m] * 3)
        usage = grip_deflection(finger, f) / limits
        j = int(np.argmax(usage))
        if usage[j] > 1.0 + _REL_TOL:
            key, unit, scale = ("max_rotation_rad", "rad", 1.0) if j < 3 else ("max_translation_m", "mm", 1e3)
            problems.append(
                (
                    loc,
                    f"a {f:g} N grip deflects the flexure of finger {finger.name!r} by up to "
                    f"{usage[j] * limits[j] * scale:.3g} {unit} (for a contact on its sensing cap), beyond "
                    f"hand.fingers[{i}].flexure.{key} = {limits[j] * scale:g} {unit}: this flexure holds at "
                    f"most {f / usage[j]:.3g} N",
                )
            )
            break  # the first finger that cannot hold the grip says enough
    return problems


def _time_step_problems(task: TaskConfig) -> list[tuple[tuple, str]]:
    sim = task.plant.sim
    h = sim.timestep_s
    loc = ("plant", "sim", "timestep_s")
    problems = []
    if task.plant.kind == "sim":
        period = 1.0 / task.loop.rate_hz
        steps = period / h
        if steps < 1.0 - _REL_TOL:
            problems.append(
                (
                    loc,
                    f"{h:g} s is longer than the control period 1/loop.rate_hz = {period * 1e3:g} ms: "
                    f"every tick would advance the plant by a whole step, {h:g} s",
                )
            )
        elif abs(steps - round(steps)) > _REL_TOL * steps:
            problems.append(
                (
                    loc,
                    f"the control period 1/loop.rate_hz = {period * 1e3:g} ms is not a whole number of "
                    f"{h * 1e3:g} ms steps ({steps:.4g}): each tick would advance the plant by "
                    f"{round(steps) * h * 1e3:g} ms",
                )
            )
    for i, finger in enumerate(task.hand.fingers):
        h_max, omega = flexure_step_limit(finger, sim.integrator)
        if h > h_max * (1.0 + _REL_TOL):
            problems.append(
                (
                    loc,
                    f"{h:g} s is beyond the largest stable step of the flexure of finger {finger.name!r} "
                    f"under {sim.integrator}, {h_max * 1e3:.3g} ms: the flexure stiffness is integrated "
                    f"explicitly and its stiffest mode has ω = {omega:.4g} rad/s, damped by "
                    f"hand.fingers[{i}].flexure.damping_s = {finger.flexure.damping_s:g} s (docs/sim.md "
                    "§Stability: ω·dt < 2 undamped; the bound here is derived for the damped mode)",
                )
            )
            break  # as for the grip: the first finger says enough
    if sim.contact_solref_s < 2.0 * h * (1.0 - _REL_TOL):
        problems.append(
            (
                ("plant", "sim", "contact_solref_s"),
                f"{sim.contact_solref_s:g} s is shorter than two time steps (2 × plant.sim.timestep_s = "
                f"{2.0 * h:g} s): MuJoCo would use {2.0 * h:g} s instead, a softer contact",
            )
        )
    return problems


def check_physical(task: TaskConfig) -> None:
    """Raise :class:`ConfigError` listing every physically impossible setting (module docstring), each at
    its key path with the limit it breaks."""
    problems = _grip_problems(task) + _time_step_problems(task)
    if problems:
        raise task.errors(problems)
