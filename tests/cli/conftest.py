"""Fixtures of the command-line tests: the fake plant and controller, the test task, a fake run."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

from qproll.apps.build import build_run
from qproll.apps.run import execute_run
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
    """``run_fake(task, plant_kw={}, controller_kw={}, plots=False) -> (summary, out_dir, plant)``: the
    fake plant and controller built and started by the run builder, then run into a folder."""

    def run(task, plant_kw=None, controller_kw=None, plots=False, name="run"):
        parts = build_run(
            task,
            plant_factory=lambda t: fakes_module.FakePlant(t, **(plant_kw or {})),
            controller_factory=lambda t, kin: fakes_module.FakeController(t, **(controller_kw or {})),
        )
        with parts:
            _, reference = parts.start()
            out = tmp_path / name
            summary, error = execute_run(task, parts.plant, parts.controller, reference, out, plots=plots)
        if error is not None:
            summary["error"] = error  # for the tests only: the exception that stopped the loop
        return summary, out, parts.plant

    return run
