"""The plant interface: what the controller reads from and writes to a hand, simulated or real.

The simulated plant (``sim``) and the real hand's driver (``hardware``) both implement :class:`Plant`, so
the controller cannot tell them apart except by the numbers. Every reading carries the time it was
*captured* (on the plant's clock, in seconds), a sequence number and a ``stale`` flag set by whoever
delivers it when the reading is older than its limit or has not been refreshed.

Frames and signs (docs/mechanics.md §1):

* {w} world, {a_i} anchor of finger i (the last link of the finger), {f_i} fingertip (dome centre),
  {o} object.
* A tactile wrench is **the wrench the fingertip applies to the object**, ordered (m, f), expressed in
  the anchor frame {a_i} with moments about the origin of {a_i}: F_i = Ad_{T_aw}ᵀ F^a.
* The contact location is ν_i, the unit direction from the dome centre to the contact point, in {f_i}.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@dataclass
class JointReading:
    """Joint encoders. ``q`` [rad or m], ``dq`` [rad/s or m/s], in the hand model's joint order."""

    t_capture: float
    seq: int
    q: np.ndarray
    dq: np.ndarray
    stale: bool = False


@dataclass
class TactileReading:
    """One Visiflex frame of finger ``finger``.

    Attributes:
        in_contact: the sensor sees a contact on the dome.
        valid: the frame is usable (false on a dropout or a failed fiducial fit).
        T_af: fingertip pose in the anchor frame, from the fiducial deflection [m].
        nu_f: unit contact direction from the dome centre, in {f}.
        F_con_a: wrench the fingertip applies to the object, (m, f) in {a} [N·m, N].
    """

    finger: int
    t_capture: float
    seq: int
    in_contact: bool
    valid: bool
    T_af: np.ndarray
    nu_f: np.ndarray
    F_con_a: np.ndarray
    stale: bool = False


@dataclass
class ObjectPoseReading:
    """Object pose from vision: ``T_wo`` [m]. ``valid`` is false when the tracker lost the object."""

    t_capture: float
    seq: int
    valid: bool
    T_wo: np.ndarray
    stale: bool = False


@dataclass
class Observation:
    """Everything the controller sees at one tick. ``t`` is the plant clock when it was read [s]."""

    t: float
    joints: JointReading
    tactile: list[TactileReading]
    object: ObjectPoseReading
    # Set by a safety layer (hardware supervisor) to tell the controller to hold, with the reason.
    hold_reason: str | None = None


class CommandMode(enum.Enum):
    """What a command asks of the joints."""

    TRACK = "track"  # follow q_des / dq_des
    HOLD = "hold"  # safe action: hold position, joint rates ramp to zero


@dataclass
class Command:
    """Joint targets for the position servos: ``q_des`` [rad], ``dq_des`` [rad/s], issued at ``t`` [s]."""

    t: float
    q_des: np.ndarray
    dq_des: np.ndarray
    mode: CommandMode = CommandMode.TRACK
    seq: int = 0
    # Reasons for any clamping or substitution applied between the desired and the applied command.
    interventions: list[str] = field(default_factory=list)


@runtime_checkable
class Plant(Protocol):
    """A hand with its sensors, simulated or real.

    The control loop calls ``read()``, computes a command, calls ``write()``, then ``step(dt)``.
    """

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the actuated joints, in the order of ``q``."""
        ...

    @property
    def n_fingers(self) -> int:
        """Number of fingers (and tactile sensors)."""
        ...

    @property
    def time(self) -> float:
        """The plant's clock [s]."""
        ...

    def reset(self, seed: int | None = None) -> Observation:
        """Place the hand in its initial grasp and return the first observation."""
        ...

    def read(self) -> Observation:
        """The latest readings, each with its own capture time."""
        ...

    def write(self, command: Command) -> Command:
        """Send joint targets; returns the command actually applied (after clamping)."""
        ...

    def step(self, duration_s: float) -> None:
        """Advance the plant by ``duration_s``: integrate simulated time, or wait for real time."""
        ...

    def close(self) -> None:
        """Release resources; a hardware plant moves to its safe posture first."""
        ...


class Controller(Protocol):
    """What the loop needs of a controller: qproll's QP controller, the paper's baseline, or a stand-in.

    ``reset(obs)`` starts a run at the first observation; ``step(obs)`` returns the tick's command. A
    controller may also keep ``last_info`` (what its last tick did), which the loop logs when present.
    """

    def reset(self, obs: Observation) -> None: ...

    def step(self, obs: Observation) -> Command: ...
