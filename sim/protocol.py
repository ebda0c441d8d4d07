"""The simulated vehicle's MAVLink 2 endpoint, sans-I/O: bytes in, bytes out, no sockets, no clock.

:class:`MavlinkVehicle` puts a :class:`sim.vehicle.Vehicle` behind any number of links (a
vehicle's TELEM1, TELEM2, USB...).  Each :class:`Link` is its own MAVLink channel with its own
parser, sequence numbers, stream rates, parameter download and mission transfer.  The caller owns
the transports and the clock:

    sim = MavlinkVehicle(SimConfig())
    gcs = sim.add_link("tcpin:0.0.0.0:5760")
    sim.receive(gcs, data)            # bytes from the link: parsed and answered at once
    sim.step_frame()                  # one frame of simulated time (see frame_ticks)
    for chunk in sim.data_to_send(gcs): transport.write(chunk)

Contracts
---------
* **Time**: every timestamp (time_boot_ms, time_usec) is simulated time since start; all the
  messages of one frame are built from one :class:`sim.vehicle.Telemetry` snapshot, so samples of
  the same instant carry the same time_boot_ms.  SYSTEM_TIME.time_unix_usec is
  ``SimConfig.unix_epoch_usec`` plus simulated time once the GPS has its fix (0 before).
* **Frames**: a frame is 20 ms of simulated time, or 10 ms while any link asks for a message
  faster than 50 Hz (MAV_CMD_SET_MESSAGE_INTERVAL); telemetry is sent at the end of the frame
  in which it falls due, so rates up to 100 Hz are exact in simulated time (faster requests get
  100 Hz).  Physics runs at 400 Hz inside.  :meth:`MavlinkVehicle.data_to_send` returns a frame's
  output as one chunk (split at 1400 bytes), so on UDP a frame is one datagram.  Sequence
  numbers count per link.
* **Positions**: LOCAL_POSITION_NED is relative to home (where the vehicle starts, ground level,
  the EKF origin) and is sent only once the GPS has its fix (as ArduPilot, which needs an EKF
  origin).  GLOBAL_POSITION_INT, GPS_RAW_INT, HOME_POSITION, GPS_GLOBAL_ORIGIN come from
  ``SimConfig.home`` through :mod:`companion.frames` (lat/lon zero before the fix).
* **Streams** (per link, ArduPilot's groups; defaults SRn_* for link n, see
  :mod:`sim.mavparams`): EXT_STAT SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT, EXTENDED_SYS_STATE,
  FENCE_STATUS (fence enabled only); POSITION GLOBAL_POSITION_INT, LOCAL_POSITION_NED; EXTRA1
  ATTITUDE; EXTRA2 VFR_HUD; EXTRA3 SYSTEM_TIME, BATTERY_STATUS, EKF_STATUS_REPORT; RC_CHAN
  SERVO_OUTPUT_RAW, RC_CHANNELS.  REQUEST_DATA_STREAM sets a group on the link (and its SRn_
  parameter, as ArduPilot); MAV_CMD_SET_MESSAGE_INTERVAL sets one message on the link (also
  ATTITUDE_QUATERNION, ATTITUDE_TARGET, HOME_POSITION, GPS_GLOBAL_ORIGIN, HEARTBEAT);
  MAV_CMD_REQUEST_MESSAGE sends one now.  HEARTBEAT: 1 Hz on every link, and at once on every
  link after a mode or arming change (ArduCopter waits for its next 1 Hz heartbeat; here a change
  made on one link is visible on all links in the same frame).
* **Commands** are answered with COMMAND_ACK (SET_MODE too, with command = 11 as ArduPilot
  does); unknown ones with MAV_RESULT_UNSUPPORTED.  Refusals come with a STATUSTEXT to every
  link.  See ``_COMMANDS`` for the list.
* **Setpoints**: SET_ATTITUDE_TARGET type_mask 7 (attitude), 0 (attitude + body-rate
  feed-forward), 128 (body rates only); other rate masks (some rates ignored, others not), the
  throttle-ignore bit (64), a non-finite field or a quaternion with | |q|^2 - 1 | >= 1e-3
  (ArduPilot's is_unit_length) are rejected: counted in ``rejected_setpoints``, the vehicle keeps
  its previous setpoint (ArduCopter would re-initialise GUIDED to a position hold).
  SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED)
  and SET_POSITION_TARGET_GLOBAL_INT (GLOBAL[_INT], GLOBAL_RELATIVE_ALT[_INT]) with position,
  velocity, position+velocity or acceleration.  Valid setpoints the mode does not use are counted
  in ``ignored_setpoints``.
* **Bad input** never raises out of :meth:`MavlinkVehicle.receive`: bytes that are not part of a
  packet are counted (``junk_bytes``), packets with a wrong CRC or length (``bad_crc``; the parser
  then resynchronises one byte later, so a good packet after a damaged one is still read), an
  incomplete packet at the end of a datagram (``truncated``), unknown message ids
  (``unknown_messages``), messages addressed to another system (``wrong_target``), mission
  protocol violations (``protocol_errors``), bad PARAM_SET / PARAM_REQUEST_READ (``bad_params``).
* **Lockstep peer**: the link given as ``SimConfig.lockstep_link``, else the first link that
  sends SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* or a HEARTBEAT of type
  MAV_TYPE_ONBOARD_CONTROLLER (a companion computer); :attr:`MavlinkVehicle.lockstep_peer`.
  Pacing is the runner's (:mod:`sim.runner`); this module only counts each link's messages.

Sources
-------
[GCS]  ArduPilot libraries/GCS_MAVLink/GCS_Common.cpp (SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM,
       REQUEST_MESSAGE, SET_MODE ack, parameters, UNSUPPORTED for unknown commands),
       MissionItemProtocol*.cpp (mission/fence transfers, 8 s upload timeout).
[ACG]  ArduCopter/GCS_Mavlink.cpp (SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* rules, stream
       groups, base_mode, NAV_TAKEOFF / LAND / RTL / LOITER_UNLIM commands).
[PX4]  PX4 mavlink_receiver.cpp / commander (custom_mode = main << 16 | sub << 24, DO_SET_MODE
       param2/param3, NAV_TAKEOFF param7 AMSL, bytewise parameters).
"""

from __future__ import annotations

import logging
import math
import struct
from dataclasses import dataclass, field, fields
from enum import Enum
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.frames import GeodeticPoint, geodetic_from_ned, ned_from_geodetic
from sim.environment import SensorNoise, Wind
from sim.fence import (
    CMD_CIRCLE_EXCLUSION, CMD_CIRCLE_INCLUSION, CMD_POLY_EXCLUSION, CMD_POLY_INCLUSION, CMD_RETURN_POINT,
    FENCE_COMMANDS, Breach, FenceCircle, FencePolygon, FenceZones,
)
from sim.mavparams import DEFAULT_STREAM_HZ, N_STREAM_PARAM_LINKS, STREAM_GROUPS, ParamTable, decode_value, encode_value, load_param_file
from sim.params import QuadParams
from sim.personality import ARDUPILOT, Behaviour, Personality, px4_mode
from companion.statemachine import IllegalTransition, TransitionTable
from sim.vehicle import (
    FORCE_MAGIC, AttitudeSetpoint, ArmingChanged, HomeChanged, ModeChanged, Outcome, PilotSticks,
    PvaSetpoint, Result, Severity, StatusText, Telemetry, Vehicle,
)

log = logging.getLogger(__name__)

M = mavlink2  # enums and message classes

COMP_ID = M.MAV_COMP_ID_AUTOPILOT1
MAV_TYPE_QUADROTOR = M.MAV_TYPE_QUADROTOR
DATAGRAM_MAX = 1400  #: bytes per UDP datagram when a frame's output is split
PARAM_BURST = 20  #: PARAM_VALUEs sent per frame while a list download runs
MISSION_RETRY_S = 1.0
MISSION_TIMEOUT_S = 8.0  #: ArduPilot's upload timeout
FLIGHT_SW_ARDUPILOT = (4 << 24) | (5 << 16) | (7 << 8) | 255  # ArduCopter 4.5.7 official
FLIGHT_SW_PX4 = (1 << 24) | (14 << 16) | (0 << 8) | 255  # PX4 1.14.0 release

# ArduCopter's stream groups (MAV_DATA_STREAM id -> messages) [ACG]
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

_ATT_RATES_IGNORED = 0b111
_THROTTLE_IGNORE = 64
_ATTITUDE_IGNORE = 128
_POS_IGNORE = 0b111
_VEL_IGNORE = 0b111000
_ACC_IGNORE = 0b111000000
_FORCE_SET = 512
_YAW_IGNORE = 1024
_YAW_RATE_IGNORE = 2048


# --- configuration -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimConfig:
    """How to build the simulated vehicle.

    personality      :data:`sim.personality.ARDUPILOT` or ``PX4``
    home             start point (ground level): LOCAL_POSITION_NED's origin
    params_file      MAVProxy .parm file applied over the personality's defaults
    param_overrides  name -> value applied after the file
    wind, noise, seed   environment (see :mod:`sim.environment`)
    gps_fix_delay_s  simulated seconds until the GPS fix
    lockstep_link    index of the link that is the lockstep peer from the start (else detected)
    unix_epoch_usec  wall-clock time of the start, for SYSTEM_TIME (0: report 0)
    """

    personality: Personality = ARDUPILOT
    home: GeodeticPoint = GeodeticPoint(19.5105, -99.1290, 2240.0)
    params_file: str | None = None
    param_overrides: tuple[tuple[str, float], ...] = ()
    wind: Wind = Wind()
    noise: SensorNoise = SensorNoise()
    seed: int = 0
    gps_fix_delay_s: float = 3.0
    lockstep_link: int | None = None
    unix_epoch_usec: int = 0
    quad: QuadParams = QuadParams()


# --- framing and counters ----------------------------------------------------------------------------


@dataclass
class LinkCounters:
    """What a link received (a plain record; :meth:`snapshot` gives a frozen copy as a dict)."""

    packets: int = 0
    bytes: int = 0
    junk_bytes: int = 0
    bad_crc: int = 0
    truncated: int = 0
    unknown_messages: int = 0
    unknown_commands: int = 0
    rejected_setpoints: int = 0
    ignored_setpoints: int = 0
    wrong_target: int = 0
    protocol_errors: int = 0
    bad_params: int = 0
    handler_errors: int = 0
    sent_packets: int = 0

    def snapshot(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @property
    def bad_packets(self) -> int:
        return self.bad_crc + self.truncated + self.unknown_messages


class MavlinkFramer:
    """Splits a byte stream into MAVLink 1/2 packets and decodes them with pymavlink's
    ``MAVLink.decode`` (CRC and length checked).  A packet that fails is dropped and the search
    for the next start byte resumes one byte after the failed one's start, so a truncated or
    corrupted packet costs only itself.  Signatures are not checked."""

    def __init__(self, mav: mavlink2.MAVLink, counters: LinkCounters) -> None:
        self._mav = mav
        self._buf = bytearray()
        self._c = counters

    def feed(self, data: bytes, datagram: bool = False) -> list:
        """Decoded messages (pymavlink objects, MAVLink_unknown included) in ``data``.  With
        ``datagram`` the data is a whole UDP datagram: an incomplete packet at its end is
        counted as truncated and dropped instead of waiting for more bytes."""
        buf = self._buf
        buf += data
        self._c.bytes += len(data)
        out = []
        i = 0
        n = len(buf)
        while i < n:
            j2 = buf.find(0xFD, i)
            j1 = buf.find(0xFE, i)
            j = j2 if j1 < 0 else (j1 if j2 < 0 else min(j1, j2))
            if j < 0:
                self._c.junk_bytes += n - i
                i = n
                break
            if j > i:
                self._c.junk_bytes += j - i
                i = j
            if buf[i] == 0xFD:
                if n - i < 3:
                    break
                total = 12 + buf[i + 1] + (13 if buf[i + 2] & 0x01 else 0)
            else:
                if n - i < 2:
                    break
                total = 8 + buf[i + 1]
            if n - i < total:
                break
            frame = buf[i : i + total]
            try:
                msg = self._mav.decode(frame)
            except Exception:  # pymavlink's MAVError, and anything its decoding trips over
                self._c.bad_crc += 1
                i += 1
                continue
            out.append(msg)
            i += total
        if datagram and i < n:
            self._c.truncated += 1
            i = n
        del buf[:i]
        return out


# --- mission transfers ---------------------------------------------------------------------------------


class Transfer(Enum):
    IDLE = "idle"
    RECEIVING = "receiving"  # an upload from the ground station
    SENDING = "sending"  # a download to the ground station


class TransferEvent(Enum):
    COUNT = "MISSION_COUNT"
    ITEM = "MISSION_ITEM(_INT)"
    REQUEST_LIST = "MISSION_REQUEST_LIST"
    REQUEST = "MISSION_REQUEST(_INT)"
    ACK = "MISSION_ACK"
    CLEAR = "MISSION_CLEAR_ALL"
    DONE = "transfer complete"
    FAIL = "transfer failed"


_T, _E = Transfer, TransferEvent
MISSION_TRANSFERS = TransitionTable("mission transfer", {
    (_T.IDLE, _E.COUNT): _T.RECEIVING,
    (_T.IDLE, _E.REQUEST_LIST): _T.SENDING,
    (_T.IDLE, _E.REQUEST): _T.SENDING,  # a request without a list is answered (as ArduPilot)
    (_T.IDLE, _E.ACK): _T.IDLE,  # e.g. the ground station's ACK after a zero-item download
    (_T.IDLE, _E.CLEAR): _T.IDLE,
    (_T.RECEIVING, _E.COUNT): _T.RECEIVING,  # a new upload restarts the transfer
    (_T.RECEIVING, _E.ITEM): _T.RECEIVING,
    (_T.RECEIVING, _E.DONE): _T.IDLE,
    (_T.RECEIVING, _E.FAIL): _T.IDLE,
    (_T.RECEIVING, _E.CLEAR): _T.IDLE,
    (_T.SENDING, _E.REQUEST): _T.SENDING,
    (_T.SENDING, _E.REQUEST_LIST): _T.SENDING,
    (_T.SENDING, _E.ACK): _T.IDLE,
    (_T.SENDING, _E.COUNT): _T.RECEIVING,
    (_T.SENDING, _E.CLEAR): _T.IDLE,
    (_T.SENDING, _E.FAIL): _T.IDLE,
})


@dataclass(frozen=True)
class MissionItem:
    """A stored mission item (MISSION_ITEM_INT fields; x/y are degrees * 1e7)."""

    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float


@dataclass
class MissionState:
    """A link's mission transfer: state, mission type, expected count, received items."""

    state: Transfer = Transfer.IDLE
    mission_type: int = 0
    count: int = 0
    items: list = field(default_factory=list)
    last_t: float = 0.0
    retry_t: float = 0.0
    peer: tuple[int, int] = (255, 0)


# --- links -------------------------------------------------------------------------------------------


class Link:
    """One MAVLink channel of the vehicle (see :class:`MavlinkVehicle`)."""

    def __init__(self, index: int, name: str, sysid: int, datagram: bool) -> None:
        self.index = index
        self.name = name
        self.datagram = datagram
        self.counters = LinkCounters()
        self.mav = mavlink2.MAVLink(None, srcSystem=sysid, srcComponent=COMP_ID)
        self.framer = MavlinkFramer(self.mav, self.counters)
        self.outbox: list[bytes] = []
        self.intervals_us: dict[int, int] = {}
        self.next_due_tick: dict[int, float] = {}
        self.next_heartbeat_tick = 0
        self.param_queue: list[int] = []
        self.mission = MissionState()
        self.remote: tuple[int, int] | None = None
        self.remote_type: int | None = None
        self.messages_received = 0

    def reset(self) -> None:
        """Forget the peer (a TCP client went away): rates back to defaults, transfers idle."""
        self.outbox.clear()
        self.param_queue.clear()
        self.mission = MissionState()
        self.remote = None
        self.remote_type = None


# --- the vehicle endpoint ------------------------------------------------------------------------------


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class MavlinkVehicle:
    """The simulated vehicle behind its MAVLink links (see the module docstring)."""

    def __init__(self, config: SimConfig = SimConfig()) -> None:
        self.config = config
        self.personality = p = config.personality
        table = p.default_params()
        if config.params_file:
            table = load_param_file(table, config.params_file)
        if config.param_overrides:
            table = table.updated(dict(config.param_overrides), create=True)
        self.params: ParamTable = table
        self.sysid = int(table[p.sysid_param])
        self.vehicle = Vehicle(p, p.settings(table, config.quad), config.home, quad=config.quad,
                               gps_fix_delay_s=config.gps_fix_delay_s, wind=config.wind, noise=config.noise,
                               seed=config.seed)
        self.links: list[Link] = []
        self.lockstep_peer: int | None = config.lockstep_link
        self.missions: dict[int, tuple[MissionItem, ...]] = {0: (), 1: (), 2: ()}
        self._tm: Telemetry | None = None
        self._tm_geo: tuple | None = None
        self._statustext_id = 0

    # --- links ---------------------------------------------------------------------------------

    def add_link(self, name: str, datagram: bool = False) -> int:
        """Open a channel; returns its index (also the n of its SRn_ stream-rate parameters)."""
        link = Link(len(self.links), name, self.sysid, datagram)
        self.links.append(link)
        self._default_intervals(link)
        link.next_heartbeat_tick = self.vehicle.ticks
        return link.index

    def reset_link(self, index: int) -> None:
        link = self.links[index]
        link.reset()
        self._default_intervals(link)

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

    def counters(self) -> dict[str, int]:
        """The links' counters summed."""
        total: dict[str, int] = {}
        for link in self.links:
            for k, v in link.counters.snapshot().items():
                total[k] = total.get(k, 0) + v
        return total

    # --- bytes in --------------------------------------------------------------------------------

    def receive(self, index: int, data: bytes) -> None:
        """Bytes from link ``index`` (a whole datagram on a datagram link).  Each complete
        message is handled at once (at the current simulated time); replies are queued."""
        link = self.links[index]
        for msg in link.framer.feed(data, datagram=link.datagram):
            self._handle(link, msg)

    def _handle(self, link: Link, msg) -> None:
        c = link.counters
        mtype = msg.get_type()
        if mtype.startswith("UNKNOWN_"):
            c.unknown_messages += 1
            return
        c.packets += 1
        link.messages_received += 1
        if log.isEnabledFor(logging.DEBUG):
            log.debug("link %d rx %s", link.index, msg)
        link.remote = (msg.get_srcSystem(), msg.get_srcComponent())
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            return  # a known message this vehicle has no use for (as ArduPilot ignores them)
        try:
            handler(self, link, msg)
        except IllegalTransition as exc:
            c.protocol_errors += 1
            log.debug("link %s: %s", link.name, exc)
        except Exception:  # a message nothing here expected must not stop the vehicle
            c.handler_errors += 1
            log.exception("link %s: error handling %s", link.name, mtype)
        self._drain_vehicle_events()

    def _for_us(self, link: Link, msg, component: bool = True) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0) if component else 0
        if ts not in (0, self.sysid) or tc not in (0, COMP_ID):
            link.counters.wrong_target += 1
            return False
        return True

    # --- bytes out ---------------------------------------------------------------------------------

    def _send(self, link: Link, msg) -> None:
        mav = link.mav
        link.outbox.append(msg if isinstance(msg, bytes) else msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256  # pack() does not count, MAVLink.send() would
        link.counters.sent_packets += 1

    def _broadcast(self, build: Callable[[Link], object]) -> None:
        for link in self.links:
            self._send(link, build(link))

    def data_to_send(self, index: int) -> list[bytes]:
        """The link's queued output, as chunks of whole packets of at most DATAGRAM_MAX bytes
        (one chunk a datagram; a stream transport may join them)."""
        link = self.links[index]
        if not link.outbox:
            return []
        out, cur, size = [], [], 0
        for pkt in link.outbox:
            if cur and size + len(pkt) > DATAGRAM_MAX:
                out.append(b"".join(cur))
                cur, size = [], 0
            cur.append(pkt)
            size += len(pkt)
        if cur:
            out.append(b"".join(cur))
        link.outbox.clear()
        return out

    def statustext(self, severity: Severity, text: str) -> None:
        """Send a STATUSTEXT to every link (split into 50-character chunks as MAVLink 2 allows)."""
        raw = text.encode("ascii", "replace")
        if len(raw) <= 50:
            self._broadcast(lambda link: link.mav.statustext_encode(int(severity), raw))
            return
        self._statustext_id = self._statustext_id % 65535 + 1
        sid = self._statustext_id
        chunks = [raw[i : i + 50] for i in range(0, len(raw), 50)]
        for k, chunk in enumerate(chunks):
            self._broadcast(lambda link, ch=chunk, k=k: link.mav.statustext_encode(int(severity), ch, sid, k))

    def _drain_vehicle_events(self) -> None:
        heartbeat = False
        for ev in self.vehicle.drain_events():
            if isinstance(ev, StatusText):
                self.statustext(ev.severity, ev.text)
            elif isinstance(ev, (ModeChanged, ArmingChanged)):
                heartbeat = True
                if isinstance(ev, ModeChanged):
                    log.info("mode %s (%s)", ev.mode.name, ev.reason)
                else:
                    log.info("%s (%s)", "armed" if ev.armed else "disarmed", ev.reason)
            elif isinstance(ev, HomeChanged):
                self._tm = None
                self._broadcast(lambda link: self._home_position(link, self.telemetry()))
        if heartbeat:
            self._tm = None
            self._broadcast(lambda link: self._heartbeat(link, self.telemetry()))

    def _outcome(self, link: Link, msg, command: int, outcome: Outcome) -> None:
        self._send(link, link.mav.command_ack_encode(command, int(outcome.result), 0, 0,
                                                     msg.get_srcSystem(), msg.get_srcComponent()))
        if outcome.text:
            self.statustext(outcome.severity, outcome.text)

    # --- time ----------------------------------------------------------------------------------------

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

    def send_heartbeats(self) -> None:
        """Queue a HEARTBEAT on every link now (the runner's 1 Hz while simulated time waits)."""
        tm = self.telemetry()
        self._broadcast(lambda link: self._heartbeat(link, tm))

    def step_frame(self) -> None:
        """Advance one frame (:attr:`frame_ticks`), then queue the telemetry that fell due."""
        self.advance(self.frame_ticks)

    def advance(self, n_ticks: int) -> None:
        """Advance ``n_ticks`` (a multiple of 4) and queue the telemetry due at the end."""
        self.vehicle.advance(n_ticks)
        self._tm = None
        self._drain_vehicle_events()
        self._mission_timeouts()
        self._send_due()

    def _send_due(self) -> None:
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
            if link.param_queue:
                burst, link.param_queue = link.param_queue[:PARAM_BURST], link.param_queue[PARAM_BURST:]
                for idx in burst:
                    self._send(link, self._param_value(link, self.params.name_at(idx)))

    # --- message builders ------------------------------------------------------------------------------

    def _build(self, link: Link, mid: int, tm: Telemetry):
        b = self._BUILDERS.get(mid)
        return None if b is None else b(self, link, tm)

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

    _BUILDERS: dict[int, Callable] = {}

    # --- parameters ----------------------------------------------------------------------------------

    def _param_value(self, link: Link, name: str):
        t = self.params.type_of(name)
        wire = encode_value(self.params[name], t, self.personality.param_encoding)
        return link.mav.param_value_encode(name.encode("ascii"), wire, int(t), self.params.count, self.params.index_of(name))

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter as PARAM_SET does (the settings follow at once; the new value is sent
        to every link).  KeyError for an unknown name, ValueError for an impossible value."""
        self.params = self.params.set(name, value)
        self.vehicle.apply_settings(self.personality.settings(self.params, self.config.quad))
        if name.startswith("SR") and "_" in name:
            head, group = name.split("_", 1)
            if head[2:].isdigit() and int(head[2:]) < len(self.links) and group in STREAM_MESSAGES:
                self._set_group(self.links[int(head[2:])], group, self.params[name])
        self._tm = None
        self._broadcast(lambda link: self._param_value(link, name))

    def _h_param_request_list(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        if self.personality.name == "ardupilot":
            self.statustext(Severity.INFO, "ArduCopter V4.5.7 (flowpilot-sim)")
            self.statustext(Severity.INFO, "Frame: QUAD/X")
        link.param_queue = list(range(self.params.count))

    def _h_param_request_read(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        try:
            if msg.param_index >= 0:
                name = self.params.name_at(msg.param_index)
            else:
                name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
                name = name.rstrip("\x00")
                self.params.index_of(name)
        except (IndexError, KeyError):
            link.counters.bad_params += 1
            return
        self._send(link, self._param_value(link, name))

    def _h_param_set(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        name = msg.param_id.decode("ascii", "replace") if isinstance(msg.param_id, bytes) else str(msg.param_id)
        name = name.rstrip("\x00")
        if name not in self.params or not math.isfinite(msg.param_value):
            link.counters.bad_params += 1
            return
        value = decode_value(msg.param_value, self.params.type_of(name), self.personality.param_encoding)
        try:
            self.set_param(name, value)
        except ValueError:
            link.counters.bad_params += 1
            self._send(link, self._param_value(link, name))  # tell it the value that stays

    # --- streams --------------------------------------------------------------------------------------

    def _h_request_data_stream(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        rate = msg.req_message_rate if msg.start_stop else 0
        groups = [g for g, sid in STREAM_GROUPS if sid] if msg.req_stream_id == 0 else \
            [g for g in (_GROUP_OF_STREAM_ID.get(msg.req_stream_id),) if g]
        for g in groups:
            self._set_group(link, g, float(rate))
            if link.index < N_STREAM_PARAM_LINKS:
                self.params = self.params.set(f"SR{link.index}_{g}", rate)

    def _supported_message(self, mid: int) -> bool:
        return mid in self._BUILDERS or mid == M.MAVLINK_MSG_ID_HEARTBEAT

    def _cmd_set_message_interval(self, link: Link, msg, p, frame=None) -> Outcome:
        mid, iv = int(p[0]), p[1]
        if not self._supported_message(mid) or not math.isfinite(iv):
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
        mid = int(p[0])
        if not self._supported_message(mid):
            iv = 0
        elif mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            iv = 1000000
        else:
            iv = link.intervals_us.get(mid, -1)
        self._send(link, link.mav.message_interval_encode(mid, iv))
        return Outcome(Result.ACCEPTED)

    def _cmd_request_message(self, link: Link, msg, p, frame=None) -> Outcome:
        mid = int(p[0])
        tm = self.telemetry()
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            self._send(link, self._heartbeat(link, tm))
            return Outcome(Result.ACCEPTED)
        if mid == M.MAVLINK_MSG_ID_PARAM_VALUE:
            return self._cmd_request_param(link, int(p[1]))
        b = self._BUILDERS.get(mid)
        if b is None:
            return Outcome(Result.FAILED)
        m = b(self, link, tm)
        if m is None:
            return Outcome(Result.FAILED)
        self._send(link, m)
        return Outcome(Result.ACCEPTED)

    def _cmd_request_param(self, link: Link, index: int) -> Outcome:
        try:
            self._send(link, self._param_value(link, self.params.name_at(index)))
        except IndexError:
            return Outcome(Result.FAILED)
        return Outcome(Result.ACCEPTED)

    # --- commands ---------------------------------------------------------------------------------------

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

    def _mode_from(self, base_mode: float, custom: float, sub: float) -> Outcome | object:
        sub = sub if math.isfinite(sub) else 0.0  # NaN: unset
        if not _finite(base_mode, custom):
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
        if not (_finite(lat, lon, p[6]) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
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

    def _cmd_change_speed(self, link, msg, p, frame=None) -> Outcome:
        return self.vehicle.change_speed(int(p[0]) if math.isfinite(p[0]) else -1, p[1])

    def _cmd_condition_yaw(self, link, msg, p, frame=None) -> Outcome:
        return self.vehicle.condition_yaw(p[0], p[2], p[3] == 1.0)

    def _cmd_flight_termination(self, link, msg, p, frame=None) -> Outcome:
        if p[0] > 0.5:
            return self.vehicle.terminate()
        return Outcome(Result.FAILED)

    def _cmd_reboot(self, link, msg, p, frame=None) -> Outcome:
        return Outcome(Result.DENIED) if self.vehicle.armed else Outcome(Result.UNSUPPORTED)

    def _cmd_send_banner(self, link, msg, p, frame=None) -> Outcome:
        self.statustext(Severity.INFO, "ArduCopter V4.5.7 (flowpilot-sim)" if self.personality.name == "ardupilot"
                        else "PX4 v1.14.0 (flowpilot-sim)")
        return Outcome(Result.ACCEPTED)

    def _cmd_reposition(self, link, msg, p, frame=None) -> Outcome:
        if self.personality.name == "px4":
            return Outcome(Result.UNSUPPORTED)
        v = self.vehicle
        if v.mode.behaviour is not Behaviour.GUIDED:
            if int(p[1]) & 1:  # MAV_DO_REPOSITION_FLAGS_CHANGE_MODE
                out = v.set_mode(self.personality.mode_by_name("GUIDED"))
                if not out.accepted:
                    return out
            else:
                return Outcome(Result.FAILED)
        lat, lon = (p[4] / 1e7, p[5] / 1e7) if frame is not None else (p[4], p[5])
        if not (_finite(lat, lon, p[6]) and abs(lat) <= 90.0 and abs(lon) <= 180.0):
            return Outcome(Result.FAILED)
        rel = frame in (M.MAV_FRAME_GLOBAL_RELATIVE_ALT, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT) or frame is None
        alt = v.origin.alt_m + p[6] if rel else p[6]
        n, e, d = ned_from_geodetic(GeodeticPoint(lat, lon, alt), v.origin)
        ok = v.pva_target(PvaSetpoint(pos_ned_m=(float(n), float(e), float(d))))
        return Outcome(Result.ACCEPTED if ok else Result.FAILED)

    _COMMANDS: dict[int, Callable] = {}

    # --- setpoints ----------------------------------------------------------------------------------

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

    def _h_timesync(self, link: Link, msg) -> None:
        if msg.tc1 == 0:
            self._send(link, link.mav.timesync_encode(self.vehicle.time_usec * 1000, msg.ts1))

    # --- mission protocol -----------------------------------------------------------------------------

    def _mission_ack(self, link: Link, msg, kind: int, mission_type: int) -> None:
        self._send(link, link.mav.mission_ack_encode(msg.get_srcSystem(), msg.get_srcComponent(), kind, mission_type))

    def _supported_mission_type(self, link: Link, msg) -> int | None:
        """The mission type of a transfer message for us, or None: not for us, or a type this
        vehicle does not hold (answered MAV_MISSION_UNSUPPORTED)."""
        if not self._for_us(link, msg):
            return None
        mt = getattr(msg, "mission_type", 0)
        if mt not in self.missions:
            self._mission_ack(link, msg, M.MAV_MISSION_UNSUPPORTED, mt)
            return None
        return mt

    def _mission_move(self, link: Link, event: TransferEvent) -> None:
        link.mission.state = MISSION_TRANSFERS.next(link.mission.state, event)

    def _h_mission_count(self, link: Link, msg) -> None:
        mt = self._supported_mission_type(link, msg)
        if mt is None:
            return
        if msg.count > 1000:
            self._mission_ack(link, msg, M.MAV_MISSION_NO_SPACE, mt)
            return
        self._mission_move(link, TransferEvent.COUNT)
        t = self.vehicle.time_s
        link.mission = MissionState(Transfer.RECEIVING, mt, msg.count, [], t, t + MISSION_RETRY_S,
                                    (msg.get_srcSystem(), msg.get_srcComponent()))
        if msg.count == 0:
            self._store_mission(link, msg, mt, [])
            return
        self._send(link, link.mav.mission_request_int_encode(msg.get_srcSystem(), msg.get_srcComponent(), 0, mt))

    def _h_mission_item_int(self, link: Link, msg, scale: float = 1.0) -> None:
        if not self._for_us(link, msg):
            return
        ms = link.mission
        mt = getattr(msg, "mission_type", 0)
        if not MISSION_TRANSFERS.allows(ms.state, TransferEvent.ITEM):
            self._mission_ack(link, msg, M.MAV_MISSION_ERROR, mt)
        self._mission_move(link, TransferEvent.ITEM)  # raises (a protocol error) outside an upload
        if mt != ms.mission_type:
            self._mission_ack(link, msg, M.MAV_MISSION_INVALID, mt)
            return
        expected = len(ms.items)
        if msg.seq != expected:
            self._mission_ack(link, msg, M.MAV_MISSION_INVALID_SEQUENCE, mt)
            link.counters.protocol_errors += 1
            return
        x, y = (msg.x, msg.y) if scale == 1.0 else (int(round(msg.x * 1e7)), int(round(msg.y * 1e7)))
        item = MissionItem(msg.frame, msg.command, msg.current, msg.autocontinue, msg.param1, msg.param2, msg.param3,
                           msg.param4, x, y, msg.z)
        if mt == M.MAV_MISSION_TYPE_FENCE:
            err = _fence_item_error(item)
            if err is not None:
                self._mission_ack(link, msg, err, mt)
                self._mission_move(link, TransferEvent.FAIL)
                return
        ms.items.append(item)
        ms.last_t = self.vehicle.time_s
        ms.retry_t = ms.last_t + MISSION_RETRY_S
        if len(ms.items) == ms.count:
            self._store_mission(link, msg, mt, ms.items)
        else:
            self._send(link, link.mav.mission_request_int_encode(msg.get_srcSystem(), msg.get_srcComponent(), len(ms.items), mt))

    def _h_mission_item(self, link: Link, msg) -> None:
        self._h_mission_item_int(link, msg, scale=1e7)

    def _store_mission(self, link: Link, msg, mt: int, items: list) -> None:
        if mt == M.MAV_MISSION_TYPE_FENCE:
            try:
                zones = fence_zones_from_items(items, self.vehicle.origin)
            except ValueError as exc:
                log.info("fence upload refused: %s", exc)
                self._mission_ack(link, msg, M.MAV_MISSION_INVALID_PARAM1, mt)
                self._mission_move(link, TransferEvent.FAIL)
                return
            self.vehicle.set_fence_zones(zones)
            log.info("fence: %d circle(s), %d polygon(s)", len(zones.circles), len(zones.polygons))
        self.missions[mt] = tuple(items)
        self._mission_ack(link, msg, M.MAV_MISSION_ACCEPTED, mt)
        self._mission_move(link, TransferEvent.DONE)

    def _mission_items_for_download(self, mt: int) -> list[MissionItem]:
        items = list(self.missions[mt])
        if mt == 0:  # ArduPilot: item 0 is home
            h = self.vehicle.home
            home = MissionItem(M.MAV_FRAME_GLOBAL, M.MAV_CMD_NAV_WAYPOINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                               int(round(h.lat_deg * 1e7)), int(round(h.lon_deg * 1e7)), float(h.alt_m))
            items = [home] + items[1:]
        return items

    def _h_mission_request_list(self, link: Link, msg) -> None:
        mt = self._supported_mission_type(link, msg)
        if mt is None:
            return
        self._mission_move(link, TransferEvent.REQUEST_LIST)
        link.mission.mission_type = mt
        n = len(self._mission_items_for_download(mt))
        self._send(link, link.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), n, mt))
        if n == 0:
            self._mission_move(link, TransferEvent.ACK)

    def _h_mission_request_int(self, link: Link, msg, as_int: bool = True) -> None:
        mt = self._supported_mission_type(link, msg)
        if mt is None:
            return
        self._mission_move(link, TransferEvent.REQUEST)
        items = self._mission_items_for_download(mt)
        if not 0 <= msg.seq < len(items):
            self._mission_ack(link, msg, M.MAV_MISSION_INVALID_SEQUENCE, mt)
            link.counters.protocol_errors += 1
            return
        it = items[msg.seq]
        s, c = msg.get_srcSystem(), msg.get_srcComponent()
        if as_int:
            m = link.mav.mission_item_int_encode(s, c, msg.seq, it.frame, it.command, it.current, it.autocontinue,
                                                 it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mt)
        else:
            m = link.mav.mission_item_encode(s, c, msg.seq, it.frame, it.command, it.current, it.autocontinue,
                                             it.param1, it.param2, it.param3, it.param4, it.x / 1e7, it.y / 1e7, it.z, mt)
        self._send(link, m)

    def _h_mission_request(self, link: Link, msg) -> None:
        self._h_mission_request_int(link, msg, as_int=False)

    def _h_mission_ack(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        if link.mission.state is Transfer.RECEIVING:
            self._mission_move(link, TransferEvent.FAIL)  # the ground station gave up
            return
        self._mission_move(link, TransferEvent.ACK)

    def _h_mission_clear_all(self, link: Link, msg) -> None:
        if not self._for_us(link, msg):
            return
        mt = getattr(msg, "mission_type", 0)
        types = list(self.missions) if mt == M.MAV_MISSION_TYPE_ALL else [mt]
        if any(t not in self.missions for t in types):
            self._mission_ack(link, msg, M.MAV_MISSION_UNSUPPORTED, mt)
            return
        for t in types:
            self.missions[t] = ()
            if t == M.MAV_MISSION_TYPE_FENCE:
                self.vehicle.set_fence_zones(FenceZones())
        self._mission_move(link, TransferEvent.CLEAR)
        self._mission_ack(link, msg, M.MAV_MISSION_ACCEPTED, mt)

    def _mission_timeouts(self) -> None:
        t = self.vehicle.time_s
        for link in self.links:
            ms = link.mission
            if ms.state is not Transfer.RECEIVING:
                continue
            if t - ms.last_t > MISSION_TIMEOUT_S:
                s, c = ms.peer
                self._send(link, link.mav.mission_ack_encode(s, c, M.MAV_MISSION_OPERATION_CANCELLED, ms.mission_type))
                self._mission_move(link, TransferEvent.FAIL)
            elif t >= ms.retry_t:  # ask again for the item we wait for
                ms.retry_t = t + MISSION_RETRY_S
                s, c = ms.peer
                self._send(link, link.mav.mission_request_int_encode(s, c, len(ms.items), ms.mission_type))

    # --- status --------------------------------------------------------------------------------------

    def status_line(self) -> str:
        """One line: mode, armed, altitude, position, simulated time, packet counters."""
        tm = self.telemetry()
        n, e, d = tm.pos_ned_m
        c = self.counters()
        bad = c["bad_crc"] + c["truncated"] + c["unknown_messages"]
        return (f"{tm.mode.name:<12} {'ARMED' if tm.armed else 'disarmed':<8} alt {-d:6.1f} m  "
                f"N {n:7.1f} E {e:7.1f}  t {tm.time_usec / 1e6:7.1f} s  "
                f"rx {c['packets']} bad {bad} junk {c['junk_bytes']}B rej {c['rejected_setpoints']} "
                f"unk-cmd {c['unknown_commands']}")


# --- tables of handlers -----------------------------------------------------------------------------------

MavlinkVehicle._HANDLERS = {
    "HEARTBEAT": MavlinkVehicle._h_heartbeat,
    "PARAM_REQUEST_LIST": MavlinkVehicle._h_param_request_list,
    "PARAM_REQUEST_READ": MavlinkVehicle._h_param_request_read,
    "PARAM_SET": MavlinkVehicle._h_param_set,
    "REQUEST_DATA_STREAM": MavlinkVehicle._h_request_data_stream,
    "COMMAND_LONG": MavlinkVehicle._h_command_long,
    "COMMAND_INT": MavlinkVehicle._h_command_int,
    "SET_MODE": MavlinkVehicle._h_set_mode,
    "SET_ATTITUDE_TARGET": MavlinkVehicle._h_set_attitude_target,
    "SET_POSITION_TARGET_LOCAL_NED": MavlinkVehicle._h_set_position_target_local_ned,
    "SET_POSITION_TARGET_GLOBAL_INT": MavlinkVehicle._h_set_position_target_global_int,
    "RC_CHANNELS_OVERRIDE": MavlinkVehicle._h_rc_channels_override,
    "TIMESYNC": MavlinkVehicle._h_timesync,
    "MISSION_COUNT": MavlinkVehicle._h_mission_count,
    "MISSION_ITEM_INT": MavlinkVehicle._h_mission_item_int,
    "MISSION_ITEM": MavlinkVehicle._h_mission_item,
    "MISSION_REQUEST_LIST": MavlinkVehicle._h_mission_request_list,
    "MISSION_REQUEST_INT": MavlinkVehicle._h_mission_request_int,
    "MISSION_REQUEST": MavlinkVehicle._h_mission_request,
    "MISSION_ACK": MavlinkVehicle._h_mission_ack,
    "MISSION_CLEAR_ALL": MavlinkVehicle._h_mission_clear_all,
}

MavlinkVehicle._BUILDERS = {
    M.MAVLINK_MSG_ID_SYS_STATUS: MavlinkVehicle._sys_status,
    M.MAVLINK_MSG_ID_SYSTEM_TIME: MavlinkVehicle._system_time,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: MavlinkVehicle._gps_raw_int,
    M.MAVLINK_MSG_ID_ATTITUDE: MavlinkVehicle._attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: MavlinkVehicle._attitude_quaternion,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: MavlinkVehicle._local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: MavlinkVehicle._global_position_int,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: MavlinkVehicle._servo_output_raw,
    M.MAVLINK_MSG_ID_RC_CHANNELS: MavlinkVehicle._rc_channels,
    M.MAVLINK_MSG_ID_MISSION_CURRENT: MavlinkVehicle._mission_current,
    M.MAVLINK_MSG_ID_VFR_HUD: MavlinkVehicle._vfr_hud,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: MavlinkVehicle._attitude_target,
    M.MAVLINK_MSG_ID_BATTERY_STATUS: MavlinkVehicle._battery_status,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: MavlinkVehicle._autopilot_version,
    M.MAVLINK_MSG_ID_FENCE_STATUS: MavlinkVehicle._fence_status,
    M.MAVLINK_MSG_ID_EKF_STATUS_REPORT: MavlinkVehicle._ekf_status,
    M.MAVLINK_MSG_ID_HOME_POSITION: MavlinkVehicle._home_or_none,
    M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: MavlinkVehicle._gps_global_origin,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: MavlinkVehicle._extended_sys_state,
}

MavlinkVehicle._COMMANDS = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: MavlinkVehicle._cmd_arm_disarm,
    M.MAV_CMD_DO_SET_MODE: MavlinkVehicle._cmd_do_set_mode,
    M.MAV_CMD_NAV_TAKEOFF: MavlinkVehicle._cmd_takeoff,
    M.MAV_CMD_NAV_LAND: MavlinkVehicle._cmd_land,
    M.MAV_CMD_NAV_RETURN_TO_LAUNCH: MavlinkVehicle._cmd_rtl,
    M.MAV_CMD_NAV_LOITER_UNLIM: MavlinkVehicle._cmd_loiter_unlim,
    M.MAV_CMD_MISSION_START: MavlinkVehicle._cmd_mission_start,
    M.MAV_CMD_SET_MESSAGE_INTERVAL: MavlinkVehicle._cmd_set_message_interval,
    M.MAV_CMD_GET_MESSAGE_INTERVAL: MavlinkVehicle._cmd_get_message_interval,
    M.MAV_CMD_REQUEST_MESSAGE: MavlinkVehicle._cmd_request_message,
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: MavlinkVehicle._cmd_autopilot_capabilities,
    M.MAV_CMD_GET_HOME_POSITION: MavlinkVehicle._cmd_get_home,
    M.MAV_CMD_DO_SET_HOME: MavlinkVehicle._cmd_set_home,
    M.MAV_CMD_DO_FENCE_ENABLE: MavlinkVehicle._cmd_fence_enable,
    M.MAV_CMD_DO_CHANGE_SPEED: MavlinkVehicle._cmd_change_speed,
    M.MAV_CMD_CONDITION_YAW: MavlinkVehicle._cmd_condition_yaw,
    M.MAV_CMD_DO_FLIGHTTERMINATION: MavlinkVehicle._cmd_flight_termination,
    M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: MavlinkVehicle._cmd_reboot,
    M.MAV_CMD_DO_SEND_BANNER: MavlinkVehicle._cmd_send_banner,
    M.MAV_CMD_DO_REPOSITION: MavlinkVehicle._cmd_reposition,
}


# --- fast packing of the high-rate messages -----------------------------------------------------------

_ATTITUDE = struct.Struct("<Iffffff")
_LOCAL_POSITION_NED = struct.Struct("<Iffffff")
_ATTITUDE_QUATERNION = struct.Struct("<I" + "f" * 11)  # ..., repr_offset_q[4] (an extension)
_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def pack_v2(mav, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
    """A MAVLink 2 packet (unsigned) as pymavlink's ``MAVLink_message.pack`` builds it, for a
    payload already in wire order: trailing zero bytes trimmed, header with ``mav``'s sequence
    number and ids, X.25 CRC with the message's CRC extra.  Byte-identical to pymavlink (tested);
    used for the messages sent at every frame.  The caller advances ``mav.seq``."""
    n = len(payload)
    while n > 1 and payload[n - 1] == 0:
        n -= 1
    head = _HEADER_V2.pack(0xFD, n, 0, 0, mav.seq, mav.srcSystem, mav.srcComponent, msg_id & 0xFFFF, msg_id >> 16)
    body = head + payload[:n]
    crc = mavlink2.x25crc(body[1:])
    crc.accumulate(bytes((crc_extra,)))
    return body + _CRC.pack(crc.crc)


# --- setpoint parsing (pure) -------------------------------------------------------------------------------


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
        if not _finite(*rates):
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
        if not _finite(x, y, z):
            return None
        x, y = rot(x, y)
        if offset:
            pn, pe, pd = vehicle.position_ned_m()
            x, y, z = x + pn, y + pe, z + pd
        pos = (x, y, z)
    if not vel_i:
        vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
        if not _finite(vx, vy, vz) or math.hypot(vx, vy, vz) > 100.0:
            return None
        vx, vy = rot(vx, vy)
        vel = (vx, vy, vz)
    if not acc_i:
        ax, ay, az = float(msg.afx), float(msg.afy), float(msg.afz)
        if not _finite(ax, ay, az) or math.hypot(ax, ay, az) > 100.0:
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
        if not _finite(*v) or math.hypot(*v) > 100.0:
            return None
        vel = v
    if not acc_i:
        a = (float(msg.afx), float(msg.afy), float(msg.afz))
        if not _finite(*a) or math.hypot(*a) > 100.0:
            return None
        acc = a
    yf = _yaw_fields(msg, mask, None)
    if yf is None:
        return None
    return PvaSetpoint(pos, vel, acc, yf[0], yf[1])


# --- fences from mission items (pure) ------------------------------------------------------------------------


def _fence_item_error(item: MissionItem) -> int | None:
    """A MAV_MISSION_RESULT for a fence item that cannot be accepted, else None."""
    if item.command not in FENCE_COMMANDS:
        return M.MAV_MISSION_UNSUPPORTED
    if not _finite(item.param1, item.z):
        return M.MAV_MISSION_INVALID_PARAM1
    if abs(item.x) > 900000000:
        return M.MAV_MISSION_INVALID_PARAM5_X
    if abs(item.y) > 1800000000:
        return M.MAV_MISSION_INVALID_PARAM6_Y
    if item.command in (CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION) and not item.param1 > 0.0:
        return M.MAV_MISSION_INVALID_PARAM1
    if item.command in (CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION) and not item.param1 >= 3.0:
        return M.MAV_MISSION_INVALID_PARAM1
    return None


def fence_zones_from_items(items: list[MissionItem], origin: GeodeticPoint) -> FenceZones:
    """The zones of a fence upload (ValueError if the polygons' vertex counts do not add up)."""
    circles, polygons, ret = [], [], None
    i = 0

    def ne(it: MissionItem) -> tuple[float, float]:
        n, e, _ = ned_from_geodetic(GeodeticPoint(it.x / 1e7, it.y / 1e7, origin.alt_m), origin)
        return float(n), float(e)

    while i < len(items):
        it = items[i]
        if it.command in (CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION):
            n, e = ne(it)
            circles.append(FenceCircle(n, e, float(it.param1), it.command == CMD_CIRCLE_INCLUSION))
            i += 1
        elif it.command in (CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION):
            count = int(it.param1)
            group = items[i : i + count]
            if len(group) != count or any(g.command != it.command or int(g.param1) != count for g in group):
                raise ValueError(f"fence item {i}: polygon of {count} vertices is not {count} consecutive vertices")
            polygons.append(FencePolygon(tuple(ne(g) for g in group), it.command == CMD_POLY_INCLUSION))
            i += count
        elif it.command == CMD_RETURN_POINT:
            ret = ne(it)
            i += 1
        else:
            raise ValueError(f"fence item {i}: command {it.command} is not a fence command")
    return FenceZones(tuple(circles), tuple(polygons), ret, tuple(items))
