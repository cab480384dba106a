"""The slow paths of the controllers — the reference mechanics (qproll.mechanics.rates.finger_terms +
assemble) with the numpy assembly, the full form, and the baseline's Ω inversion — against the compiled fast
path, on a closed-loop sequence; and the choice between them made by QPProblem.assemble_tick."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from qproll._codegen_cache import find_compiler
from qproll.control.controller import FeedforwardController, QPController
from qproll.control.kinematics import HandKinematics
from qproll.control.qp import problem as qp_problem

pytestmark = pytest.mark.skipif(find_compiler() is None, reason="no C compiler: there is no fast path")


@pytest.fixture(scope="module")
def sequence(cylinder_start):
    """30 observations of the cylinder task in closed loop (compiled assembly), from the settled start."""
    from sim.plant import SimPlant

    task, _, _ = cylinder_start
    plant = SimPlant(task)
    obs0 = plant.reset()
    c = QPController(task, HandKinematics.from_task(task, joint_names=plant.joint_names), assembly="compiled")
    c.reset(obs0)
    seq = []
    for _ in range(30):
        obs = plant.read()
        seq.append(copy.deepcopy(obs))
        plant.write(c.step(obs))
        plant.step(c.dt)
    plant.close()
    return obs0, seq


def _commands(c, obs0, seq):
    c.reset(obs0)
    out = [c.step(o) for o in seq]
    return np.array([k.q_des for k in out]), np.array([k.dq_des for k in out])


@pytest.mark.parametrize(
    ("cls", "kw", "tol", "formulation"),
    [
        (QPController, {"assembly": "numpy"}, 1e-12, "condensed"),
        # the full form's equality elimination amplifies the 1e-15 differences of the two assemblies
        (QPController, {"assembly": "compiled", "formulation": "full"}, 1e-10, "full"),
        (FeedforwardController, {"assembly": "numpy", "feedback": True}, 1e-12, "feedforward"),
    ],
)
def test_slow_path_commands_match_the_fast_path(cylinder_start, sequence, cls, kw, tol, formulation):
    task, names, _ = cylinder_start
    obs0, seq = sequence
    fast_kw = {"feedback": True} if cls is FeedforwardController else {}
    fast = cls(task, HandKinematics.from_task(task, joint_names=names), assembly="compiled", **fast_kw)
    slow = cls(task, HandKinematics.from_task(task, joint_names=names), **kw)
    q_f, dq_f = _commands(fast, obs0, seq)
    q_s, dq_s = _commands(slow, obs0, seq)
    assert slow.last_info.formulation == formulation
    assert fast.last_info.formulation in ("condensed", "feedforward")
    assert np.abs(dq_s).max() > 1e-3  # the hand moves [rad/s]
    np.testing.assert_allclose(dq_s, dq_f, rtol=0, atol=tol)  # [rad/s]
    np.testing.assert_allclose(q_s, q_f, rtol=0, atol=tol)  # [rad]


def test_a_near_singular_tick_takes_the_reference_mechanics_and_the_full_form(
    cylinder_start, sequence, monkeypatch
):
    """With the near-singularity threshold above every σ_min/σ_max, each tick is near-singular: the problem
    leaves the compiled path, says why, and solves the full form; its commands are the full form's."""
    task, names, _ = cylinder_start
    obs0, seq = sequence
    ref = QPController(task, HandKinematics.from_task(task, joint_names=names), formulation="full")
    q_r, dq_r = _commands(ref, obs0, seq)
    monkeypatch.setattr(qp_problem, "NEAR_SINGULAR_REL", 2.0)
    c = QPController(task, HandKinematics.from_task(task, joint_names=names), assembly="compiled")
    q_c, dq_c = _commands(c, obs0, seq)
    info = c.last_info
    assert info.formulation == "full"
    assert any("near-singular" in n for n in info.notes)
    np.testing.assert_allclose(dq_c, dq_r, rtol=0, atol=1e-10)
    np.testing.assert_allclose(q_c, q_r, rtol=0, atol=1e-10)
