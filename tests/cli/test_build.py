"""The run builder (qproll.apps.build): one build order for every run, everything closed on every exit,
and the applications that run a task (``run``, ``compare``, ``bench tick``) all start through it."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from qproll.apps.build import RunParts, build_run

REPO = Path(__file__).parents[2]
CYL = REPO / "problems" / "cylinder_spin.yaml"


class _Spy:
    """A fake plant and controller (tests/cli/fakes.py) that write every call the builder makes into
    ``calls``, failing with ``exc`` at the call named ``fail``. The plant knows its joint names only once
    configured, as the hand driver does, and lists them in an order of its own (the model's reversed)."""

    def __init__(self, fakes, fail: str | None = None, exc: type[BaseException] = RuntimeError, truth=True):
        self.fakes, self.fail, self.exc, self.truth = fakes, fail, exc, truth
        self.calls: list[str] = []
        self.plant = self.controller = self.kinematics = self.reset_with = None

    def _call(self, name: str) -> None:
        self.calls.append(name)
        if self.fail == name:
            raise self.exc(f"{name} failed")

    def make_plant(self, task):
        spy, fake = self, self.fakes.FakePlant(task)
        self._call("plant built")

        class Plant:
            configured = closed = False

            @property
            def joint_names(self):
                if not self.configured:
                    raise RuntimeError("joint names asked for before configure()")
                return tuple(reversed(fake.joint_names))

            def configure(self):
                spy._call("plant.configure")
                self.configured = True

            def reset(self, seed=None):
                spy._call(f"plant.reset(seed={seed})")
                return fake.reset(seed)

            def close(self):
                spy.calls.append("plant.close")
                self.closed = True

        if self.truth:
            Plant.truth = lambda self: fake.truth()
        self.plant = Plant()
        return self.plant

    def make_controller(self, task, kinematics):
        spy, fake = self, self.fakes.FakeController(task)
        self.kinematics = kinematics
        self._call("controller built")

        class Controller:
            def reset(self, obs):
                spy.reset_with = obs
                spy._call("controller.reset")
                fake.reset(obs)

            def step(self, obs):
                return fake.step(obs)

            def close(self):
                spy._call("controller.close")

        self.controller = Controller()
        return self.controller


@pytest.fixture
def seeded_task(fake_task):
    task = fake_task.model_copy(deep=True)
    task.plant.seed = 7
    return task


def test_build_order(seeded_task, fakes):
    """plant → configure → kinematics and controller → plant.reset(seed) → controller.reset(obs)."""
    task, spy, stages = seeded_task, _Spy(fakes), []
    with build_run(task, spy.make_plant, spy.make_controller, stages.append) as parts:
        assert spy.calls == ["plant built", "plant.configure", "controller built"]
        # the kinematics were built after configure(), in the plant's joint order, not the model's
        assert parts.kinematics is spy.kinematics
        model_order = fakes.FakePlant(task).joint_names
        assert parts.kinematics.joint_names == parts.plant.joint_names == tuple(reversed(model_order))
        obs, reference = parts.start()
        assert spy.calls[3:] == ["plant.reset(seed=7)", "controller.reset"]
        assert spy.reset_with is obs
        # with ground truth (simulation) the reference starts at the true pose, not the observed one
        T_des0, _ = reference(0.0)
        np.testing.assert_allclose(T_des0, parts.plant.truth().T_wo, atol=1e-12)
        assert np.abs(T_des0 - obs.object.T_wo).max() > 1e-6  # the fake's vision noise
    assert spy.calls[5:] == ["controller.close", "plant.close"]
    assert stages == [
        "building the sim plant",
        f"building the {task.controller.kind} controller",
        f"settling the initial grasp ({task.initial_grasp.settle_s:g} s)",
    ]


def test_reference_starts_at_the_observed_pose_without_ground_truth(seeded_task, fakes):
    spy = _Spy(fakes, truth=False)
    with build_run(seeded_task, spy.make_plant, spy.make_controller) as parts:
        obs, reference = parts.start()
        np.testing.assert_allclose(reference(0.0)[0], obs.object.T_wo, atol=1e-12)


_BUILD = ["plant built", "plant.configure", "controller built"]
_START = ["plant.reset(seed=7)", "controller.reset"]
_CLOSE = ["controller.close", "plant.close"]


@pytest.mark.parametrize(
    "fail, calls",
    [
        ("plant built", ["plant built"]),  # nothing was built: nothing to close
        ("plant.configure", [*_BUILD[:2], "plant.close"]),
        ("controller built", [*_BUILD, "plant.close"]),
        ("plant.reset(seed=7)", [*_BUILD, _START[0], *_CLOSE]),
        ("controller.reset", [*_BUILD, *_START, *_CLOSE]),
        ("controller.close", [*_BUILD, *_START, *_CLOSE]),  # the plant is closed all the same
    ],
)
@pytest.mark.parametrize("exc", [RuntimeError, KeyboardInterrupt])
def test_everything_built_is_closed_on_error(seeded_task, fakes, fail, calls, exc):
    spy = _Spy(fakes, fail=fail, exc=exc)
    with pytest.raises(exc, match=f"{re.escape(fail)} failed"):
        with build_run(seeded_task, spy.make_plant, spy.make_controller) as parts:
            parts.start()
    assert spy.calls == calls


def test_run_compare_and_bench_tick_start_the_same_way(tmp_path, monkeypatch):
    """The three applications that run a task build it with :func:`build_run` and start it with
    :meth:`RunParts.start`: on the same task and seed their first commands are the same to the bit."""
    from qproll.apps.bench_tick import bench_tick
    from qproll.apps.compare import Scenario, run_one
    from qproll.cli import main
    from qproll.task.loading import load_task

    first: dict[str, np.ndarray] = {}
    app = {"name": ""}
    start = RunParts.start

    def spying_start(self):
        obs, reference = start(self)
        step = self.controller.step

        def first_step(o):
            cmd = step(o)
            first.setdefault(app["name"], np.concatenate([cmd.q_des, cmd.dq_des]))
            return cmd

        self.controller.step = first_step
        return obs, reference

    monkeypatch.setattr(RunParts, "start", spying_start)
    seed = 3
    app["name"] = "run"
    argv = ["run", str(CYL), "--seed", str(seed), "--duration", "0.01", "--out", str(tmp_path / "r")]
    assert main([*argv, "--quiet", "--no-plots"]) == 0
    app["name"] = "compare"
    record = run_one(CYL, Scenario("nominal"), "qp", seed, duration_s=0.01)
    assert record["ticks"] == 5, record.get("message")
    app["name"] = "bench tick"
    task = load_task(CYL)
    task.plant.seed = seed
    bench_tick(task, solvers=["daqp"], ticks=2)
    assert set(first) == {"run", "compare", "bench tick"}
    np.testing.assert_array_equal(first["compare"], first["run"])
    np.testing.assert_array_equal(first["bench tick"], first["run"])
    assert np.any(first["run"] != 0.0)
