"""Telemetry messages: what each outgoing status message says, built from one snapshot.

* **Time**: every timestamp (time_boot_ms, time_usec) is simulated time since start; all the
  messages of one frame are built from one :class:`sim.autopilot.vehicle.Telemetry` snapshot
  (:meth:`TelemetryMixin.telemetry`), so samples of the same instant carry the same
  time_boot_ms.  SYSTEM_TIME.time_unix_usec is ``SimConfig.unix_epoch_usec`` plus simulated time
  once the GPS has its fix (0 before).
* **Positions**: LOCAL_POSITION_NED is relative to home (where the vehicle starts, ground level,
  the EKF origin) and is sent only once the GPS has its fix (as ArduPilot, which needs an EKF
  origin).  GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION, GPS_GLOBAL_ORIGIN come from
  ``SimConfig.home`` through :mod:`companion.core.frames` (lat/lon zero before the fix).
* **Builders** take ``(endpoint, link, snapshot)`` and return a message to pack, packed bytes
  (the high-rate ones, :func:`sim.mavlink.packing.pack_v2`) or None (nothing to say yet);
  :data:`TELEMETRY_BUILDERS` maps message ids to them.

Sources: ArduCopter/GCS_Mavlink.cpp (base_mode); PX4 mavlink_receiver.cpp / commander
(custom_mode = main << 16 | sub << 24).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import GeodeticPoint, geodetic_from_ned, ned_from_geodetic
from sim.autopilot.fence import Breach
from sim.mavlink.packing import _ATTITUDE, _ATTITUDE_QUATERNION, _LOCAL_POSITION_NED, pack_v2
from sim.autopilot.personality import Behaviour
from sim.autopilot.vehicle import Telemetry

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

M = mavlink2

MAV_TYPE_QUADROTOR = M.MAV_TYPE_QUADROTOR
FLIGHT_SW_ARDUPILOT = (4 << 24) | (5 << 16) | (7 << 8) | 255  # ArduCopter 4.5.7 official
FLIGHT_SW_PX4 = (1 << 24) | (14 << 16) | (0 << 8) | 255  # PX4 1.14.0 release


class TelemetryMixin:
    """The snapshot and the message builders of :class:`MavlinkVehicle`.  Uses the endpoint's
    ``vehicle``, ``config``, ``personality``, ``sysid``, ``missions`` and the snapshot cache
    ``_tm`` / ``_tm_geo`` (cleared by the endpoint whenever the vehicle changes)."""

    def telemetry(self) -> Telemetry:
        """The snapshot all messages of the current frame are built from."""
        if self._tm is None:
            self._tm = self.vehicle.telemetry()
            self._tm_geo = None
        return self._tm

    def _geo(self, tm: Telemetry) -> GeodeticPoint:
        if self._tm_geo is None or self._tm_geo[0] is not tm:
            self._tm_geo = (tm, geodetic_from_ned(tm.pos_ned_m, tm.origin))
        return self._tm_geo[1]

    def _base_mode(self, tm: Telemetry) -> int:
        bm = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        b = tm.mode.behaviour
        if self.personality.name == "ardupilot":
            bm |= M.MAV_MODE_FLAG_STABILIZE_ENABLED | M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if b in (Behaviour.GUIDED, Behaviour.LOITER, Behaviour.RTL) or tm.mode.name in ("AUTO", "CIRCLE", "POSHOLD", "BRAKE", "SMART_RTL"):
                bm |= M.MAV_MODE_FLAG_GUIDED_ENABLED
        else:
            bm |= M.MAV_MODE_FLAG_STABILIZE_ENABLED
            if b in (Behaviour.STABILIZE, Behaviour.ALT_HOLD, Behaviour.LOITER) and not tm.mode.name.startswith("AUTO"):
                bm |= M.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            if b in (Behaviour.OFFBOARD, Behaviour.LOITER, Behaviour.RTL, Behaviour.LAND, Behaviour.TAKEOFF):
                bm |= M.MAV_MODE_FLAG_GUIDED_ENABLED
            if tm.mode.name.startswith("AUTO"):
                bm |= M.MAV_MODE_FLAG_AUTO_ENABLED
        if tm.armed:
            bm |= M.MAV_MODE_FLAG_SAFETY_ARMED
        return bm

    def _heartbeat(self, link: Link, tm: Telemetry):
        return link.mav.heartbeat_encode(MAV_TYPE_QUADROTOR, self.personality.autopilot_id, self._base_mode(tm),
                                         tm.mode.custom_mode, int(tm.system_status), 3)

    _SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL | M.MAV_SYS_STATUS_SENSOR_3D_MAG
                | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | M.MAV_SYS_STATUS_SENSOR_GPS
                | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | M.MAV_SYS_STATUS_SENSOR_YAW_POSITION | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
                | M.MAV_SYS_STATUS_AHRS | M.MAV_SYS_STATUS_SENSOR_BATTERY | M.MAV_SYS_STATUS_PREARM_CHECK)

    def _sys_status(self, link: Link, tm: Telemetry):
        # as ArduPilot: the fence is present always, enabled with FENCE_ENABLE, healthy unless breached
        present = self._SENSORS | M.MAV_SYS_STATUS_GEOFENCE
        enabled = present if tm.fence_enabled else present & ~M.MAV_SYS_STATUS_GEOFENCE
        health = present
        if not tm.position_ok:
            health &= ~M.MAV_SYS_STATUS_SENSOR_GPS
        if not tm.prearm_ok:
            health &= ~M.MAV_SYS_STATUS_PREARM_CHECK
        if tm.fence_breaches:
            health &= ~M.MAV_SYS_STATUS_GEOFENCE
        c = link.counters
        bad = c.bad_packets
        drop = int(min(10000, 10000 * bad / max(1, bad + c.packets)))
        bat = tm.battery
        return link.mav.sys_status_encode(present, enabled, health, 0, int(bat.voltage_v * 1000),
                                          int(bat.current_a * 100), int(round(bat.remaining_percent)), drop,
                                          min(bad, 65535), min(c.rejected_setpoints, 65535), min(c.junk_bytes, 65535), 0, 0)

    def _gps_raw_int(self, link: Link, tm: Telemetry):
        vn, ve, vd = tm.vel_ned_m_s
        speed = math.hypot(vn, ve)
        cog = int(round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100)) % 36000
        if not tm.position_ok:
            return link.mav.gps_raw_int_encode(tm.time_usec, M.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, 65535, 65535, 0, 0, 0)
        g = self._geo(tm)
        return link.mav.gps_raw_int_encode(tm.time_usec, M.GPS_FIX_TYPE_3D_FIX, int(round(g.lat_deg * 1e7)),
                                           int(round(g.lon_deg * 1e7)), int(round(g.alt_m * 1000)), 121, 200,
                                           int(round(speed * 100)), cog, 10, int(round(g.alt_m * 1000)), 300, 500, 100, 0)

    def _attitude(self, link: Link, tm: Telemetry):
        r, p, y = tm.euler_rad
        w = tm.rate_frd_rad_s
        return pack_v2(link.mav, M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLink_attitude_message.crc_extra,
                       _ATTITUDE.pack(tm.time_boot_ms, r, p, y, w[0], w[1], w[2]))

    def _attitude_quaternion(self, link: Link, tm: Telemetry):
        q = tm.quat_ned_frd
        w = tm.rate_frd_rad_s
        return pack_v2(link.mav, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLink_attitude_quaternion_message.crc_extra,
                       _ATTITUDE_QUATERNION.pack(tm.time_boot_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2], 0.0, 0.0, 0.0, 0.0))

    def _local_position_ned(self, link: Link, tm: Telemetry):
        if not tm.position_ok:
            return None
        p, v = tm.pos_ned_m, tm.vel_ned_m_s
        return pack_v2(link.mav, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLink_local_position_ned_message.crc_extra,
                       _LOCAL_POSITION_NED.pack(tm.time_boot_ms, p[0], p[1], p[2], v[0], v[1], v[2]))

    def _global_position_int(self, link: Link, tm: Telemetry):
        vn, ve, vd = tm.vel_ned_m_s
        hdg = int(round(math.degrees(tm.euler_rad[2]) % 360.0 * 100)) % 36000
        rel = int(round(tm.alt_rel_m * 1000))
        if not tm.position_ok:
            return link.mav.global_position_int_encode(tm.time_boot_ms, 0, 0, int(round((tm.origin.alt_m + tm.alt_rel_m) * 1000)),
                                                       rel, int(vn * 100), int(ve * 100), int(vd * 100), hdg)
        g = self._geo(tm)
        return link.mav.global_position_int_encode(tm.time_boot_ms, int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
                                                   int(round(g.alt_m * 1000)), rel, int(round(vn * 100)),
                                                   int(round(ve * 100)), int(round(vd * 100)), hdg)

    def _vfr_hud(self, link: Link, tm: Telemetry):
        vn, ve, vd = tm.vel_ned_m_s
        gs = math.hypot(vn, ve)
        hdg = int(round(math.degrees(tm.euler_rad[2]))) % 360
        return link.mav.vfr_hud_encode(gs, gs, hdg, int(round(100 * tm.throttle)), tm.origin.alt_m + tm.alt_rel_m, -vd)

    def _battery_status(self, link: Link, tm: Telemetry):
        b = tm.battery
        volts = [min(int(b.voltage_v * 1000), 65534)] + [65535] * 9
        return link.mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_ALL, M.MAV_BATTERY_TYPE_LIPO, 32767, volts,
                                              int(b.current_a * 100), int(b.consumed_mah), -1,
                                              int(round(b.remaining_percent)), 0, 1)

    def _system_time(self, link: Link, tm: Telemetry):
        unix = self.config.unix_epoch_usec + tm.time_usec if (tm.position_ok and self.config.unix_epoch_usec) else 0
        return link.mav.system_time_encode(unix, tm.time_boot_ms)

    def _extended_sys_state(self, link: Link, tm: Telemetry):
        return link.mav.extended_sys_state_encode(M.MAV_VTOL_STATE_UNDEFINED, int(tm.landed_state))

    def _home_position(self, link: Link, tm: Telemetry):
        h = tm.home
        x, y, z = ned_from_geodetic(h, tm.origin) if h != tm.origin else (0.0, 0.0, 0.0)
        return link.mav.home_position_encode(int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), int(round(h.alt_m * 1000)),
                                             float(x), float(y), float(z), [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, tm.time_usec)

    def _home_or_none(self, link: Link, tm: Telemetry):
        return self._home_position(link, tm) if tm.position_ok else None

    def _gps_global_origin(self, link: Link, tm: Telemetry):
        if not tm.position_ok:
            return None
        o = tm.origin
        return link.mav.gps_global_origin_encode(int(round(o.lat_deg * 1e7)), int(round(o.lon_deg * 1e7)),
                                                 int(round(o.alt_m * 1000)), tm.time_usec)

    def _mission_current(self, link: Link, tm: Telemetry):
        return link.mav.mission_current_encode(0, len(self.missions[0]))

    def _fence_status(self, link: Link, tm: Telemetry):
        if not tm.fence_enabled:
            return None
        br = tm.fence_breaches
        if not br:
            kind = M.FENCE_BREACH_NONE
        elif Breach.ALT_MAX in br:
            kind = M.FENCE_BREACH_MAXALT
        elif Breach.ALT_MIN in br:
            kind = M.FENCE_BREACH_MINALT
        else:
            kind = M.FENCE_BREACH_BOUNDARY
        return link.mav.fence_status_encode(1 if br else 0, min(tm.fence_breach_count, 65535), kind,
                                            tm.fence_breach_time_ms & 0xFFFFFFFF)

    def _ekf_status(self, link: Link, tm: Telemetry):
        flags = M.EKF_ATTITUDE | M.EKF_VELOCITY_VERT | M.EKF_POS_VERT_ABS | M.EKF_CONST_POS_MODE
        if tm.position_ok:
            flags = (M.EKF_ATTITUDE | M.EKF_VELOCITY_HORIZ | M.EKF_VELOCITY_VERT | M.EKF_POS_HORIZ_REL
                     | M.EKF_POS_HORIZ_ABS | M.EKF_POS_VERT_ABS | M.EKF_PRED_POS_HORIZ_REL | M.EKF_PRED_POS_HORIZ_ABS)
        return link.mav.ekf_status_report_encode(flags, 0.02, 0.02, 0.02, 0.02, 0.0, 0.0)

    def _servo_output_raw(self, link: Link, tm: Telemetry):
        wmax = self.config.quad.rotor_max_rad_s
        pwm = [1000 + int(round(1000 * min(1.0, (w / wmax) ** 2))) if tm.armed else 1000 for w in tm.rotor_rad_s]
        return link.mav.servo_output_raw_encode(tm.time_usec & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)

    def _rc_channels(self, link: Link, tm: Telemetry):
        ch = [1500, 1500, 1000, 1500] + [1000] * 14
        return link.mav.rc_channels_encode(tm.time_boot_ms, 16, *ch, 255)

    def _attitude_target(self, link: Link, tm: Telemetry):
        q = tm.attitude_target_quat
        w = tm.attitude_target_rate_frd_rad_s
        return link.mav.attitude_target_encode(tm.time_boot_ms, 0, list(q), w[0], w[1], w[2], tm.attitude_target_thrust)

    def _autopilot_version(self, link: Link, tm: Telemetry):
        caps = (M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)
        if self.personality.param_encoding == "bytewise":
            caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
            sw = FLIGHT_SW_PX4
        else:
            caps |= M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            sw = FLIGHT_SW_ARDUPILOT
        return link.mav.autopilot_version_encode(caps, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid)


TELEMETRY_BUILDERS: dict[int, Callable] = {
    M.MAVLINK_MSG_ID_SYS_STATUS: TelemetryMixin._sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: TelemetryMixin._system_time,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: TelemetryMixin._gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: TelemetryMixin._attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: TelemetryMixin._attitude_quaternion,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: TelemetryMixin._local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: TelemetryMixin._global_position_int,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: TelemetryMixin._servo_output_raw,
    M.MAVLINK_MSG_ID_RC_CHANNELS: TelemetryMixin._rc_channels,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: TelemetryMixin._mission_current,
    M.MAVLINK_MSG_ID_VFR_HUD: TelemetryMixin._vfr_hud,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: TelemetryMixin._attitude_target,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: TelemetryMixin._battery_status,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: TelemetryMixin._autopilot_version,
    M.MAVLINK_MSG_ID_FENCE_STATUS: TelemetryMixin._fence_status,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: TelemetryMixin._ekf_status,
    M.MAVLINK_MSG_ID_HOME_POSITION: TelemetryMixin._home_or_none,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: TelemetryMixin._gps_global_origin,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: TelemetryMixin._extended_sys_state,
}
