"""What the vehicle exchanges, all immutable: the answer to a request (:class:`Outcome` with its
MAV_RESULT and MAV_SEVERITY), the events it emits by itself (:class:`StatusText`,
:class:`ModeChanged`, :class:`ArmingChanged`, :class:`HomeChanged`), the validated setpoints it
takes (:class:`AttitudeSetpoint`, :class:`PvaSetpoint`, :class:`PilotSticks`) and the snapshot it
reports (:class:`Telemetry`, with :class:`LandedState` and :class:`SystemStatus`).  SI units,
local NED relative to home; MAVLink's integer scalings stay in :mod:`sim.mavlink`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum
from typing import Union

from companion.core.frames import GeodeticPoint
from sim.physics.environment import BatteryState
from sim.autopilot.personality import FlightMode


class Result(IntEnum):
    """MAV_RESULT."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4


class Severity(IntEnum):
    """MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True)
class Outcome:
    """The answer to a request: MAV_RESULT, and the status text that explains a refusal."""

    result: Result
    text: str | None = None
    severity: Severity = Severity.CRITICAL

    @property
    def accepted(self) -> bool:
        return self.result is Result.ACCEPTED


ACCEPTED = Outcome(Result.ACCEPTED)


@dataclass(frozen=True)
class StatusText:
    severity: Severity
    text: str


@dataclass(frozen=True)
class ModeChanged:
    mode: FlightMode
    reason: str


@dataclass(frozen=True)
class ArmingChanged:
    armed: bool
    reason: str


@dataclass(frozen=True)
class HomeChanged:
    home: GeodeticPoint


VehicleEvent = Union[StatusText, ModeChanged, ArmingChanged, HomeChanged]


@dataclass(frozen=True)
class AttitudeSetpoint:
    """SET_ATTITUDE_TARGET, validated.  quat_ned_frd (w, x, y, z) unit or None (rates only);
    rate_frd_rad_s (3,) or None (zero feed-forward); thrust as sent (0..1, its meaning depends on
    the mode and GUID_OPTIONS, see :meth:`Vehicle.attitude_target`)."""

    quat_ned_frd: tuple[float, float, float, float] | None
    rate_frd_rad_s: tuple[float, float, float] | None
    thrust: float


@dataclass(frozen=True)
class PvaSetpoint:
    """SET_POSITION_TARGET_*, validated and converted to local NED (m, m/s, m/s^2, relative to
    home); None = ignored.  yaw_rad absolute heading, yaw_rate_rad_s."""

    pos_ned_m: tuple[float, float, float] | None = None
    vel_ned_m_s: tuple[float, float, float] | None = None
    accel_ned_m_s2: tuple[float, float, float] | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True)
class PilotSticks:
    """RC_CHANNELS_OVERRIDE read as sticks: roll, pitch, yaw in -1..1 (right, nose up... see
    below), throttle 0..1; None = that channel not overridden.  Pitch stick forward (PWM < 1500 on
    channel 2, as ArduCopter) is nose down."""

    roll: float | None = None
    pitch: float | None = None
    throttle: float | None = None
    yaw: float | None = None


class LandedState(IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class SystemStatus(IntEnum):
    """MAV_STATE."""

    BOOT = 1
    STANDBY = 3
    ACTIVE = 4
    CRITICAL = 5


@dataclass(frozen=True)
class Telemetry:
    """What the vehicle reports at one instant (every message of a frame is built from one).

    Positions NED m relative to home, velocities NED m/s, attitude quaternion FRD->NED and
    MAVLink Euler angles (rad), body rates FRD rad/s; ``throttle`` 0..1 in ArduCopter's throttle
    units; ``position_ok`` once the GPS has its fix (before that, no local position is reported).
    """

    time_usec: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    quat_ned_frd: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    rate_frd_rad_s: tuple[float, float, float]
    rotor_rad_s: tuple[float, float, float, float]
    throttle: float
    armed: bool
    mode: FlightMode
    landed_state: LandedState
    system_status: SystemStatus
    position_ok: bool
    home: GeodeticPoint
    origin: GeodeticPoint
    battery: BatteryState
    fence_enabled: bool
    fence_breaches: frozenset
    fence_breach_count: int
    fence_breach_time_ms: int
    prearm_ok: bool
    attitude_target_quat: tuple[float, float, float, float]
    attitude_target_rate_frd_rad_s: tuple[float, float, float]
    attitude_target_thrust: float

    @property
    def time_boot_ms(self) -> int:
        return self.time_usec // 1000

    @property
    def alt_rel_m(self) -> float:
        """Altitude above home, m."""
        return -self.pos_ned_m[2]
