"""Every solver qproll knows (one not installed skips) reaches the same solution, within its tolerance, on
QPs recorded from closed-loop runs of the cylinder task (a normal run and an aggressive one with many rows
active)."""

from __future__ import annotations

import numpy as np
import pytest

from qproll.control.controller import QPController
from qproll.control.kinematics import HandKinematics
from qproll.control.qp.data import QPData, QPStatus
from qproll.control.qp.solvers import make_backend
from qproll.task.feasibility import solver_installed

from ..optional import QPROLL_SOLVERS, solver_cases

SOLVERS = solver_cases(QPROLL_SOLVERS, solver_installed)
# Joint-rate agreement with the reference [rad/s]. The joint-rate regulariser ρ = 1e-5 leaves H with
# eigenvalues ~1e-5, so a solver stopping at a KKT residual ε is off by up to ~ε/ρ along those directions.
# Measured worst cases on this set at ε = 1e-9: daqp 5e-14, quadprog 8e-12, proxqp 6e-5 (native) /
# 2e-5 (qpsolvers, duality-gap check on), osqp 3e-4 (no polishing) / 9e-5, clarabel 2e-3, piqp 3e-3.
# The tolerances below are those with a margin of ~3.
X_TOL = {"daqp": 1e-10, "qpsolvers:daqp": 1e-10, "qpsolvers:quadprog": 1e-10, "proxqp": 2e-4}
X_TOL |= {"qpsolvers:proxqp": 6e-5, "qpsolvers:piqp": 1e-2, "qpsolvers:clarabel": 6e-3}
X_TOL |= {"osqp": 1e-3, "qpsolvers:osqp": 3e-4}


@pytest.fixture(scope="module")
def recorded(cylinder_start, tmp_path_factory):
    """Hard condensed QPs of two short closed-loop runs (normal and aggressive motion)."""
    from sim.plant import SimPlant

    task0, _, _ = cylinder_start
    # The recorded run must not depend on the machine's load: with the task's 2 ms a solve can hit the
    # time limit, and the hard QP of such a tick is recorded as if it had been solved.
    normal = task0.model_copy(deep=True)
    normal.controller.solver.time_limit_s = 1.0
    fast = normal.model_copy(deep=True)
    fast.motion.waypoints[1].t_s = 0.1  # 0.35 rad in 0.1 s: acceleration limits active
    problems, active = [], 0
    for task in (normal, fast):
        plant = SimPlant(task)
        obs = plant.reset()
        c = QPController(task, HandKinematics.from_task(task, joint_names=plant.joint_names))
        c.reset(obs)
        path = tmp_path_factory.mktemp("rec") / "qp.npz"
        c.record_qp(path)
        for _ in range(120):
            plant.write(c.step(obs))
            plant.step(c.dt)
            obs = plant.read()
        c.record_qp(None)
        plant.close()
        d = np.load(path)
        for k in range(0, d["H"].shape[0], 8):
            qp = QPData.from_arrays(
                {key: d[key][k] for key in ("H", "g", "A", "b", "C", "l", "u", "lb", "ub")}
            )
            problems.append((qp, str(d["status"][k])))
            if problems[-1][1] != "optimal":
                continue
            x = d["x"][k]
            assert np.isfinite(x).all(), f"tick {k} is recorded optimal without a solution"
            Cx = qp.C @ x
            active += int(np.sum(np.isclose(Cx, qp.u, atol=1e-9)) + np.sum(np.isclose(Cx, qp.l, atol=1e-9)))
            active += int(np.sum(np.isclose(x, qp.ub, atol=1e-12)) + np.sum(np.isclose(x, qp.lb, atol=1e-12)))
    assert active > 0, "the recorded set should have active constraints"
    assert sum(st == "optimal" for _, st in problems) >= 20
    return problems


def _reference(qp: QPData) -> np.ndarray:
    r = make_backend("daqp", tolerance=1e-12).solve(qp)
    assert r.status is QPStatus.OPTIMAL
    return r.x.copy()


@pytest.mark.parametrize("name", SOLVERS)
def test_solver_reaches_the_reference_on_recorded_problems(name, recorded):
    backend = make_backend(name, tolerance=1e-9, time_limit_s=1.0)
    tol = X_TOL.get(name, 1e-3)
    for qp, recorded_status in recorded:
        r = backend.solve(qp)
        if recorded_status != "optimal":  # the hard QP was infeasible (the controller went elastic)
            assert r.status is not QPStatus.OPTIMAL
            continue
        assert r.status is QPStatus.OPTIMAL, r.message
        x_ref = _reference(qp)
        assert np.abs(r.x - x_ref).max() <= tol
        _, ineq = qp.residuals(r.x)
        assert ineq <= 1e-6
        f_ref = qp.objective(x_ref)
        assert qp.objective(r.x) <= f_ref + 1e-6 * abs(f_ref) + 1e-8
