"""Static equilibrium, and the rate model checked against it: central differences of equilibria solved at
two nearby anchor configurations (rolling without slip from the base state) against the Ω prediction;
oracle O12 (integrating the rate model keeps the static residuals at O(dt²))."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.mechanics import lie
from qproll.mechanics.equilibrium import EquilibriumError, anchors_for_grip, static_equilibrium
from qproll.mechanics.grasp import EnvironmentJoint, grasp_from_poses
from qproll.mechanics.rates import forward_rates
from qproll.mechanics.surfaces import Cylinder, Ellipsoid, Fingertip, Sphere

from .conftest import K_DIAG, random_pose, random_spd

STATIC_TOL = {"gap": 1e-13, "contact_moment": 1e-12, "location": 1e-12, "net_wrench": 1e-11}
FD_RTOL = 1e-7  # Ω prediction vs central differences of equilibria, h = 1e-5 (error O(h²))


def solve_like(state, T_wa_list, **kw):
    fs = state.fingers
    return static_equilibrium(
        state.T_wo,
        state.surface,
        T_wa_list,
        [f.T_af0 for f in fs],
        [f.K_spr for f in fs],
        [f.fingertip for f in fs],
        mass_kg=state.mass_kg,
        com_o=state.com_o,
        gravity_w=state.gravity_w,
        env=state.env,
        T_wf_guess=[f.T_wf for f in fs],
        **kw,
    )


def grasp_case(name):
    rng = np.random.default_rng(21)
    tip = Fingertip()
    qs = [np.array([np.cos(a), np.sin(a), 0.2]) for a in (0.1, 2.2, 4.1)]
    Ks = [random_spd(rng) for _ in range(3)]
    T_af0 = [random_pose(rng, 0.02) for _ in range(3)]
    if name == "free sphere, gravity":
        return anchors_for_grip(
            random_pose(rng, 0.05),
            Sphere(0.04),
            qs,
            tip,
            Ks,
            T_af0,
            [2.0, 3.0, 2.5],
            mass_kg=0.1,
            com_o=np.array([0.004, -0.002, 0.001]),
        ), {}
    if name == "free ellipsoid, F_ext":
        F_ext = np.array([0.01, -0.02, 0.005, 0.3, -0.2, 0.4])
        return anchors_for_grip(
            random_pose(rng, 0.05),
            Ellipsoid([0.05, 0.04, 0.03]),
            qs,
            tip,
            Ks,
            T_af0,
            3.0,
            mass_kg=0.05,
            F_ext=F_ext,
        ), {"F_ext": F_ext}
    if name == "cylinder on hinge, axis torque":
        env = EnvironmentJoint("hinge", axis_w=np.array([0.1, 0.0, 1.0]), point_w=np.array([0.01, 0.0, 0.0]))
        F_axis = 0.02 * np.concatenate([env.axis_w, np.cross(env.point_w, env.axis_w)])
        state = anchors_for_grip(
            np.eye(4),
            Cylinder(0.03, -0.05, 0.05),
            qs,
            tip,
            Ks,
            T_af0,
            2.0,
            mass_kg=0.1,
            com_o=np.array([0.002, 0, 0.01]),
            env=env,
            F_axis=F_axis,
        )
        return state, {"F_axis": F_axis}
    env = EnvironmentJoint("screw", axis_w=np.array([0, 0, 1.0]), pitch_m_per_rad=0.002)
    return anchors_for_grip(np.eye(4), Cylinder(0.03), qs, tip, Ks, T_af0, 2.0, mass_kg=0.1, env=env), {}


CASES = ["free sphere, gravity", "free ellipsoid, F_ext", "cylinder on hinge, axis torque", "screw"]


@pytest.mark.parametrize("name", CASES)
def test_anchors_for_grip_is_an_equilibrium(name):
    state, _ = grasp_case(name)
    assert np.abs(state.net_wrench).max() < 1e-12
    assert state.contact_moment_residuals().max() < 1e-14
    assert np.abs(state.gaps()).max() < 1e-15
    if state.env.k < 6:
        # along the joint the environment carries exactly the requested axis wrench (none for the screw)
        F_axis = grasp_case(name)[1].get("F_axis", np.zeros(6))
        assert np.allclose(state.env.S.T @ state.F_ext, state.env.S.T @ F_axis, rtol=0, atol=1e-12)


@pytest.mark.parametrize("name,mode", [(c, "nu") for c in CASES[1:3]] + [(c, "reference") for c in CASES])
def test_equilibrium_recovers_the_grip(name, mode):
    """Solving from a perturbed guess at the grip's anchors returns the grip's own poses.

    With the contacts pinned on the domes ("nu") the free sphere and the screw are left out: the sphere's
    orientation is then held only by the gravity torque of its COM offset, and a cylinder on a screw is
    invariant under the screw motion (see test_ill_posed_equilibrium_is_reported).
    """
    state, kw = grasp_case(name)
    rng = np.random.default_rng(2)
    guess = [f.T_wf @ lie.exp_se3(rng.normal(size=6) * 1e-3) for f in state.fingers]
    fs = state.fingers
    res = static_equilibrium(
        state.T_wo,
        state.surface,
        [f.T_wa for f in fs],
        [f.T_af0 for f in fs],
        [f.K_spr for f in fs],
        [f.fingertip for f in fs],
        mass_kg=state.mass_kg,
        com_o=state.com_o,
        gravity_w=state.gravity_w,
        env=state.env,
        T_wf_guess=guess,
        **kw,
        **(
            {"reference": state}
            if mode == "reference"
            else {"nu_f_list": [f.fingertip.contact_direction(f.T_wf, f.n_w) for f in fs]}
        ),
    )
    for key, tol in STATIC_TOL.items():
        assert res.residuals[key] < tol, f"{key} residual {res.residuals[key]:.2e}"
    for a, b in zip(res.state.fingers, fs, strict=True):
        assert np.abs(a.T_wf - b.T_wf).max() < 1e-10
    assert np.abs(res.state.T_wo - state.T_wo).max() < 1e-10


@pytest.mark.parametrize("name", CASES)
def test_omega_against_equilibrium_fd(name):
    """The Ω prediction (V_o, V_f, Ḟ, Ḟ_ext) against central differences of static equilibria at anchors
    exp(±hV_a)T_wa, rolling without slip from the base state; h = 1e-5, error O(h²)."""
    state, kw = grasp_case(name)
    rng = np.random.default_rng(5)
    V_a = rng.normal(size=(3, 6)) * np.array([0.3, 0.3, 0.3, 0.01, 0.01, 0.01])
    h = 1e-5
    sols = []
    for s in (h, -h):
        Ta = [lie.exp_se3(s * V_a[i]) @ f.T_wa for i, f in enumerate(state.fingers)]
        res = solve_like(state, Ta, reference=state, **kw)
        sols.append(res.state)
    pred = forward_rates(state, V_a)
    sp, sm = sols
    V_o = lie.log_se3(sp.T_wo @ lie.inv_pose(sm.T_wo)) / (2 * h)
    scale = np.abs(pred.V_o).max() + np.abs(pred.V_f).max()
    assert np.abs(V_o - pred.V_o).max() < FD_RTOL * scale, f"V_o: {np.abs(V_o - pred.V_o).max():.2e}"
    for i in range(3):
        V_f = lie.log_se3(sp.fingers[i].T_wf @ lie.inv_pose(sm.fingers[i].T_wf)) / (2 * h)
        assert np.abs(V_f - pred.V_f[i]).max() < FD_RTOL * scale, f"V_f{i}"
        Fd = (sp.fingers[i].F_con - sm.fingers[i].F_con) / (2 * h)
        assert np.abs(Fd - pred.Fdot[i]).max() < FD_RTOL * np.abs(pred.Fdot).max(), f"Ḟ{i}"
        pd = (sp.fingers[i].p_w - sm.fingers[i].p_w) / (2 * h)
        assert np.abs(pd - pred.p_dot[i]).max() < FD_RTOL * scale, f"ṗ{i}"
    Fext = (sp.F_ext - sm.F_ext) / (2 * h)
    assert np.abs(Fext - pred.Fdot_ext).max() < FD_RTOL * max(1.0, np.abs(pred.Fdot).max()), "Ḟ_ext"


def test_equilibrium_failure_is_reported():
    state, _ = grasp_case("free sphere, gravity")
    Ta = [f.T_wa for f in state.fingers]
    with pytest.raises(EquilibriumError, match="did not converge") as exc:
        solve_like(state, Ta, max_iter=0, nu_f_list=[np.array([1.0, 0, 0])] * 3)
    assert set(exc.value.residuals) == {"gap", "contact_moment", "location", "net_wrench"}


def test_ill_posed_equilibrium_is_reported():
    state, kw = grasp_case("screw")
    fs = state.fingers
    guess = [f.T_wf @ lie.exp_se3(np.full(6, 1e-3)) for f in fs]
    with pytest.raises(EquilibriumError, match="not isolated"):
        static_equilibrium(
            state.T_wo,
            state.surface,
            [f.T_wa for f in fs],
            [f.T_af0 for f in fs],
            [f.K_spr for f in fs],
            Fingertip(),
            mass_kg=state.mass_kg,
            env=state.env,
            T_wf_guess=guess,
            nu_f_list=[f.fingertip.contact_direction(f.T_wf, f.n_w) for f in fs],
            **kw,
        )


def integrate(state0, V_a, dt, t_end, exact=True):
    """Second-order (midpoint) integration on SE(3) of the object and tip poses under the rate model,
    with anchors T_wa(t) = exp(tV_a)T_wa(0) and F_ext held at 0. Returns the final state."""
    fs = state0.fingers
    T_af0, Ks, tips = [f.T_af0 for f in fs], [f.K_spr for f in fs], [f.fingertip for f in fs]
    n = len(fs)

    def state_at(t, T_wo, T_wf):
        Ta = [lie.exp_se3(t * V_a[i]) @ fs[i].T_wa for i in range(n)]
        return grasp_from_poses(
            T_wo,
            state0.surface,
            Ta,
            T_af0,
            T_wf,
            Ks,
            tips,
            mass_kg=state0.mass_kg,
            com_o=state0.com_o,
            gravity_w=state0.gravity_w,
            F_ext=np.zeros(6),
        )

    T_wo, T_wf = state0.T_wo, [f.T_wf for f in fs]
    steps = round(t_end / dt)
    for k in range(steps):
        t = k * dt
        r1 = forward_rates(state_at(t, T_wo, T_wf), V_a, exact=exact)
        T_wo_m = lie.exp_se3(0.5 * dt * r1.V_o) @ T_wo
        T_wf_m = [lie.exp_se3(0.5 * dt * r1.V_f[i]) @ T_wf[i] for i in range(n)]
        r2 = forward_rates(state_at(t + 0.5 * dt, T_wo_m, T_wf_m), V_a, exact=exact)
        T_wo = lie.exp_se3(dt * r2.V_o) @ T_wo
        T_wf = [lie.exp_se3(dt * r2.V_f[i]) @ T_wf[i] for i in range(n)]
    return state_at(steps * dt, T_wo, T_wf)


def test_O12_integrated_rates_keep_statics():
    """3 fingers, a free sphere, gravity, arbitrary anchor twists, 1 s: the static residuals of the
    integrated poses shrink as dt²; with J_l⁻¹ := I the net-wrench residual does not shrink."""
    qs = [np.array([np.cos(a), np.sin(a), -0.3]) for a in (0.0, 2.1, 4.2)]
    state0 = anchors_for_grip(
        np.eye(4),
        Sphere(0.04),
        qs,
        Fingertip(),
        K_DIAG,
        np.eye(4),
        3.0,
        mass_kg=0.1,
        com_o=np.array([0.003, 0.0, 0.0]),
    )
    rng = np.random.default_rng(8)
    V_a = np.concatenate([rng.normal(size=(3, 3)) * 0.2, rng.normal(size=(3, 3)) * 0.002], axis=1)
    res = {}
    for dt in (0.02, 0.01):
        s = integrate(state0, V_a, dt, 1.0)
        res[dt] = (np.linalg.norm(s.net_wrench), s.contact_moment_residuals().max(), np.abs(s.gaps()).max())
    change = max(np.linalg.norm(f.F_con - f0.F_con) for f, f0 in zip(s.fingers, state0.fingers, strict=True))
    assert change > 1.0, f"the contact forces changed by {change:.2f} N"
    for j, name in enumerate(("net wrench", "contact moment", "gap")):
        ratio = res[0.02][j] / res[0.01][j]
        assert 3.0 < ratio < 5.5, f"O12 {name} residual ratio {ratio:.2f} (dt² ⇒ 4): {res}"
    assert res[0.01][0] < 1e-3, "O12 net wrench residual at dt = 10 ms"
    approx = integrate(state0, V_a, 0.01, 1.0, exact=False)
    assert np.linalg.norm(approx.net_wrench) > 20 * res[0.01][0], "J_l⁻¹ := I disagrees with the static model"
