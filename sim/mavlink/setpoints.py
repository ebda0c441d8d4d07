"""Setpoints, pilot input and the lockstep peer: SET_ATTITUDE_TARGET, SET_POSITION_TARGET_*,
RC_CHANNELS_OVERRIDE, and the HEARTBEAT that names an onboard controller.

* **Setpoints**: SET_ATTITUDE_TARGET type_mask 7 (attitude), 0 (attitude + body-rate
  feed-forward), 128 (body rates only); other rate masks (some rates ignored, others not), the
  throttle-ignore bit (64), a non-finite field or a quaternion with | |q|^2 - 1 | >= 1e-3
  (ArduPilot's is_unit_length) are rejected: counted in ``rejected_setpoints``, the vehicle keeps
  its previous setpoint (ArduCopter would re-initialise GUIDED to a position hold).
  SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED)
  and SET_POSITION_TARGET_GLOBAL_INT (GLOBAL[_INT], GLOBAL_RELATIVE_ALT[_INT]) with position,
  velocity, position+velocity or acceleration.  Valid setpoints the mode does not use are counted
  in ``ignored_setpoints``.
* **Lockstep peer**: the link given as ``SimConfig.lockstep_link``, else the first link that
  sends SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* or a HEARTBEAT of type
  MAV_TYPE_ONBOARD_CONTROLLER (a companion computer); :attr:`MavlinkVehicle.lockstep_peer`.
  Pacing is the runner's (:mod:`sim.runner`); the endpoint only counts each link's messages.

The parsers (:func:`parse_attitude_target`, :func:`parse_position_target_local`,
:func:`parse_position_target_global`) are pure: a message (and the vehicle's pose, for offsets
and body frames) in, a setpoint or None out.

Source: ArduCopter/GCS_Mavlink.cpp (SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* rules).
"""

from __future__ import annotations

import logging
import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import GeodeticPoint, ned_from_geodetic
from sim.autopilot.vehicle import AttitudeSetpoint, PilotSticks, PvaSetpoint, Vehicle

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

log = logging.getLogger(__name__)

M = mavlink2

_ATT_RATES_IGNORED = 0b111
_THROTTLE_IGNORE = 64
_ATTITUDE_IGNORE = 128
_POS_IGNORE = 0b111
_VEL_IGNORE = 0b111000
_ACC_IGNORE = 0b111000000
_FORCE_SET = 512
_YAW_IGNORE = 1024
_YAW_RATE_IGNORE = 2048


def all_finite(*values: float) -> bool:
    """True when no value is NaN or infinite (the check every inbound MAVLink float gets)."""
    return all(math.isfinite(v) for v in values)


# --- parsing (pure) ----------------------------------------------------------------------------------


def parse_attitude_target(msg) -> AttitudeSetpoint | None:
    """SET_ATTITUDE_TARGET -> :class:`AttitudeSetpoint`, or None when ArduCopter's rules reject
    it (see the module docstring)."""
    mask = int(msg.type_mask)
    if mask & _THROTTLE_IGNORE:
        return None
    rates_ignored = mask & _ATT_RATES_IGNORED
    if rates_ignored not in (0, _ATT_RATES_IGNORED):
        return None
    thrust = float(msg.thrust)
    if not math.isfinite(thrust):
        return None
    quat = None
    if not mask & _ATTITUDE_IGNORE:
        w, x, y, z = msg.q
        n2 = w * w + x * x + y * y + z * z  # NaN and inf fail the test below
        if not abs(n2 - 1.0) < 1e-3:
            return None
        n = math.sqrt(n2)
        quat = (w / n, x / n, y / n, z / n)
    rates = None
    if rates_ignored == 0:
        rates = (float(msg.body_roll_rate), float(msg.body_pitch_rate), float(msg.body_yaw_rate))
        if not all_finite(*rates):
            return None
    elif quat is None:
        return None  # attitude and rates both ignored: nothing to fly
    return AttitudeSetpoint(quat, rates, thrust)


def _yaw_fields(msg, mask: int, relative_to: float | None) -> tuple[float | None, float | None] | None:
    yaw = None if mask & _YAW_IGNORE else float(msg.yaw)
    rate = None if mask & _YAW_RATE_IGNORE else float(msg.yaw_rate)
    if (yaw is not None and not math.isfinite(yaw)) or (rate is not None and not math.isfinite(rate)):
        return None
    if yaw is not None and relative_to is not None:
        yaw += relative_to
    return yaw, rate


def parse_position_target_local(msg, vehicle: Vehicle) -> PvaSetpoint | None:
    """SET_POSITION_TARGET_LOCAL_NED -> :class:`PvaSetpoint` in local NED, or None if invalid."""
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED):
        return None
    if mask & _FORCE_SET and not (mask & _ACC_IGNORE) == _ACC_IGNORE:
        return None
    pos_i, vel_i, acc_i = (mask & _POS_IGNORE) == _POS_IGNORE, (mask & _VEL_IGNORE) == _VEL_IGNORE, (mask & _ACC_IGNORE) == _ACC_IGNORE
    if (pos_i and vel_i and acc_i) or (not pos_i and vel_i and not acc_i):
        return None
    body = frame in (M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
    offset = frame in (M.MAV_FRAME_LOCAL_OFFSET_NED, M.MAV_FRAME_BODY_NED, M.MAV_FRAME_BODY_OFFSET_NED)
    yaw = vehicle.yaw_rad()
    c, s = math.cos(yaw), math.sin(yaw)

    def rot(x: float, y: float) -> tuple[float, float]:
        return (c * x - s * y, s * x + c * y) if body else (x, y)

    pos = vel = acc = None
    if not pos_i:
        x, y, z = float(msg.x), float(msg.y), float(msg.z)
        if not all_finite(x, y, z):
            return None
        x, y = rot(x, y)
        if offset:
            pn, pe, pd = vehicle.position_ned_m()
            x, y, z = x + pn, y + pe, z + pd
        pos = (x, y, z)
    if not vel_i:
        vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
        if not all_finite(vx, vy, vz) or math.hypot(vx, vy, vz) > 100.0:
            return None
        vx, vy = rot(vx, vy)
        vel = (vx, vy, vz)
    if not acc_i:
        ax, ay, az = float(msg.afx), float(msg.afy), float(msg.afz)
        if not all_finite(ax, ay, az) or math.hypot(ax, ay, az) > 100.0:
            return None
        ax, ay = rot(ax, ay)
        acc = (ax, ay, az)
    yf = _yaw_fields(msg, mask, yaw if body else None)
    if yf is None:
        return None
    return PvaSetpoint(pos, vel, acc, yf[0], yf[1])


def parse_position_target_global(msg, vehicle: Vehicle) -> PvaSetpoint | None:
    """SET_POSITION_TARGET_GLOBAL_INT -> :class:`PvaSetpoint` in local NED, or None if invalid."""
    mask = int(msg.type_mask)
    frame = int(msg.coordinate_frame)
    if frame not in (M.MAV_FRAME_GLOBAL, M.MAV_FRAME_GLOBAL_INT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                     M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        return None
    if mask & _FORCE_SET and not (mask & _ACC_IGNORE) == _ACC_IGNORE:
        return None
    pos_i, vel_i, acc_i = (mask & _POS_IGNORE) == _POS_IGNORE, (mask & _VEL_IGNORE) == _VEL_IGNORE, (mask & _ACC_IGNORE) == _ACC_IGNORE
    if (pos_i and vel_i and acc_i) or (not pos_i and vel_i and not acc_i):
        return None
    pos = vel = acc = None
    if not pos_i:
        lat, lon, alt = msg.lat_int / 1e7, msg.lon_int / 1e7, float(msg.alt)
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
            return None
        if frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            alt += vehicle.home.alt_m
        n, e, d = ned_from_geodetic(GeodeticPoint(lat, lon, alt), vehicle.origin)
        pos = (float(n), float(e), float(d))
    if not vel_i:
        v = (float(msg.vx), float(msg.vy), float(msg.vz))
        if not all_finite(*v) or math.hypot(*v) > 100.0:
            return None
        vel = v
    if not acc_i:
        a = (float(msg.afx), float(msg.afy), float(msg.afz))
        if not all_finite(*a) or math.hypot(*a) > 100.0:
            return None
        acc = a
    yf = _yaw_fields(msg, mask, None)
    if yf is None:
        return None
    return PvaSetpoint(pos, vel, acc, yf[0], yf[1])


# --- the endpoint's handlers ----------------------------------------------------------------------------


class SetpointsMixin:
    """Setpoint, pilot-input and peer-detection handlers of :class:`MavlinkVehicle`.  Uses the
    endpoint's ``vehicle``, ``lockstep_peer`` and ``_for_us``."""

    def _note_setpoint_link(self, link: Link) -> None:
        if self.lockstep_peer is None:
            self.lockstep_peer = link.index
            log.info("lockstep peer: link %d (%s), the first to send setpoints", link.index, link.name)

    def _h_heartbeat(self, link: Link, msg) -> None:
        link.remote_type = msg.type
        if msg.type == M.MAV_TYPE_ONBOARD_CONTROLLER and self.lockstep_peer is None:
            self.lockstep_peer = link.index
            log.info("lockstep peer: link %d (%s), an onboard controller", link.index, link.name)

    def _setpoint(self, link: Link, msg, parse, apply) -> None:
        """Any setpoint message: for us, parsed by ArduCopter's rules (rejected: counted), then
        given to the vehicle (unused by the mode: counted)."""
        if not self._for_us(link, msg):
            return
        self._note_setpoint_link(link)
        link.setpoints_received += 1
        sp = parse(msg)
        if sp is None:
            link.counters.rejected_setpoints += 1
            return
        if not apply(sp):
            link.counters.ignored_setpoints += 1

    def _h_set_attitude_target(self, link: Link, msg) -> None:
        self._setpoint(link, msg, parse_attitude_target, self.vehicle.attitude_target)

    def _h_set_position_target_local_ned(self, link: Link, msg) -> None:
        self._setpoint(link, msg, lambda m: parse_position_target_local(m, self.vehicle), self.vehicle.pva_target)

    def _h_set_position_target_global_int(self, link: Link, msg) -> None:
        self._setpoint(link, msg, lambda m: parse_position_target_global(m, self.vehicle), self.vehicle.pva_target)

    def _h_rc_channels_override(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return

        def ch(v: int, centred: bool) -> float | None:
            if v in (0, 65535) or not 800 <= v <= 2200:
                return None
            x = min(max(v, 1000), 2000)
            return (x - 1500) / 500.0 if centred else (x - 1000) / 1000.0

        pitch = ch(msg.chan2_raw, True)
        self.vehicle.pilot_sticks(PilotSticks(roll=ch(msg.chan1_raw, True), pitch=None if pitch is None else -pitch,
                                              throttle=ch(msg.chan3_raw, False), yaw=ch(msg.chan4_raw, True)))


SETPOINT_HANDLERS = {
    "HEARTBEAT": SetpointsMixin._h_heartbeat,
    "SET_ATTITUDE_TARGET": SetpointsMixin._h_set_attitude_target,
    "SET_POSITION_TARGET_LOCAL_NED": SetpointsMixin._h_set_position_target_local_ned,
    "SET_POSITION_TARGET_GLOBAL_INT": SetpointsMixin._h_set_position_target_global_int,
    "RC_CHANNELS_OVERRIDE": SetpointsMixin._h_rc_channels_override,
}
