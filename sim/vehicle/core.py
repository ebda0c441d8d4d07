"""The emulated autopilot's flight logic: modes, arming, take-off, landing, setpoints, failsafes.

A :class:`Vehicle` is the autopilot without its MAVLink face: requests come in as Python calls
with SI values (:meth:`Vehicle.arm`, :meth:`Vehicle.set_mode`, :meth:`Vehicle.takeoff`,
:meth:`Vehicle.attitude_target`, :meth:`Vehicle.pva_target`, ...), answers go out as
:class:`Outcome` values, and what the vehicle says by itself (status texts, mode and arming
changes, a new home) is queued as events for :meth:`Vehicle.drain_events`.  Time advances only
through :meth:`Vehicle.advance` (in 2.5 ms ticks; the caller owns the clock), so the vehicle is
deterministic: the same calls at the same simulated times give the same flight.

It is the one mutable object of the simulator's core (like h11's ``Connection``); everything it
exchanges is immutable.  Its phase (disarmed / landed / flying) and the stages of RTL are
transition tables (:mod:`companion.statemachine`).

Time and rates
--------------
* fast loop, 400 Hz (2.5 ms ticks), compiled (:func:`sim.poscontrol.fast_loop_kernel`): vertical
  controller, attitude controller, plant;
* outer loop, 100 Hz: the mode's behaviour (horizontal controller, setpoint timeouts, take-off
  and landing logic), landing detector, auto-disarm;
* slow loop, 10 Hz: battery, geofence.
``advance`` takes a multiple of 4 ticks.

Behaviour per mode (ArduCopter personality; PX4's equivalents in brackets)
-------------------------------------------------------------------------
No RC transmitter is simulated unless RC_CHANNELS_OVERRIDE arrives; the *virtual pilot* holds
roll, pitch and yaw centred and the throttle stick low while landed and at mid-stick once flying,
so no mode ever leaves the ground without being asked, and a flying vehicle is kept up.

* STABILIZE [MANUAL, STABILIZED]: level, heading held; throttle = MOT_THST_HOVER in flight (the
  virtual pilot's mid-stick), the stick value with RC override.
* ALT_HOLD [ALTCTL]: level, heading and altitude held.
* LOITER [POSCTL, AUTO.LOITER]: position (its stopping point when entered), heading, altitude.
* BRAKE: as LOITER without pilot input (what MAVSDK's Offboard.stop() selects on ArduCopter).
* GUIDED: position hold when entered; then the last setpoint:
  - SET_ATTITUDE_TARGET (see :meth:`attitude_target`): the attitude (and body-rate feed-forward)
    or body rates; its thrust is a climb rate (0 = WPNAV_SPEED_DN down, 0.5 = hold, 1 =
    WPNAV_SPEED_UP up) or, with GUID_OPTIONS bit 3, the throttle (MOT_THST_HOVER hovers, ANGLE
    BOOST applies as in ArduCopter's ``set_throttle_out(thrust, true, ...)``).  Landed, a
    positive climb rate or thrust takes off.  No setpoint for GUID_TIMEOUT: level (keeping the
    target's heading), zero rates, zero climb rate (and back to the climb-rate controller).
  - SET_POSITION_TARGET_*: position, velocity, position + velocity, or acceleration targets
    (horizontal controller + altitude/climb controller); velocity and acceleration targets time
    out after GUID_TIMEOUT to a stop.  They never take off.
  - MAV_CMD_NAV_TAKEOFF: climb at WPNAV_SPEED_UP to the relative altitude, holding position,
    then hold.
* GUIDED_NOGPS: SET_ATTITUDE_TARGET only; level with zero climb rate when entered.
* RTL [AUTO.RTL]: climb to max(RTL_ALT, current + RTL_CLIMB_MIN), fly home at RTL_SPEED or
  WPNAV_SPEED, loiter RTL_LOIT_TIME, then land (or hold at RTL_ALT_FINAL when > 0).
* LAND [AUTO.LAND]: hold position, descend at LAND_SPEED_HIGH (or WPNAV_SPEED_DN) above
  LAND_ALT_LOW and LAND_SPEED below, disarm once landed.
* [AUTO.TAKEOFF]: climb at MPC_TKO_SPEED to the take-off altitude, then switch to AUTO.LOITER.
* [OFFBOARD]: entered only while a setpoint stream is alive (at least two setpoints, the last
  two at most 0.5 s apart and the last at most 0.5 s old: >= 2 Hz); attitude setpoints' thrust is
  the normalised thrust (MPC_THR_HOVER hovers, no angle boost); position/velocity setpoints as
  GUIDED; no setpoint for COM_OF_LOSS_T: failsafe to COM_OBL_RC_ACT's mode.  PX4 stores
  setpoints in every mode; ArduCopter ignores them outside GUIDED / GUIDED_NOGPS.

Landing and disarming: landed ("land complete") when the plant rests on the ground with the
throttle demand under a quarter of the hover throttle for 1 s (ArduCopter's
LAND_DETECTOR_TRIGGER_SEC).  Armed and landed with the throttle low for DISARM_DELAY s
[COM_DISARM_PRFLT]: auto-disarm.  LAND and RTL disarm as soon as landed [COM_DISARM_LAND after
landing, any mode].  MAVLink disarm in flight is refused unless forced (param2 = 21196).

Pre-arm checks (skipped by a forced arm, except the mode check): the mode must allow arming;
with ARMING_CHECK != 0: a GPS fix (only for modes that need a position: the simulated GPS gets
its fix ``gps_fix_delay_s`` of simulated time after start), the fence not breached, the battery
above BATT_LOW_VOLT.  A refusal is ArduCopter's COMMAND_ACK FAILED with
"PreArm: <reason>" [PX4: DENIED with "Arming denied: <reason>"].

Home is where the vehicle starts (ground level, the EKF origin: ``pos_ned_m`` is relative to
it); it is set when the GPS fix arrives and stays there (ArduCopter would move it to where the
vehicle is armed; here only MAV_CMD_DO_SET_HOME moves it, and never the local origin).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum, IntEnum
from typing import Union

import numpy as np

from companion.frames import GeodeticPoint, euler_from_quat, quat_from_euler, wrap_pi
from sim.attitude import M_QUAT, M_QUAT_RATES, M_RATE, AttitudeControllerParams, AttitudeControllerState
from sim.environment import Battery, BatteryState, SensorNoise, Wind, battery_step, measure
from sim.fence import FenceConfig, FenceZones, breaches
from sim.params import QuadParams
from sim.personality import Behaviour, FenceAction, FlightMode, Personality
from sim.plant import S_GROUND, S_POS, S_Q, S_ROT, S_VEL, S_W, PlantState
from sim.poscontrol import (
    Z_ALT, Z_ALT_T, Z_CLIMB, Z_IDLE, Z_OFF, Z_THR, Z_THRUST,
    HorizontalGains, VerticalGains, XYState, fast_loop_kernel, initial_z_state, lean_quat,
    stopping_point, xy_step,
)
from companion.statemachine import TransitionTable

TICK_S = 0.0025  #: fast-loop period, s (400 Hz)
OUTER_TICKS = 4  #: outer loop every 4 ticks (100 Hz)
OUTER_S = TICK_S * OUTER_TICKS
SLOW_EVERY = 10  #: slow loop every 10 outer steps (10 Hz)
FORCE_MAGIC = 21196  #: COMPONENT_ARM_DISARM param2 that forces arming / disarming
LAND_DETECT_S = 1.0  #: ArduCopter LAND_DETECTOR_TRIGGER_SEC
OFFBOARD_GAP_S = 0.5  #: 2 Hz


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


# --- events the vehicle emits ----------------------------------------------------------------------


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


# --- setpoints ---------------------------------------------------------------------------------------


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


# --- settings ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class VehicleSettings:
    """Everything the parameters say, in SI (built by :meth:`sim.personality.Personality.settings`)."""

    personality: str = "ardupilot"
    guided_timeout_s: float = 3.0
    thrust_is_thrust: bool = False
    angle_max_rad: float = math.radians(30.0)
    vertical: VerticalGains = VerticalGains()
    horizontal: HorizontalGains = HorizontalGains()
    speed_xy_m_s: float = 5.0
    accel_xy_m_s2: float = 2.5
    pilot_climb_m_s: float = 2.5
    pilot_descent_m_s: float = 2.5
    loiter_speed_m_s: float = 12.5
    takeoff_climb_m_s: float = 2.5
    takeoff_default_alt_m: float | None = None
    land_speed_m_s: float = 0.5
    land_speed_high_m_s: float = 1.5
    land_alt_low_m: float = 10.0
    rtl_alt_m: float = 15.0
    rtl_alt_final_m: float = 0.0
    rtl_climb_min_m: float = 0.0
    rtl_speed_m_s: float = 5.0
    rtl_loiter_s: float = 5.0
    disarm_delay_s: float = 10.0
    disarm_on_land_s: float = 0.0
    offboard_loss_s: float = 1.0
    offboard_loss_action: str = "POSCTL"
    fence: FenceConfig = FenceConfig()
    fence_action: FenceAction = FenceAction.RTL
    battery_capacity_mah: float = 5100.0
    battery_low_v: float = 10.5
    battery_low_action: str | None = None
    arming_checks: bool = True


# --- state machines -------------------------------------------------------------------------------


class Phase(Enum):
    DISARMED = "disarmed"
    LANDED = "landed"  # armed, on the ground (ArduCopter's land_complete)
    FLYING = "flying"


class PhaseEvent(Enum):
    ARM_ON_GROUND = "arm on the ground"
    ARM_IN_AIR = "arm in the air"
    TAKE_OFF = "take off"
    TOUCH_DOWN = "touch down"
    DISARM = "disarm"


PHASES = TransitionTable("vehicle phase", {
    (Phase.DISARMED, PhaseEvent.ARM_ON_GROUND): Phase.LANDED,
    (Phase.DISARMED, PhaseEvent.ARM_IN_AIR): Phase.FLYING,
    (Phase.LANDED, PhaseEvent.TAKE_OFF): Phase.FLYING,
    (Phase.FLYING, PhaseEvent.TOUCH_DOWN): Phase.LANDED,
    (Phase.LANDED, PhaseEvent.DISARM): Phase.DISARMED,
    (Phase.FLYING, PhaseEvent.DISARM): Phase.DISARMED,
})


class RtlStage(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LOITER = "loiter"
    DESCEND = "descend"


class RtlEvent(Enum):
    AT_ALTITUDE = "at return altitude"
    AT_HOME = "above home"
    LOITER_DONE = "loiter time over"


RTL_STAGES = TransitionTable("RTL", {
    (RtlStage.CLIMB, RtlEvent.AT_ALTITUDE): RtlStage.RETURN,
    (RtlStage.RETURN, RtlEvent.AT_HOME): RtlStage.LOITER,
    (RtlStage.LOITER, RtlEvent.LOITER_DONE): RtlStage.DESCEND,
})


class GuidedSub(Enum):
    PVA = "position/velocity"
    ANGLE = "attitude"
    TAKEOFF = "take-off"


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


# --- telemetry -------------------------------------------------------------------------------------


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


# --- the vehicle -------------------------------------------------------------------------------------


def _yaw_of(q) -> float:
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Vehicle:
    """The emulated autopilot (see the module docstring).

    personality   :class:`sim.personality.Personality` (mode table, texts, parameter meanings)
    settings      :class:`VehicleSettings` (use ``personality.settings(params, quad)``)
    home          where the vehicle starts (ground level)
    gps_fix_delay_s  simulated seconds until the GPS has a 3D fix (position modes need it)
    wind          :class:`sim.environment.Wind` (default calm)
    noise         :class:`sim.environment.SensorNoise` applied to the telemetry (default none)
    seed          seeds the sensor noise
    """

    def __init__(
        self,
        personality: Personality,
        settings: VehicleSettings,
        home: GeodeticPoint,
        *,
        quad: QuadParams = QuadParams(),
        gps_fix_delay_s: float = 3.0,
        wind: Wind | None = None,
        noise: SensorNoise | None = None,
        seed: int = 0,
    ) -> None:
        if gps_fix_delay_s < 0.0:
            raise ValueError(f"gps_fix_delay_s must be >= 0, got {gps_fix_delay_s}")
        self.personality = personality
        self.quad = quad
        self.home = home
        self.origin = home
        self.gps_fix_delay_s = gps_fix_delay_s
        self._wind = wind if wind is not None else Wind()
        self._wind_const = None if self._wind.gust_std_m_s > 0.0 else self._wind.at(0.0)
        self._noise = noise if noise is not None and any(
            (noise.pos_std_m, noise.vel_std_m_s, noise.att_std_rad, noise.rate_std_rad_s)) else None
        self._rng = np.random.default_rng(seed)
        self.ticks = 0
        self._outer_count = 0
        self._events: list[VehicleEvent] = []
        self._ps = PlantState.at_rest().packed.copy()
        self._cs = AttitudeControllerState().packed
        self._zs = initial_z_state()
        self.phase = Phase.DISARMED
        self.mode = personality.mode_by_name(personality.initial_mode)
        self.position_ok = gps_fix_delay_s == 0.0
        self._q_level = np.array([1.0, 0.0, 0.0, 0.0])
        self._zero3 = np.zeros(3)
        self._landed_since: float | None = None
        self._disarm_since: float | None = None
        self._armed_at = 0.0
        self._took_off_since_arming = False
        self._xy = XYState()
        self._hold_ne: tuple[float, float] | None = None
        self._yaw_hold = 0.0
        self._guided = GuidedSub.PVA
        self._angle = (None, None, Z_CLIMB, 0.0)  # (quat, rates, z mode, z value)
        self._angle_t = 0.0
        self._angle_timed_out = False
        self._angle_arrived = False  # a SET_ATTITUDE_TARGET arrived since the last outer step
        self._pva: PvaSetpoint | None = None
        self._pva_t = 0.0
        self._takeoff_alt: float | None = None
        self._takeoff_done = False
        self._user_takeoff_alt: float | None = None
        self._rtl_stage = RtlStage.CLIMB
        self._rtl_alt = 0.0
        self._rtl_loiter_until = 0.0
        self._offboard_att: AttitudeSetpoint | None = None
        self._offboard_pva: PvaSetpoint | None = None
        self._offboard_last_t = -math.inf
        self._offboard_prev_t = -math.inf
        self._offboard_att_t = -math.inf
        self._offboard_pva_t = -math.inf
        self._speed_override: float | None = None
        self._sticks = PilotSticks()
        self._sticks_t = -math.inf
        self._battery_model = Battery(capacity_mah=settings.battery_capacity_mah, quad=quad)
        self.battery = BatteryState.full(self._battery_model)
        self._battery_low_since: float | None = None
        self._battery_failsafe = False
        self.fence_zones = FenceZones()
        self._breaches: frozenset = frozenset()
        self._breach_count = 0
        self._breach_time_ms = 0
        self._alt_min_armed = False
        self._last_throttle = 0.0
        self._demand = (M_QUAT, self._q_level, self._zero3, Z_OFF, 0.0)
        self.settings = settings
        self.apply_settings(settings)
        if self.position_ok:
            self._events.append(HomeChanged(self.home))

    # --- configuration ----------------------------------------------------------------------

    def apply_settings(self, settings: VehicleSettings) -> None:
        """Take new settings (after a PARAM_SET); the controllers keep their state."""
        self.settings = settings
        # the personality's calibrated attitude controller; its thrust is the vertical controller's
        # (sim.poscontrol scales and boosts it), so the attitude controller's thrust is neutral
        self._atc = AttitudeControllerParams.for_autopilot(
            settings.personality, angle_max_rad=settings.angle_max_rad, thrust_scale=1.0, angle_boost=False)
        self._a_packed = self._atc.packed
        self._zc = settings.vertical.packed()
        self._zc_takeoff = replace(settings.vertical, climb_max_m_s=settings.takeoff_climb_m_s).packed()
        self._zc_pilot = replace(settings.vertical, climb_max_m_s=settings.pilot_climb_m_s,
                                 descent_max_m_s=settings.pilot_descent_m_s).packed()
        self._zc_rtl = self._zc
        self._lean_accel_max = self.quad.gravity_m_s2 * math.tan(settings.angle_max_rad)
        cap = settings.battery_capacity_mah
        if cap != self._battery_model.capacity_mah:
            self._battery_model = Battery(capacity_mah=cap, quad=self.quad)

    def set_fence_zones(self, zones: FenceZones) -> None:
        self.fence_zones = zones

    def set_home(self, home: GeodeticPoint) -> None:
        """Move home (RTL target, HOME_POSITION); the local origin stays."""
        self.home = home
        self._events.append(HomeChanged(home))

    # --- time ---------------------------------------------------------------------------------

    @property
    def time_s(self) -> float:
        return self.ticks * TICK_S

    @property
    def time_usec(self) -> int:
        return self.ticks * 2500

    @property
    def armed(self) -> bool:
        return self.phase is not Phase.DISARMED

    @property
    def land_complete(self) -> bool:
        return self.phase is not Phase.FLYING

    @property
    def plant(self) -> PlantState:
        """The true plant state now."""
        return PlantState.from_packed(self._ps.copy())

    def drain_events(self) -> list[VehicleEvent]:
        """Events since the last call, oldest first."""
        out, self._events = self._events, []
        return out

    def _say(self, text: str, severity: Severity = Severity.INFO) -> None:
        self._events.append(StatusText(severity, text))

    def advance(self, n_ticks: int) -> None:
        """Run ``n_ticks`` fast-loop ticks (a multiple of :data:`OUTER_TICKS`)."""
        if n_ticks % OUTER_TICKS:
            raise ValueError(f"advance takes a multiple of {OUTER_TICKS} ticks, got {n_ticks}")
        steps = n_ticks // OUTER_TICKS
        while steps:
            k = self._steady_steps(steps) if self.merge_steady_steps else 1
            self._outer_step(k)
            steps -= k

    #: Run consecutive outer steps as one compiled call when nothing the outer loop decides can
    #: change between them (see :meth:`_steady_steps`); the result is bit for bit the same.
    merge_steady_steps = True

    def _steady_steps(self, most: int) -> int:
        """How many of the next ``most`` outer steps are steady: an attitude setpoint in flight
        (GUIDED / GUIDED_NOGPS / OFFBOARD angle control) that does not time out, calm or steady
        wind, well clear of the ground, no GPS fix arriving and no slow-loop step in between.
        Their demand, and so the fast loop's input, is then the same for all of them."""
        if most < 2 or self.phase is not Phase.FLYING or self._wind_const is None or not self.position_ok:
            return 1
        b = self.mode.behaviour
        if self._guided is not GuidedSub.ANGLE or b not in (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS, Behaviour.OFFBOARD):
            return 1
        ps = self._ps
        alt = -float(ps[S_POS + 2])
        sink = max(float(ps[S_VEL + 2]), 0.0)
        k = 1
        t_last = self.time_s
        while k < most:
            if (self._outer_count + k) % SLOW_EVERY == 0:
                break  # the slow loop runs after step k; the next block starts after it
            t_last += OUTER_S
            if not self._angle_timed_out and t_last - self._angle_t > self.settings.guided_timeout_s:
                break
            if b is Behaviour.OFFBOARD and t_last - self._offboard_last_t > self.settings.offboard_loss_s:
                break
            if alt - (sink + 5.0) * (k + 1) * OUTER_S < 1.0:
                break  # the landing detector may have something to see
            k += 1
        return k

    # --- the outer loop -----------------------------------------------------------------------

    def position_ned_m(self) -> tuple[float, float, float]:
        """True position now, NED m from home."""
        return self._pos()

    def yaw_rad(self) -> float:
        """True heading now (MAVLink yaw, rad)."""
        return self._yaw()

    def _pos(self) -> tuple[float, float, float]:
        ps = self._ps
        return float(ps[S_POS]), float(ps[S_POS + 1]), float(ps[S_POS + 2])

    def _vel(self) -> tuple[float, float, float]:
        ps = self._ps
        return float(ps[S_VEL]), float(ps[S_VEL + 1]), float(ps[S_VEL + 2])

    def _yaw(self) -> float:
        return _yaw_of(self._ps[S_Q : S_Q + 4])

    def _target_yaw(self) -> float:
        cs = self._cs
        return _yaw_of(cs[0:4]) if cs[28] > 0.5 else self._yaw()

    def _outer_step(self, k: int = 1) -> None:
        """One outer step (or ``k`` steady ones, see :meth:`_steady_steps`) and its fast-loop ticks."""
        t = self.time_s
        if not self.position_ok and t >= self.gps_fix_delay_s:
            self._gps_fix()
        if self.armed:
            att_mode, q, w, zm, zv, climb = self._behaviour(t)
            if self.phase is Phase.LANDED:
                if climb:
                    self._set_phase(PhaseEvent.TAKE_OFF)
                    self._landed_since = None
                    self._took_off_since_arming = True
                else:
                    att_mode, q, w, zm, zv = M_QUAT, quat_from_euler(0.0, 0.0, self._yaw()), self._zero3, Z_IDLE, 0.0
        else:
            att_mode, q, w, zm, zv = M_QUAT, self._q_level, self._zero3, Z_OFF, 0.0
        self._demand = (att_mode, q, w, zm, zv)
        # an attitude setpoint stream is a new message only when one arrived; every other demand
        # is the autopilot's own, new each outer step
        streamed = self._guided is GuidedSub.ANGLE and self.mode.behaviour in (
            Behaviour.GUIDED, Behaviour.GUIDED_NOGPS, Behaviour.OFFBOARD) and not self._angle_timed_out
        new = self._angle_arrived or not streamed
        self._angle_arrived = False
        zc = self._zc_for(zm)
        wind = self._wind_const if self._wind_const is not None else self._wind.at(t)
        ps, cs, zs = fast_loop_kernel(self._a_packed, self.quad.packed, zc, self._cs, self._ps, self._zs,
                                      att_mode, q, w if w is not None else self._zero3, zm, float(zv), TICK_S,
                                      OUTER_TICKS * k, wind, new)
        if zm == Z_OFF:
            cs = AttitudeControllerState().packed  # a fresh controller at the next arming
        self._ps, self._cs, self._zs = ps, cs, zs
        self._last_throttle = float(zs[Z_THR])
        self.ticks += OUTER_TICKS * k
        self._outer_count += k
        if self.armed:
            self._landing_detector()
            self._auto_disarm()
        if self._outer_count % SLOW_EVERY == 0:
            self._slow_step()

    def _zc_for(self, zm: int) -> np.ndarray:
        if zm == Z_ALT and (self._guided is GuidedSub.TAKEOFF or self.mode.behaviour is Behaviour.TAKEOFF):
            return self._zc_takeoff
        b = self.mode.behaviour
        if b in (Behaviour.ALT_HOLD, Behaviour.LOITER) and zm in (Z_CLIMB, Z_ALT):
            return self._zc_pilot
        return self._zc

    def _set_phase(self, event: PhaseEvent) -> None:
        self.phase = PHASES.next(self.phase, event)

    def _gps_fix(self) -> None:
        self.position_ok = True
        self._say("EKF3 IMU0 is using GPS")
        self._events.append(HomeChanged(self.home))

    # --- behaviours: each returns (att mode, quat, rates, z mode, z value, wants to climb) ----

    def _behaviour(self, t: float):
        b = self.mode.behaviour
        if b is Behaviour.GUIDED:
            return self._guided_step(t)
        if b is Behaviour.GUIDED_NOGPS:
            return self._angle_step(t)
        if b is Behaviour.OFFBOARD:
            return self._offboard_step(t)
        if b is Behaviour.LOITER:
            return self._loiter_step(t)
        if b is Behaviour.BRAKE:
            return self._brake_step(t)
        if b is Behaviour.ALT_HOLD:
            return self._alt_hold_step(t)
        if b is Behaviour.STABILIZE:
            return self._stabilize_step(t)
        if b is Behaviour.LAND:
            return self._land_step(t)
        if b is Behaviour.RTL:
            return self._rtl_step(t)
        if b is Behaviour.TAKEOFF:
            return self._px4_takeoff_step(t)
        raise AssertionError(f"no behaviour for mode {self.mode.name}")

    def _sticks_now(self, t: float) -> PilotSticks:
        if t - self._sticks_t > 3.0:  # ArduCopter RC_OVERRIDE_TIME
            return PilotSticks()
        return self._sticks

    def _heading_hold(self, sticks: PilotSticks) -> float:
        if sticks.yaw is not None and abs(sticks.yaw) > 0.05:
            self._yaw_hold = wrap_pi(self._yaw_hold + sticks.yaw * math.radians(202.5) * OUTER_S)
        return self._yaw_hold

    def _pilot_climb(self, sticks: PilotSticks) -> float:
        """Climb rate (m/s) of the throttle stick with ArduCopter's 10 % dead zone; 0 unless
        overridden (the virtual pilot's mid-stick)."""
        thr = sticks.throttle
        if thr is None:
            return 0.0
        if thr > 0.55:
            return (thr - 0.55) / 0.45 * self.settings.pilot_climb_m_s
        if thr < 0.45:
            return (thr - 0.45) / 0.45 * self.settings.pilot_descent_m_s
        return 0.0

    def _xy_hold(self, target_ne, vel_ff_ne=(0.0, 0.0), speed=None, yaw=None):
        pn, pe, _ = self._pos()
        vn, ve, _ = self._vel()
        s = self.settings
        tn, te = (target_ne if target_ne is not None else (None, None))
        an, ae, self._xy = xy_step(self._xy, pn, pe, vn, ve, tn, te, vel_ff_ne[0], vel_ff_ne[1], s.horizontal,
                                   speed if speed is not None else s.speed_xy_m_s, s.accel_xy_m_s2,
                                   self._lean_accel_max, OUTER_S)
        return lean_quat(an, ae, self._yaw_hold if yaw is None else yaw, self.quad.gravity_m_s2)

    def _reset_xy(self) -> None:
        vn, ve, _ = self._vel()
        self._xy = XYState.starting_at(vn, ve)

    def _stopping_point(self) -> tuple[float, float]:
        pn, pe, _ = self._pos()
        vn, ve, _ = self._vel()
        a = self.settings.accel_xy_m_s2
        return stopping_point(pn, vn, a), stopping_point(pe, ve, a)

    def _stabilize_step(self, t):
        sticks = self._sticks_now(t)
        yaw = self._heading_hold(sticks)
        amax = self.settings.angle_max_rad
        roll = (sticks.roll or 0.0) * amax
        pitch = (sticks.pitch or 0.0) * amax
        q = quat_from_euler(roll, pitch, yaw)
        hover = self.settings.vertical.hover_throttle
        if sticks.throttle is None:
            thr = hover  # the virtual pilot keeps a flying vehicle at mid-stick; landed it idles
            climb = False
        else:
            st = sticks.throttle
            thr = st / 0.5 * hover if st < 0.5 else hover + (st - 0.5) / 0.5 * (1.0 - hover)
            climb = st > 0.05
        return M_QUAT, q, None, Z_THRUST, thr, climb

    def _alt_hold_step(self, t):
        sticks = self._sticks_now(t)
        yaw = self._heading_hold(sticks)
        amax = self.settings.angle_max_rad
        q = quat_from_euler((sticks.roll or 0.0) * amax, (sticks.pitch or 0.0) * amax, yaw)
        return (M_QUAT, q, None) + self._pilot_vertical()

    def _pilot_vertical(self):
        """(z mode, z value, wants to climb) for the pilot modes, with MAV_CMD_NAV_TAKEOFF's
        user take-off."""
        sticks = self._sticks_now(self.time_s)
        if self._user_takeoff_alt is not None:
            alt = -self._pos()[2]
            if alt >= self._user_takeoff_alt - 0.1:
                self._user_takeoff_alt = None
            else:
                return Z_ALT, self._user_takeoff_alt, True
        climb = self._pilot_climb(sticks)
        return Z_CLIMB, climb, climb > 0.0

    def _loiter_step(self, t):
        sticks = self._sticks_now(t)
        yaw = self._heading_hold(sticks)
        if not self.position_ok:
            return self._alt_hold_step(t)
        if (sticks.roll and abs(sticks.roll) > 0.05) or (sticks.pitch and abs(sticks.pitch) > 0.05):
            fwd = -(sticks.pitch or 0.0) * self.settings.loiter_speed_m_s
            right = (sticks.roll or 0.0) * self.settings.loiter_speed_m_s
            c, s = math.cos(yaw), math.sin(yaw)
            q = self._xy_hold(None, (fwd * c - right * s, fwd * s + right * c), self.settings.loiter_speed_m_s)
            self._hold_ne = None
        else:
            if self._hold_ne is None:
                self._hold_ne = self._stopping_point()
            q = self._xy_hold(self._hold_ne)
        return (M_QUAT, q, None) + self._pilot_vertical()

    def _brake_step(self, t):
        if self._hold_ne is None:
            self._hold_ne = self._stopping_point()
        return M_QUAT, self._xy_hold(self._hold_ne), None, Z_CLIMB, 0.0, False

    def _land_descent(self) -> float:
        alt = -self._pos()[2]
        s = self.settings
        return -(s.land_speed_high_m_s if alt > s.land_alt_low_m else s.land_speed_m_s)

    def _land_step(self, t):
        if self.position_ok and self._hold_ne is None:
            self._hold_ne = self._stopping_point()
        if self.position_ok:
            q = self._xy_hold(self._hold_ne)
        else:
            q = quat_from_euler(0.0, 0.0, self._yaw_hold)
        return M_QUAT, q, None, Z_CLIMB, self._land_descent(), False

    def _rtl_step(self, t):
        s = self.settings
        pn, pe, pd = self._pos()
        alt = -pd
        stage = self._rtl_stage
        if stage is RtlStage.CLIMB:
            q = self._xy_hold(self._hold_ne)
            if alt >= self._rtl_alt - 0.3:
                self._rtl_event(RtlEvent.AT_ALTITUDE)
            return M_QUAT, q, None, Z_ALT, self._rtl_alt, True
        if stage is RtlStage.RETURN:
            speed = self._speed_override or s.rtl_speed_m_s
            q = self._xy_hold((0.0, 0.0), speed=speed)
            vn, ve, _ = self._vel()
            if math.hypot(pn, pe) < 2.0 and math.hypot(vn, ve) < 0.5:
                self._rtl_event(RtlEvent.AT_HOME)
                self._rtl_loiter_until = t + s.rtl_loiter_s
            return M_QUAT, q, None, Z_ALT, self._rtl_alt, False
        q = self._xy_hold((0.0, 0.0))
        if stage is RtlStage.LOITER:
            if t >= self._rtl_loiter_until:
                self._rtl_event(RtlEvent.LOITER_DONE)
            return M_QUAT, q, None, Z_ALT, self._rtl_alt, False
        if s.rtl_alt_final_m > 0.0:
            return M_QUAT, q, None, Z_ALT, s.rtl_alt_final_m, False
        return M_QUAT, q, None, Z_CLIMB, self._land_descent(), False

    def _rtl_event(self, event: RtlEvent) -> None:
        self._rtl_stage = RTL_STAGES.next(self._rtl_stage, event)

    def _guided_step(self, t):
        sub = self._guided
        if sub is GuidedSub.ANGLE:
            return self._angle_step(t)
        if sub is GuidedSub.TAKEOFF:
            return self._takeoff_hold_step()
        return self._pva_step(t, self._pva, self._pva_t, timeout=self.settings.guided_timeout_s, may_take_off=False)

    def _takeoff_hold_step(self):
        alt = -self._pos()[2]
        target = self._takeoff_alt if self._takeoff_alt is not None else alt
        # done once the climb trajectory has arrived and the vehicle is close to it
        if not self._takeoff_done and self._zs[Z_ALT_T] >= target - 0.02 and abs(alt - target) < 0.3:
            self._takeoff_done = True
        q = self._xy_hold(self._hold_ne) if self.position_ok else quat_from_euler(0.0, 0.0, self._yaw_hold)
        return M_QUAT, q, None, Z_ALT, target, True

    def _px4_takeoff_step(self, t):
        out = self._takeoff_hold_step()
        if self._takeoff_done and self.phase is Phase.FLYING:
            self._change_mode(self.personality.mode_by_name("AUTO.LOITER"), "take-off complete")
        return out

    def _angle_step(self, t):
        quat, rates, zm, zv = self._angle
        if t - self._angle_t > self.settings.guided_timeout_s and not self._angle_timed_out:
            # ArduCopter: level at the target's heading, no rates, zero climb, climb-rate control
            self._angle_timed_out = True
            self._angle = quat, rates, zm, zv = quat_from_euler(0.0, 0.0, self._target_yaw()), None, Z_CLIMB, 0.0
        climb = zv > 0.0 if zm in (Z_CLIMB, Z_THRUST) else False
        if quat is None:
            return M_RATE, self._q_level, rates, zm, zv, climb
        return (M_QUAT if rates is None else M_QUAT_RATES), quat, rates, zm, zv, climb

    def _pva_step(self, t, sp: PvaSetpoint | None, sp_t: float, timeout: float, may_take_off: bool):
        pn, pe, pd = self._pos()
        alt = -pd
        if sp is not None and (sp.vel_ned_m_s is not None or sp.accel_ned_m_s2 is not None) and sp.pos_ned_m is None \
                and t - sp_t > timeout:
            # velocity/acceleration targets time out to a stop
            sp = None
            self._pva = None
            self._hold_ne = self._stopping_point()
        if sp is None:
            if self._hold_ne is None:
                self._hold_ne = self._stopping_point()
            q = self._xy_hold(self._hold_ne)
            return M_QUAT, q, None, Z_CLIMB, 0.0, False
        if sp.yaw_rad is not None:
            self._yaw_hold = sp.yaw_rad
        elif sp.yaw_rate_rad_s is not None:
            self._yaw_hold = wrap_pi(self._yaw_hold + sp.yaw_rate_rad_s * OUTER_S)
        vel = sp.vel_ned_m_s
        if vel is None and sp.accel_ned_m_s2 is not None:
            a = sp.accel_ned_m_s2
            vn, ve, vd = self._vel()
            vel = (self._xy.vel_target_n + a[0] * OUTER_S, self._xy.vel_target_e + a[1] * OUTER_S, vd + a[2] * OUTER_S)
        speed = self._speed_override or self.settings.speed_xy_m_s
        if sp.pos_ned_m is not None:
            ff = (vel[0], vel[1]) if vel is not None else (0.0, 0.0)
            q = self._xy_hold((sp.pos_ned_m[0], sp.pos_ned_m[1]), ff, speed=speed)
            target_alt = -sp.pos_ned_m[2]
            wants = may_take_off and target_alt > alt + 0.2
            return M_QUAT, q, None, Z_ALT, target_alt, wants
        # velocity control, position-stabilised around a target that follows the velocity
        if self._hold_ne is None:
            self._hold_ne = (pn, pe)
        hn = self._hold_ne[0] + vel[0] * OUTER_S
        he = self._hold_ne[1] + vel[1] * OUTER_S
        en, ee = hn - pn, he - pe
        d = math.hypot(en, ee)
        if d > 2.0:  # a leash, so a blocked vehicle does not wind the target away
            hn, he = pn + en * 2.0 / d, pe + ee * 2.0 / d
        self._hold_ne = (hn, he)
        q = self._xy_hold(self._hold_ne, (vel[0], vel[1]), speed=max(speed, math.hypot(vel[0], vel[1])))
        wants = may_take_off and vel[2] < -0.1
        return M_QUAT, q, None, Z_CLIMB, -vel[2], wants

    def _offboard_step(self, t):
        s = self.settings
        if t - self._offboard_last_t > s.offboard_loss_s:
            self._offboard_failsafe()
            return self._behaviour(t) if self.mode.behaviour is not Behaviour.OFFBOARD else \
                (M_QUAT, self._q_level, None, Z_CLIMB, 0.0, False)
        if self._guided is GuidedSub.ANGLE:
            return self._angle_step(t)
        return self._pva_step(t, self._offboard_pva, self._offboard_last_t, timeout=math.inf, may_take_off=True)

    def _offboard_failsafe(self) -> None:
        action = self.settings.offboard_loss_action
        self._say("Failsafe activated: no offboard signal", Severity.CRITICAL)
        if action == "TERMINATE" or action == "DISARM":
            self._disarm_now("offboard loss")
            self._change_mode(self.personality.mode_by_name("AUTO.LOITER"), "offboard loss")
            return
        mode = self.personality.mode_by_name(action)
        if mode.requires_position and not self.position_ok:
            mode = self.personality.mode_by_name("AUTO.LAND")
        self._change_mode(mode, "offboard loss")

    # --- landing, disarming, slow loop ----------------------------------------------------------

    def _landing_detector(self) -> None:
        t = self.time_s
        if self.phase is Phase.FLYING:
            low = self._last_throttle < 0.25 * self.settings.vertical.hover_throttle
            if self._ps[S_GROUND] > 0.5 and (low or self._demand[3] == Z_IDLE):
                if self._landed_since is None:
                    self._landed_since = t
                elif t - self._landed_since >= LAND_DETECT_S:
                    self._set_phase(PhaseEvent.TOUCH_DOWN)
                    self._landed_since = t
                    self._disarm_since = t
                    self._user_takeoff_alt = None
                    if self._guided is GuidedSub.TAKEOFF:
                        self._guided = GuidedSub.PVA
                        self._pva = None
            else:
                self._landed_since = None
        elif self._ps[S_GROUND] <= 0.5:  # pushed off the ground without a climb demand
            self._landed_since = None

    def _auto_disarm(self) -> None:
        if self.phase is not Phase.LANDED:
            self._disarm_since = None
            return
        t = self.time_s
        s = self.settings
        if self._disarm_since is None:
            self._disarm_since = t
        landing_mode = self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL)
        if s.personality == "px4":
            delay = s.disarm_on_land_s if self._took_off_since_arming else s.disarm_delay_s
        else:
            delay = s.disarm_on_land_s if (landing_mode and self._took_off_since_arming) else s.disarm_delay_s
            if delay <= 0.0 and not landing_mode:
                return  # DISARM_DELAY 0: off
        if t - self._disarm_since >= delay:
            self._disarm_now("landed" if self._took_off_since_arming else "auto disarm")

    def _disarm_now(self, reason: str) -> None:
        if not self.armed:
            return
        self._set_phase(PhaseEvent.DISARM)
        self._disarm_since = None
        self._landed_since = None
        self._user_takeoff_alt = None
        self._guided = GuidedSub.PVA
        self._pva = None
        self._say("Disarming motors")
        self._events.append(ArmingChanged(False, reason))

    def _slow_step(self) -> None:
        t = self.time_s
        self.battery = battery_step(self._battery_model, self.battery, self._ps[S_ROT : S_ROT + 4], OUTER_S * SLOW_EVERY)
        if self.phase is Phase.FLYING:
            self._took_off_since_arming = True
        s = self.settings
        if s.battery_low_action and self.armed and not self._battery_failsafe:
            if self.battery.voltage_v < s.battery_low_v:
                if self._battery_low_since is None:
                    self._battery_low_since = t
                elif t - self._battery_low_since >= 10.0:  # ArduPilot BATT_LOW_TIMER
                    self._battery_failsafe = True
                    self._say(f"Battery 1 is low {self.battery.voltage_v:.2f}V used {self.battery.consumed_mah:.0f} mAh",
                              Severity.CRITICAL)
                    if self.phase is Phase.FLYING:
                        self._failsafe_mode(s.battery_low_action, "battery failsafe")
            else:
                self._battery_low_since = None
        self._fence_check()

    def _fence_check(self) -> None:
        s = self.settings
        pn, pe, pd = self._pos()
        alt = -pd
        if self.phase is Phase.FLYING and alt > s.fence.alt_min_m:
            self._alt_min_armed = True
        if not self.position_ok:
            return
        now = breaches(s.fence, self.fence_zones, pn, pe, alt, self._alt_min_armed)
        new = now - self._breaches
        self._breaches = now
        if not new:
            return
        self._breach_count += 1
        self._breach_time_ms = self.time_usec // 1000
        kinds = ", ".join(sorted(b.value for b in new))
        self._say(f"Fence Breached: {kinds}", Severity.CRITICAL)
        if self.phase is not Phase.FLYING or s.fence_action is FenceAction.REPORT:
            return
        if self.mode.behaviour in (Behaviour.LAND, Behaviour.RTL) and s.fence_action is not FenceAction.TERMINATE:
            return  # already on the way
        if s.fence_action is FenceAction.TERMINATE:
            self._disarm_now("fence breach")
            return
        self._failsafe_mode({FenceAction.RTL: "RTL", FenceAction.LAND: "LAND", FenceAction.HOLD: "HOLD"}[s.fence_action],
                            "fence breach")

    def _failsafe_mode(self, what: str, reason: str) -> None:
        """Switch to RTL (or LAND when RTL is not possible), LAND or HOLD in this personality."""
        px4 = self.personality.name == "px4"
        names = {"RTL": "AUTO.RTL" if px4 else "RTL", "LAND": "AUTO.LAND" if px4 else "LAND",
                 "HOLD": "AUTO.LOITER" if px4 else "LOITER"}
        mode = self.personality.mode_by_name(names[what])
        if mode.requires_position and not self.position_ok:
            mode = self.personality.mode_by_name(names["LAND"])
        self._change_mode(mode, reason)

    # --- requests --------------------------------------------------------------------------------

    def prearm_failures(self) -> list[str]:
        """Reasons arming would be refused now in the current mode (empty: armable)."""
        out = []
        if not self.mode.armable or not self.mode.supported:
            out.append("Mode not armable")
        s = self.settings
        if s.arming_checks:
            if self.mode.requires_position and not self.position_ok:
                out.append("GPS 1: Bad fix" if s.personality == "ardupilot" else "No valid global position")
            if s.fence.enabled and self._breaches:
                out.append("Fence: vehicle outside fence")
            if s.fence.enabled and not self.position_ok and s.personality == "ardupilot":
                out.append("Fence requires position")
            if s.battery_low_v > 0.0 and self.battery.voltage_v < s.battery_low_v:
                out.append("Battery 1 low voltage failsafe")
        if self.mode.behaviour is Behaviour.OFFBOARD and not self.offboard_stream_alive():
            out.append("No offboard setpoint stream")
        return out

    def _refuse(self, text: str) -> Outcome:
        if self.personality.name == "px4":
            return Outcome(Result.DENIED, text, Severity.CRITICAL)
        return Outcome(Result.FAILED, text, Severity.CRITICAL)

    def arm(self, force: bool = False) -> Outcome:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1 (force: param2 = 21196 skips the checks but the
        mode's)."""
        if self.armed:
            return ACCEPTED
        failures = self.prearm_failures()
        if force:
            failures = [f for f in failures if f == "Mode not armable"]
        if failures:
            prefix = "PreArm: " if self.personality.name == "ardupilot" else "Arming denied: "
            return self._refuse(prefix + failures[0])
        on_ground = self._ps[S_GROUND] > 0.5
        self._set_phase(PhaseEvent.ARM_ON_GROUND if on_ground else PhaseEvent.ARM_IN_AIR)
        self._cs = AttitudeControllerState().packed
        self._armed_at = self.time_s
        self._took_off_since_arming = not on_ground
        self._disarm_since = self.time_s
        self._landed_since = None
        self._yaw_hold = self._yaw()
        self._reset_xy()
        self._hold_ne = None
        self._say("Arming motors")
        self._events.append(ArmingChanged(True, "forced" if force else "armed"))
        return ACCEPTED

    def disarm(self, force: bool = False) -> Outcome:
        """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0; refused in flight unless forced."""
        if not self.armed:
            return ACCEPTED
        if self.phase is Phase.FLYING and not force:
            return self._refuse("Disarm refused: flying (param2 21196 forces it)")
        self._disarm_now("forced" if force else "commanded")
        return ACCEPTED

    def set_mode(self, mode: FlightMode, reason: str = "GCS command") -> Outcome:
        """SET_MODE / MAV_CMD_DO_SET_MODE to a mode of this personality."""
        if mode == self.mode:
            return ACCEPTED
        px4 = self.personality.name == "px4"
        why = None
        if not mode.supported:
            why = "not supported by this simulator"
        elif mode.requires_position and not self.position_ok:
            why = "requires position"
        elif mode.behaviour is Behaviour.OFFBOARD and not self.offboard_stream_alive():
            why = "no offboard setpoint stream (>= 2 Hz)"
        elif mode.behaviour is Behaviour.TAKEOFF and not self.armed:
            why = "disarmed"
        if why is not None:
            if px4:
                return Outcome(Result.DENIED, f"Switching to {mode.name} is currently not possible: {why}", Severity.CRITICAL)
            return Outcome(Result.FAILED, f"Mode change to {mode.name} failed: {why}", Severity.WARNING)
        self._change_mode(mode, reason)
        return ACCEPTED

    def _change_mode(self, mode: FlightMode, reason: str) -> None:
        """Enter a mode (the checks are the caller's)."""
        self.mode = mode
        b = mode.behaviour
        self._reset_xy()
        self._hold_ne = self._stopping_point() if self.position_ok else None
        self._yaw_hold = self._target_yaw() if self.armed else self._yaw()
        self._user_takeoff_alt = None
        self._speed_override = None
        if b is Behaviour.GUIDED:
            self._guided = GuidedSub.PVA
            self._pva = None
        elif b is Behaviour.GUIDED_NOGPS:
            self._guided = GuidedSub.ANGLE
            self._angle = (quat_from_euler(0.0, 0.0, self._yaw_hold), None, Z_CLIMB, 0.0)
            self._angle_t = self.time_s
            self._angle_timed_out = False
        elif b is Behaviour.OFFBOARD:
            if self._offboard_att is not None and (self._offboard_pva is None or self._offboard_att_t >= self._offboard_pva_t):
                self._apply_offboard_att(self._offboard_att)
            else:
                self._guided = GuidedSub.PVA
        elif b is Behaviour.RTL:
            alt = -self._pos()[2]
            s = self.settings
            target = max(s.rtl_alt_m, alt + s.rtl_climb_min_m) if s.rtl_alt_m > 0.0 else alt + s.rtl_climb_min_m
            if s.fence.enabled and s.fence.types & 1:
                target = min(target, s.fence.alt_max_m - s.fence.margin_m)
            self._rtl_alt = max(target, alt) if s.personality == "px4" else target
            self._rtl_stage = RtlStage.CLIMB
            if self.land_complete:  # on the ground already: nothing to return from
                self._rtl_stage = RtlStage.DESCEND
        elif b is Behaviour.TAKEOFF:
            self._takeoff_done = False
            if self._takeoff_alt is None or reason != "takeoff command":
                self._takeoff_alt = -self._pos()[2] + (self.settings.takeoff_default_alt_m or 2.5)
        self._events.append(ModeChanged(mode, reason))

    def takeoff(self, alt_m: float, horizontal_nav: bool = True) -> Outcome:
        """MAV_CMD_NAV_TAKEOFF to ``alt_m`` above home (ArduCopter: param7 relative; the PX4
        protocol layer converts its AMSL param7).  ArduCopter: GUIDED, LOITER, or ALT_HOLD when
        ``horizontal_nav`` is False (param3 != 0); armed and landed; the altitude above the
        current one."""
        if not math.isfinite(alt_m):
            alt_m = self.settings.takeoff_default_alt_m or 2.5
        alt = -self._pos()[2]
        if self.personality.name == "px4":
            if not self.armed:
                return Outcome(Result.DENIED, "Takeoff denied: disarmed", Severity.CRITICAL)
            if not self.position_ok:
                return Outcome(Result.DENIED, "Takeoff denied: no valid global position", Severity.CRITICAL)
            self._takeoff_alt = max(alt_m, alt + 0.5)
            mode = self.personality.mode_by_name("AUTO.TAKEOFF")
            self._change_mode(mode, "takeoff command")
            return ACCEPTED
        b = self.mode.behaviour
        allowed = b in (Behaviour.GUIDED, Behaviour.LOITER) or (b is Behaviour.ALT_HOLD and not horizontal_nav)
        if not allowed or not self.armed or self.phase is Phase.FLYING or alt_m <= alt:
            return Outcome(Result.FAILED)
        if b is Behaviour.GUIDED:
            self._guided = GuidedSub.TAKEOFF
            self._takeoff_alt = alt_m
            self._takeoff_done = False
            self._hold_ne = (self._pos()[0], self._pos()[1])
            self._reset_xy()
        else:
            self._user_takeoff_alt = alt_m
        return ACCEPTED

    @property
    def taking_off(self) -> bool:
        if self.phase is not Phase.FLYING:
            return False
        if self._user_takeoff_alt is not None:
            return True
        return (self._guided is GuidedSub.TAKEOFF and self.mode.behaviour is Behaviour.GUIDED and not self._takeoff_done) \
            or self.mode.behaviour is Behaviour.TAKEOFF

    @property
    def landing(self) -> bool:
        b = self.mode.behaviour
        return self.phase is Phase.FLYING and (b is Behaviour.LAND or (b is Behaviour.RTL and self._rtl_stage is RtlStage.DESCEND))

    def _interpret_thrust(self, thrust: float) -> tuple[int, float]:
        """(z mode, z value) of a SET_ATTITUDE_TARGET thrust in the current mode."""
        s = self.settings
        if s.thrust_is_thrust or self.mode.behaviour is Behaviour.OFFBOARD:
            return Z_THRUST, min(max(thrust, 0.0), 1.0)
        t = min(max(thrust, 0.0), 1.0)
        if t == 0.5:
            return Z_CLIMB, 0.0
        if t > 0.5:
            return Z_CLIMB, (t - 0.5) * 2.0 * s.vertical.climb_max_m_s
        return Z_CLIMB, (t - 0.5) * 2.0 * s.vertical.descent_max_m_s

    def attitude_target(self, sp: AttitudeSetpoint) -> bool:
        """A SET_ATTITUDE_TARGET (already validated).  Returns whether it was used: ArduCopter
        uses it in GUIDED / GUIDED_NOGPS only; PX4 keeps it as the offboard setpoint in every
        mode and flies it in OFFBOARD."""
        t = self.time_s
        b = self.mode.behaviour
        if self.personality.name == "px4":
            self._note_offboard(t)
            self._offboard_att = sp
            self._offboard_att_t = t
            if b is Behaviour.OFFBOARD:
                self._apply_offboard_att(sp)
            return True
        if b not in (Behaviour.GUIDED, Behaviour.GUIDED_NOGPS):
            return False
        zm, zv = self._interpret_thrust(sp.thrust)
        prev = self._guided
        self._guided = GuidedSub.ANGLE
        quat = None if sp.quat_ned_frd is None else np.asarray(sp.quat_ned_frd, dtype=np.float64)
        rates = None if sp.rate_frd_rad_s is None else np.asarray(sp.rate_frd_rad_s, dtype=np.float64)
        self._angle = (quat, rates, zm, zv)
        self._angle_t = t
        self._angle_timed_out = False
        self._angle_arrived = True
        if prev is not GuidedSub.ANGLE:
            self._hold_ne = None
        return True

    def _apply_offboard_att(self, sp: AttitudeSetpoint) -> None:
        zm, zv = self._interpret_thrust(sp.thrust)
        self._guided = GuidedSub.ANGLE
        quat = None if sp.quat_ned_frd is None else np.asarray(sp.quat_ned_frd, dtype=np.float64)
        rates = None if sp.rate_frd_rad_s is None else np.asarray(sp.rate_frd_rad_s, dtype=np.float64)
        self._angle = (quat, rates, zm, zv)
        self._angle_t = self.time_s
        self._angle_timed_out = False
        self._angle_arrived = True

    def pva_target(self, sp: PvaSetpoint) -> bool:
        """A SET_POSITION_TARGET_* (validated, local NED).  ArduCopter: GUIDED only; PX4: kept
        as the offboard setpoint, flown in OFFBOARD.  Returns whether it was used."""
        t = self.time_s
        b = self.mode.behaviour
        if self.personality.name == "px4":
            self._note_offboard(t)
            self._offboard_pva = sp
            self._offboard_pva_t = t
            if b is Behaviour.OFFBOARD:
                self._start_pva(sp)
            return True
        if b is not Behaviour.GUIDED or not self.position_ok:
            return False
        self._start_pva(sp)
        return True

    def _start_pva(self, sp: PvaSetpoint) -> None:
        if self._guided is not GuidedSub.PVA or (self._pva is not None and (self._pva.pos_ned_m is None) != (sp.pos_ned_m is None)):
            self._reset_xy()
            self._hold_ne = None
        self._guided = GuidedSub.PVA
        self._pva = sp
        self._pva_t = self.time_s
        if sp.pos_ned_m is None and self._hold_ne is None:
            pn, pe, _ = self._pos()
            self._hold_ne = (pn, pe)

    def _note_offboard(self, t: float) -> None:
        self._offboard_prev_t = self._offboard_last_t
        self._offboard_last_t = t

    def offboard_stream_alive(self) -> bool:
        """PX4: at least two setpoints, the last two at most 0.5 s apart and the last at most
        0.5 s old (a >= 2 Hz stream)."""
        t = self.time_s
        return (t - self._offboard_last_t <= OFFBOARD_GAP_S
                and self._offboard_last_t - self._offboard_prev_t <= OFFBOARD_GAP_S)

    def pilot_sticks(self, sticks: PilotSticks) -> None:
        """RC_CHANNELS_OVERRIDE (held for 3 s)."""
        self._sticks = sticks
        self._sticks_t = self.time_s

    def change_speed(self, kind: int, speed_m_s: float) -> Outcome:
        """MAV_CMD_DO_CHANGE_SPEED: param1 0/1 horizontal (airspeed/groundspeed), param2 m/s."""
        if not (speed_m_s > 0.0 and math.isfinite(speed_m_s)):
            return Outcome(Result.FAILED)
        if kind in (0, 1):
            self._speed_override = speed_m_s
            return ACCEPTED
        return Outcome(Result.FAILED)

    def condition_yaw(self, angle_deg: float, direction: float, relative: bool) -> Outcome:
        """MAV_CMD_CONDITION_YAW: heading target for the position-holding modes."""
        if not (0.0 <= angle_deg <= 360.0 and math.isfinite(direction)):
            return Outcome(Result.FAILED)
        a = math.radians(angle_deg)
        if relative:
            a = self._yaw_hold + (a if direction >= 0 else -a)
        self._yaw_hold = wrap_pi(a)
        return ACCEPTED

    def terminate(self) -> Outcome:
        """MAV_CMD_DO_FLIGHTTERMINATION: disarm at once (the vehicle falls)."""
        self._disarm_now("flight termination")
        return ACCEPTED

    # --- telemetry ----------------------------------------------------------------------------------

    @property
    def landed_state(self) -> LandedState:
        if self.land_complete and (self.armed or self._ps[S_GROUND] > 0.5):
            return LandedState.ON_GROUND
        if self.taking_off:
            return LandedState.TAKEOFF
        if self.landing:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def telemetry(self) -> Telemetry:
        """The vehicle's report now (sensor noise, if configured, drawn here: one draw a call)."""
        vals = self._ps.tolist()
        if self._noise is not None:
            m = measure(PlantState.from_packed(self._ps.copy()), self._noise, self._rng)
            pos, vel = tuple(m.pos_ned_m.tolist()), tuple(m.vel_ned_m_s.tolist())
            q, w = tuple(m.quat_ned_frd.tolist()), tuple(m.rate_frd_rad_s.tolist())
        else:
            pos, vel = tuple(vals[S_POS : S_POS + 3]), tuple(vals[S_VEL : S_VEL + 3])
            q, w = tuple(vals[S_Q : S_Q + 4]), tuple(vals[S_W : S_W + 3])
        cs = self._cs.tolist()
        qt = tuple(cs[0:4]) if cs[28] > 0.5 else q
        land_complete = self.phase is not Phase.FLYING
        status = SystemStatus.CRITICAL if self._battery_failsafe else (
            SystemStatus.STANDBY if land_complete else SystemStatus.ACTIVE)
        return Telemetry(
            self.ticks * 2500, pos, vel, q, euler_from_quat(q), w, tuple(vals[S_ROT : S_ROT + 4]),
            self._last_throttle, self.phase is not Phase.DISARMED, self.mode, self.landed_state, status,
            self.position_ok, self.home, self.origin, self.battery, self.settings.fence.enabled, self._breaches,
            self._breach_count, self._breach_time_ms, not self.prearm_failures(), qt, tuple(cs[4:7]),
            min(max(self._last_throttle, 0.0), 1.0),
        )
