"""Rolling contact kinematics: oracles O4, O5, O6 of mechanics.md §6 and FD checks of the rates."""

from __future__ import annotations

import math

import numpy as np
import pytest

from qproll.mechanics import lie
from qproll.mechanics.contact import (
    contact_point_rate,
    fingertip_location_rate,
    normal_rate,
    object_location_rate,
    parametrised_rates,
    rolling_map,
)
from qproll.mechanics.errors import ContactError
from qproll.mechanics.surfaces import (
    Cylinder,
    Ellipsoid,
    Plane,
    Sphere,
    contact_on_object,
    curvature_form,
    metric,
    shape_operator_world,
    torsion_form,
)

R_TIP = 0.0127
O4_TOL = 1e-7  # [m] after 1 s at dt = 1 ms (mechanics.md O4)
O5_TOL = 1e-8  # [m] centre return after one orbit
O6_TOL = 1e-7  # [1] contact coordinates against geometry
FD_TOL = 1e-8  # [m/s] central differences h = 1e-6 s


def S_tip(n):
    return (np.eye(3) - np.outer(n, n)) / R_TIP


def test_ball_on_ground():
    """§2.1 sanity check: n = ẑ, ω_f = ωŷ ⇒ u = rω x̂."""
    n = np.array([0.0, 0, 1])
    C = rolling_map(np.zeros((3, 3)), S_tip(n), n)
    assert np.allclose(C @ np.array([0, 2.0, 0]), [2.0 * R_TIP, 0, 0], atol=1e-15)


@pytest.mark.parametrize("Rk", [0.03, 0.1])
def test_special_cases(Rk, rng):
    """§2.2: sphere u = rR/(R+r)(ω×n); cylinder: circumferential rR/(R+r), axial r."""
    n = np.array([0.6, 0.0, 0.8])
    w = rng.normal(size=3)
    S_sph = (np.eye(3) - np.outer(n, n)) / Rk
    C = rolling_map(S_sph, S_tip(n), n)
    assert np.allclose(C @ w, R_TIP * Rk / (Rk + R_TIP) * np.cross(w, n), atol=1e-15)
    n = np.array([1.0, 0, 0])
    a = np.array([0, 0, 1.0])
    S_cyl = (np.eye(3) - np.outer(n, n) - np.outer(a, a)) / Rk
    u = rolling_map(S_cyl, S_tip(n), n) @ w
    e_th = np.cross(a, n)
    assert abs(u @ e_th - R_TIP * Rk / (Rk + R_TIP) * np.cross(w, n) @ e_th) < 1e-15
    assert abs(u @ a - R_TIP * np.cross(w, n) @ a) < 1e-15
    assert abs(u @ n) < 1e-15


def test_conforming_contact_raises():
    n = np.array([0.0, 0, 1])
    with pytest.raises(ContactError, match="conforming contact at finger 2"):
        rolling_map(-S_tip(n), S_tip(n), n, finger=2)


def rolling_setup(surface, rng, c_o):
    """An object pose, a fingertip touching the object at the closest point to c_o, and twists."""
    T_wo = lie.make_pose(lie.exp_so3(rng.normal(size=3)), rng.normal(size=3) * 0.05)
    q = surface.closest_point(c_o)
    n_o = surface.normal(q)
    c_w = T_wo[:3, :3] @ (q + R_TIP * n_o) + T_wo[:3, 3]
    T_wf = lie.make_pose(lie.exp_so3(rng.normal(size=3)), c_w)
    V_o = np.concatenate([rng.normal(size=3) * 0.5, rng.normal(size=3) * 0.02])
    omega_f = rng.normal(size=3) * 1.0
    return T_wo, T_wf, V_o, omega_f


def rolling_rhs(surface, T_wo, R_wf, c_f, q_o, V_o, omega_f):
    """World-form rates of the tip centre, q_o and q_f under rolling (mechanics.md §2.1)."""
    R_o = T_wo[:3, :3]
    p = R_o @ q_o + T_wo[:3, 3]
    n = R_o @ surface.normal(q_o)
    C = rolling_map(R_o @ surface.shape_operator(q_o) @ R_o.T, S_tip(n), n)
    w_rel = omega_f - V_o[:3]
    # tip twist from rolling: v_f + ω_f × p = v_o + ω_o × p
    v_f = V_o[3:] + np.cross(V_o[:3] - omega_f, p)
    c_dot = v_f + np.cross(omega_f, c_f)
    return c_dot, object_location_rate(R_o, C, w_rel), fingertip_location_rate(R_wf, C, w_rel)


def integrate_rolling(surface, T_wo0, T_wf0, V_o, omega_f, t_end, dt, q_f0=None):
    """RK4 of (c_f, q_o, q_f); object pose and tip rotation are exact exponentials of constant twists."""
    q_o = surface.closest_point(lie.inv_pose(T_wo0)[:3, :3] @ T_wf0[:3, 3] + lie.inv_pose(T_wo0)[:3, 3])
    c = T_wf0[:3, 3].copy()
    p0 = T_wo0[:3, :3] @ q_o + T_wo0[:3, 3]
    q_f = T_wf0[:3, :3].T @ (p0 - c)
    R_f0 = T_wf0[:3, :3]

    def poses(t):
        return lie.exp_se3(t * V_o) @ T_wo0, lie.exp_so3(t * omega_f) @ R_f0

    def f(t, y):
        T_wo, R_f = poses(t)
        a, b, d = rolling_rhs(surface, T_wo, R_f, y[:3], y[3:6], V_o, omega_f)
        return np.concatenate([a, b, d])

    y = np.concatenate([c, q_o, q_f])
    steps = round(t_end / dt)
    for k in range(steps):
        t = k * dt
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    T_wo, R_f = poses(steps * dt)
    return y, T_wo, R_f


O4_CASES = {
    "plane": (Plane(), np.array([0.01, 0.02, 0.03])),
    "cylinder": (Cylinder(0.03), np.array([0.05, 0.01, 0.0])),
    "sphere": (Sphere(0.04), np.array([0.03, 0.02, 0.04])),
    "ellipsoid": (Ellipsoid([0.05, 0.04, 0.035]), np.array([0.05, 0.02, 0.03])),
}


@pytest.mark.parametrize("name", list(O4_CASES))
def test_O4_rolling_integration_matches_geometry(name):
    surface, c_o = O4_CASES[name]
    rng = np.random.default_rng(7)
    T_wo0, T_wf0, V_o, omega_f = rolling_setup(surface, rng, c_o)
    y, T_wo, R_f = integrate_rolling(surface, T_wo0, T_wf0, V_o, omega_f * 2.0, 1.0, 1e-3)
    c, q_o, q_f = y[:3], y[3:6], y[6:]
    p_w, n_w, gap = contact_on_object(surface, T_wo, c, R_TIP)
    q_geom = lie.inv_pose(T_wo)[:3, :3] @ p_w + lie.inv_pose(T_wo)[:3, 3]
    moved = np.linalg.norm(q_geom - surface.closest_point(c_o))
    assert moved > 5e-3, f"the contact actually rolled ({moved:.3e} m)"
    assert np.linalg.norm(q_o - q_geom) < O4_TOL, f"O4 q_o error {np.linalg.norm(q_o - q_geom):.2e}"
    assert abs(gap) < O4_TOL, f"O4 gap {gap:.2e}"
    q_f_geom = -R_TIP * (R_f.T @ n_w)
    assert np.linalg.norm(q_f - q_f_geom) < O4_TOL, "O4 q_f error"


def test_O5_sphere_around_sphere():
    """r rolled once around a fixed R = 2r along the equator: 1 + R/r = 3 turns, back at the start."""
    Rk = 2 * R_TIP
    surface = Sphere(Rk)
    T_wf0 = lie.make_pose(np.eye(3), np.array([Rk + R_TIP, 0, 0]))
    Om = 2.0
    period = 2 * math.pi * (Rk + R_TIP) / (R_TIP * Om)
    y, _, R_f = integrate_rolling(
        surface, np.eye(4), T_wf0, np.zeros(6), np.array([0, 0, Om]), period, period / 4000
    )
    assert np.linalg.norm(y[:3] - T_wf0[:3, 3]) < O5_TOL, "O5 centre returns"
    assert Om * period / (2 * math.pi) == pytest.approx(1 + Rk / R_TIP, rel=1e-14)
    assert np.linalg.norm(R_f - np.eye(3)) < 1e-12, "3 whole turns"
    assert np.linalg.norm(y[6:] - np.array([-R_TIP, 0, 0])) < O5_TOL, "O5 tip location returns"
    # half an orbit: the centre is opposite
    y, _, _ = integrate_rolling(
        surface, np.eye(4), T_wf0, np.zeros(6), np.array([0, 0, Om]), period / 2, period / 4000
    )
    assert np.linalg.norm(y[:3] + T_wf0[:3, 3]) < O5_TOL


@pytest.mark.parametrize("Rk", [0.04, 0.025])
def test_O6_parametrised_form_with_torsion(Rk):
    """Integrate (u_o, u_f, ψ) of §2.3 on a sphere object (T ≠ 0) against the world-form geometry."""
    obj, tip = Sphere(Rk), Sphere(R_TIP)
    T_wo0 = lie.make_pose(lie.exp_so3(np.array([0.2, -0.1, 0.3])), np.array([0.01, 0.02, 0.0]))
    q0 = Rk * np.array([math.cos(0.4) * math.cos(0.2), math.cos(0.4) * math.sin(0.2), math.sin(0.4)])
    n0 = T_wo0[:3, :3] @ (q0 / Rk)
    c0 = T_wo0[:3, :3] @ q0 + T_wo0[:3, 3] + R_TIP * n0
    T_wf0 = lie.make_pose(lie.exp_so3(np.array([0.5, 0.3, -0.2])), c0)
    V_o = np.array([0.3, -0.2, 0.4, 0.01, 0.0, -0.02])
    omega_f = np.array([-0.5, 1.0, 0.7])

    def geometry(T_wo, R_f, c):
        """(u_o, u_f, ψ) measured from poses."""
        p, n, _ = contact_on_object(obj, T_wo, c, R_TIP)
        q_o = lie.inv_pose(T_wo)[:3, :3] @ p + lie.inv_pose(T_wo)[:3, 3]
        q_f = R_f.T @ (p - c)
        u_o, u_f = obj.coordinates(q_o), tip.coordinates(q_f)
        e1o = T_wo[:3, :3] @ obj.parametrisation(u_o)[1]
        e1f = R_f @ tip.parametrisation(u_f)[1]
        e1o /= np.linalg.norm(e1o)
        e1f /= np.linalg.norm(e1f)
        return u_o, u_f, math.atan2(np.cross(e1o, e1f) @ n, e1o @ e1f)

    u_o, u_f, psi = geometry(T_wo0, T_wf0[:3, :3], c0)

    def f(t, y):
        T_wo = lie.exp_se3(t * V_o) @ T_wo0
        R_o = T_wo[:3, :3]
        uo, uf, ps = y[:2], y[2:4], y[4]
        _, x1, x2, *_ = obj.parametrisation(uo)
        E_o = R_o @ np.stack([x1 / np.linalg.norm(x1), x2 / np.linalg.norm(x2)], axis=1)
        n = np.cross(E_o[:, 0], E_o[:, 1])
        du_o, du_f, dpsi = parametrised_rates(
            metric(obj, uo),
            curvature_form(obj, uo),
            torsion_form(obj, uo),
            metric(tip, uf),
            curvature_form(tip, uf),
            torsion_form(tip, uf),
            ps,
            E_o,
            n,
            omega_f - V_o[:3],
        )
        return np.concatenate([du_o, du_f, [dpsi]])

    y = np.array([*u_o, *u_f, psi])
    dt, t_end = 1e-3, 0.5
    for k in range(round(t_end / dt)):
        t = k * dt
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    yw, T_wo, R_f = integrate_rolling(obj, T_wo0, T_wf0, V_o, omega_f, t_end, dt)
    g_uo, g_uf, g_psi = geometry(T_wo, R_f, yw[:3])
    assert np.linalg.norm(y[:2] - g_uo) < O6_TOL, f"O6 u_o {np.abs(y[:2] - g_uo).max():.2e}"
    assert np.linalg.norm(y[2:4] - g_uf) < O6_TOL, "O6 u_f"
    dpsi = (y[4] - g_psi + math.pi) % (2 * math.pi) - math.pi
    assert abs(dpsi) < O6_TOL, f"O6 ψ {dpsi:.2e}"
    assert np.linalg.norm(y[:2] - u_o) > 0.05, "the contact moved"


@pytest.mark.parametrize("name", list(O4_CASES))
def test_contact_rates_fd(name):
    """ṗ, ṅ, q̇_o, q̇_f against central differences of the geometric contact under a rolling motion."""
    surface, c_o = O4_CASES[name]
    rng = np.random.default_rng(11)
    T_wo, T_wf, V_o, omega_f = rolling_setup(surface, rng, c_o)
    p, n, _ = contact_on_object(surface, T_wo, T_wf[:3, 3], R_TIP)
    q = lie.inv_pose(T_wo)[:3, :3] @ p + lie.inv_pose(T_wo)[:3, 3]
    S_o = shape_operator_world(surface, T_wo, q)
    C = rolling_map(S_o, S_tip(n), n)
    V_f = np.concatenate([omega_f, V_o[3:] + np.cross(V_o[:3] - omega_f, p)])

    def at(t):
        To, Tf = lie.exp_se3(t * V_o) @ T_wo, lie.exp_se3(t * V_f) @ T_wf
        pp, nn, _ = contact_on_object(surface, To, Tf[:3, 3], R_TIP)
        return (
            pp,
            nn,
            lie.inv_pose(To)[:3, :3] @ pp + lie.inv_pose(To)[:3, 3],
            Tf[:3, :3].T @ (pp - Tf[:3, 3]),
        )

    h = 1e-6
    plus, minus = at(h), at(-h)
    fd = [(a - b) / (2 * h) for a, b in zip(plus, minus, strict=True)]
    w_rel = omega_f - V_o[:3]
    assert np.abs(fd[0] - contact_point_rate(p, C, V_o, omega_f)).max() < FD_TOL, "ṗ"
    assert np.abs(fd[1] - normal_rate(n, S_o, C, V_o, omega_f)).max() < FD_TOL * 100, "ṅ"
    assert np.abs(fd[2] - object_location_rate(T_wo[:3, :3], C, w_rel)).max() < FD_TOL, "q̇_o"
    assert np.abs(fd[3] - fingertip_location_rate(T_wf[:3, :3], C, w_rel)).max() < FD_TOL, "q̇_f"
