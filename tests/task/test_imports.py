"""The task layer's imports: loading a task needs neither Pinocchio nor MuJoCo, and the task and control
layers import each other's modules in either order without a cycle."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).parents[2]


def _run(code: str) -> None:
    r = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_loading_a_task_stays_light():
    _run(
        "import sys; import qproll.task.feasibility, qproll.task.loading, qproll.task.model, qproll.task.physical; "
        "qproll.task.loading.load_task('problems/cylinder_spin.yaml'); "
        "heavy = {'pinocchio', 'mujoco', 'casadi', 'qproll.control.kinematics'} & set(sys.modules); "
        "assert not heavy, heavy"
    )


@pytest.mark.parametrize(
    "first",
    ["qproll.control.sensing", "qproll.task.feasibility", "qproll.task.initial_grasp", "qproll.task.model"],
)
def test_no_import_cycle(first):
    _run(f"import {first}; import qproll.control.sensing, qproll.task.feasibility, qproll.task.initial_grasp")
