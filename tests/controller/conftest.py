"""Shared fixtures of the controller tests: the cylinder task on the MuJoCo plant (noise off), and a
QP controller set up at its initial grasp."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qproll.control.controller import QPController
from qproll.control.kinematics import HandKinematics
from qproll.mechanics import rates
from qproll.task.loading import load_task

ROOT = Path(__file__).resolve().parents[2]
CYLINDER = ROOT / "problems" / "cylinder_spin.yaml"


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261214)


def quiet_task(path: Path = CYLINDER):
    """The task with sensor noise off (exact readings, so the tests can assert tight tolerances)."""
    task = load_task(path)
    task.plant.sim.tactile.noise = False
    task.plant.sim.vision.noise = False
    return task


@pytest.fixture(scope="module")
def cylinder_start():
    """(task, plant joint names, first observation) of the cylinder task after settling."""
    from sim.plant import SimPlant

    task = quiet_task()
    plant = SimPlant(task)
    obs = plant.reset()
    names = plant.joint_names
    plant.close()
    return task, names, obs


class Tick:
    """One tick of a QP controller taken apart: state, rate system, parameters, assembled QP."""

    def __init__(self, controller: QPController, obs):
        self.c = controller
        self.obs = obs
        sensed = controller.sensing.update(obs)
        assert sensed.ok, sensed.hold_reasons
        set_reference(controller, obs.t)
        self.state, self.terms, self.system = reference_physics(controller)
        self.P = controller.problem.P

    def assemble(self):
        return self.c.problem.assemble(self.system, self.c.kin.q, self.c.dq_cmd)


def set_reference(c, t_obs: float, pose_fresh: bool = True, age_s: float = 0.0) -> None:
    """The controller's reference phase at observation time ``t_obs``, with the vision pose ``age_s`` old."""
    r = c.reference.sample(t_obs, pose_fresh)
    c.problem.set_reference(r.T_des, r.V_ff, r.kp, age_s, c._V_pred, r.Fdot_des)


def reference_physics(c):
    """(state, terms, system) of the reference mechanics at the sensed grasp, with P's physics fields and
    V_o* filled from them (what the slow path does)."""
    state = c.sensing.grasp_state()
    terms = rates.finger_terms(state)
    system = rates.assemble(state, terms=terms)
    c.problem.set_physics(terms, c.sensing.T_wf, c.sensing.surface)
    c.problem.P.V_des[:] = c.problem.desired_twist()
    return state, terms, system


def make_controller(task, names, **kw) -> QPController:
    kin = HandKinematics.from_task(task, joint_names=names)
    kw.setdefault("assembly", "numpy")
    return QPController(task, kin, **kw)


@pytest.fixture
def tick(cylinder_start):
    task, names, obs = cylinder_start
    c = make_controller(task, names)
    c.reset(obs)
    return Tick(c, obs)


@pytest.fixture
def new_controller(cylinder_start):
    """Factory: a QP controller for the cylinder task (optionally a modified task), reset at the start."""
    task0, names, obs = cylinder_start

    def make(task=None, **kw) -> QPController:
        c = make_controller(task or task0, names, **kw)
        c.reset(obs)
        return c

    return make


@pytest.fixture
def take_tick(cylinder_start):
    """Factory: :class:`Tick` of a controller at the start observation."""
    _, _, obs = cylinder_start
    return lambda c: Tick(c, obs)
