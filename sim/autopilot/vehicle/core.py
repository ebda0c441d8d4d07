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
transition tables (:mod:`sim.vehicle.states`).

:class:`Vehicle` holds the state and runs the loops (this module: construction, settings, time,
the outer step and the telemetry snapshot); its handlers are mixins, one per concern, sharing
that state: :class:`sim.vehicle.modes.ModesMixin`, :class:`sim.vehicle.takeoff.TakeoffMixin`,
:class:`sim.vehicle.setpoints.SetpointsMixin`, :class:`sim.vehicle.arming.ArmingMixin`,
:class:`sim.vehicle.failsafes.FailsafesMixin`.

Time and rates
--------------
* fast loop, 400 Hz (2.5 ms ticks), compiled (:func:`sim.poscontrol.fast_loop_kernel`): vertical
  controller, attitude controller, plant;
* outer loop, 100 Hz: the mode's behaviour (horizontal controller, setpoint timeouts, take-off
  and landing logic), landing detector, auto-disarm;
* slow loop, 10 Hz: battery, geofence.
``advance`` takes a multiple of 4 ticks.

Home is where the vehicle starts (ground level, the EKF origin: ``pos_ned_m`` is relative to
it); it is set when the GPS fix arrives and stays there (ArduCopter would move it to where the
vehicle is armed; here only MAV_CMD_DO_SET_HOME moves it, and never the local origin).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from companion.core.frames import GeodeticPoint, euler_from_quat, quat_from_euler
from sim.autopilot.attitude import M_QUAT, AttitudeControllerParams, AttitudeControllerState
from sim.physics.environment import Battery, BatteryState, SensorNoise, Wind, measure
from sim.autopilot.fence import FenceZones
from sim.physics.params import QuadParams
from sim.autopilot.personality import Behaviour, Personality
from sim.physics.plant import S_GROUND, S_POS, S_Q, S_ROT, S_VEL, S_W, PlantState
from sim.autopilot.poscontrol import Z_ALT, Z_CLIMB, Z_IDLE, Z_OFF, Z_THR, XYState, fast_loop_kernel, initial_z_state
from sim.autopilot.vehicle.arming import ArmingMixin
from sim.autopilot.vehicle.failsafes import FailsafesMixin
from sim.autopilot.vehicle.messages import (
    AttitudeSetpoint, HomeChanged, LandedState, PilotSticks, PvaSetpoint, Severity, StatusText, SystemStatus, Telemetry,
    VehicleEvent,
)
from sim.autopilot.vehicle.modes import ModesMixin
from sim.autopilot.vehicle.settings import OUTER_S, OUTER_TICKS, SLOW_EVERY, TICK_S, VehicleSettings
from sim.autopilot.vehicle.setpoints import SetpointsMixin
from sim.autopilot.vehicle.states import PHASES, GuidedSub, Phase, PhaseEvent, RtlStage
from sim.autopilot.vehicle.takeoff import TakeoffMixin


def _yaw_of(q) -> float:
    w, x, y, z = float(q[0]), float(q[1]), float(q[2]), float(q[3])
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class Vehicle(ModesMixin, TakeoffMixin, SetpointsMixin, ArmingMixin, FailsafesMixin):
    """The emulated autopilot (see the module docstring).

    personality   :class:`sim.autopilot.personality.Personality` (mode table, texts, parameter meanings)
    settings      :class:`VehicleSettings` (use ``personality.settings(params, quad)``)
    home          where the vehicle starts (ground level)
    gps_fix_delay_s  simulated seconds until the GPS has a 3D fix (position modes need it)
    wind          :class:`sim.physics.environment.Wind` (default calm)
    noise         :class:`sim.physics.environment.SensorNoise` applied to the telemetry (default none)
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

    def apply_settings(self, settings: VehicleSettings) -> None:
        """Take new settings (after a PARAM_SET); the controllers keep their state."""
        self.settings = settings
        # the personality's calibrated attitude controller; its thrust is the vertical controller's
        # (sim.autopilot.poscontrol scales and boosts it), so the attitude controller's thrust is neutral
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
