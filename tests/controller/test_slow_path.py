"""The slow paths (numpy assembly, full form, feedforward fallback) on the compiled rate equations give the
commands of the reference mechanics (qproll.mechanics.rates.finger_terms + assemble) on a closed-loop sequence."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from qproll.control.controller import FeedforwardController, QPController
from qproll.control.kinematics import HandKinematics
from qproll.control.sensing import GRAVITY_W
from qproll.mechanics_fast import RateSystemBuilder


@pytest.fixture(scope="module")
def sequence(cylinder_start):
    """30 observations of the cylinder task in closed loop (numpy assembly), from the settled start."""
    from sim.plant import SimPlant

    task, _, _ = cylinder_start
    plant = SimPlant(task)
    obs0 = plant.reset()
    c = QPController(task, HandKinematics.from_task(task, joint_names=plant.joint_names), assembly="numpy")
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
    ("cls", "kw", "tol"),
    [
        (QPController, {"assembly": "numpy"}, 1e-12),
        # the full form's equality elimination amplifies the 1e-15 differences of the rate equations
        # (measured 1.4e-11)
        (QPController, {"formulation": "full"}, 1e-10),
        (FeedforwardController, {"assembly": "numpy", "feedback": True}, 1e-12),
    ],
)
def test_slow_path_commands_match_the_reference_mechanics(cylinder_start, sequence, cls, kw, tol):
    task, names, _ = cylinder_start
    obs0, seq = sequence
    fast = cls(task, HandKinematics.from_task(task, joint_names=names), **kw)
    assert fast.rates.backend in ("compiled", "interpreted")
    ref = cls(task, HandKinematics.from_task(task, joint_names=names), **kw)
    ref.rates = RateSystemBuilder(ref.n, ref.sensing.env.kind, backend="numpy")
    s = ref.sensing
    ref.rates.set_constants(
        s.surface, ref.kin.T_af0, s.K_spr, s.fingertips, s.mass_kg, s.com_o, GRAVITY_W, s.env
    )
    q_f, dq_f = _commands(fast, obs0, seq)
    q_r, dq_r = _commands(ref, obs0, seq)
    assert np.abs(dq_r).max() > 1e-3  # the hand moves [rad/s]
    np.testing.assert_allclose(dq_f, dq_r, rtol=0, atol=tol)  # [rad/s]
    np.testing.assert_allclose(q_f, q_r, rtol=0, atol=tol)  # [rad]


def test_the_rate_backend_is_reported_on_the_first_tick(cylinder_start, new_controller):
    _, _, obs = cylinder_start
    c = new_controller(assembly="numpy")
    assert c.rates.note
    c.step(obs)
    assert c.rates.note in c.last_info.notes
    c.step(obs)
    assert c.rates.note not in c.last_info.notes
