"""Flight modes: what the vehicle does in each (one outer step, 100 Hz), and mode changes.

Each behaviour step returns ``(attitude mode, quaternion, body rates, vertical mode, vertical
value, wants to climb)`` for the fast loop (:func:`sim.poscontrol.fast_loop_kernel`);
:meth:`ModesMixin._behaviour` picks the mode's.  :meth:`ModesMixin.set_mode` checks a request
(supported, position, OFFBOARD stream, armed for AUTO.TAKEOFF) and :meth:`ModesMixin._change_mode`
enters a mode: controllers reset to the stopping point, heading held, RTL's target altitude
chosen.  GUIDED, GUIDED_NOGPS and OFFBOARD fly setpoints (:mod:`sim.vehicle.setpoints`);
take-off is :mod:`sim.vehicle.takeoff`.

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
* GUIDED, GUIDED_NOGPS, [OFFBOARD]: see :mod:`sim.vehicle.setpoints`.
* RTL [AUTO.RTL]: climb to max(RTL_ALT, current + RTL_CLIMB_MIN), fly home at RTL_SPEED or
  WPNAV_SPEED, loiter RTL_LOIT_TIME, then land (or hold at RTL_ALT_FINAL when > 0).
* LAND [AUTO.LAND]: hold position, descend at LAND_SPEED_HIGH (or WPNAV_SPEED_DN) above
  LAND_ALT_LOW and LAND_SPEED below, disarm once landed.

Sources: ArduCopter mode_*.cpp (stopping point, pilot climb dead zone, RTL stages), PX4
navigator / flight_mode_manager (AUTO.RTL, AUTO.LAND, POSCTL).
"""

from __future__ import annotations

import math

from companion.core.frames import quat_from_euler, wrap_pi
from sim.autopilot.attitude import M_QUAT
from sim.autopilot.personality import Behaviour, FlightMode
from sim.autopilot.poscontrol import Z_ALT, Z_CLIMB, Z_THRUST, XYState, lean_quat, stopping_point, xy_step
from sim.autopilot.vehicle.messages import ACCEPTED, ModeChanged, Outcome, PilotSticks, Result, Severity
from sim.autopilot.vehicle.settings import OUTER_S
from sim.autopilot.vehicle.states import RTL_STAGES, GuidedSub, Phase, RtlEvent, RtlStage


class ModesMixin:
    """The mode behaviours and mode changes of :class:`sim.autopilot.vehicle.Vehicle`.  Uses the vehicle's
    state ``_angle``, ``_angle_t``, ``_angle_timed_out``, ``_events``, ``_guided``, ``_hold_ne``,
    ``_lean_accel_max``, ``_offboard_att``, ``_offboard_att_t``, ``_offboard_pva``,
    ``_offboard_pva_t``, ``_pva``, ``_rtl_alt``, ``_rtl_loiter_until``, ``_rtl_stage``,
    ``_speed_override``, ``_sticks``, ``_sticks_t``, ``_takeoff_alt``, ``_takeoff_done``,
    ``_user_takeoff_alt``, ``_xy``, ``_yaw_hold``, ``mode``, ``personality``, ``phase``,
    ``position_ok``, ``quad``, ``settings`` and its methods and properties ``_angle_step``,
    ``_apply_offboard_att``, ``_guided_step``, ``_offboard_step``, ``_pos``,
    ``_px4_takeoff_step``, ``_target_yaw``, ``_vel``, ``_yaw``, ``armed``, ``land_complete``,
    ``offboard_stream_alive``, ``time_s``."""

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

    @property
    def landing(self) -> bool:
        b = self.mode.behaviour
        return self.phase is Phase.FLYING and (b is Behaviour.LAND or (b is Behaviour.RTL and self._rtl_stage is RtlStage.DESCEND))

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
