"""Take-off: MAV_CMD_NAV_TAKEOFF in both personalities, and the climb that follows.

* GUIDED (ArduCopter): climb at WPNAV_SPEED_UP to the relative altitude, holding position, then
  hold.
* LOITER, ALT_HOLD (ArduCopter; ALT_HOLD only with ``horizontal_nav`` False): a user take-off:
  the pilot modes climb to the altitude, then hand back to the pilot
  (:meth:`sim.vehicle.modes.ModesMixin._pilot_vertical`).
* [AUTO.TAKEOFF]: climb at MPC_TKO_SPEED to the take-off altitude, then switch to AUTO.LOITER.

A take-off request is refused (ArduCopter FAILED; PX4 DENIED with a text) when disarmed, flying
(ArduCopter), without a position (PX4), in a mode that cannot take off, or below the current
altitude (ArduCopter).
"""

from __future__ import annotations

import math

from companion.core.frames import quat_from_euler
from sim.autopilot.attitude import M_QUAT
from sim.autopilot.personality import Behaviour
from sim.autopilot.poscontrol import Z_ALT, Z_ALT_T
from sim.autopilot.vehicle.messages import ACCEPTED, Outcome, Result, Severity
from sim.autopilot.vehicle.states import GuidedSub, Phase


class TakeoffMixin:
    """Take-off requests and the take-off climb of :class:`sim.autopilot.vehicle.Vehicle`.  Uses the vehicle's
    state ``_guided``, ``_hold_ne``, ``_takeoff_alt``, ``_takeoff_done``, ``_user_takeoff_alt``,
    ``_yaw_hold``, ``_zs``, ``mode``, ``personality``, ``phase``, ``position_ok``, ``settings``
    and its methods and properties ``_change_mode``, ``_pos``, ``_reset_xy``, ``_xy_hold``,
    ``armed``."""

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
