"""The companion's side of MAVLink, sans-I/O: bytes in, events out; requests in, bytes out.

:class:`MavlinkSession` owns no socket and no clock (h11-style).  ``receive(data)`` parses bytes
from the autopilot link with pymavlink's MAVLink 2 codec and returns :mod:`events <Event>`; the
``encode_*`` methods return the bytes of the messages the companion sends.  Bad packets (wrong
CRC, truncated, garbage) are dropped and counted; messages from other systems or components (a
ground station, a camera) are ignored and counted.  The autopilot is the first system whose
HEARTBEAT names a real autopilot (not a GCS, not an onboard computer); from then on only its
autopilot component is listened to.

Telemetry samples
-----------------
The control loop runs once per :class:`Sample`: the autopilot's LOCAL_POSITION_NED (position and
velocity, NED metres from the EKF origin) paired with its ATTITUDE_QUATERNION (attitude FRD->NED
and FRD body rates) of the same instant.  A sample is emitted when the second of the two arrives
with a ``time_boot_ms`` within 25 ms of the first (the same scheduler slot), so each instant gives
exactly one sample; an older message arriving late never re-emits an instant.  A sample is made
only of messages newer than the last sample's instant, and within 8 ms of each other (ArduPilot
schedules the two streams in the same or the next 400 Hz loop; a 100 Hz stream is 10 ms apart).

Modes are named as pymavlink names them (ArduCopter: ``mavutil.mode_mapping_acm``; PX4:
``mavutil.px4_map`` / ``interpret_px4_mode``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
_PAIR_WINDOW_MS = 8
_NOT_AUTOPILOTS = {
    mavlink.MAV_TYPE_GCS,
    mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
    mavlink.MAV_TYPE_GIMBAL,
    mavlink.MAV_TYPE_CAMERA,
    mavlink.MAV_TYPE_ADSB,
}


# --- events ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Heartbeat:
    """The autopilot's HEARTBEAT: ``firmware`` is "ardupilot", "px4" or "other"."""

    firmware: str
    mode: str
    armed: bool
    system_status: int
    custom_mode: int
    base_mode: int


@dataclass(frozen=True)
class Sample:
    """One instant of the vehicle: NED position (m) and velocity (m/s) from the EKF origin,
    attitude FRD->NED (w, x, y, z) and FRD body rates (rad/s); ``time_boot_ms`` the autopilot's."""

    time_boot_ms: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    quat_ned_frd: np.ndarray
    rate_frd_rad_s: np.ndarray
    received_s: float = 0.0  # time.perf_counter() when its last byte was read (for the latency)


@dataclass(frozen=True)
class CommandAck:
    command: int
    result: int

    @property
    def accepted(self) -> bool:
        return self.result == mavlink.MAV_RESULT_ACCEPTED


@dataclass(frozen=True)
class ParamValue:
    name: str
    value: float


@dataclass(frozen=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True)
class HomePosition:
    lat_deg: float
    lon_deg: float
    alt_m: float
    pos_ned_m: np.ndarray


@dataclass(frozen=True)
class GpsStatus:
    fix_type: int
    satellites: int


@dataclass(frozen=True)
class LandedState:
    """EXTENDED_SYS_STATE's landed state (MAV_LANDED_STATE_*)."""

    state: int

    @property
    def in_air(self) -> bool:
        return self.state in (mavlink.MAV_LANDED_STATE_IN_AIR, mavlink.MAV_LANDED_STATE_TAKEOFF)


Event = Heartbeat | Sample | CommandAck | ParamValue | StatusText | HomePosition | GpsStatus | LandedState


@dataclass
class LinkCounters:
    """What the session has seen: messages accepted from the autopilot, bad packets dropped,
    messages ignored (other systems or components), messages sent."""

    received: int = 0
    bad_packets: int = 0
    ignored: int = 0
    sent: int = 0
    samples: int = 0


def firmware_of(autopilot: int) -> str:
    if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
        return "ardupilot"
    if autopilot == mavlink.MAV_AUTOPILOT_PX4:
        return "px4"
    return "other"


def mode_name(firmware: str, base_mode: int, custom_mode: int) -> str:
    if firmware == "px4":
        return mavutil.interpret_px4_mode(base_mode, custom_mode)
    return mavutil.mode_mapping_acm.get(custom_mode, f"MODE({custom_mode})")


# --- the session ----------------------------------------------------------------------------------


@dataclass
class _Pending:
    pos: tuple | None = None
    att: tuple | None = None
    last_emitted_ms: int = -1


class MavlinkSession:
    """See the module docstring.  ``system_id`` is the companion's own (default: the autopilot's,
    learned from its heartbeat, as a companion on the same vehicle is); its component is
    MAV_COMP_ID_ONBOARD_COMPUTER (191)."""

    def __init__(self, system_id: int | None = None, component_id: int = COMPANION_COMPONENT) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=system_id or 255, srcComponent=component_id)
        self._mav.robust_parsing = True
        self._own_system_fixed = system_id is not None
        self.target_system: int | None = None
        self.target_component: int | None = None
        self.firmware: str = "other"
        self.counters = LinkCounters()
        self._pending = _Pending()
        self._received_s = 0.0
        self.raw_in: list[bytes] = []  # the packets accepted or ignored since take_raw(): for the tlog

    # --- input --------------------------------------------------------------------------------

    def receive(self, data: bytes) -> list[Event]:
        """Parse bytes from the link; return the events they carry (possibly none)."""
        events: list[Event] = []
        self._received_s = time.perf_counter()
        try:
            messages = self._mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.counters.bad_packets += 1
            return events
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.counters.bad_packets += 1
                continue
            self.raw_in.append(bytes(msg.get_msgbuf()))
            event = self._accept(msg)
            if event is not None:
                events.append(event)
        return events

    def take_raw(self) -> list[bytes]:
        raw, self.raw_in = self.raw_in, []
        return raw

    def _accept(self, msg) -> Event | None:
        src_system, src_component = msg.get_srcSystem(), msg.get_srcComponent()
        kind = msg.get_type()
        if self.target_system is None:
            if kind == "HEARTBEAT" and msg.type not in _NOT_AUTOPILOTS and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.target_system, self.target_component = src_system, src_component
                self.firmware = firmware_of(msg.autopilot)
                if not self._own_system_fixed:
                    self._mav.srcSystem = src_system
            else:
                self.counters.ignored += 1
                return None
        if src_system != self.target_system or src_component != self.target_component:
            self.counters.ignored += 1
            return None
        self.counters.received += 1
        handler = getattr(self, "_on_" + kind, None)
        return handler(msg) if handler is not None else None

    def _on_HEARTBEAT(self, msg) -> Event:
        return Heartbeat(
            firmware=self.firmware,
            mode=mode_name(self.firmware, msg.base_mode, msg.custom_mode),
            armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            system_status=msg.system_status,
            custom_mode=msg.custom_mode,
            base_mode=msg.base_mode,
        )

    def _on_LOCAL_POSITION_NED(self, msg) -> Event | None:
        values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(v) for v in values):
            self.counters.bad_packets += 1
            return None
        self._pending.pos = (msg.time_boot_ms, values)
        return self._pair()

    def _on_ATTITUDE_QUATERNION(self, msg) -> Event | None:
        values = (msg.q1, msg.q2, msg.q3, msg.q4, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(v) for v in values) or abs(math.hypot(*values[:4]) - 1.0) > 0.01:
            self.counters.bad_packets += 1
            return None
        self._pending.att = (msg.time_boot_ms, values)
        return self._pair()

    def _pair(self) -> Sample | None:
        p = self._pending
        if p.pos is None or p.att is None:
            return None
        t_pos, pos = p.pos
        t_att, att = p.att
        instant = max(t_pos, t_att)
        if abs(t_pos - t_att) > _PAIR_WINDOW_MS or min(t_pos, t_att) <= p.last_emitted_ms:
            return None
        p.last_emitted_ms = instant
        self.counters.samples += 1
        return Sample(
            time_boot_ms=t_pos,
            pos_ned_m=np.array(pos[:3]),
            vel_ned_m_s=np.array(pos[3:]),
            quat_ned_frd=np.array(att[:4]),
            rate_frd_rad_s=np.array(att[4:]),
            received_s=self._received_s,
        )

    def _on_COMMAND_ACK(self, msg) -> Event:
        return CommandAck(msg.command, msg.result)

    def _on_PARAM_VALUE(self, msg) -> Event:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        return ParamValue(name.rstrip("\x00"), float(msg.param_value))

    def _on_STATUSTEXT(self, msg) -> Event:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        return StatusText(msg.severity, text.rstrip("\x00"))

    def _on_HOME_POSITION(self, msg) -> Event:
        return HomePosition(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3, np.array([msg.x, msg.y, msg.z]))

    def _on_GPS_RAW_INT(self, msg) -> Event:
        return GpsStatus(msg.fix_type, msg.satellites_visible)

    def _on_EXTENDED_SYS_STATE(self, msg) -> Event:
        return LandedState(msg.landed_state)

    # --- output -------------------------------------------------------------------------------

    def _pack(self, msg) -> bytes:
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        self.counters.sent += 1
        return bytes(data)

    @property
    def _target(self) -> tuple[int, int]:
        return self.target_system or 1, self.target_component or 1

    def encode_heartbeat(self) -> bytes:
        """The companion's own 1 Hz heartbeat, as an onboard computer."""
        return self._pack(
            self._mav.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, mavlink.MAV_STATE_ACTIVE
            )
        )

    def encode_command(self, command: int, *params: float) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self._pack(self._mav.command_long_encode(*self._target, command, 0, *p))

    def encode_message_interval(self, message_id: int, rate_hz: float) -> bytes:
        """MAV_CMD_SET_MESSAGE_INTERVAL: `message_id` every 1/rate_hz seconds."""
        return self.encode_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)

    def encode_request_message(self, message_id: int) -> bytes:
        return self.encode_command(mavlink.MAV_CMD_REQUEST_MESSAGE, message_id)

    def encode_param_read(self, name: str) -> bytes:
        return self._pack(self._mav.param_request_read_encode(*self._target, name.encode(), -1))

    def encode_arm(self, arm: bool) -> bytes:
        return self.encode_command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)

    def encode_takeoff(self, altitude_m: float) -> bytes:
        return self.encode_command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, float("nan"), 0, 0, altitude_m)

    def encode_set_mode(self, name: str) -> bytes:
        """MAV_CMD_DO_SET_MODE for a mode named as pymavlink names it; KeyError if unknown."""
        if self.firmware == "px4":
            base, main, sub = mavutil.px4_map[name]
            return self.encode_command(mavlink.MAV_CMD_DO_SET_MODE, base, main, sub)
        number = {v: k for k, v in mavutil.mode_mapping_acm.items()}[name]
        return self.encode_command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def encode_attitude_target(
        self, time_boot_ms: int, quat_ned_frd, rate_frd_rad_s, thrust: float, with_rates: bool = True
    ) -> bytes:
        """SET_ATTITUDE_TARGET: attitude (and body-rate feed-forward, type_mask 0) and thrust (a
        normalised thrust or, on ArduCopter without GUID_OPTIONS bit 3, a climb-rate demand)."""
        mask = 0 if with_rates else (
            mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
        )
        q = [float(x) for x in quat_ned_frd]
        r = [float(x) for x in rate_frd_rad_s] if with_rates else [0.0, 0.0, 0.0]
        return self._pack(
            self._mav.set_attitude_target_encode(int(time_boot_ms) & 0xFFFFFFFF, *self._target, mask, q, *r, float(thrust))
        )

    def encode_position_hold_velocity(self, time_boot_ms: int) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED with zero velocity: brake (used on PX4 before OFFBOARD)."""
        ignore = (
            mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        return self._pack(
            self._mav.set_position_target_local_ned_encode(
                int(time_boot_ms) & 0xFFFFFFFF, *self._target, mavlink.MAV_FRAME_LOCAL_NED, ignore,
                0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
            )
        )


@dataclass
class VehicleStatus:
    """What the companion knows of the vehicle, updated from events (:meth:`apply`)."""

    firmware: str = "other"
    mode: str = ""
    armed: bool = False
    in_air: bool | None = None
    gps_fix: int | None = None  # GPS_RAW_INT's fix type; None before one arrives
    home: HomePosition | None = None
    params: dict = field(default_factory=dict)
    texts: list = field(default_factory=list)
    last_sample: Sample | None = None
    heartbeats: int = 0

    def apply(self, event: Event) -> None:
        if isinstance(event, Heartbeat):
            self.firmware, self.mode, self.armed = event.firmware, event.mode, event.armed
            self.heartbeats += 1
        elif isinstance(event, Sample):
            self.last_sample = event
        elif isinstance(event, LandedState):
            self.in_air = event.in_air
        elif isinstance(event, GpsStatus):
            self.gps_fix = event.fix_type
        elif isinstance(event, HomePosition):
            self.home = event
        elif isinstance(event, ParamValue):
            self.params[event.name] = event.value
        elif isinstance(event, StatusText):
            self.texts.append(event.text)
            del self.texts[:-20]
