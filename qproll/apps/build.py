"""The run builder: a task's plant, hand kinematics and controller, put together in one order.

Every closed-loop use of a task builds here — ``qproll run``, ``qproll compare``, ``qproll bench tick``, the
tick profile, the QP-set recording — and the hand emulator takes its plant from :func:`make_sim_plant`.
The order, the same for all of them:

1. the plant (:func:`make_plant`), and ``configure()`` when it has one: the hand driver opens its link and
   learns the joint names from the hand, which the kinematics needs;
2. the hand kinematics in the plant's joint order, and the controller on it. Everything slow (the hand
   model, the compiled assembly, the solver workspaces) is built before the reset, because on hardware the
   hand is live from the reset on: activated, with its command watchdog running;
3. ``plant.reset(seed)`` (:meth:`RunParts.start`): the simulated grasp settles, or the hand goes to its
   initial grasp and activates;
4. ``controller.reset(obs)`` at that first observation;
5. the reference (the desired object motion the run log records) from the start pose: the true pose when
   the plant has ground truth (simulation), so that the logged tracking error, measured against the true
   pose, starts at zero; else the observed (vision) pose, which is then also what the error is measured on.

:func:`build_run` closes the plant when a later part of the build fails; from then on :class:`RunParts`
closes the controller (which writes a QP recording) and the plant on every exit, used as a context manager.

The kinematics (Pinocchio) and the controller are imported when first built, so that a process that only
wants the plant (the hand emulator) does not load them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from qproll.apps.backend import import_backend
from qproll.apps.loop import Reference
from qproll.control.plant import Controller, Observation, Plant
from qproll.task.schema import TaskConfig

if TYPE_CHECKING:
    from qproll.control.kinematics import HandKinematics

__all__ = [
    "ControllerFactory",
    "PlantFactory",
    "RunParts",
    "Stage",
    "build_controller",
    "build_run",
    "make_plant",
    "make_reference",
    "make_sim_plant",
]

PlantFactory = Callable[[TaskConfig], Plant]
# Builds the controller of a task on hand kinematics that are already in the plant's joint order.
ControllerFactory = Callable[[TaskConfig, "HandKinematics"], Controller]
Stage = Callable[[str], None]


def _quiet(text: str) -> None:
    """A stage report nobody reads (text unused)."""


def make_sim_plant(task: TaskConfig) -> Plant:
    """The task's simulated plant, ``sim.plant.SimPlant`` with the noise seed ``plant.seed``, whatever
    ``plant.kind`` says (the benchmarks and the hand emulator simulate a task meant for the hand)."""
    SimPlant = import_backend("sim.plant", "SimPlant", "the simulated plant")
    return SimPlant(task, seed=task.plant.seed)


def make_plant(task: TaskConfig) -> Plant:
    """The plant ``plant.kind`` asks for: :func:`make_sim_plant`, or ``hardware.driver.HandDriver`` on the
    ``plant.hardware`` section. Both are imported here, so qproll itself depends on neither."""
    if task.plant.kind == "sim":
        lat = task.plant.hand_latency(task._base_dir)
        if lat.command_s or lat.state_s:
            LatentPlant = import_backend("sim.latency", "LatentPlant", "the simulated plant's latency")
            return LatentPlant(make_sim_plant(task), lat.command_s, lat.state_s, task.plant.sim.timestep_s)
        return make_sim_plant(task)
    if task.plant.hardware.get("bus") == "dynamixel":
        what = "the Dynamixel joint backend (plant.hardware.bus dynamixel)"
        return import_backend("hardware.dynamixel.driver", "DynamixelDriver", what).for_task(task)
    HandDriver = import_backend("hardware.driver", "HandDriver", "the hardware plant (plant.kind hardware)")
    return HandDriver(task.plant.hardware)


def make_reference(task: TaskConfig, T_wo0: np.ndarray) -> Reference:
    """The task's desired object motion (:class:`qproll.control.trajectory.DesiredMotion`) from the start
    pose ``T_wo0`` [m]; ``angle_rad`` waypoints turn about the environment joint's screw axis."""
    from qproll.control.trajectory import DesiredMotion
    from qproll.task.model import environment_from_task

    env = environment_from_task(task)
    joint_axis = env.S[:, 0] if env.kind in ("hinge", "screw") else None
    return DesiredMotion(task.motion, T_wo0, joint_axis).sample


def build_controller(
    task: TaskConfig,
    joint_names: Sequence[str] | None,
    controller_factory: ControllerFactory | None = None,
) -> tuple[HandKinematics, Controller]:
    """The hand kinematics in the order ``joint_names`` (None: the model's order) and the controller on
    them: ``controller_factory(task, kinematics)``, by default the one ``controller.kind`` asks for
    (:func:`qproll.control.controller.make_controller`)."""
    from qproll.control.controller import make_controller
    from qproll.control.kinematics import HandKinematics

    names = None if joint_names is None else list(joint_names)
    kinematics = HandKinematics.from_task(task, joint_names=names)
    factory = make_controller if controller_factory is None else controller_factory
    return kinematics, factory(task, kinematics)


@dataclass
class RunParts:
    """The built parts of one run (see the module docstring for the order); a context manager that closes
    them. ``task`` is the plant's task (what the run is judged by), which the controller's task equals
    unless the run has model error (:func:`build_run`)."""

    task: TaskConfig
    plant: Plant
    kinematics: HandKinematics
    controller: Controller
    stage: Stage = _quiet

    def start(self) -> tuple[Observation, Reference]:
        """Reset the plant with ``plant.seed`` and the controller at its first observation; returns that
        observation and the reference from the start pose (true in simulation, else observed)."""
        self.stage(f"settling the initial grasp ({self.task.initial_grasp.settle_s:g} s)")
        obs = self.plant.reset(seed=self.task.plant.seed)
        self.controller.reset(obs)
        truth = getattr(self.plant, "truth", None)
        T_wo0 = truth().T_wo if truth is not None else obs.object.T_wo
        return obs, make_reference(self.task, np.array(T_wo0))

    def close(self) -> None:
        """Close the controller (it writes its QP recording, if any), then the plant, even when closing the
        controller fails."""
        try:
            close = getattr(self.controller, "close", None)
            if close is not None:
                close()
        finally:
            self.plant.close()

    def __enter__(self) -> RunParts:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def build_run(
    task: TaskConfig,
    plant_factory: PlantFactory | None = None,
    controller_factory: ControllerFactory | None = None,
    stage: Stage | None = None,
    controller_task: TaskConfig | None = None,
) -> RunParts:
    """Build the plant (``plant_factory(task)``, default :func:`make_plant`), configure it, then the
    kinematics and the controller (:func:`build_controller`) of ``controller_task`` (default ``task``:
    another task is what the controller believes where it differs from the plant, model error);
    ``stage`` hears what is being built. The plant is closed again if anything after it fails, Ctrl-C
    included."""
    ctrl_task = task if controller_task is None else controller_task
    stage = _quiet if stage is None else stage
    stage(f"building the {task.plant.kind} plant")
    plant = (make_plant if plant_factory is None else plant_factory)(task)
    try:
        configure = getattr(plant, "configure", None)
        if configure is not None:
            configure()
        stage(f"building the {ctrl_task.controller.kind} controller")
        kinematics, controller = build_controller(ctrl_task, plant.joint_names, controller_factory)
    except BaseException:
        plant.close()
        raise
    return RunParts(task, plant, kinematics, controller, stage)
