"""The per-tick QP against the paper's feedforward and the forward mechanics; each inequality family made
active by a targeted scenario; full and condensed formulations agree."""

from __future__ import annotations

import numpy as np

from qproll.control.qp.data import QPStatus
from qproll.control.qp.solvers import make_backend
from qproll.control.qp.tasks import W_CENTRING, W_GRIP, W_JOINT, W_WRENCH
from qproll.mechanics.rates import feedforward, forward_rates

from .conftest import reference_physics, set_reference

SPIN = np.array([0.0, 0.0, 0.8, 0.0, 0.0, 0.0])  # 0.8 rad/s about the support axis (world z, through 0)


def solve(qp, tol=1e-10):
    r = make_backend("daqp", tolerance=tol).solve(qp)
    assert r.status is QPStatus.OPTIMAL, r.message
    return r.x.copy()


def unconstrained(tick):
    """Only the object-twist task and a vanishing joint-rate regulariser; no limits."""
    P = tick.P
    P.w[W_WRENCH] = P.w[W_GRIP] = P.w[W_CENTRING] = 0.0
    P.w[W_JOINT] = 1e-12
    qp = tick.assemble()
    qp.l[:] = -np.inf
    qp.u[:] = np.inf
    qp.lb[:] = -np.inf
    qp.ub[:] = np.inf
    return qp


def test_unconstrained_qp_is_the_papers_feedforward(tick):
    """Without inequalities and secondary terms, the QP's θ̇ is the min-norm Ω inversion (ΠΩ_aJ)⁺V_o*."""
    tick.P.V_des[:] = SPIN
    qp = unconstrained(tick)
    dq = solve(qp)
    dq_ff = feedforward(tick.state, SPIN, tick.c.kin.J)
    np.testing.assert_allclose(dq, dq_ff, atol=1e-7 * np.abs(dq_ff).max())
    x = tick.c.problem.predict(dq)
    np.testing.assert_allclose(tick.P.S @ x[tick.c.sizes.zeta], SPIN, atol=1e-9)


def test_qp_rates_through_the_forward_mechanics_give_the_qp_object_twist(tick):
    """All terms and limits on: the predicted x (V_o, V_f, Ḟ) equals the forward solve of Ω for J θ̇."""
    tick.P.V_des[:] = SPIN
    dq = solve(tick.assemble())
    s = tick.c.sizes
    x = tick.c.problem.predict(dq)
    rates = forward_rates(tick.state, tick.c.kin.J @ dq)
    np.testing.assert_allclose(tick.P.S @ x[s.zeta], rates.V_o, atol=1e-10)
    for i in range(s.n):
        np.testing.assert_allclose(x[s.vf(i)], rates.V_f[i], atol=1e-10)
        np.testing.assert_allclose(x[s.fdot(i)], rates.Fdot[i], atol=1e-8)
    assert rates.V_o[2] > 0.1  # spinning the right way (the acceleration limit caps the first tick)


def test_full_and_condensed_formulations_agree(tick):
    """The full QP (x with E1–E6 as equalities) and the condensed QP in θ̇ have the same solution."""
    tick.P.V_des[:] = SPIN
    hard = tick.assemble()
    dq = solve(hard)
    full = tick.c.problem.assemble_full(tick.system)
    # an interior-point solver: the full form mixes N/m and m in one matrix, which active-set solvers
    # resolve less accurately along the weakly weighted joint directions (H eigenvalues ~ρ = 1e-5)
    r = make_backend("qpsolvers:piqp", tolerance=1e-11).solve(full)
    assert r.status is QPStatus.OPTIMAL
    eq, ineq = full.residuals(r.x)
    assert eq < 1e-8 and ineq < 1e-8
    # θ̇ of the full solution solves the condensed QP: feasible there, with the same objective. Along the
    # weakly weighted joint directions (H eigenvalues ~ρ = 1e-5) the solver's tolerance allows θ̇ to move
    # by ~tol/ρ, so the rates are compared in the H-norm, which the objective bounds: ½‖Δθ̇‖²_H ≤ Δf.
    d = r.x[: tick.c.sizes.nq]
    Cd = hard.C @ d
    assert np.all(Cd >= hard.l - 1e-8) and np.all(Cd <= hard.u + 1e-8)
    assert np.all(d >= hard.lb - 1e-10) and np.all(d <= hard.ub + 1e-10)

    def objective(x):
        return 0.5 * x @ hard.H @ x + hard.g @ x

    df = objective(d) - objective(dq)
    assert abs(df) <= 1e-9 * max(1.0, abs(objective(dq)))
    e = d - dq
    assert 0.5 * e @ hard.H @ e <= abs(df) + 1e-12
    np.testing.assert_allclose(d, dq, atol=1e-5)  # [rad/s]


def test_daqp_is_exact_on_the_full_form(cylinder_start, new_controller):
    """daqp (the default solver, on both forms) gives the condensed form's joint rates on the full form.

    Over closed-loop ticks (the same daqp backend warm-started as in the controller): the condensed form
    is θ̇ of the full form with E1–E6 eliminated, so the two agree up to the solver tolerance 1e-10 times
    the conditioning, here measured 3e-11 rad/s.
    """
    from sim.plant import SimPlant

    task, _, _ = cylinder_start
    plant = SimPlant(task)
    plant.reset()
    c = new_controller(task, formulation="full", assembly="numpy")
    ref = new_controller(task, assembly="numpy")
    cond, full = make_backend("daqp", tolerance=1e-10), make_backend("daqp", tolerance=1e-10)
    nq = c.sizes.nq
    for _ in range(20):
        obs = plant.read()
        cmd = c.step(obs)
        assert c.last_info.formulation == "full" and c.last_info.status is QPStatus.OPTIMAL
        assert c.last_info.solver == "daqp"
        ref.sensing.update(obs)
        set_reference(ref, obs.t)
        _, _, system = reference_physics(ref)
        dq = cond.solve(ref.problem.assemble(system, ref.kin.q, c.dq_cmd, reference=True)).x[:nq]
        r = full.solve(ref.problem.assemble_full(system))
        assert r.status is QPStatus.OPTIMAL
        np.testing.assert_allclose(r.x[:nq], dq, rtol=0, atol=1e-9)  # [rad/s]
        eq, _ = ref.problem.full_qp.residuals(r.x)
        assert eq < 1e-9
        plant.write(cmd)
        plant.step(c.dt)
    plant.close()
    assert np.abs(dq).max() > 0.01  # the hand moved [rad/s]


# --- each inequality family active and respected ------------------------------------------------------


def _lam_plus(tick, rates, i, dt):
    t = tick.terms[i]
    return -(t.n @ t.f) - dt * (t.n @ rates.Fdot[i, 3:] + t.f @ rates.n_dot[i])


def test_normal_force_at_its_minimum(tick):
    """f_min set to finger 0's present normal force and a grip target below it: the QP holds λ_N⁺ = f_min,
    and the forward mechanics confirm it."""
    P, dt = tick.P, tick.c.dt
    lam0 = -(tick.terms[0].n @ tick.terms[0].f)
    P.fn_bounds[0] = lam0
    P.f_target[:] = 0.2 * lam0
    P.w[W_GRIP] = 1.0
    P.gain[0] = 50.0
    qp = tick.assemble()
    dq = solve(qp)
    rates = forward_rates(tick.state, tick.c.kin.J @ dq)
    lam = [_lam_plus(tick, rates, i, dt) for i in range(3)]
    # fingers 1, 2 start ~1e-9 N below finger 0's force: the barrier recovers that at γ|h|, not at once
    assert min(lam) >= lam0 - 1e-8
    assert abs(lam[0] - lam0) < 1e-7  # active
    # without the bound the grip task would have lowered it
    P.fn_bounds[0] = 0.0
    dq_free = solve(tick.assemble())
    rates = forward_rates(tick.state, tick.c.kin.J @ dq_free)
    assert _lam_plus(tick, rates, 0, dt) < lam0 - 1e-4


def test_friction_cone_at_its_margin(tick):
    """μ_c chosen between the present friction usage and the unconstrained solution's: the solution sits
    on a pyramid facet, and the forward mechanics' predicted force respects the pyramid."""
    P, dt, m = tick.P, tick.c.dt, tick.c.sizes.facets
    P.V_des[:] = 3.0 * SPIN

    def usage(dq):
        rates = forward_rates(tick.state, tick.c.kin.J @ dq)
        out = []
        for i, t in enumerate(tick.terms):
            B = P.B[i]
            lam = _lam_plus(tick, rates, i, dt)
            f_plus = t.f + dt * rates.Fdot[i, 3:]
            worst = -np.inf
            for j in range(m):
                d = np.cos(2 * np.pi * j / m) * B[:, 0] + np.sin(2 * np.pi * j / m) * B[:, 1]
                d_plus = d - dt * (d @ rates.n_dot[i]) * t.n
                worst = max(worst, (d_plus @ f_plus) / lam)
            out.append(worst)
        return np.array(out)

    P.mu_c[0] = 10.0
    dq0 = solve(tick.assemble())
    u_now, u_free = usage(np.zeros_like(dq0)), usage(dq0)
    i = int(np.argmax(u_free - u_now))
    assert u_free[i] > u_now[i] + 1e-6, "scenario does not load the friction cone"
    P.mu_c[0] = max(0.5 * (u_now[i] + u_free[i]), u_now.max() + 1e-9)
    qp = tick.assemble()
    dq = solve(qp)
    fr = tick.c.problem.hard.layout.ineq("friction")
    slack = qp.u[fr] - qp.C[fr] @ dq
    assert slack.min() > -1e-9 and slack.min() < 1e-8  # a facet is active
    # first-order rows vs the exact product: agree to O(Δt²)
    assert usage(dq).max() <= P.mu_c[0] + 1e-6


def test_joint_at_its_position_limit(tick):
    """A joint's upper limit placed halfway along the unconstrained step: θ + Δt θ̇ stops at the limit."""
    P, c = tick.P, tick.c
    P.V_des[:] = SPIN
    dq0 = solve(tick.assemble())
    j = int(np.argmax(np.abs(dq0)))
    q = c.kin.q.copy()
    q_max = c.q_max.copy()
    q_min = c.q_min.copy()
    if dq0[j] > 0:
        q_max[j] = q[j] + 0.5 * c.dt * dq0[j]
    else:
        q_min[j] = q[j] + 0.5 * c.dt * dq0[j]
    c.problem.set_joint_limits(q_min, q_max)
    dq = solve(tick.assemble())
    q_next = q + c.dt * dq
    assert np.all(q_next <= q_max + 1e-12) and np.all(q_next >= q_min - 1e-12)
    target = q_max[j] if dq0[j] > 0 else q_min[j]
    assert abs(q_next[j] - target) < 1e-12


def test_contact_at_the_cap_edge(tick):
    """Finger 0's dome axis tilted so that its contact sits exactly on the cap edge (cos γ = a·ν), and a
    centring target beyond the edge pulls it outward: the QP keeps it on the cap (the forward mechanics'
    predicted a·ν⁺ ≥ cos γ) with the row active."""
    from qproll.mechanics.lie import exp_so3

    P, c, dt = tick.P, tick.c, tick.c.dt
    nu = P.nu[0].copy()
    tangent = np.cross(nu, [1.0, 0.0, 0.0] if abs(nu[0]) < 0.9 else [0.0, 1.0, 0.0])
    tangent /= np.linalg.norm(tangent)
    a = exp_so3(0.9 * tangent) @ nu  # the contact is 0.9 rad off the dome axis
    P.axis_f[0] = a
    P.nu_target[0] = exp_so3(-0.5 * tangent) @ nu  # further out, away from a
    P.w[W_CENTRING], P.gain[1] = 1.0, 200.0
    r = P.radius[0]

    def cap_value(dq):
        rates = forward_rates(tick.state, c.kin.J @ dq)
        return a @ (nu + dt * rates.q_f_dot[0] / r)

    P.cos_cap[0] = -1.0
    dq0 = solve(tick.assemble())
    assert cap_value(dq0) < a @ nu - 1e-7, "scenario does not roll the contact outward"
    P.cos_cap[0] = a @ nu
    dq = solve(tick.assemble())
    assert cap_value(dq) >= P.cos_cap[0] - 1e-10
    assert abs(cap_value(dq) - P.cos_cap[0]) < 1e-9  # active


def test_flexure_range_and_surface_rows_hold(tick):
    """Rows I5 (usable band) and I6 (flexure range) are satisfied at the solution for a fast spin."""
    tick.P.V_des[:] = 3.0 * SPIN
    qp = tick.assemble()
    dq = solve(qp)
    for name in ("object_surface", "flexure_range"):
        rows = qp.layout.ineq(name)
        v = qp.C[rows] @ dq
        assert np.all(v >= qp.l[rows] - 1e-9) and np.all(v <= qp.u[rows] + 1e-9)
