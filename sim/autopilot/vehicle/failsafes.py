"""Failsafes and the checks that run by themselves: the landing detector and auto-disarm (outer
loop, 100 Hz), the battery and the geofence (slow loop, 10 Hz), PX4's offboard loss.

Landing and disarming: landed ("land complete") when the plant rests on the ground with the
throttle demand under a quarter of the hover throttle for 1 s (ArduCopter's
LAND_DETECTOR_TRIGGER_SEC).  Armed and landed with the throttle low for DISARM_DELAY s
[COM_DISARM_PRFLT]: auto-disarm.  LAND and RTL disarm as soon as landed [COM_DISARM_LAND after
landing, any mode].  MAVLink disarm in flight is refused unless forced (param2 = 21196).

Battery: armed and below BATT_LOW_VOLT for 10 s (ArduPilot's BATT_LOW_TIMER), once: a CRITICAL
status text and, flying, BATT_FS_LOW_ACT's mode (LAND or RTL); the system status is
MAV_STATE_CRITICAL from then on.  Fence: a new breach (:func:`sim.fence.breaches`) is counted and
reported; flying, the fence action applies (RTL, LAND, HOLD, or TERMINATE, which disarms), except
REPORT, and in LAND or RTL unless it is TERMINATE.  A failsafe mode that needs a position falls
back to LAND without one.  Offboard loss (PX4): no setpoint for COM_OF_LOSS_T in OFFBOARD
switches to COM_OBL_RC_ACT's mode (TERMINATE / DISARM disarm).

Sources: ArduCopter land_detector.cpp, motors.cpp (auto_disarm_check), AP_BattMonitor,
AC_Fence; PX4 commander (COM_DISARM_LAND, COM_DISARM_PRFLT, COM_OBL_RC_ACT).
"""

from __future__ import annotations

from sim.physics.environment import battery_step
from sim.autopilot.fence import breaches
from sim.autopilot.personality import Behaviour, FenceAction
from sim.physics.plant import S_GROUND, S_ROT
from sim.autopilot.poscontrol import Z_IDLE
from sim.autopilot.vehicle.messages import Severity
from sim.autopilot.vehicle.settings import LAND_DETECT_S, OUTER_S, SLOW_EVERY
from sim.autopilot.vehicle.states import GuidedSub, Phase, PhaseEvent


class FailsafesMixin:
    """Landing detection, auto-disarm, battery, fence and offboard-loss failsafes of
    :class:`sim.autopilot.vehicle.Vehicle`.  Uses the vehicle's state ``_alt_min_armed``,
    ``_battery_failsafe``, ``_battery_low_since``, ``_battery_model``, ``_breach_count``,
    ``_breach_time_ms``, ``_breaches``, ``_demand``, ``_disarm_since``, ``_guided``,
    ``_landed_since``, ``_last_throttle``, ``_ps``, ``_pva``, ``_took_off_since_arming``,
    ``_user_takeoff_alt``, ``battery``, ``fence_zones``, ``mode``, ``personality``, ``phase``,
    ``position_ok``, ``settings`` and its methods and properties ``_change_mode``,
    ``_disarm_now``, ``_pos``, ``_say``, ``_set_phase``, ``armed``, ``time_s``, ``time_usec``."""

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
