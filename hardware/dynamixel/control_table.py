"""The X-series control table (XM430 / XL430 / XC330 share these addresses) as data, and unit conversions.

EEPROM fields are writable only with torque off; a field's value is little-endian, signed where marked.
Only the fields qproll reads or writes are listed, plus the identification ones a ping and a bring-up need.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Field:
    name: str
    address: int
    size: int  # [bytes]
    eeprom: bool
    writable: bool
    signed: bool = False
    default: int = 0


FIELDS: tuple[Field, ...] = (
    Field("model_number", 0, 2, True, False, default=1030),  # XM430-W210
    Field("firmware_version", 6, 1, True, False, default=0x26),
    Field("id", 7, 1, True, True, default=1),
    Field("baud_rate", 8, 1, True, True, default=1),
    Field("return_delay_time", 9, 1, True, True, default=250),  # [2 µs]
    Field("drive_mode", 10, 1, True, True),
    Field("operating_mode", 11, 1, True, True, default=3),
    Field("homing_offset", 20, 4, True, True, signed=True),  # [ticks]
    Field("temperature_limit", 31, 1, True, True, default=80),  # [°C]
    Field("max_voltage_limit", 32, 2, True, True, default=160),  # [0.1 V]
    Field("min_voltage_limit", 34, 2, True, True, default=95),  # [0.1 V]
    Field("current_limit", 38, 2, True, True, default=1193),  # [model unit, 2.69 mA on XM430]
    Field("velocity_limit", 44, 4, True, True, default=200),  # [0.229 rpm]
    Field("max_position_limit", 48, 4, True, True, default=4095),  # [ticks]
    Field("min_position_limit", 52, 4, True, True, default=0),  # [ticks]
    Field("torque_enable", 64, 1, False, True),
    Field("led", 65, 1, False, True),
    Field("status_return_level", 68, 1, False, True, default=2),
    Field("hardware_error_status", 70, 1, False, False),
    Field("goal_current", 102, 2, False, True, signed=True),
    Field("goal_velocity", 104, 4, False, True, signed=True),
    Field("profile_acceleration", 108, 4, False, True),
    Field("profile_velocity", 112, 4, False, True),
    Field("goal_position", 116, 4, False, True, signed=True),
    Field("moving", 122, 1, False, False),
    Field("present_current", 126, 2, False, False, signed=True),
    Field("present_velocity", 128, 4, False, False, signed=True),
    Field("present_position", 132, 4, False, False, signed=True),
    Field("present_input_voltage", 144, 2, False, False, default=120),  # [0.1 V]
    Field("present_temperature", 146, 1, False, False, default=30),  # [°C]
)
BY_NAME = {f.name: f for f in FIELDS}
BY_ADDRESS = {f.address: f for f in FIELDS}
TABLE_SIZE = 147  # [bytes] up to present_temperature

# The block read every tick: present current, velocity, position (126..135), one contiguous read.
STATE_ADDRESS = 126
STATE_LENGTH = 10


class OperatingMode(enum.IntEnum):
    CURRENT = 0
    VELOCITY = 1
    POSITION = 3
    EXTENDED_POSITION = 4
    CURRENT_BASED_POSITION = 5
    PWM = 16


class HardwareError(enum.IntFlag):
    """Bits of Hardware Error Status (address 70)."""

    INPUT_VOLTAGE = 0x01
    OVERHEATING = 0x04
    MOTOR_ENCODER = 0x08
    ELECTRICAL_SHOCK = 0x10
    OVERLOAD = 0x20


# Baud Rate register (address 8) value → bit rate [bit/s].
BAUD_RATES = {0: 9600, 1: 57_600, 2: 115_200, 3: 1_000_000, 4: 2_000_000, 5: 3_000_000, 6: 4_000_000}

TICKS_PER_REV = 4096
CENTRE_TICKS = 2048
RAD_PER_TICK = 2.0 * math.pi / TICKS_PER_REV
RAD_S_PER_VELOCITY_UNIT = 0.229 * 2.0 * math.pi / 60.0  # 0.229 rpm


def to_int(data: bytes, signed: bool) -> int:
    return int.from_bytes(data, "little", signed=signed)


def to_bytes(value: int, size: int, signed: bool) -> bytes:
    return int(value).to_bytes(size, "little", signed=signed)
