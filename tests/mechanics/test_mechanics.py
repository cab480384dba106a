"""The quasistatic rate equations: oracles O7–O11, O13 of mechanics.md §6, singular grasps, bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from qproll.mechanics import lie
from qproll.mechanics.equilibrium import anchors_for_grip
from qproll.mechanics.errors import ContactError, InvalidInputError, SingularGraspError
from qproll.mechanics.grasp import EnvironmentJoint, GraspState, grasp_from_poses
from qproll.mechanics.rates import (
    assemble,
    feedforward,
    finger_terms,
    forward_rates,
    gravity_matrix,
    object_map,
    sigma_min,
)
from qproll.mechanics.surfaces import Cylinder, Fingertip, Sphere

from .conftest import K_DIAG, random_grasp

O7_TOL = 1e-9  # [rad/s, m/s] rigid-motion equivariance (mechanics.md: ~1e-12 for unit twists)
O8_TOL = 1e-12  # [W] power identity, relative to Σ‖F‖‖V‖
O10_TOL = 1e-10  # [rad/s] ω = v/R at zero grip load
O13_TOL = 1e-9  # [m/s, rad/s] feedforward reproduces the planned V_o

seeds = st.integers(0, 2**31 - 1)


@settings(max_examples=15, deadline=None)
@given(seeds)
def test_O7_rigid_motion_equivariance(seed):
    """Every V_ai = V, gravity off, Ḟ_ext = −ad_VᵀF_ext ⇒ V_fi = V_o = V."""
    state = random_grasp(seed, gravity=False)
    assume(sigma_min(state) > 1e-9)
    V = np.random.default_rng(seed).normal(size=6)
    r = forward_rates(state, np.tile(V, (state.n_fingers, 1)), Fdot=-lie.ad(V).T @ state.F_ext)
    err = max(np.abs(r.V_o - V).max(), np.abs(r.V_f - V).max())
    assert err < O7_TOL, f"O7 error {err:.2e}"
    assert np.allclose(r.Fdot, -np.stack([lie.wrench_matrix(f.F_con) @ V for f in state.fingers]), atol=1e-8)


@settings(max_examples=15, deadline=None)
@given(seeds)
def test_O8_power_identity(seed):
    """Σ F_i·(V_o − V_fi) = 0 at any rolling state (pure forces at contacts with no slip)."""
    state = random_grasp(seed)
    assume(sigma_min(state) > 1e-9)
    rng = np.random.default_rng(seed + 1)
    r = forward_rates(state, rng.normal(size=(state.n_fingers, 6)), Fdot=rng.normal(size=6))
    power = sum(f.F_con @ (r.V_o - r.V_f[i]) for i, f in enumerate(state.fingers))
    scale = sum(
        np.linalg.norm(f.F_con) * np.linalg.norm(r.V_o - r.V_f[i]) for i, f in enumerate(state.fingers)
    )
    assert abs(power) < O8_TOL * scale, f"O8 power {power:.2e} W (scale {scale:.2e})"


def test_assembly_layout_and_seed_structure():
    state = random_grasp(5)
    sys_ = assemble(state)
    n = state.n_fingers
    assert sys_.Omega_fo.shape == (6 * (n + 1),) * 2 and sys_.Omega_a.shape == (6 * (n + 1), 6 * n)
    rng = np.random.default_rng(0)
    Va, Fd = rng.normal(size=6 * n), rng.normal(size=6)
    r = forward_rates(state, Va, Fd)
    beta = np.zeros(6 * (n + 1))
    beta[-6:] = Fd
    assert np.allclose(sys_.Pi @ (sys_.Omega_a @ Va + beta), r.V_o, atol=1e-9), "V_o = Π(Ω_a V_a + β)"
    assert np.allclose(object_map(state) @ Va, forward_rates(state, Va).V_o, atol=1e-9)
    # the rows hold: rolling, pure-force rate, object balance
    for i, t in enumerate(sys_.terms):
        assert np.allclose(t.G @ (r.V_f[i] - r.V_o), 0, atol=1e-12)
        assert np.allclose(t.P @ r.Fdot[i] + np.cross(t.f, r.p_dot[i]), 0, atol=1e-9)
    assert np.allclose(r.Fdot.sum(0) + Fd + gravity_matrix(state) @ r.V_o, 0, atol=1e-9)
    assert finger_terms(state)[0].K.shape == (6, 6)


def test_gravity_matrix_fd():
    """Ḟ_g = W_g V_o against central differences of (c × mg, mg) under exp(tV)."""
    state = random_grasp(1)
    V = np.array([0.3, -0.2, 0.5, 0.01, 0.02, -0.03])
    h = 1e-6

    def Fg(t):
        s = GraspState(
            lie.exp_se3(t * V) @ state.T_wo,
            state.surface,
            state.mass_kg,
            state.com_o,
            state.gravity_w,
            state.env,
            state.fingers,
            np.zeros(6),
            contact_tol_m=None,
        )
        return s.F_g

    assert np.allclose((Fg(h) - Fg(-h)) / (2 * h), gravity_matrix(state) @ V, atol=1e-9)


def two_finger_cylinder(env: EnvironmentJoint, grip_N: float, R: float = 0.03):
    """Cylinder of radius R, two opposed fingers at ±x, tips at the pole, anchors at rest for zero load."""
    return anchors_for_grip(
        np.eye(4),
        Cylinder(R),
        [np.array([1.0, 0, 0]), np.array([-1.0, 0, 0])],
        Fingertip(),
        K_DIAG,
        np.eye(4),
        grip_N,
        gravity_w=np.zeros(3),
        env=env,
    )


def test_O9_two_antipodal_fingers_singular():
    state = anchors_for_grip(
        np.eye(4),
        Sphere(0.04),
        [np.array([1.0, 0, 0]), np.array([-1.0, 0, 0])],
        Fingertip(),
        K_DIAG,
        np.eye(4),
        2.0,
        gravity_w=np.zeros(3),
    )
    sys_ = assemble(state)
    _, s, Vt = np.linalg.svd(sys_.Omega_fo)
    assert s[-1] < 1e-12 * s[0] and s[-2] > 1e-6 * s[0], "O9: rank 6(n+1) − 1"
    null = Vt[-1]
    V_o = null[sys_.zeta_cols]
    spin = np.array([1.0, 0, 0, 0, 0, 0])  # spin about the x axis through both contacts
    assert abs(abs(V_o @ spin) / np.linalg.norm(V_o) - 1) < 1e-9, "null vector = spin about the grasp line"
    with pytest.raises(SingularGraspError) as exc:
        forward_rates(state, np.zeros(12))
    assert exc.value.sigma_min < 1e-10 and "singular" in str(exc.value)
    r = forward_rates(state, np.zeros(12), least_squares=True)
    assert r.singular and r.sigma_min == exc.value.sigma_min
    with pytest.raises(SingularGraspError):
        feedforward(state, np.zeros(6))


def test_O9_hinge_removes_the_spin_singularity():
    """A hinge across the grasp line (the cylinder axis z, contacts at ±x) forbids the free spin."""
    state = two_finger_cylinder(EnvironmentJoint("hinge", axis_w=np.array([0, 0, 1.0])), 2.0)
    assert sigma_min(state) > 1e-6
    along = two_finger_cylinder(EnvironmentJoint("hinge", axis_w=np.array([1.0, 0, 0])), 2.0)
    assert sigma_min(along) < 1e-12, "a hinge along the grasp line keeps it"


def test_O10_hinge_zero_load():
    R, v = 0.03, 0.01
    env = EnvironmentJoint("hinge", axis_w=np.array([0, 0, 1.0]), point_w=np.zeros(3))
    state = two_finger_cylinder(env, 0.0, R)
    assert np.abs(state.fingers[0].F_con).max() < 1e-15
    V_a = np.array([[0, 0, 0, 0, v, 0], [0, 0, 0, 0, -v, 0.0]])
    r = forward_rates(state, V_a)
    assert abs(r.zeta[0] - v / R) < O10_TOL, f"O10 ω = {r.zeta[0]}, expected {v / R}"
    assert np.allclose(r.V_o, [0, 0, v / R, 0, 0, 0], atol=O10_TOL)
    # with a grip load the ratio grows, without bound as the grip nears the critical squeeze
    ratios = [
        forward_rates(two_finger_cylinder(env, g, R), V_a).zeta[0] / (v / R) for g in (0.0, 2.0, 20.0, 80.0)
    ]
    assert np.all(np.diff(ratios) > 0), f"ω/v grows with grip: {ratios}"
    assert ratios[-1] > 10.0


def test_critical_squeeze_is_singular():
    """Two-finger cylinder on its hinge: Ω is singular at f_crit = k_t(R + r) (mechanics.md §3.6 (b))."""
    R = 0.03
    env = EnvironmentJoint("hinge", axis_w=np.array([0, 0, 1.0]))
    f_crit = K_DIAG[3, 3] * (R + 0.0127)
    assert sigma_min(two_finger_cylinder(env, f_crit, R)) < 1e-12
    assert sigma_min(two_finger_cylinder(env, 0.9 * f_crit, R)) > 1e-4
    with pytest.raises(SingularGraspError):
        forward_rates(two_finger_cylinder(env, f_crit, R), np.zeros(12))


def test_O11_screw_zero_load():
    R, v, h = 0.03, 0.01, 0.002
    env = EnvironmentJoint("screw", axis_w=np.array([0, 0, 1.0]), point_w=np.zeros(3), pitch_m_per_rad=h)
    state = two_finger_cylinder(env, 0.0, R)
    feed = h * v / R
    V_a = np.array([[0, 0, 0, 0, v, feed], [0, 0, 0, 0, -v, feed]])
    r = forward_rates(state, V_a)
    assert abs(r.zeta[0] - v / R) < O10_TOL, "O11 ζ = v/R"
    assert abs(r.V_o[5] - h * r.zeta[0]) < O10_TOL, "O11 axial velocity hζ"


def test_environment_bases():
    for kind in ("free", "hinge", "screw", "prismatic", "fixed"):
        env = EnvironmentJoint(
            kind, axis_w=np.array([1.0, 2.0, 2.0]), point_w=np.array([0.1, 0, 0.2]), pitch_m_per_rad=0.003
        )
        assert env.S.shape == (6, env.k) and env.N.shape == (6, 6 - env.k)
        assert np.allclose(env.S.T @ env.N, 0, atol=1e-14)
        assert np.allclose(env.N.T @ env.N, np.eye(6 - env.k), atol=1e-14)
    with pytest.raises(InvalidInputError, match="kind"):
        EnvironmentJoint("ball")


@pytest.mark.parametrize("seed", [2, 3])
def test_O13_feedforward_reproduces_plan(seed):
    state = random_grasp(seed)
    n = state.n_fingers
    rng = np.random.default_rng(seed)
    V_des = rng.normal(size=6) * 0.1
    Fd = rng.normal(size=6)
    V_a = feedforward(state, V_des, Fdot_ext=Fd)
    assert np.abs(forward_rates(state, V_a, Fd).V_o - V_des).max() < O13_TOL, "O13 (anchor twists)"
    M = object_map(state)
    # min-norm: V_a lies in the row space of the object map
    assert np.allclose(V_a, np.linalg.pinv(M) @ (M @ V_a), atol=1e-10)
    J = rng.normal(size=(6 * n, 4 * n))
    qd = feedforward(state, V_des, J=J, Fdot_ext=Fd)
    assert np.abs(forward_rates(state, J @ qd, Fd).V_o - V_des).max() < O13_TOL, "O13 (joint rates)"


def test_O13_feedforward_hinge():
    env = EnvironmentJoint("hinge", axis_w=np.array([0, 0, 1.0]))
    state = two_finger_cylinder(env, 2.0)
    V_des = np.array([0, 0, 0.4, 0, 0, 0])
    V_a = feedforward(state, V_des)
    assert np.abs(forward_rates(state, V_a).V_o - V_des).max() < O13_TOL


# --- bad input ------------------------------------------------------------------------------------------


def _kw(state):
    return dict(
        T_wo=state.T_wo,
        surface=state.surface,
        mass_kg=state.mass_kg,
        com_o=state.com_o,
        gravity_w=state.gravity_w,
        env=state.env,
        F_ext=state.F_ext,
    )


def _poses(state):
    return (
        [f.T_wa for f in state.fingers],
        [f.T_af0 for f in state.fingers],
        [f.T_wf for f in state.fingers],
        [f.K_spr for f in state.fingers],
    )


def test_bad_stiffness_names_finger():
    state = random_grasp(4)
    Ta, T0, Tf, Ks = _poses(state)
    Ks[1] = Ks[1].copy()
    Ks[1][3, 3] = -5.0
    with pytest.raises(InvalidInputError, match="K_spr of finger 1 is not positive definite"):
        grasp_from_poses(state.T_wo, state.surface, Ta, T0, Tf, Ks, Fingertip())
    Ks[1] = np.ones((5, 5))
    with pytest.raises(InvalidInputError, match="K_spr of finger 1 has shape"):
        grasp_from_poses(state.T_wo, state.surface, Ta, T0, Tf, Ks, Fingertip())
    f = state.fingers[2]
    f.K_spr = f.K_spr + np.triu(np.ones((6, 6)), 1)
    with pytest.raises(InvalidInputError, match="finger 2 is not symmetric"):
        GraspState(fingers=state.fingers, **_kw(state))


def test_fingertip_not_touching_names_finger():
    state = random_grasp(6)
    f = state.fingers[2]
    f.T_wf = f.T_wf.copy()
    f.T_wf[:3, 3] += 0.01 * f.n_w
    with pytest.raises(ContactError, match="finger 2 is not touching the surface"):
        GraspState(fingers=state.fingers, **_kw(state))


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_nonfinite_pose_names_quantity_and_finger(bad):
    state = random_grasp(7)
    Ta, T0, Tf, Ks = _poses(state)
    Tf[1] = Tf[1].copy()
    Tf[1][0, 3] = bad
    with pytest.raises(InvalidInputError, match="fingertip pose T_wf of finger 1 contains NaN or inf"):
        grasp_from_poses(state.T_wo, state.surface, Ta, T0, Tf, Ks, Fingertip())
    T_wo = state.T_wo.copy()
    T_wo[2, 2] = bad
    with pytest.raises(InvalidInputError, match="object pose T_wo"):
        GraspState(fingers=state.fingers, **{**_kw(state), "T_wo": T_wo})


def test_non_orthonormal_rotation_names_finger():
    state = random_grasp(8)
    f = state.fingers[0]
    f.T_wa = f.T_wa.copy()
    f.T_wa[:3, :3] *= 1.01
    with pytest.raises(InvalidInputError, match="rotation of anchor pose T_wa of finger 0 is not a rotation"):
        GraspState(fingers=state.fingers, **_kw(state))


def test_bad_anchor_twist_shape_and_nan():
    state = random_grasp(9)
    with pytest.raises(InvalidInputError, match="anchor twists V_a"):
        forward_rates(state, np.zeros(5))
    with pytest.raises(InvalidInputError, match="NaN"):
        forward_rates(state, np.full(6 * state.n_fingers, np.nan))


def test_singular_omega_reports_sigma_min():
    """Three collinear contacts along a cylinder's side at zero load: spin about that line is free.

    With a load (here a 3 N push balanced by the environment) the [f]C terms make the same grasp regular.
    """
    qs = [np.array([1.0, 0, z]) for z in (-0.02, 0.0, 0.02)]
    state = anchors_for_grip(
        np.eye(4), Cylinder(0.03), qs, Fingertip(), K_DIAG, np.eye(4), 0.0, gravity_w=np.zeros(3)
    )
    with pytest.raises(SingularGraspError, match="singular") as exc:
        forward_rates(state, np.zeros(18))
    assert exc.value.sigma_min == pytest.approx(sigma_min(state), abs=1e-12)
    loaded = anchors_for_grip(
        np.eye(4),
        Cylinder(0.03),
        qs,
        Fingertip(),
        K_DIAG,
        np.eye(4),
        1.0,
        gravity_w=np.zeros(3),
        F_ext=np.array([0, 0, 0, 3.0, 0, 0]),
    )
    assert not forward_rates(loaded, np.zeros(18)).singular
