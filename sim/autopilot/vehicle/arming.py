"""Arming and disarming: the pre-arm checks, MAV_CMD_COMPONENT_ARM_DISARM (forced with param2 =
:data:`sim.vehicle.settings.FORCE_MAGIC`), flight termination.

Pre-arm checks (skipped by a forced arm, except the mode check): the mode must allow arming;
with ARMING_CHECK != 0: a GPS fix (only for modes that need a position: the simulated GPS gets
its fix ``gps_fix_delay_s`` of simulated time after start), the fence not breached, the battery
above BATT_LOW_VOLT.  A refusal is ArduCopter's COMMAND_ACK FAILED with
"PreArm: <reason>" [PX4: DENIED with "Arming denied: <reason>"].

Disarming in flight is refused (ArduCopter FAILED, PX4 DENIED) unless forced; disarming for any
reason (command, landing, failsafe, termination) goes through :meth:`ArmingMixin._disarm_now`,
which emits "Disarming motors" and a :class:`sim.vehicle.messages.ArmingChanged`.
"""

from __future__ import annotations

from sim.autopilot.attitude import AttitudeControllerState
from sim.autopilot.personality import Behaviour
from sim.physics.plant import S_GROUND
from sim.autopilot.vehicle.messages import ACCEPTED, ArmingChanged, Outcome, Result, Severity
from sim.autopilot.vehicle.states import GuidedSub, Phase, PhaseEvent


class ArmingMixin:
    """Arming, disarming and the pre-arm checks of :class:`sim.autopilot.vehicle.Vehicle`.  Uses the vehicle's
    state ``_armed_at``, ``_breaches``, ``_cs``, ``_disarm_since``, ``_events``, ``_guided``,
    ``_hold_ne``, ``_landed_since``, ``_ps``, ``_pva``, ``_took_off_since_arming``,
    ``_user_takeoff_alt``, ``_yaw_hold``, ``battery``, ``mode``, ``personality``, ``phase``,
    ``position_ok``, ``settings`` and its methods and properties ``_reset_xy``, ``_say``,
    ``_set_phase``, ``_yaw``, ``armed``, ``offboard_stream_alive``, ``time_s``."""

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

    def terminate(self) -> Outcome:
        """MAV_CMD_DO_FLIGHTTERMINATION: disarm at once (the vehicle falls)."""
        self._disarm_now("flight termination")
        return ACCEPTED
