"""Shared fixtures of the plant tests."""

import pytest

from qproll.task.loading import parse_task
from qproll.task.schema import TaskConfig

# Two fingers on a free sphere; no hand file is loaded (the sensor models need only the task's numbers).
_SENSOR_TASK_YAML = """
name: sensors-test
hand:
  model_file: none.xml
  fingers:
    - {name: f0, anchor_body: a0}
    - {name: f1, anchor_body: a1, T_af0: {position_m: [0, 0, 0.02]}}
object:
  shape: {type: sphere, radius_m: 0.03}
  mass_kg: 0.05
  environment: {type: free}
initial_grasp: {joint_angles_rad: [0, 0]}
motion: {twist_profile: [{duration_s: 1.0, twist: [0, 0, 0, 0, 0, 0]}]}
plant: {seed: 42}
"""


@pytest.fixture
def sensor_task() -> TaskConfig:
    """A two-finger task for the sensor models (seed 42), parsed anew for each test."""
    return parse_task(_SENSOR_TASK_YAML)
