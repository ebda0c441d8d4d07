"""Stream scheduling: which telemetry each link gets, how often, and in which frame.

* **Frames**: a frame is 20 ms of simulated time, or 10 ms while any link asks for a message
  faster than 50 Hz (MAV_CMD_SET_MESSAGE_INTERVAL); telemetry is sent at the end of the frame
  in which it falls due, so rates up to 100 Hz are exact in simulated time (faster requests get
  100 Hz).  Physics runs at 400 Hz inside.
* **Streams** (per link, ArduPilot's groups; defaults SRn_* for link n, see
  :mod:`sim.autopilot.mavparams`): EXT_STAT SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT, EXTENDED_SYS_STATE,
  FENCE_STATUS (fence enabled only); POSITION GLOBAL_POSITION_INT, LOCAL_POSITION_NED; EXTRA1
  ATTITUDE; EXTRA2 VFR_HUD; EXTRA3 SYSTEM_TIME, BATTERY_STATUS, EKF_STATUS_REPORT; RC_CHAN
  SERVO_OUTPUT_RAW, RC_CHANNELS.  REQUEST_DATA_STREAM sets a group on the link (and its SRn_
  parameter, as ArduPilot); MAV_CMD_SET_MESSAGE_INTERVAL sets one message on the link (also
  ATTITUDE_QUATERNION, ATTITUDE_TARGET, HOME_POSITION, GPS_GLOBAL_ORIGIN, HEARTBEAT);
  MAV_CMD_REQUEST_MESSAGE sends one now.  HEARTBEAT: 1 Hz on every link, and at once on every
  link after a mode or arming change (ArduCopter waits for its next 1 Hz heartbeat; here a change
  made on one link is visible on all links in the same frame).

A link's schedule is its ``intervals_us`` (message id -> interval) and ``next_due_tick``
(message id -> the vehicle tick, 2.5 ms, when it is next due; fractional, so intervals that are
not a whole number of ticks keep their mean rate).

Sources: ArduPilot libraries/GCS_MAVLink/GCS_Common.cpp (SET_MESSAGE_INTERVAL,
REQUEST_DATA_STREAM, REQUEST_MESSAGE); ArduCopter/GCS_Mavlink.cpp (stream groups).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from sim.mavlink.telemetry import TELEMETRY_BUILDERS
from sim.autopilot.mavparams import DEFAULT_STREAM_HZ, N_STREAM_PARAM_LINKS, STREAM_GROUPS
from sim.autopilot.vehicle import Outcome, Result, Telemetry

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

M = mavlink2

_SR_MAX_HZ = 2**15 - 1  # the SRn_* parameters are INT16
_MESSAGE_ID_MAX = 2**16 - 1  # MESSAGE_INTERVAL's message_id (and every message this vehicle sends)
_INTERVAL_MAX_US = 2**31 - 1  # MESSAGE_INTERVAL's interval_us (int32)


def whole_number(value: float, lo: int, hi: int) -> int | None:
    """A COMMAND_* float parameter that must hold a whole number in ``lo..hi`` (a message id,
    an index), truncated as ArduPilot casts it; None for NaN, infinities and values outside."""
    if not (math.isfinite(value) and lo <= value <= hi):
        return None
    return int(value)

# ArduCopter's stream groups (MAV_DATA_STREAM id -> messages), as in its GCS_Mavlink.cpp
STREAM_MESSAGES: dict[str, tuple[int, ...]] = {
    "RAW_SENS": (),
    "EXT_STAT": (M.MAVLINK_MSG_ID_SYS_STATUS, M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_MISSION_CURRENT,
                 M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_FENCE_STATUS),
    "RC_CHAN": (M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, M.MAVLINK_MSG_ID_RC_CHANNELS),
    "RAW_CTRL": (),
    "POSITION": (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    "EXTRA1": (M.MAVLINK_MSG_ID_ATTITUDE,),
    "EXTRA2": (M.MAVLINK_MSG_ID_VFR_HUD,),
    "EXTRA3": (M.MAVLINK_MSG_ID_SYSTEM_TIME, M.MAVLINK_MSG_ID_BATTERY_STATUS, M.MAVLINK_MSG_ID_EKF_STATUS_REPORT),
    "PARAMS": (),
    "ADSB": (),
}
_GROUP_OF_STREAM_ID = {sid: g for g, sid in STREAM_GROUPS if sid}
_GROUP_OF_MESSAGE = {mid: g for g, mids in STREAM_MESSAGES.items() for mid in mids}


class StreamsMixin:
    """The stream scheduler of :class:`MavlinkVehicle`.  Uses the endpoint's ``links``,
    ``params``, ``vehicle`` (its tick count), ``telemetry()``, ``_send`` and ``_for_us``."""

    def _group_rate_hz(self, link: Link, group: str) -> float:
        if link.index < N_STREAM_PARAM_LINKS:
            return float(self.params.get(f"SR{link.index}_{group}", DEFAULT_STREAM_HZ[group]))
        return float(DEFAULT_STREAM_HZ[group])

    def _set_group(self, link: Link, group: str, rate_hz: float) -> None:
        for mid in STREAM_MESSAGES[group]:
            self._set_interval(link, mid, int(1e6 / rate_hz) if rate_hz > 0 else -1)

    def _default_intervals(self, link: Link) -> None:
        link.intervals_us.clear()
        link.next_due_tick.clear()
        for group, _ in STREAM_GROUPS:
            self._set_group(link, group, self._group_rate_hz(link, group))

    def _set_interval(self, link: Link, msg_id: int, interval_us: int) -> None:
        if interval_us <= 0:
            link.intervals_us.pop(msg_id, None)
            link.next_due_tick.pop(msg_id, None)
            return
        link.intervals_us[msg_id] = interval_us
        # first one at the end of the next frame; then every interval after that due time
        link.next_due_tick[msg_id] = float(self.vehicle.ticks + 1)

    @property
    def frame_ticks(self) -> int:
        """Ticks (2.5 ms) in the next frame: 4 (10 ms) while any link wants a message faster
        than 50 Hz, else 8 (20 ms)."""
        for link in self.links:
            for iv in link.intervals_us.values():
                if iv < 20000:
                    return 4
        return 8

    @property
    def frame_s(self) -> float:
        return self.frame_ticks * 0.0025

    def send_heartbeats(self) -> None:
        """Queue a HEARTBEAT on every link now (the runner's 1 Hz while simulated time waits)."""
        tm = self.telemetry()
        self._broadcast(lambda link: self._heartbeat(link, tm))

    def _send_due(self) -> None:
        """Queue, link by link, the heartbeat, the telemetry and the parameter burst now due."""
        now = self.vehicle.ticks
        tm = None
        for link in self.links:
            if now >= link.next_heartbeat_tick:
                tm = tm or self.telemetry()
                self._send(link, self._heartbeat(link, tm))
                link.next_heartbeat_tick = now + 400
            due = link.next_due_tick
            for mid, iv in link.intervals_us.items():
                if now >= due[mid]:
                    step = iv / 2500.0
                    nxt = due[mid] + step
                    due[mid] = nxt if nxt > now else now + step
                    tm = tm or self.telemetry()
                    msg = self._build(link, mid, tm)
                    if msg is not None:
                        self._send(link, msg)
            self._send_param_burst(link)
        self._send_traffic()

    def _build(self, link: Link, mid: int, tm: Telemetry):
        b = TELEMETRY_BUILDERS.get(mid)
        return None if b is None else b(self, link, tm)

    def _h_request_data_stream(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        rate = msg.req_message_rate if msg.start_stop else 0
        if rate > _SR_MAX_HZ:  # refused before anything changes: the SRn_ parameter cannot hold it
            link.counters.bad_params += 1
            return
        groups = [g for g, sid in STREAM_GROUPS if sid] if msg.req_stream_id == 0 else \
            [g for g in (_GROUP_OF_STREAM_ID.get(msg.req_stream_id),) if g]
        for g in groups:
            self._set_group(link, g, float(rate))
            if link.index < N_STREAM_PARAM_LINKS:
                self.params = self.params.set(f"SR{link.index}_{g}", rate)

    def _supported_message(self, mid: int) -> bool:
        return mid in TELEMETRY_BUILDERS or mid == M.MAVLINK_MSG_ID_HEARTBEAT

    def _cmd_set_message_interval(self, link: Link, msg, p, frame=None) -> Outcome:
        mid, iv = whole_number(p[0], 0, _MESSAGE_ID_MAX), p[1]
        if mid is None or not self._supported_message(mid) or not (math.isfinite(iv) and iv <= _INTERVAL_MAX_US):
            return Outcome(Result.FAILED)
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return Outcome(Result.ACCEPTED)  # always 1 Hz, as ArduPilot's
        if iv == 0:  # the default rate
            group = _GROUP_OF_MESSAGE.get(mid)
            rate = self._group_rate_hz(link, group) if group else 0.0
            self._set_interval(link, mid, int(1e6 / rate) if rate > 0 else -1)
        else:
            self._set_interval(link, mid, int(iv) if iv > 0 else -1)
        return Outcome(Result.ACCEPTED)

    def _cmd_get_message_interval(self, link: Link, msg, p, frame=None) -> Outcome:
        mid = whole_number(p[0], 0, _MESSAGE_ID_MAX)
        if mid is None:
            return Outcome(Result.FAILED)
        if not self._supported_message(mid):
            iv = 0
        elif mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            iv = 1000000
        else:
            iv = link.intervals_us.get(mid, -1)
        self._send(link, link.mav.message_interval_encode(mid, iv))
        return Outcome(Result.ACCEPTED)

    def _cmd_request_message(self, link: Link, msg, p, frame=None) -> Outcome:
        mid = whole_number(p[0], 0, _MESSAGE_ID_MAX)
        if mid is None:
            return Outcome(Result.FAILED)
        tm = self.telemetry()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._send(link, self._heartbeat(link, tm))
            return Outcome(Result.ACCEPTED)
        if mid == M.MAVLINK_MSG_ID_PARAM_VALUE:
            index = whole_number(p[1], 0, _MESSAGE_ID_MAX)  # PARAM_VALUE's param_index is 16 bits
            return Outcome(Result.FAILED) if index is None else self._cmd_request_param(link, index)
        b = TELEMETRY_BUILDERS.get(mid)
        if b is None:
            return Outcome(Result.FAILED)
        m = b(self, link, tm)
        if m is None:
            return Outcome(Result.FAILED)
        self._send(link, m)
        return Outcome(Result.ACCEPTED)


STREAM_HANDLERS = {
    "REQUEST_DATA_STREAM": StreamsMixin._h_request_data_stream,
}

STREAM_COMMANDS = {
    M.MAV_CMD_SET_MESSAGE_INTERVAL: StreamsMixin._cmd_set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: StreamsMixin._cmd_get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: StreamsMixin._cmd_request_message,
}
