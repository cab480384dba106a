"""Static equilibrium, and the rate model checked against it: central differences of equilibria solved at
two nearby anchor configurations (rolling without slip from the base state) against the Ω prediction;
oracle O12 (integrating the rate model keeps the static residuals at O(dt²))."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from qproll.mechanics import lie
from qproll.mechanics.equilibrium import EquilibriumError, anchors_for_grip, static_equilibrium
from qproll.mechanics.errors import InvalidInputError
from qproll.mechanics.grasp import GRAVITY_W, EnvironmentJoint, ObjectLoad, grasp_from_poses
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
    state, kw = grasp_case(name)
    assert state.contact_moment_residuals().max() < 1e-14
    assert np.abs(state.gaps()).max() < 1e-15
    # the state's F_ext balances the fingers and gravity: for a free object it is the given F_ext, with a
    # joint its part along the joint is the given F_axis (the support takes the rest)
    if state.env.k == 6:
        assert np.abs(state.F_ext - kw.get("F_ext", np.zeros(6))).max() < 1e-12
    else:
        S = state.env.S
        assert np.abs(S.T @ (state.F_ext - kw.get("F_axis", np.zeros(6)))).max() < 1e-12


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


def test_object_load_is_checked_once_for_both_solvers():
    """The object's load goes through one ObjectLoad: a wrench given for the wrong kind of support and an
    unknown keyword are refused by anchors_for_grip and static_equilibrium alike."""
    state, _ = grasp_case("cylinder on hinge, axis torque")
    fs = state.fingers
    poses = ([f.T_wa for f in fs], [f.T_af0 for f in fs], [f.K_spr for f in fs], Fingertip())
    grip = (
        [np.array([np.cos(a), np.sin(a), 0.0]) for a in (0.0, 2.1, 4.2)],
        Fingertip(),
        K_DIAG,
        np.eye(4),
        2.0,
    )
    hinge = state.env
    for bad in ({"env": hinge, "F_ext": np.zeros(6)}, {"F_axis": np.zeros(6)}):
        with pytest.raises(InvalidInputError, match="F_axis"):
            static_equilibrium(state.T_wo, state.surface, *poses, **bad)
        with pytest.raises(InvalidInputError, match="F_axis"):
            anchors_for_grip(np.eye(4), Cylinder(0.03), *grip, **bad)
    with pytest.raises(TypeError, match="masskg"):
        anchors_for_grip(np.eye(4), Cylinder(0.03), *grip, masskg=0.1)
    with pytest.raises(InvalidInputError, match="com_o"):
        static_equilibrium(state.T_wo, state.surface, *poses, env=hinge, com_o=np.zeros(2))
    assert ObjectLoad().gravity_w is GRAVITY_W and ObjectLoad().env.kind == "free"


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


# --- anchors_for_grip with soft rotational flexures and firm grips --------------------------------------


def requested_wrenches(state, f_N, g):
    """The contact wrenches a symmetric grip asks for, written out: n fingers equally spaced round the
    object with the COM at the centroid of the contacts, so the min-norm balance of gravity gives every
    finger the same share, f_i = −f_N n_i − m g / n (pure forces at p_i)."""
    n = state.n_fingers
    out = []
    for fs in state.fingers:
        f = -f_N * fs.n_w - state.mass_kg * g / n
        out.append(np.concatenate([np.cross(fs.p_w, f), f]))
    return out


def independent_rest_pose(T_wf, K, F):
    """The flexure rest pose T_wf0 with spring_wrench(T_wf0, T_wf, K) = F, by scipy's Levenberg–Marquardt
    on the rest pose parametrised by a rotation vector and a translation (scipy's rotation, not lie's),
    started from the undeflected pose T_wf0 = T_wf."""
    from scipy.optimize import least_squares
    from scipy.spatial.transform import Rotation

    from qproll.mechanics.flexure import spring_wrench

    def pose(x):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
        T[:3, 3] = x[3:]
        return T

    scale = 1.0 / np.diag(K)  # rows in rad and m
    x0 = np.concatenate([Rotation.from_matrix(T_wf[:3, :3]).as_rotvec(), T_wf[:3, 3]])
    sol = least_squares(
        lambda x: scale * (spring_wrench(pose(x), T_wf, K) - F), x0, method="lm", xtol=1e-15, ftol=1e-15
    )
    return pose(sol.x)


def opposed_grip(k_rot, k_t, f_N, mass_kg, n=2, radius_m=0.025, tilt=(0.3, -0.2, 0.1)):
    """n domes equally spaced round a cylinder of radius R (COM on the axis, at the contacts' height), the
    object tilted so that gravity loads the contacts both along the axis and across it."""
    K = np.diag([k_rot] * 3 + [k_t] * 3)
    T_wo = lie.make_pose(lie.exp_so3(np.array(tilt)), np.array([0.01, -0.02, 0.05]))
    qs = [np.array([np.cos(a), np.sin(a), 0.0]) for a in 2 * np.pi * np.arange(n) / n]
    T_af0 = lie.make_pose(lie.exp_so3(np.array([0.0, 0.0, 0.4])), np.array([0.0, 0.0, 0.03]))
    state = anchors_for_grip(T_wo, Cylinder(radius_m), qs, Fingertip(), K, T_af0, f_N, mass_kg=mass_kg)
    return state, K


def check_soft_grip(state, K, f_N):
    """The grip the anchors give: the flexure law produces the requested wrenches (and the rest poses
    agree with an independent solve), the domes touch at their poles with pure forces, and the object is
    in equilibrium with no environment wrench."""
    g = state.gravity_w
    F_req = requested_wrenches(state, f_N, g)
    F_scale = max(np.abs(F).max() for F in F_req)
    for i, fs in enumerate(state.fingers):
        assert np.abs(fs.F_con - F_req[i]).max() < 1e-12 * F_scale, f"flexure law, finger {i}"
        T_wf0 = independent_rest_pose(fs.T_wf, K, F_req[i])
        assert np.abs(fs.T_wf0 - T_wf0).max() < 1e-12, f"rest pose vs the independent solve, finger {i}"
        nu = fs.fingertip.contact_direction(fs.T_wf, fs.n_w)
        assert np.abs(nu - fs.fingertip.axis_f).max() < 1e-14, f"contact at the pole, finger {i}"
        assert np.abs(fs.T_wf[:3, 3] - fs.fingertip.radius_m * fs.n_w - fs.p_w).max() < 1e-15
    assert np.abs(state.gaps()).max() < 1e-15, "the domes touch the surface"
    assert state.contact_moment_residuals().max() < 1e-13 * F_scale, "pure forces at the contacts"
    balance = sum(f.F_con for f in state.fingers) + state.F_g
    assert np.abs(balance).max() < 1e-12 * F_scale, "ΣF_con + F_g = 0 (no environment wrench)"


def test_soft_rotational_flexure_firm_grip():
    """0.05 N·m/rad, 600 N/m, two opposed domes on a 25 mm cylinder at 20 N holding 0.1 kg: the plain
    fixed point X ← −K⁻¹Ad_{T_wf0}ᵀF does not contract there (the moment of the 20 N force about the
    deflected rest frame against 0.05 N·m/rad)."""
    state, K = opposed_grip(0.05, 600.0, 20.0, 0.1)
    check_soft_grip(state, K, 20.0)
    for f in state.fingers:  # the derivative of that map at the solution, K⁻¹W(F^f0)J_l(X), has |λ| > 1
        X = lie.log_se3(lie.inv_pose(f.T_wf0) @ f.T_wf)
        F_f0 = lie.Ad(f.T_wf0).T @ f.F_con
        D = np.linalg.solve(K, lie.wrench_matrix(F_f0) @ lie.left_jacobian_se3(X))
        assert np.abs(np.linalg.eigvals(D)).max() > 1.0


@settings(max_examples=40, deadline=None)
@given(
    k_rot=st.floats(0.02, 5.0),
    k_t=st.floats(300.0, 5000.0),
    f_N=st.floats(0.5, 30.0),
    mass_kg=st.floats(0.0, 0.3),
    n=st.integers(2, 4),
)
def test_soft_and_firm_flexures_under_load(k_rot, k_t, f_N, mass_kg, n):
    """Soft and firm rotational [N·m/rad] and translational [N/m] flexures, light and firm grips [N],
    2–4 fingers; flexure compressions up to 50 mm (rotations then reach ~0.6 rad)."""
    assume(f_N / k_t <= 0.05)
    state, K = opposed_grip(k_rot, k_t, f_N, mass_kg, n)
    check_soft_grip(state, K, f_N)
