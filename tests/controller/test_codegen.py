"""The compiled assembly (casadi-generated C, zero-copy buffers) against the numpy reference built on
qproll.mechanics.rates: the same QP, condensation map and desired twist to 1e-12 on random states."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from qproll._codegen_cache import find_compiler
from qproll.mechanics import lie

from .conftest import reference_physics, set_reference

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler")


def _random_observation(obs0, rng):
    """The start observation with every reading moved: joints, tactile deflections, contact directions,
    wrenches, object pose."""
    obs = copy.deepcopy(obs0)
    obs.joints.q = obs.joints.q + rng.normal(scale=0.05, size=obs.joints.q.shape)
    for r in obs.tactile:
        X = np.concatenate([rng.normal(scale=0.08, size=3), rng.normal(scale=0.002, size=3)])
        r.T_af = r.T_af @ lie.exp_se3(X)
        nu = r.nu_f + rng.normal(scale=0.3, size=3)
        r.nu_f = nu / np.linalg.norm(nu)
        r.F_con_a = r.F_con_a + rng.normal(scale=0.5, size=6)
    T = obs.object.T_wo.copy()
    obs.object.T_wo = (
        lie.exp_se3(np.concatenate([rng.normal(scale=0.3, size=3), rng.normal(scale=0.003, size=3)])) @ T
    )
    return obs


@pytest.fixture(scope="module")
def compiled_controller(cylinder_start):
    from qproll.control.controller import QPController
    from qproll.control.kinematics import HandKinematics

    task, names, obs = cylinder_start
    c = QPController(task, HandKinematics.from_task(task, joint_names=names), assembly="compiled")
    c.reset(obs)
    return c


def _rel(a, b):
    fin = np.isfinite(a)
    assert np.array_equal(fin, np.isfinite(b))
    scale = max(np.abs(a[fin]).max(initial=0.0), 1e-300)
    return float(np.abs(a[fin] - b[fin]).max(initial=0.0) / scale)


def test_compiled_and_numpy_assembly_agree_on_random_states(compiled_controller, cylinder_start, rng):
    c = compiled_controller
    _, _, obs0 = cylinder_start
    P, prob = c.problem.P, c.problem
    worst = {}
    for _ in range(10):
        obs = _random_observation(obs0, rng)
        assert c.sensing.update(obs).ok
        c._V_pred[:] = rng.normal(scale=0.3, size=6)
        set_reference(c, c.t0 + rng.uniform(0.0, 7.0), age_s=rng.uniform(0.0, 0.05))
        c.dq_cmd[:] = rng.normal(scale=0.1, size=c.sizes.nq)
        # reference: mechanics + numpy assembly
        _, _, system = reference_physics(c)
        ref = prob.assemble(system, c.kin.q, c.dq_cmd, reference=True).copy()
        M_ref, m0_ref, V_ref = P.Mmap.copy(), P.m0.copy(), P.V_des.copy()
        # compiled, from the raw fields only
        out = prob.assemble(None, c.kin.q, c.dq_cmd)
        for k in ("H", "g", "C", "l", "u", "lb", "ub"):
            worst[k] = max(worst.get(k, 0.0), _rel(getattr(ref, k), getattr(out, k)))
        obj = slice(c.sizes.zeta.start, c.sizes.zeta.start + 6)  # what the compiled map exposes
        worst["Mmap"] = max(worst.get("Mmap", 0.0), _rel(M_ref[obj], P.Mmap[obj]))
        worst["m0"] = max(worst.get("m0", 0.0), np.abs(m0_ref[obj] - P.m0[obj]).max())
        worst["V_des"] = max(worst.get("V_des", 0.0), _rel(V_ref, prob.assembler.V_des))
        # the compiled σ check sees the same (non-)singularity: L is invertible iff Ω is
        assert np.linalg.svd(prob.assembler.L, compute_uv=False)[-1] > 0.0
    assert max(worst.values()) < 1e-12, worst


def test_compiled_and_numpy_prediction_agree_on_random_states(compiled_controller, cylinder_start, rng):
    """The predict phase (V_o and the per-finger margins at t + Δt) compiled = numpy, on random states and
    random joint rates, to 1e-12 relative."""
    _, _, obs0 = cylinder_start
    c = compiled_controller
    assert c.predictor.compiled
    for _ in range(10):
        obs = _random_observation(obs0, rng)
        assert c.sensing.update(obs).ok
        set_reference(c, obs.t)
        c.problem.assemble(None, c.kin.q, c.dq_cmd)
        dtheta = rng.normal(scale=0.5, size=c.sizes.nq)
        fast, ref = c.predictor(dtheta), c.predictor.numpy(dtheta)
        for name in ("V_o_pred", "friction_margin", "normal_force_n", "cap_margin"):
            assert _rel(getattr(fast, name), getattr(ref, name)) < 1e-12, name


def test_controller_runs_the_compiled_path(compiled_controller, cylinder_start):
    _, _, obs = cylinder_start
    c = compiled_controller
    c.reset(obs)
    cmd = c.step(obs)
    assert c.last_info.status.value == "optimal" and c.last_info.formulation == "condensed"
    assert "physics" not in c.last_info.phases_s  # the reference mechanics were not called
    assert np.all(np.isfinite(cmd.q_des))


def test_no_compiler_falls_back_to_numpy_and_says_so(cylinder_start, monkeypatch, tmp_path):
    from qproll.control.controller import QPController
    from qproll.control.kinematics import HandKinematics

    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))  # a missing compiler, an empty cache
    monkeypatch.setenv("QPROLL_CACHE", str(tmp_path))
    task, names, obs = cylinder_start
    c = QPController(task, HandKinematics.from_task(task, joint_names=names), assembly="auto")
    assert c.problem.assembler is c.problem.reference_assembler
    assert "no C compiler" in c.assembly_note
    # the other compiled pieces of the tick fall back too, and say why
    assert not c.predictor.compiled and "no C compiler" in c.predictor.note
    assert c.kin.backend == "pinocchio" and "no C compiler" in c.kin.kinematics_note
    c.reset(obs)
    c.step(obs)
    assert "no C compiler" in c.last_info.notes[0]  # reported in the first tick's notes too
    assert c.last_info.status.value == "optimal"
    with pytest.raises(RuntimeError, match="no C compiler"):
        QPController(task, HandKinematics.from_task(task, joint_names=names), assembly="compiled")


def test_compiled_finiteness_output_sees_a_non_finite_grasp(compiled_controller, cylinder_start, rng):
    """The assembly's one finiteness number is finite on a usable state and non-finite as soon as a raw
    field is (here a fingertip pose written behind sensing's back), where H, g or L are non-finite too."""
    c = compiled_controller
    _, _, obs0 = cylinder_start
    prob = c.problem
    assert c.sensing.update(_random_observation(obs0, rng)).ok
    set_reference(c, c.t0)
    prob.assemble(None, c.kin.q, c.dq_cmd)
    arrays = lambda: (prob.hard.H, prob.hard.g, prob.assembler.L)  # noqa: E731
    assert prob.assembler.finite and all(np.isfinite(a).all() for a in arrays())
    kept = prob.P.T_af[1, 0, 3]
    try:
        prob.P.T_af[1, 0, 3] = np.nan
        prob.assemble(None, c.kin.q, c.dq_cmd)
        assert not prob.assembler.finite
        assert not all(np.isfinite(a).all() for a in arrays())
    finally:
        prob.P.T_af[1, 0, 3] = kept


def test_compiled_path_sigma_min_is_that_of_the_condensed_object_matrix(
    compiled_controller, cylinder_start, rng
):
    """σ_min reported on the compiled path is the smallest singular value of L (numpy's SVD as the
    reference), evaluated at the first tick after a reset and every SIGMA_EVERY ticks."""
    from qproll.control.qp.problem import SIGMA_EVERY

    c = compiled_controller
    _, _, obs0 = cylinder_start
    prob = c.problem
    prob.reset()
    for k in range(SIGMA_EVERY + 1):
        assert c.sensing.update(_random_observation(obs0, rng)).ok
        set_reference(c, c.t0)
        tick = prob.assemble_tick(c.kin.q, c.dq_cmd, lambda: pytest.fail("left the compiled path"))
        if k % SIGMA_EVERY == 0:
            expect = np.linalg.svd(prob.assembler.L, compute_uv=False)[-1]
            assert expect > 0.0 and abs(tick.sigma_min - expect) <= 1e-12 * expect, k
            evaluated = tick.sigma_min
        assert tick.sigma_min == evaluated and tick.formulation == "condensed"
