"""The companion's side of MAVLink, sans-I/O: bytes in, events out; requests in, bytes out.

:class:`MavlinkSession` owns no socket and no clock (h11-style).  ``receive(data)`` parses bytes
from the autopilot link with pymavlink's MAVLink 2 codec and returns :mod:`events <Event>`; the
``encode_*`` methods return the bytes of the messages the companion sends.  Bad packets (wrong
CRC, truncated, garbage) are dropped and counted, and so are messages whose numbers no autopilot
sends (a non-finite position, velocity, home or parameter value, a quaternion not of unit norm,
a home outside latitude/longitude's range): no event carries a NaN; messages from other systems or components (a
ground station, a camera) are ignored and counted, except a COMMAND_LONG / COMMAND_INT addressed
to the companion itself (its system, component 191), which is a :class:`GcsCommand` event
(answered with :meth:`MavlinkSession.encode_command_ack`), and those a ``_other_<TYPE>`` handler
reads (another vehicle's GLOBAL_POSITION_INT: a :class:`Traffic` event, as is an ADSB_VEHICLE the
autopilot relays).  The autopilot is the first system whose
HEARTBEAT names a real autopilot (not a GCS, not an onboard computer); from then on only its
autopilot component is listened to.

Sequence gaps and signing
-------------------------
Every sender's packets are counted with the gaps in their header sequence numbers
(:class:`SequenceCounter`: loss overall and over the last 200 packets).  With a
:class:`~flowpilot.signing.SigningState` the session signs every message it encodes and refuses
what the signing rules refuse (unsigned, wrongly signed, replayed, stale: each counted in
:class:`LinkCounters`, heartbeats claiming to be the autopilot once more as spoofed); a refused
packet makes no event and counts in no sequence.  The signing timestamps come from
``clock_unix_s`` (``time.time`` unless given).

Telemetry samples
-----------------
The control loop runs once per :class:`Sample`: the autopilot's LOCAL_POSITION_NED (position and
velocity, NED metres from the EKF origin) paired with its ATTITUDE_QUATERNION (attitude FRD->NED
and FRD body rates) nearest to it in the autopilot's time (:class:`StreamPairer`).  One position
message gives one sample, whatever the offset between the two streams (the autopilot schedules
them independently: ArduPilot in the same or the next 400 Hz loop, PX4 anywhere within a
period), and no instant is emitted twice.

Mode changes
------------
ArduCopter sends HEARTBEAT at the rate asked for (MAV_CMD_SET_MESSAGE_INTERVAL).  PX4 refuses a
heartbeat rate (its ``set_message_interval`` fails for HEARTBEAT: COMMAND_ACK result 4) and keeps
it at 1 Hz, but PX4 1.15 streams CURRENT_MODE (the development dialect's message 436), which it
sends whenever ``vehicle_status`` is published (on every change of ``nav_state``, and at least
twice a second), at most at the rate asked for.  A CURRENT_MODE whose custom mode differs from the
last one known becomes a :class:`Heartbeat` event (``source`` "CURRENT_MODE", with the armed state
and flags of the last HEARTBEAT), so the app sees a mode change within one message interval on
both autopilots.

Mission transfers
-----------------
MISSION_COUNT, MISSION_ITEM(_INT), MISSION_REQUEST(_INT) and MISSION_ACK become the events of
:mod:`companion.mavlink.mission_protocol` (a MISSION_ITEM's float position in 1e-7 degrees, as
MISSION_ITEM_INT's; one outside latitude/longitude's range dropped and counted), and
:meth:`MavlinkSession.encode_mission` encodes that module's requests.

Modes are named as pymavlink names them (ArduCopter: ``mavutil.mode_mapping_acm``; PX4:
``mavutil.px4_map`` / ``interpret_px4_mode``).
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field, replace
from typing import Callable

import numpy as np
from pymavlink import mavutil
# the 'all' dialect: ardupilotmega's messages (same ids and CRCs) and the development dialect's
# CURRENT_MODE, which PX4 1.15 sends
from pymavlink.dialects.v20 import all as mavlink

from companion.mavlink import mission_protocol as mp
from flowpilot.signing import SigningState, count_refusal, timestamp_from_unix

COMPANION_COMPONENT = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
# what the signing specification lets through unsigned: a radio's own reports, injected without the key
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO})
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
    source: str = "HEARTBEAT"  # or "CURRENT_MODE" (PX4: a mode change seen before the next heartbeat)


@dataclass(frozen=True)
class Sample:
    """One instant of the vehicle: NED position (m) and velocity (m/s) from the EKF origin,
    attitude FRD->NED (w, x, y, z) and FRD body rates (rad/s); ``time_boot_ms`` the autopilot's."""

    time_boot_ms: int
    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    quat_ned_frd: np.ndarray
    rate_frd_rad_s: np.ndarray
    received_s: float = 0.0  # time.perf_counter() when the message completing it was received
    attitude_time_boot_ms: int = -1  # the ATTITUDE_QUATERNION's own time (the pairing's choice)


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


@dataclass(frozen=True)
class PrearmStatus:
    """SYS_STATUS's pre-arm check (MAV_SYS_STATUS_PREARM_CHECK): ``ok`` True when the autopilot
    reports its pre-arm checks passing, False when failing, None when it does not report the
    bit.  ArduPilot and PX4 both report it; PX4 refuses to arm ("Resolve system health failures
    first") for some seconds after its estimate arrives, while the bit is clear."""

    ok: bool | None


def prearm_status(present: int, health: int) -> PrearmStatus:
    bit = mavlink.MAV_SYS_STATUS_PREARM_CHECK
    return PrearmStatus(bool(health & bit) if present & bit else None)


@dataclass(frozen=True)
class Traffic:
    """Another vehicle's position report: by ``system_id`` (its own GLOBAL_POSITION_INT) or by
    ``icao_address`` (an ADSB_VEHICLE the autopilot relays); WGS-84 degrees, NED velocity m/s."""

    lat_deg: float
    lon_deg: float
    vel_north_m_s: float
    vel_east_m_s: float
    system_id: int | None = None
    icao_address: int | None = None


@dataclass(frozen=True)
class GcsCommand:
    """A COMMAND_LONG or COMMAND_INT addressed to the companion (its system, component 191), from a
    ground station (forwarded by the autopilot) or the autopilot itself: the seven params as sent
    (COMMAND_INT's x and y are the integers, ``frame`` its MAV_FRAME; COMMAND_LONG: ``frame`` None),
    and who sent it (the COMMAND_ACK goes back there)."""

    command: int
    params: tuple[float, ...]
    frame: int | None
    source_system: int
    source_component: int


Event = Traffic | Heartbeat | Sample | CommandAck | GcsCommand | ParamValue | StatusText | HomePosition | GpsStatus | LandedState | PrearmStatus


@dataclass
class LinkCounters:
    """What the session has seen: messages accepted from the autopilot, bad packets dropped,
    messages ignored (other systems or components), messages sent; with a signing key, the
    messages refused by the signing rules (:mod:`flowpilot.signing`), each kind on its own, and
    among them the heartbeats that claimed to be the autopilot (or, before it is known, any
    autopilot)."""

    received: int = 0
    bad_packets: int = 0
    ignored: int = 0
    sent: int = 0
    samples: int = 0
    samples_skipped: int = 0  # samples superseded by a newer one before the app took them
    unsigned_refused: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_signature: int = 0
    spoofed_heartbeats: int = 0
    signed_unchecked: int = 0  # signed messages taken without a key (the autopilot signs, the companion does not)

    @property
    def signing_refused(self) -> int:
        return self.unsigned_refused + self.bad_signature + self.replayed + self.stale_signature


# --- sequence gaps ----------------------------------------------------------------------------------


@dataclass
class SequenceStats:
    """One sender's packets, from the MAVLink header's sequence number (one counter per sender,
    modulo 256): ``received`` packets, ``lost`` (the gaps), ``duplicates`` (the same number again)
    and ``late`` (a number a little behind the newest: it arrived out of order, and fills a gap
    counted before).  ``window`` holds, for the last ``WINDOW`` packets, the gap before each."""

    WINDOW = 200  # packets (at 100 packets/s: the last 2 s)
    LATE = 32  # a number at most this far behind the newest is late, not a jump ahead

    received: int = 0
    lost: int = 0
    duplicates: int = 0
    late: int = 0
    last_seq: int | None = None
    window: collections.deque = field(default_factory=lambda: collections.deque(maxlen=SequenceStats.WINDOW))

    def push(self, seq: int) -> None:
        if self.last_seq is None:
            self.received, self.last_seq = 1, seq
            self.window.append(0)
            return
        ahead = (seq - self.last_seq) % 256
        if ahead == 0:
            self.duplicates += 1
            return
        self.received += 1
        if ahead > 256 - self.LATE:
            self.late += 1
            if self.lost > 0:  # it was counted lost when the ones after it came
                self.lost -= 1
                for i in range(len(self.window) - 1, -1, -1):
                    if self.window[i] > 0:
                        self.window[i] -= 1
                        break
            self.window.append(0)
            return
        self.lost += ahead - 1
        self.window.append(ahead - 1)
        self.last_seq = seq

    @staticmethod
    def _quality(received: int, lost: int) -> float | None:
        return received / (received + lost) if received + lost else None

    @property
    def quality(self) -> float | None:
        """received / (received + lost) since the first packet."""
        return self._quality(self.received, self.lost)

    @property
    def recent_quality(self) -> float | None:
        """received / (received + lost) over the last WINDOW packets."""
        return self._quality(len(self.window), sum(self.window))

    def summary(self) -> dict:
        q, r = self.quality, self.recent_quality
        return {"received": self.received, "lost": self.lost, "duplicates": self.duplicates, "late": self.late,
                "loss_pct": None if q is None else round(100.0 * (1.0 - q), 2),
                "recent_loss_pct": None if r is None else round(100.0 * (1.0 - r), 2)}


class SequenceCounter:
    """:class:`SequenceStats` per sender, (system id, component id) (pure: feed it headers)."""

    def __init__(self) -> None:
        self.senders: dict[tuple[int, int], SequenceStats] = {}

    def push(self, system: int, component: int, seq: int) -> SequenceStats:
        stats = self.senders.get((system, component))
        if stats is None:
            stats = self.senders[(system, component)] = SequenceStats()
        stats.push(seq)
        return stats

    def summary(self) -> dict[str, dict]:
        """{"SYSTEM:COMPONENT": SequenceStats.summary()}, the senders in order of id."""
        return {f"{s}:{c}": self.senders[(s, c)].summary() for s, c in sorted(self.senders)}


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


def current_mode_heartbeat(last: Heartbeat | None, custom_mode: int, keep=lambda hb: hb) -> Heartbeat | None:
    """The Heartbeat a CURRENT_MODE implies: the last heartbeat with this custom mode, when the mode
    differs from the last known one (None otherwise, or before any heartbeat); `keep` is given it."""
    if last is None or last.firmware != "px4" or int(custom_mode) == last.custom_mode:
        return None
    return keep(replace(last, custom_mode=int(custom_mode), source="CURRENT_MODE",
                        mode=mode_name(last.firmware, last.base_mode, int(custom_mode))))


# --- pairing the two telemetry streams --------------------------------------------------------------


@dataclass(frozen=True)
class _Stamped:
    time_boot_ms: int
    values: tuple
    received_s: float


class StreamPairer:
    """Pairs each LOCAL_POSITION_NED with the ATTITUDE_QUATERNION nearest to it in the
    autopilot's time, whatever the offset between the two streams (pure: no clock, no I/O).

    The two streams are scheduled independently by the autopilot, so their ``time_boot_ms`` may
    differ by anything from 0 to a whole period (PX4 boots where they are 8-12 ms apart at 50 Hz
    are common).  Each position message gives at most one :class:`Sample`, stamped with the
    position's time:

    * its attitude is the one nearest in time among those received (ties: the earlier), if it
      is within ``max_gap_ms`` (0.75 of the position period, the lower quartile of the stream's
      intervals, which lost messages do not lengthen; 20 ms until known) of the position: never
      across a gap in either stream;
    * the sample is emitted as soon as no closer attitude can still come: at once when an
      attitude at or after the position's time is known, or when the previous attitude is near
      enough and at least as close as the next one is expected to be (previous attitude + the
      attitude period); otherwise it waits for the next attitude, or is emitted with the best one
      known when the next position arrives first;
    * a position not newer than the last one paired (a duplicate, or one arriving late out of
      order) gives nothing, so no instant is emitted twice and time never runs backwards.

    ``push_position`` / ``push_attitude`` return the samples they complete (zero or one, or two
    when a waiting position is flushed by the next).  ``received_s`` of a sample is the receipt
    time of the message that completed it.
    """

    DEFAULT_PERIOD_MS = 20.0
    _KEEP = 8  # attitudes kept (at 50 Hz: 160 ms)

    def __init__(self) -> None:
        self._atts: list[_Stamped] = []  # sorted by time_boot_ms
        self._waiting: _Stamped | None = None  # a position waiting for a closer attitude
        self._last_pos_ms: int | None = None  # the newest position seen (for the period)
        self._last_paired_ms = -1  # the newest position paired or given up
        self.pos_period_ms = self.DEFAULT_PERIOD_MS
        self.att_period_ms = self.DEFAULT_PERIOD_MS
        self._pos_intervals: list[float] = []
        self._att_intervals: list[float] = []

    @staticmethod
    def _period(intervals: list, interval_ms: float) -> float:
        """The stream's period: the lower quartile of its last 9 intervals between messages
        (intervals outside 2..500 ms are duplicates or outages, not the period).  A lost message
        only lengthens an interval, so a low quantile keeps the period while up to three quarters
        of them are lost; the median took 40 ms for 20 on a link losing a fifth, and then gave up
        positions whose attitude was still coming."""
        if 2.0 <= interval_ms <= 500.0:
            intervals.append(interval_ms)
            del intervals[:-9]
        return float(np.percentile(intervals, 25)) if intervals else StreamPairer.DEFAULT_PERIOD_MS

    @property
    def max_gap_ms(self) -> float:
        return 0.75 * self.pos_period_ms

    def push_attitude(self, time_boot_ms: int, values: tuple, received_s: float) -> list:
        atts = self._atts
        if atts and any(a.time_boot_ms == time_boot_ms for a in atts):
            return []  # a duplicate
        if atts and time_boot_ms > atts[-1].time_boot_ms:
            self.att_period_ms = self._period(self._att_intervals, time_boot_ms - atts[-1].time_boot_ms)
        atts.append(_Stamped(time_boot_ms, values, received_s))
        atts.sort(key=lambda a: a.time_boot_ms)
        del atts[:-self._KEEP]
        pos = self._waiting
        if pos is None:
            return []
        if time_boot_ms >= pos.time_boot_ms or self._can_decide(pos):
            self._waiting = None
            return self._pair(pos, received_s)
        return []

    def push_position(self, time_boot_ms: int, values: tuple, received_s: float) -> list:
        if self._last_pos_ms is not None and time_boot_ms > self._last_pos_ms:
            self.pos_period_ms = self._period(self._pos_intervals, time_boot_ms - self._last_pos_ms)
        self._last_pos_ms = time_boot_ms if self._last_pos_ms is None else max(self._last_pos_ms, time_boot_ms)
        out = []
        if self._waiting is not None:
            if time_boot_ms <= self._waiting.time_boot_ms:
                return []  # older than the one waiting: too late
            out += self._pair(self._waiting, self._waiting.received_s)  # the best attitude it can still get
            self._waiting = None
        if time_boot_ms <= self._last_paired_ms:
            return out
        pos = _Stamped(time_boot_ms, values, received_s)
        if self._can_decide(pos):
            out += self._pair(pos, received_s)
        else:
            self._waiting = pos
        return out

    def _neighbours(self, t: int) -> tuple[_Stamped | None, _Stamped | None]:
        before = after = None
        for a in self._atts:
            if a.time_boot_ms < t:
                before = a
            else:
                after = a
                break
        return before, after

    def _can_decide(self, pos: _Stamped) -> bool:
        before, after = self._neighbours(pos.time_boot_ms)
        if after is not None:
            return True
        if before is None or pos.time_boot_ms - before.time_boot_ms > self.max_gap_ms:
            return False  # nothing near enough yet: wait for the next attitude (or position)
        expected_next = before.time_boot_ms + self.att_period_ms
        return pos.time_boot_ms - before.time_boot_ms <= expected_next - pos.time_boot_ms

    def _pair(self, pos: _Stamped, received_s: float) -> list:
        self._last_paired_ms = max(self._last_paired_ms, pos.time_boot_ms)
        before, after = self._neighbours(pos.time_boot_ms)
        candidates = [a for a in (before, after) if a is not None]
        if not candidates:
            return []
        att = min(candidates, key=lambda a: abs(a.time_boot_ms - pos.time_boot_ms))
        if abs(att.time_boot_ms - pos.time_boot_ms) > self.max_gap_ms:
            return []
        p, q = pos.values, att.values
        return [Sample(
            time_boot_ms=pos.time_boot_ms,
            pos_ned_m=np.array(p[:3]),
            vel_ned_m_s=np.array(p[3:6]),
            quat_ned_frd=np.array(q[:4]),
            rate_frd_rad_s=np.array(q[4:7]),
            received_s=max(received_s, pos.received_s, att.received_s),
            attitude_time_boot_ms=att.time_boot_ms,
        )]


# --- the session ----------------------------------------------------------------------------------


class MavlinkSession:
    """See the module docstring.  ``system_id`` is the companion's own (default: the autopilot's,
    learned from its heartbeat, as a companion on the same vehicle is); its component is
    MAV_COMP_ID_ONBOARD_COMPUTER (191)."""

    def __init__(self, system_id: int | None = None, component_id: int = COMPANION_COMPONENT,
                 signing: SigningState | None = None, clock_unix_s: Callable[[], float] = time.time) -> None:
        self._mav = mavlink.MAVLink(None, srcSystem=system_id or 255, srcComponent=component_id)
        self.signing = signing  # with a key: sign what is sent, refuse what the rules refuse
        self._clock_unix_s = clock_unix_s  # the signing timestamps' clock (only with a key)
        self.sequences = SequenceCounter()  # every sender's sequence gaps
        self._mav.robust_parsing = True
        self._own_system_fixed = system_id is not None
        self.target_system: int | None = None
        self.target_component: int | None = None
        self.firmware: str = "other"
        self.counters = LinkCounters()
        self.seen: dict[str, int] = {}  # messages accepted from the autopilot, by type (preflight says what is missing)
        self.pairer = StreamPairer()
        self._last_heartbeat: Heartbeat | None = None
        self._received_s = 0.0
        self.raw_in: list[bytes] = []  # the packets accepted or ignored since take_raw(): for the tlog

    # --- input --------------------------------------------------------------------------------

    def receive(self, data: bytes, received_s: float | None = None, datagram: bool = False) -> list[Event]:
        """Parse bytes from the link; return the events they carry (possibly none).  `received_s`:
        when the bytes arrived (time.perf_counter(); the socket's own timestamp where the
        transport has one), else now.  With `datagram` the bytes are one whole UDP datagram: a
        packet left incomplete at its end (a damaged length byte, a datagram cut short) is counted
        and dropped, not completed with the next datagram's bytes (which would lose those too)."""
        events: list[Event] = []
        self._received_s = time.perf_counter() if received_s is None else received_s
        try:
            messages = self._mav.parse_buffer(data) or []
        except mavlink.MAVError:
            self.counters.bad_packets += 1
            messages = []
        if datagram and self._mav.buf_len() > 0:
            self.counters.bad_packets += 1
            self._mav.buf = bytearray()
            self._mav.buf_index = 0
            self._mav.expected_length = mavlink.HEADER_LEN_V1 + 2
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                self.counters.bad_packets += 1
                continue
            raw = bytes(msg.get_msgbuf())
            if self.signing is not None and not self._signature_ok(msg, raw):
                continue
            if self.signing is None and raw[0] == 0xFD and raw[2] & 0x01:
                self.counters.signed_unchecked += 1
            self.sequences.push(msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq())
            self.raw_in.append(raw)
            event = self._accept(msg)
            if isinstance(event, list):
                events.extend(event)
            elif event is not None:
                events.append(event)
        return events

    def signing_now(self) -> int:
        return timestamp_from_unix(self._clock_unix_s())

    def _signature_ok(self, msg, raw: bytes) -> bool:
        """The signing rules' verdict on one message; a refusal is counted by kind (and as a
        spoofed heartbeat when it is a HEARTBEAT claiming to be the autopilot)."""
        verdict = self.signing.check(raw, msg.get_msgId() in UNSIGNED_ALLOWED, self.signing_now())
        if verdict.ok:
            return True
        c = self.counters
        count_refusal(c, verdict)
        if msg.get_type() == "HEARTBEAT":
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if (src == (self.target_system, self.target_component) if self.target_system is not None
                    else msg.type not in _NOT_AUTOPILOTS):
                c.spoofed_heartbeats += 1
        return False

    def link_quality(self) -> dict[str, dict]:
        """Every sender's packets and sequence gaps (:meth:`SequenceCounter.summary`)."""
        return self.sequences.summary()

    def autopilot_quality(self) -> SequenceStats | None:
        """The autopilot component's sequence statistics (None before it is known)."""
        if self.target_system is None:
            return None
        return self.sequences.senders.get((self.target_system, self.target_component))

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
            other = getattr(self, "_other_" + kind, None)
            if other is not None:  # what other systems may tell the companion (a handler per type)
                return other(msg)
            self.counters.ignored += 1
            return None
        self.counters.received += 1
        self.seen[kind] = self.seen.get(kind, 0) + 1
        handler = getattr(self, "_on_" + kind, None)
        return handler(msg) if handler is not None else None

    def _on_HEARTBEAT(self, msg) -> Event:
        return self._remember(Heartbeat(
            firmware=self.firmware,
            mode=mode_name(self.firmware, msg.base_mode, msg.custom_mode),
            armed=bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
            system_status=msg.system_status,
            custom_mode=msg.custom_mode,
            base_mode=msg.base_mode,
        ))

    def _on_LOCAL_POSITION_NED(self, msg) -> list[Sample]:
        values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
        if not all(math.isfinite(v) for v in values):
            self.counters.bad_packets += 1
            return []
        return self._count(self.pairer.push_position(msg.time_boot_ms, values, self._received_s))

    def _on_ATTITUDE_QUATERNION(self, msg) -> list[Sample]:
        values = (msg.q1, msg.q2, msg.q3, msg.q4, msg.rollspeed, msg.pitchspeed, msg.yawspeed)
        if not all(math.isfinite(v) for v in values) or abs(math.hypot(*values[:4]) - 1.0) > 0.01:
            self.counters.bad_packets += 1
            return []
        return self._count(self.pairer.push_attitude(msg.time_boot_ms, values, self._received_s))

    def _count(self, samples: list[Sample]) -> list[Sample]:
        self.counters.samples += len(samples)
        return samples

    def _on_CURRENT_MODE(self, msg) -> Event | None:
        """PX4's CURRENT_MODE: a Heartbeat event when it shows a mode the last heartbeat did not."""
        return current_mode_heartbeat(self._last_heartbeat, msg.custom_mode, self._remember)

    def _remember(self, hb: Heartbeat) -> Heartbeat:
        self._last_heartbeat = hb
        return hb

    def _command_for_us(self, msg, params: tuple, frame: int | None) -> GcsCommand | None:
        """A command addressed to the companion itself (its system and component) becomes an
        event; addressed to the autopilot or broadcast (component 0) it is the autopilot's to
        answer (PX4 flies its own Orbit on a DO_ORBIT for it): ignored and counted."""
        if msg.target_system != self._mav.srcSystem or msg.target_component != self._mav.srcComponent:
            self.counters.ignored += 1
            return None
        if not all(math.isfinite(p) or math.isnan(p) for p in params):  # an infinity: a broken sender
            self.counters.bad_packets += 1
            return None
        return GcsCommand(msg.command, params, frame, msg.get_srcSystem(), msg.get_srcComponent())

    def _other_COMMAND_LONG(self, msg) -> GcsCommand | None:
        return self._command_for_us(msg, (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                                          msg.param7), None)

    def _other_COMMAND_INT(self, msg) -> GcsCommand | None:
        return self._command_for_us(msg, (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y),
                                          msg.z), msg.frame)

    _on_COMMAND_LONG = _other_COMMAND_LONG  # the autopilot's own commands for the companion
    _on_COMMAND_INT = _other_COMMAND_INT

    def _on_COMMAND_ACK(self, msg) -> Event:
        return CommandAck(msg.command, msg.result)

    def _on_PARAM_VALUE(self, msg) -> Event | None:
        if not math.isfinite(msg.param_value):  # no parameter holds NaN: a broken sender
            self.counters.bad_packets += 1
            return None
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        return ParamValue(name.rstrip("\x00"), float(msg.param_value))

    def _on_STATUSTEXT(self, msg) -> Event:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
        return StatusText(msg.severity, text.rstrip("\x00"))

    def _on_HOME_POSITION(self, msg) -> Event | None:
        lat, lon = msg.latitude * 1e-7, msg.longitude * 1e-7
        local = (msg.x, msg.y, msg.z)
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and all(math.isfinite(v) for v in local)):
            self.counters.bad_packets += 1  # every sample is taken relative to it: never a NaN home
            return None
        return HomePosition(lat, lon, msg.altitude * 1e-3, np.array(local))

    def _on_GPS_RAW_INT(self, msg) -> Event:
        return GpsStatus(msg.fix_type, msg.satellites_visible)

    def _on_EXTENDED_SYS_STATE(self, msg) -> Event:
        return LandedState(msg.landed_state)

    def _on_SYS_STATUS(self, msg) -> Event:
        return prearm_status(msg.onboard_control_sensors_present, msg.onboard_control_sensors_health)

    def _on_ADSB_VEHICLE(self, msg) -> Event | None:
        """Traffic the autopilot relays (ArduPilot's AP_ADSB): degE7, course cdeg, speed cm/s;
        only with valid coordinates, heading and velocity."""
        if msg.flags & 13 != 13:  # ADSB_FLAGS_VALID_COORDS | VALID_HEADING | VALID_VELOCITY
            return None
        course, speed = math.radians(msg.heading * 0.01), msg.hor_velocity * 0.01
        return Traffic(msg.lat * 1e-7, msg.lon * 1e-7, speed * math.cos(course), speed * math.sin(course),
                       icao_address=msg.ICAO_address)

    def _other_GLOBAL_POSITION_INT(self, msg) -> Event:
        """Another system's own position (degE7) and NED velocity (cm/s)."""
        return Traffic(msg.lat * 1e-7, msg.lon * 1e-7, msg.vx * 0.01, msg.vy * 0.01, system_id=msg.get_srcSystem())

    # the mission protocol's answers (companion.mavlink.mission_protocol runs the transfers)

    def _on_MISSION_COUNT(self, msg) -> Event:
        return mp.MissionCountIn(msg.count, msg.mission_type)

    def _on_MISSION_ITEM_INT(self, msg) -> Event:
        return mp.MissionItemIn(msg.seq, mp.Item(msg.command, msg.frame, msg.param1, msg.param2, msg.param3, msg.param4,
                                                 msg.x, msg.y, msg.z), msg.mission_type)

    def _on_MISSION_ITEM(self, msg) -> Event | None:
        if not (abs(msg.x) <= 90.0 and abs(msg.y) <= 180.0):  # NaN too: no item holds one
            self.counters.bad_packets += 1
            return None
        return mp.MissionItemIn(msg.seq, mp.Item(msg.command, msg.frame, msg.param1, msg.param2, msg.param3, msg.param4,
                                                 int(round(msg.x * 1e7)), int(round(msg.y * 1e7)), msg.z), msg.mission_type)

    def _on_MISSION_REQUEST_INT(self, msg) -> Event:
        return mp.MissionRequestIn(msg.seq, msg.mission_type)

    _on_MISSION_REQUEST = _on_MISSION_REQUEST_INT  # ArduPilot asks for upload items with MISSION_REQUEST

    def _on_MISSION_ACK(self, msg) -> Event:
        return mp.MissionAckIn(msg.type, msg.mission_type)

    # --- output -------------------------------------------------------------------------------

    def _pack(self, msg) -> bytes:
        data = msg.pack(self._mav)
        if self.signing is not None:
            data = self.signing.sign(data, msg.crc_extra, self.signing_now())
        self._mav.seq = (self._mav.seq + 1) % 256
        self.counters.sent += 1
        return bytes(data)

    @property
    def _target(self) -> tuple[int, int]:
        return self.target_system or 1, self.target_component or 1

    def encode_mission(self, out) -> bytes:
        """One message of a mission transfer (:mod:`companion.mavlink.mission_protocol`)."""
        m, (ts, tc) = self._mav, self._target
        if isinstance(out, mp.RequestList):
            msg = m.mission_request_list_encode(ts, tc, out.mission_type)
        elif isinstance(out, mp.RequestItem):
            msg = m.mission_request_int_encode(ts, tc, out.seq, out.mission_type)
        elif isinstance(out, mp.Count):
            msg = m.mission_count_encode(ts, tc, out.count, out.mission_type)
        elif isinstance(out, mp.ItemOut):
            it = out.item
            msg = m.mission_item_int_encode(ts, tc, out.seq, it.frame, it.command, 0, 1, it.param1, it.param2,
                                            it.param3, it.param4, it.x, it.y, it.z, out.mission_type)
        elif isinstance(out, mp.Ack):
            msg = m.mission_ack_encode(ts, tc, out.result, out.mission_type)
        else:
            raise TypeError(f"not a mission protocol message: {out!r}")
        return self._pack(msg)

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

    def encode_command_ack(self, command: int, result: int, target_system: int, target_component: int) -> bytes:
        """COMMAND_ACK for a command received (:class:`GcsCommand`), to its sender."""
        return self._pack(self._mav.command_ack_encode(command, result, 0, 0, target_system, target_component))

    def encode_statustext(self, severity: int, text: str) -> bytes:
        """STATUSTEXT (the first 50 characters): what a ground station shows its operator."""
        return self._pack(self._mav.statustext_encode(severity, text.encode("ascii", "replace")[:50]))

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
        """MAV_CMD_NAV_TAKEOFF straight up from where the vehicle is, `altitude_m` as the firmware
        reads param 7 (the caller converts: ArduCopter above home, PX4 above mean sea level).

        PX4 (``Commander`` / ``Navigator``'s take-off) reads params 5 and 6 as the latitude and
        longitude to climb towards: NaN means "here", while 0, 0 is the point 0 N 0 E (PX4 accepts
        it, selects TAKEOFF and never climbs); param 4 (yaw) NaN keeps the heading.  ArduCopter's
        GUIDED take-off (``GCS_MAVLINK_Copter``, ``do_user_takeoff``) reads only param 7 (and
        param 3, 0 = the autopilot navigates horizontally); its COMMAND_LONG to COMMAND_INT
        conversion scales params 5 and 6 to integers, so they are sent as 0, not NaN."""
        nan = float("nan")
        if self.firmware == "px4":
            return self.encode_command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, altitude_m)
        return self.encode_command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, altitude_m)

    def encode_set_mode(self, name: str) -> bytes:
        """MAV_CMD_DO_SET_MODE for a mode named as pymavlink names it; KeyError if unknown."""
        if self.firmware == "px4":
            base, main, sub = mavutil.px4_map[name]
            return self.encode_command(mavlink.MAV_CMD_DO_SET_MODE, base, main, sub)
        number = {v: k for k, v in mavutil.mode_mapping_acm.items()}[name]
        return self.encode_command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def attitude_type_mask(self, with_rates: bool = True) -> int:
        """SET_ATTITUDE_TARGET's type_mask for this firmware.

        ArduCopter (``GCS_MAVLINK_Copter::handle_message_set_attitude_target`` ->
        ``ModeGuided::set_angle``) adds body rates that are not ignored to its shaped attitude
        target as angular-velocity feed-forward: type_mask 0 sends the law's rates that way.
        PX4 1.15 (``MavlinkReceiver::handle_message_set_attitude_target``) publishes the body
        rates as ``vehicle_rates_setpoint`` whenever roll *and* pitch rates are not ignored,
        *replacing* its attitude controller's output until the next attitude update, and uses a
        body yaw rate that is not ignored as the yaw feed-forward (``yaw_sp_move_rate``, an earth
        yaw rate).  So on PX4 all rates are ignored (type_mask 7, also what MAVSDK's offboard
        attitude API sends): the attitude controller alone turns the quaternion into rates."""
        if not with_rates or self.firmware != "ardupilot":
            return (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
                    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
                    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
        return 0

    def encode_attitude_target(
        self, time_boot_ms: int, quat_ned_frd, rate_frd_rad_s, thrust: float, with_rates: bool = True
    ) -> bytes:
        """SET_ATTITUDE_TARGET: attitude, body-rate feed-forward where the firmware treats it as
        such (:meth:`attitude_type_mask`; ignored rates are sent as 0) and thrust (a normalised
        thrust or, on ArduCopter without GUID_OPTIONS bit 3, a climb-rate demand)."""
        mask = self.attitude_type_mask(with_rates)
        q = [float(x) for x in quat_ned_frd]
        r = [float(x) for x in rate_frd_rad_s] if mask == 0 else [0.0, 0.0, 0.0]
        return self._pack(
            self._mav.set_attitude_target_encode(int(time_boot_ms) & 0xFFFFFFFF, *self._target, mask, q, *r, float(thrust))
        )

    def encode_position_hold_velocity(self, time_boot_ms: int, climb_m_s: float = 0.0) -> bytes:
        """SET_POSITION_TARGET_LOCAL_NED with a velocity of ``climb_m_s`` straight up (zero: brake;
        used on PX4 before OFFBOARD, and for a take-off flown in OFFBOARD)."""
        ignore = (
            mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
        )
        return self._pack(
            self._mav.set_position_target_local_ned_encode(
                int(time_boot_ms) & 0xFFFFFFFF, *self._target, mavlink.MAV_FRAME_LOCAL_NED, ignore,
                0, 0, 0, 0, 0, -float(climb_m_s), 0, 0, 0, 0, 0,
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
    prearm_ok: bool | None = None  # SYS_STATUS's pre-arm check; None where the autopilot does not report it
    sys_status_seen: bool = False  # whether a SYS_STATUS arrived (so prearm_ok is known)
    home: HomePosition | None = None
    params: dict = field(default_factory=dict)
    texts: list = field(default_factory=list)
    alerts: int = 0  # STATUSTEXTs of severity ERROR or worse so far (a refusal, a failure)
    last_alert: str = ""
    last_sample: Sample | None = None
    heartbeats: int = 0

    def apply(self, event: Event) -> None:
        if isinstance(event, Heartbeat):
            self.firmware, self.mode, self.armed = event.firmware, event.mode, event.armed
            self.heartbeats += 1
        elif isinstance(event, Sample):
            self.last_sample = event
        elif isinstance(event, PrearmStatus):
            self.prearm_ok, self.sys_status_seen = event.ok, True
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
            if event.severity <= mavlink.MAV_SEVERITY_ERROR:
                self.alerts += 1
                self.last_alert = event.text
