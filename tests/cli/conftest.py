"""Fixtures of the command-line tests: the fake plant and controller, the test task, a fake run."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from qproll.cli import execute_run, make_reference
from qproll.task.loading import load_task

HERE = Path(__file__).parent
REPO = HERE.parents[1]
FAKE_TASK = HERE / "data" / "fake_spin.yaml"

_spec = importlib.util.spec_from_file_location("cli_fakes", HERE / "fakes.py")
fakes_module = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fakes_module)


@pytest.fixture
def fakes():
    """The module tests/cli/fakes.py (FakePlant, FakeController and their constants)."""
    return fakes_module


@pytest.fixture
def fake_task():
    return load_task(FAKE_TASK)


@pytest.fixture
def run_fake(tmp_path):
    """``run_fake(task, plant_kw={}, controller_kw={}, plots=False) -> (summary, out_dir, plant)``."""

    def run(task, plant_kw=None, controller_kw=None, plots=False, name="run"):
        plant = fakes_module.FakePlant(task, **(plant_kw or {}))
        obs = plant.reset()
        controller = fakes_module.FakeController(task, **(controller_kw or {}))
        controller.reset(obs)
        out = tmp_path / name
        summary, error = execute_run(
            task, plant, controller, make_reference(task, plant.truth().T_wo), out, plots=plots
        )
        if error is not None:
            summary["error"] = error  # for the tests only: the exception that stopped the loop
        return summary, out, plant

    return run
