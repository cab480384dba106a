"""Closed-loop runs of the shipped tasks with the real plant (sim.plant.SimPlant) and controller
(qproll.control.controller), shortened for CI, through ``qproll run``: each must succeed by its own task's
criteria (no criteria are loosened here), and the QP controller must keep the grasp on cylinder_spin and
screw with the sensor noise on, for other noise seeds too."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from qproll.apps.runlog import load_log
from qproll.cli import main
from qproll.task.loading import load_task

REPO = Path(__file__).parents[2]
SHIPPED = sorted((REPO / "problems").glob("*.yaml"))
SHORT_S = 2.0

pytestmark = pytest.mark.slow


def _run(tmp_path, task_path, *extra):
    out = tmp_path / "run"
    rc = main(["run", str(task_path), "--out", str(out), "--quiet", "--no-plots", *extra])
    summary = json.loads((out / "summary.json").read_text())
    return rc, summary, out


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
def test_shipped_task_succeeds_shortened(tmp_path, path):
    rc, s, out = _run(tmp_path, path, "--duration", str(SHORT_S))
    task = load_task(path)
    assert s["ticks"] == round(SHORT_S * task.loop.rate_hz)
    assert s["success"], s["failures"]
    assert rc == 0
    assert s["grasp_maintained"] and s["end_reason"] == "completed"
    # The object really moved (a run that stands still cannot pass by luck of a flat trajectory).
    log = load_log(out / "log.npz")
    moved = np.linalg.norm(log["T_wo"][-1, :3, :3] - log["T_wo"][0, :3, :3])
    assert moved > 0.05, "the object barely turned: the shortened run tests nothing"
    # Every tick was solved by the QP (no hold, no failure).
    assert set(s["qp_status_counts"]) <= {"optimal", "relaxed"}, s["qp_status_counts"]


@pytest.mark.parametrize("name", ["cylinder_spin", "screw"])
@pytest.mark.parametrize("seed", [1, 2])
def test_qp_keeps_the_grasp_with_sensor_noise(tmp_path, name, seed):
    path = REPO / "problems" / f"{name}.yaml"
    task = load_task(path)
    sim = task.plant.sim
    assert sim.tactile.noise and sim.vision.noise, "the shipped task must have its sensor noise on"
    assert sim.vision.rotation_noise_rad > 0 and sim.tactile.deflection_noise_m > 0
    assert task.controller.kind == "qp"
    rc, s, _ = _run(tmp_path, path, "--duration", str(SHORT_S), "--seed", str(seed))
    assert s["seed"] == seed
    assert s["grasp_maintained"], s["failures"]
    assert s["min_normal_force_n"] >= task.success.min_normal_force_n
    assert s["max_slip_m"] <= task.success.max_slip_m
    assert s["success"] and rc == 0, s["failures"]


@pytest.mark.parametrize("kind", ["feedforward", "feedforward+feedback"])
def test_baseline_controllers_run_through_the_cli(tmp_path, kind):
    _, s, out = _run(
        tmp_path, REPO / "problems" / "cylinder_spin.yaml", "--duration", "0.5", "--controller", kind
    )
    assert s["controller"] == kind and s["ticks"] == 250 and s["end_reason"] == "completed"
    assert load_task(out / "task.yaml").controller.kind == kind  # the resolved task has the override
