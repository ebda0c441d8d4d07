"""Commands: COMMAND_LONG / COMMAND_INT and SET_MODE, each answered with a COMMAND_ACK.

* **Commands** are answered with COMMAND_ACK (SET_MODE too, with command = 11 as ArduPilot
  does); unknown ones with MAV_RESULT_UNSUPPORTED (counted in ``unknown_commands``).  Refusals
  come with a STATUSTEXT to every link.  :data:`COMMANDS` lists the commands handled here (the
  endpoint adds the stream commands of :mod:`sim.mavlink.streams`).  A handler takes
  ``(endpoint, link, msg, params, frame)``, where ``params`` are param1..param7 (x and y of a
  COMMAND_INT as floats, still degrees * 1e7) and ``frame`` is the COMMAND_INT's frame (None for
  a COMMAND_LONG), and returns the :class:`sim.autopilot.vehicle.Outcome` to acknowledge.

Sources: ArduPilot libraries/GCS_MAVLink/GCS_Common.cpp (SET_MODE ack, UNSUPPORTED for unknown
commands); ArduCopter/GCS_Mavlink.cpp (NAV_TAKEOFF / LAND / RTL / LOITER_UNLIM); PX4 commander
(custom_mode = main << 16 | sub << 24, DO_SET_MODE param2/param3, NAV_TAKEOFF param7 AMSL).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import GeodeticPoint, ned_from_geodetic
from sim.mavlink.setpoints import all_finite
from sim.autopilot.personality import Behaviour, px4_mode
from sim.autopilot.vehicle import FORCE_MAGIC, Outcome, PvaSetpoint, Result, Severity

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

M = mavlink2

HOME_ALT_MAX_M = (2**31 - 1) / 1000.0  # HOME_POSITION carries the altitude in mm in an int32


class CommandsMixin:
    """The command handlers of :class:`MavlinkVehicle`.  Uses the endpoint's ``vehicle``,
    ``personality``, ``_COMMANDS``, ``_send``, ``_for_us``, ``statustext``, ``telemetry()`` /
    ``_geo``, ``set_param`` and the builders ``_autopilot_version`` / ``_home_or_none``."""

    def _outcome(self, link: Link, msg, command: int, outcome: Outcome) -> None:
        self._send(link, link.mav.command_ack_encode(command, int(outcome.result), 0, 0,
                                                     msg.get_srcSystem(), msg.get_srcComponent()))
        if outcome.text:
            self.statustext(outcome.severity, outcome.text)

    def _h_command_long(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        self._command(link, msg, msg.command, p, None)

    def _h_command_int(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        self._command(link, msg, msg.command, p, msg.frame)

    def _command(self, link: Link, msg, command: int, p: tuple, frame: int | None) -> None:
        handler = self._COMMANDS.get(command)
        if handler is None:
            link.counters.unknown_commands += 1
            self._outcome(link, msg, command, Outcome(Result.UNSUPPORTED))
            return
        self._outcome(link, msg, command, handler(self, link, msg, p, frame))

    def _cmd_arm_disarm(self, link, msg, p, frame=None) -> Outcome:
        if not math.isfinite(p[0]):
            return Outcome(Result.DENIED)
        force = math.isfinite(p[1]) and int(round(p[1])) == FORCE_MAGIC  # NaN: unset (PX4 style)
        if p[0] == 1.0:
            return self.vehicle.arm(force)
        if p[0] == 0.0:
            return self.vehicle.disarm(force)
        return Outcome(Result.DENIED)

    # --- modes ----------------------------------------------------------------------------------

    def _mode_from(self, base_mode: float, custom: float, sub: float) -> Outcome | object:
        sub = sub if math.isfinite(sub) else 0.0  # NaN: unset
        if not all_finite(base_mode, custom):
            return Outcome(Result.DENIED)
        if not int(base_mode) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(Result.UNSUPPORTED)
        if self.personality.name == "px4":
            main, sub_ = int(custom), int(sub)
            number = px4_mode(main, sub_ if main == 4 else 0)
        else:
            number = int(custom)
        mode = self.personality.mode_by_custom(number)
        if mode is None:
            return Outcome(Result.FAILED, f"Unknown mode {int(custom)}", Severity.WARNING)
        return mode

    def _set_mode_to(self, mode_or_outcome) -> Outcome:
        if isinstance(mode_or_outcome, Outcome):
            return mode_or_outcome
        return self.vehicle.set_mode(mode_or_outcome, "GCS command")

    def _cmd_do_set_mode(self, link, msg, p, frame=None) -> Outcome:
        return self._set_mode_to(self._mode_from(p[0], p[1], p[2]))

    def _h_set_mode(self, link: Link, msg) -> None:
        if not self._for_us(link, msg, component=False):
            return
        if self.personality.name == "px4":
            cm = int(msg.custom_mode)
            mode = self.personality.mode_by_custom(cm) or self.personality.mode_by_custom(cm & 0x00FF0000)
            res = Outcome(Result.FAILED, f"Unknown mode {cm}") if mode is None else (
                Outcome(Result.UNSUPPORTED) if not msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED else mode)
        else:
            res = self._mode_from(msg.base_mode, msg.custom_mode, 0)
        self._outcome(link, msg, M.MAVLINK_MSG_ID_SET_MODE, self._set_mode_to(res))

    def _mode_named(self, ardupilot: str, px4: str) -> Outcome:
        name = px4 if self.personality.name == "px4" else ardupilot
        return self.vehicle.set_mode(self.personality.mode_by_name(name), "GCS command")

    # --- flight -----------------------------------------------------------------------------------

    def _cmd_takeoff(self, link, msg, p, frame=None) -> Outcome:
        alt = p[6]
        if self.personality.name == "px4":
            rel = (alt - self.vehicle.home.alt_m) if math.isfinite(alt) else math.nan
            if math.isfinite(rel) and rel < 1.0:
                rel = math.nan  # PX4 falls back to MIS_TAKEOFF_ALT
            if not math.isfinite(rel):
                rel = -self.vehicle.position_ned_m()[2] + (self.vehicle.settings.takeoff_default_alt_m or 2.5)
            return self.vehicle.takeoff(rel)
        if not math.isfinite(alt):
            return Outcome(Result.FAILED)
        return self.vehicle.takeoff(alt, horizontal_nav=(p[2] == 0.0))

    def _cmd_land(self, link, msg, p, frame=None) -> Outcome:
        return self._mode_named("LAND", "AUTO.LAND")

    def _cmd_rtl(self, link, msg, p, frame=None) -> Outcome:
        return self._mode_named("RTL", "AUTO.RTL")

    def _cmd_loiter_unlim(self, link, msg, p, frame=None) -> Outcome:
        return self._mode_named("LOITER", "AUTO.LOITER")

    def _cmd_mission_start(self, link, msg, p, frame=None) -> Outcome:
        return self._mode_named("AUTO", "AUTO.MISSION")

    def _cmd_change_speed(self, link, msg, p, frame=None) -> Outcome:
        return self.vehicle.change_speed(int(p[0]) if math.isfinite(p[0]) else -1, p[1])

    def _cmd_condition_yaw(self, link, msg, p, frame=None) -> Outcome:
        return self.vehicle.condition_yaw(p[0], p[2], p[3] == 1.0)

    def _cmd_flight_termination(self, link, msg, p, frame=None) -> Outcome:
        if p[0] > 0.5:
            return self.vehicle.terminate()
        return Outcome(Result.FAILED)

    def _cmd_reposition(self, link, msg, p, frame=None) -> Outcome:
        if self.personality.name == "px4":
            return Outcome(Result.UNSUPPORTED)
        v = self.vehicle
        if v.mode.behaviour is not Behaviour.GUIDED:
            flags = int(p[1]) if math.isfinite(p[1]) else 0  # (ArduCopter casts the float to uint32)
            if flags & 1:  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
                out = v.set_mode(self.personality.mode_by_name("GUIDED"))
                if not out.accepted:
                    return out
            else:
                return Outcome(Result.FAILED)
        lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
        if not (all_finite(lat, lon, p[6]) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
            return Outcome(Result.FAILED)
        rel = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) or frame is None
        alt = v.origin.alt_m + p[6] if rel else p[6]
        n, e, d = ned_from_geodetic(GeodeticPoint(lat, lon, alt), v.origin)
        ok = v.pva_target(PvaSetpoint(pos_ned_m=(float(n), float(e), float(d))))
        return Outcome(Result.ACCEPTED if ok else Result.FAILED)

    # --- home, fence, information -------------------------------------------------------------------

    def _cmd_autopilot_capabilities(self, link, msg, p, frame=None) -> Outcome:
        self._send(link, self._autopilot_version(link, self.telemetry()))
        return Outcome(Result.ACCEPTED)

    def _cmd_get_home(self, link, msg, p, frame=None) -> Outcome:
        m = self._home_or_none(link, self.telemetry())
        if m is None:
            return Outcome(Result.FAILED)
        self._send(link, m)
        return Outcome(Result.ACCEPTED)

    def _cmd_set_home(self, link, msg, p, frame=None) -> Outcome:
        v = self.vehicle
        if not v.position_ok:
            return Outcome(Result.FAILED)
        if p[0] == 1.0:
            tm = self.telemetry()
            g = self._geo(tm)
            v.set_home(GeodeticPoint(g.lat_deg, g.lon_deg, v.origin.alt_m))
            return Outcome(Result.ACCEPTED)
        lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
        if not (all_finite(lat, lon, p[6]) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
            return Outcome(Result.FAILED)
        if not abs(p[6]) < HOME_ALT_MAX_M:
            return Outcome(Result.FAILED)
        v.set_home(GeodeticPoint(lat, lon, p[6]))
        return Outcome(Result.ACCEPTED)

    def _cmd_fence_enable(self, link, msg, p, frame=None) -> Outcome:
        if p[0] not in (0.0, 1.0, 2.0):
            return Outcome(Result.FAILED)
        name = "FENCE_ENABLE" if self.personality.name == "ardupilot" else None
        if name is None:
            return Outcome(Result.UNSUPPORTED)
        self.set_param(name, 1.0 if p[0] == 1.0 else 0.0)
        return Outcome(Result.ACCEPTED)

    def _cmd_reboot(self, link, msg, p, frame=None) -> Outcome:
        return Outcome(Result.DENIED) if self.vehicle.armed else Outcome(Result.UNSUPPORTED)

    def _cmd_send_banner(self, link, msg, p, frame=None) -> Outcome:
        self.statustext(Severity.INFO, "ArduCopter V4.5.7 (flowpilot-sim)" if self.personality.name == "ardupilot"
                        else "PX4 v1.14.0 (flowpilot-sim)")
        return Outcome(Result.ACCEPTED)


COMMAND_HANDLERS = {
    "COMMAND_LONG": CommandsMixin._h_command_long,
    "COMMAND_INT": CommandsMixin._h_command_int,
    "SET_MODE": CommandsMixin._h_set_mode,
}

COMMANDS: dict[int, Callable] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: CommandsMixin._cmd_arm_disarm,
    M.MAV_CMD_DO_SET_MODE: CommandsMixin._cmd_do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: CommandsMixin._cmd_takeoff,
    M.MAV_CMD_NAV_LAND: CommandsMixin._cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: CommandsMixin._cmd_rtl,
    M.MAV_CMD_NAV_LOITER_UNLIM: CommandsMixin._cmd_loiter_unlim,
    M.MAV_CMD_MISSION_START: CommandsMixin._cmd_mission_start,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: CommandsMixin._cmd_autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: CommandsMixin._cmd_get_home,
    M.MAV_CMD_DO_SET_HOME: CommandsMixin._cmd_set_home,
    M.MAV_CMD_DO_FENCE_ENABLE: CommandsMixin._cmd_fence_enable,
    M.MAV_CMD_DO_CHANGE_SPEED: CommandsMixin._cmd_change_speed,
    M.MAV_CMD_CONDITION_YAW: CommandsMixin._cmd_condition_yaw,
    M.MAV_CMD_DO_FLIGHTTERMINATION: CommandsMixin._cmd_flight_termination,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: CommandsMixin._cmd_reboot,
    M.MAV_CMD_DO_SEND_BANNER: CommandsMixin._cmd_send_banner,
    M.MAV_CMD_DO_REPOSITION: CommandsMixin._cmd_reposition,
}
