"""The servo map of a Dynamixel hand (the hardware file a task names) and joint ↔ servo unit conversions.

A joint angle q [rad] and the servo's position p [ticks] are related by

    q = zero_offset_rad + direction · (p − 2048) · (2π / 4096) / gear_ratio

(``gear_ratio``: servo revolutions per joint revolution), and likewise for rates with the velocity unit
0.229 rpm. The map is validated strictly: unknown keys, duplicate IDs or joints are errors.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, model_validator

from hardware.dynamixel import control_table as T

Pos = Annotated[float, Field(gt=0.0)]
NonNegFloat = Annotated[float, Field(ge=0.0)]
HANDS_DIR = Path(__file__).resolve().parents[1] / "hands"  # the servo maps shipped with qproll


class ServoConfig(BaseModel):
    """One servo: its bus ID, the joint it drives and how its units map to the joint's."""

    model_config = ConfigDict(extra="forbid")

    id: int = Field(ge=0, le=252)
    joint: str
    zero_offset_rad: float = 0.0  # joint angle at the servo's centre position (2048 ticks)
    direction: Literal[1, -1] = 1
    gear_ratio: Pos = 1.0
    current_limit: int | None = Field(None, ge=0, le=2047)  # [register units]; None: the bus default
    # Joint limits written to the servo's position limit registers [rad]; None: the hand's hard limits.
    # Must lie inside the hand's hard limits.
    min_rad: float | None = None
    max_rad: float | None = None


class MeasuredLatency(BaseModel):
    """The hand's latency as its driver measured it (``python -m hardware.bench latency``) [s]: what
    ``plant.latency: measured`` gives a task that names this file."""

    model_config = ConfigDict(extra="forbid")

    command_s: NonNegFloat
    state_s: NonNegFloat


class BusConfig(BaseModel):
    """The bus and its servos. Limits are written to the servos' own limit registers at start-up."""

    model_config = ConfigDict(extra="forbid")

    baud_rate: Literal[57_600, 115_200, 1_000_000, 2_000_000, 3_000_000, 4_000_000] = 4_000_000
    operating_mode: Literal["current_based_position", "position"] = "current_based_position"
    # Caps the squeeze if something goes wrong (current-based position) [register units, 2.69 mA on XM430].
    current_limit: int = Field(400, ge=0, le=2047)
    velocity_limit: int = Field(300, ge=0, le=1023)  # [0.229 rpm]
    return_delay_us: int = Field(0, ge=0, le=508)  # written to Return Delay Time (2 µs units)
    read: Literal["sync", "fast_sync"] = "sync"
    reply_timeout_s: Pos = 0.002  # for one reply, after its wire time
    retries: int = Field(1, ge=0)  # re-reads within the tick when a read fails
    torque_enable_tolerance_rad: Pos = 0.05  # commanded vs measured posture before torque goes on
    on_stop: Literal["hold", "torque_off"] = "hold"
    min_voltage_v: Pos = 9.5
    max_voltage_v: Pos = 16.0
    servos: list[ServoConfig]
    latency: MeasuredLatency | None = None

    @model_validator(mode="after")
    def _check(self) -> BusConfig:
        ids = [s.id for s in self.servos]
        joints = [s.joint for s in self.servos]
        for what, xs in (("ID", ids), ("joint", joints)):
            dup = sorted({x for x in xs if xs.count(x) > 1})
            if dup:
                raise ValueError(f"servo {what} used twice: {dup}")
        if self.return_delay_us % 2:
            raise ValueError("return_delay_us must be even (the register counts 2 µs)")
        if self.min_voltage_v >= self.max_voltage_v:
            raise ValueError("min_voltage_v must be below max_voltage_v")
        return self

    @property
    def mode_value(self) -> int:
        return int(
            T.OperatingMode.CURRENT_BASED_POSITION
            if self.operating_mode == "current_based_position"
            else T.OperatingMode.POSITION
        )


def load_bus_config(path: str | Path) -> BusConfig:
    """A servo map from its YAML file."""
    return BusConfig.model_validate(yaml.safe_load(Path(path).read_text()))


def servo_map_path(task: object) -> Path:
    """The servo map file a task's ``plant.hardware.servo_map`` names, resolved against the task file's
    folder."""
    from hardware.config import HardwareConfig

    hw = HardwareConfig.model_validate(task.plant.hardware)  # type: ignore[attr-defined]
    if hw.servo_map is None:
        path = HANDS_DIR / f"{Path(task.hand.model_file).stem}.yaml"  # type: ignore[attr-defined]
        if not path.is_file():
            raise ValueError(f"no servo map: plant.hardware.servo_map is not set and {path} does not exist")
        return path
    base = getattr(task, "_base_dir", None) or Path()
    return (Path(base) / hw.servo_map).resolve()


class JointMap:
    """Conversions between joint vectors in ``joint_names`` order and per-servo register values."""

    def __init__(self, cfg: BusConfig, joint_names: tuple[str, ...] | list[str]) -> None:
        by_joint = {s.joint: s for s in cfg.servos}
        missing = [j for j in joint_names if j not in by_joint]
        extra = sorted(set(by_joint) - set(joint_names))
        if missing or extra:
            raise ValueError(f"servo map vs hand joints: missing {missing}, not in the hand {extra}")
        self.servos = [by_joint[j] for j in joint_names]
        self.ids = [s.id for s in self.servos]
        self.joint_names = tuple(joint_names)
        self._zero = np.array([s.zero_offset_rad for s in self.servos])
        # joint rad per servo tick, signed by the direction
        self._k = np.array([s.direction / s.gear_ratio for s in self.servos])

    def ticks(self, q: np.ndarray) -> np.ndarray:
        """Servo positions [ticks] for joint angles ``q`` [rad] (rounded to the nearest tick)."""
        return np.rint(T.CENTRE_TICKS + (np.asarray(q, float) - self._zero) / (self._k * T.RAD_PER_TICK))

    def q(self, ticks: np.ndarray) -> np.ndarray:
        """Joint angles [rad] for servo positions [ticks]."""
        return self._zero + self._k * T.RAD_PER_TICK * (np.asarray(ticks, float) - T.CENTRE_TICKS)

    def velocity_units(self, dq: np.ndarray) -> np.ndarray:
        """Servo velocities [0.229 rpm] for joint rates ``dq`` [rad/s]."""
        return np.rint(np.asarray(dq, float) / (self._k * T.RAD_S_PER_VELOCITY_UNIT))

    def dq(self, units: np.ndarray) -> np.ndarray:
        """Joint rates [rad/s] for servo velocities [0.229 rpm]."""
        return self._k * T.RAD_S_PER_VELOCITY_UNIT * np.asarray(units, float)

    def tick_limits(self, q_min: np.ndarray, q_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The servos' (min, max) position limit registers [ticks] for joint limits [rad]: inside the
        joint range whatever the direction (rounded inwards)."""
        a = (np.asarray(q_min, float) - self._zero) / (self._k * T.RAD_PER_TICK) + T.CENTRE_TICKS
        b = (np.asarray(q_max, float) - self._zero) / (self._k * T.RAD_PER_TICK) + T.CENTRE_TICKS
        return np.ceil(np.minimum(a, b)), np.floor(np.maximum(a, b))
