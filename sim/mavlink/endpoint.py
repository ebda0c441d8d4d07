"""The simulated vehicle's MAVLink 2 endpoint, sans-I/O: bytes in, bytes out, no sockets, no clock.

:class:`MavlinkVehicle` puts a :class:`sim.autopilot.vehicle.Vehicle` behind any number of links (a
vehicle's TELEM1, TELEM2, USB...).  Each :class:`Link` is its own MAVLink channel with its own
parser, sequence numbers, stream rates, parameter download and mission transfer.  The caller owns
the transports and the clock:

    sim = MavlinkVehicle(SimConfig())
    gcs = sim.add_link("tcpin:0.0.0.0:5760")
    sim.receive(gcs, data)            # bytes from the link: parsed and answered at once
    sim.step_frame()                  # one frame of simulated time (see frame_ticks)
    for chunk in sim.data_to_send(gcs): transport.write(chunk)

This module holds the endpoint's state, the dispatch of received messages and the output queue;
each concern's handlers are a mixin in a module of their own (see :mod:`sim.mavlink`), and the
tables ``_HANDLERS`` (message type -> handler) and ``_COMMANDS`` (MAV_CMD -> handler) are
composed here from theirs.

Contracts
---------
* **Time and frames**: see :mod:`sim.mavlink.telemetry` (one snapshot a frame) and
  :mod:`sim.mavlink.streams` (20 or 10 ms frames).  :meth:`MavlinkVehicle.data_to_send` returns a
  frame's output as one chunk (split at 1400 bytes), so on UDP a frame is one datagram.
  Sequence numbers count per link.
* **Bad input** never raises out of :meth:`MavlinkVehicle.receive`: what the framer drops is
  counted there (:mod:`sim.mavlink.framing`); here unknown message ids (``unknown_messages``),
  messages addressed to another system (``wrong_target``), mission protocol violations
  (``protocol_errors``), and any exception of a handler (``handler_errors``, logged).
* **Signing** (``SimConfig.signing_key``, or a SETUP_SIGNING on a trusted link): every frame sent
  is signed (each link its own link id), every frame received is checked by
  :mod:`flowpilot.signing`'s rules; what they refuse is not handled but counted by kind
  (``unsigned_refused``, ``bad_signature``, ``replayed``, ``stale_signature``; the commands and
  setpoints among them in ``refused_commands``, an untrusted SETUP_SIGNING in
  ``setup_signing_refused``).  RADIO_STATUS and RADIO pass unsigned (ArduPilot's list).
* **Routing** between the links, as ArduPilot's (:mod:`sim.mavlink.routing`): a message for a
  system or component seen on another link is forwarded there unchanged (a ground station on one
  link reaches the companion on another, and its answers come back); heartbeats go to every
  other link; what is not addressed to the vehicle is not handled by it.
* **Events** of the vehicle (status texts, mode and arming changes, a new home) are sent after
  every handled message and every frame: a STATUSTEXT, a HEARTBEAT or a HOME_POSITION on every
  link.  STATUSTEXTs longer than 50 characters go in chunks with an id, as MAVLink 2 allows.

Sources
-------
[GCS]  ArduPilot libraries/GCS_MAVLink/GCS_Common.cpp (parameters, commands, streams),
       MissionItemProtocol*.cpp (mission/fence transfers).
[ACG]  ArduCopter/GCS_Mavlink.cpp (setpoint rules, stream groups, base_mode, commands).
[PX4]  PX4 mavlink_receiver.cpp / commander (custom_mode, DO_SET_MODE, bytewise parameters).
[SGN]  ArduPilot libraries/GCS_MAVLink/GCS_Signing.cpp (SETUP_SIGNING stores the key for every
       link, a zero key turns signing off, accept_unsigned_callback); mavlink.io "Message signing".
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import GeodeticPoint
from flowpilot.signing import (EPOCH_2015_UNIX_S, TIMESTAMP_LIMIT, SigningState, count_refusal, message_id,
                               timestamp_from_unix)
from flowpilot.statemachine import IllegalTransition
from sim.physics.environment import SensorNoise, Wind
from sim.mavlink.commands import COMMAND_HANDLERS, COMMANDS, CommandsMixin
from sim.mavlink.framing import LinkCounters, MavlinkFramer
from sim.mavlink.parameters import PARAM_HANDLERS, ParametersMixin
from sim.mavlink.routing import RouteTable
from sim.mavlink.setpoints import SETPOINT_HANDLERS, SetpointsMixin
from sim.mavlink.streams import STREAM_COMMANDS, STREAM_HANDLERS, StreamsMixin
from sim.mavlink.telemetry import TelemetryMixin
from sim.mavlink.traffic import TrafficMixin, TrafficVehicle
from sim.mavlink.transfers import MISSION_HANDLERS, MissionItem, MissionState, MissionTransfersMixin
from sim.autopilot.mavparams import ParamTable, load_param_file
from sim.physics.params import QuadParams
from sim.autopilot.personality import ARDUPILOT, Personality
from sim.autopilot.vehicle import ArmingChanged, HomeChanged, ModeChanged, Outcome, Severity, StatusText, Telemetry, Vehicle

SETUP_HEADROOM_TICKS = 1 << 32  # a SETUP_SIGNING's timestamp must leave this many frames before 2^48

log = logging.getLogger(__name__)

M = mavlink2  # enums and message classes

COMP_ID = M.MAV_COMP_ID_AUTOPILOT1
DATAGRAM_MAX = 1400  #: bytes per UDP datagram when a frame's output is split
#: with signing on, what is still taken unsigned: ArduPilot's accept_unsigned_callback list (a
#: radio's own reports, injected without the key).  ArduPilot also takes anything on channel 0
#: (USB, assumed secure); no link of the simulator is trusted that way.
UNSIGNED_ALLOWED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})
#: what a refused message must not do: command, steer, reconfigure (counted as refused_commands)
CONTROL_MESSAGES = frozenset({"COMMAND_LONG", "COMMAND_INT", "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
                              "SET_POSITION_TARGET_GLOBAL_INT", "SET_MODE", "PARAM_SET", "MISSION_COUNT",
                              "MISSION_CLEAR_ALL", "SETUP_SIGNING"})


# --- configuration -------------------------------------------------------------------------------


@dataclass(frozen=True)
class SimConfig:
    """How to build the simulated vehicle.

    personality      :data:`sim.autopilot.personality.ARDUPILOT` or ``PX4``
    home             start point (ground level): LOCAL_POSITION_NED's origin
    params_file      MAVProxy .parm file applied over the personality's defaults
    param_overrides  name -> value applied after the file
    wind, noise, seed   environment (see :mod:`sim.physics.environment`)
    gps_fix_delay_s  simulated seconds until the GPS fix
    lockstep_link    index of the link that is the lockstep peer from the start (else detected)
    unix_epoch_usec  wall-clock time of the start, for SYSTEM_TIME (0: report 0) and the signing
                     timestamps (0: 2015-01-01 plus the simulated time)
    signing_key      the 32-byte MAVLink 2 signing key (None: signing off until a SETUP_SIGNING)
    traffic          other vehicles reported on every link (:mod:`sim.mavlink.traffic`)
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
    signing_key: bytes | None = None
    traffic: tuple[TrafficVehicle, ...] = ()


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
        self.intervals_us: dict[int, int] = {}  # stream schedule (sim.mavlink.streams)
        self.next_due_tick: dict[int, float] = {}
        self.next_heartbeat_tick = 0
        self.param_queue: list[int] = []  # a running list download (sim.mavlink.parameters)
        self.mission = MissionState()  # the mission transfer (sim.mavlink.transfers)
        self.remote: tuple[int, int] | None = None
        self.remote_type: int | None = None
        self.messages_received = 0
        self.setpoints_received = 0  # setpoint messages for us (the lockstep peer's answers to frames)
        self.traffic_mav: dict[int, mavlink2.MAVLink] = {}  # other systems' encoders (sim.mavlink.traffic)

    def reset(self) -> None:
        """Forget the peer (a TCP client went away): rates back to defaults, transfers idle."""
        self.outbox.clear()
        self.param_queue.clear()
        self.mission = MissionState()
        self.remote = None
        self.remote_type = None


# --- the vehicle endpoint ------------------------------------------------------------------------------


class MavlinkVehicle(StreamsMixin, TelemetryMixin, ParametersMixin, CommandsMixin, SetpointsMixin,
                     MissionTransfersMixin, TrafficMixin):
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
        self.routes = RouteTable(self.sysid, COMP_ID)  # MAVLink routing between the links (sim.mavlink.routing)
        self.lockstep_peer: int | None = config.lockstep_link
        self.missions: dict[int, tuple[MissionItem, ...]] = {0: (), 1: (), 2: ()}
        self._tm: Telemetry | None = None  # this frame's snapshot (sim.mavlink.telemetry)
        self._tm_geo: tuple | None = None
        self._statustext_id = 0
        self._traffic_due: dict[int, float] = {}  # traffic index -> the tick its next report is due
        self.signing: SigningState | None = None  # one for every link, each signing with its own link id
        if config.signing_key is not None:
            self.signing = SigningState(config.signing_key, timestamp=self.signing_now())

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
            if self.signing is None or self._signature_ok(link, msg):
                if self._route(link, msg):
                    self._handle(link, msg)

    def _route(self, link: Link, msg) -> bool:
        """Forward ``msg`` to the other links its target was seen on (ArduPilot's routing,
        :mod:`sim.mavlink.routing`), unchanged (its sequence number and signature are the
        sender's); True when the vehicle handles it too.  A message for another system or
        component that is handled nowhere counts as ``wrong_target``."""
        mtype = msg.get_type()
        if mtype.startswith("UNKNOWN_"):
            return True
        route = self.routes.route(link.index, len(self.links), mtype, msg.get_srcSystem(), msg.get_srcComponent(),
                                  getattr(msg, "target_system", None), getattr(msg, "target_component", None))
        if route.forward_to:
            raw = bytes(msg.get_msgbuf())
            for i in route.forward_to:
                self.links[i].outbox.append(raw)
                self.links[i].counters.forwarded += 1
        if not route.local and not route.forward_to:
            link.counters.wrong_target += 1
        return route.local

    # --- signing ---------------------------------------------------------------------------------

    def signing_now(self) -> int:
        """The signing clock: the start's wall-clock time plus the simulated time."""
        epoch_s = self.config.unix_epoch_usec / 1e6 if self.config.unix_epoch_usec else EPOCH_2015_UNIX_S
        return timestamp_from_unix(epoch_s + self.vehicle.time_usec / 1e6)

    def _signature_ok(self, link: Link, msg) -> bool:
        """With signing on, whether a message passes :mod:`flowpilot.signing`'s rules; a refused
        one is counted by kind, and a refused command, setpoint or SETUP_SIGNING besides."""
        verdict = self.signing.check(msg.get_msgbuf(), msg.get_msgId() in UNSIGNED_ALLOWED, self.signing_now())
        if verdict.ok:
            return True
        c = link.counters
        count_refusal(c, verdict)
        mtype = msg.get_type()
        if mtype == "SETUP_SIGNING":
            c.setup_signing_refused += 1
        if mtype in CONTROL_MESSAGES:
            c.refused_commands += 1
            if c.refused_commands == 1 or log.isEnabledFor(logging.DEBUG):
                log.warning("link %s: refused %s from system %d component %d: %s", link.name, mtype,
                            msg.get_srcSystem(), msg.get_srcComponent(), verdict.value)
        return False

    def _h_setup_signing(self, link: Link, msg) -> None:
        """SETUP_SIGNING, reached only on a trusted link (signed with the current key, or any link
        while signing is off): the new key for every link, as ArduPilot stores it; an all-zero
        key and timestamp turns signing off."""
        if not self._for_us(link, msg):
            return
        key = bytes(msg.secret_key)
        # the field is 8 bytes, a signature's timestamp 6, and each frame sent adds at least 1 to it
        if int(msg.initial_timestamp) >= TIMESTAMP_LIMIT - SETUP_HEADROOM_TICKS:
            link.counters.setup_signing_refused += 1
            log.warning("link %s: refused SETUP_SIGNING from system %d: initial_timestamp %d leaves no room in the "
                        "6 bytes of a signature's timestamp", link.name, msg.get_srcSystem(), msg.initial_timestamp)
            return
        link.counters.setup_signing_accepted += 1
        if not any(key) and msg.initial_timestamp == 0:
            self.signing = None
            log.info("link %s: signing off (SETUP_SIGNING with a zero key)", link.name)
            return
        timestamp = max(int(msg.initial_timestamp), self.signing_now(),
                        self.signing.timestamp if self.signing is not None else 0)
        self.signing = SigningState(key, timestamp=timestamp)
        log.info("link %s: signing key set by SETUP_SIGNING from system %d", link.name, msg.get_srcSystem())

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

    def _h_timesync(self, link: Link, msg) -> None:
        if msg.tc1 == 0:
            self._send(link, link.mav.timesync_encode(self.vehicle.time_usec * 1000, msg.ts1))

    # --- bytes out ---------------------------------------------------------------------------------

    def _send(self, link: Link, msg) -> None:
        mav = link.mav
        data = msg if isinstance(msg, bytes) else msg.pack(mav)
        if self.signing is not None and data[0] == 0xFD:  # (a MAVLink 1 frame cannot be signed)
            crc_extra = M.mavlink_map[message_id(data)].crc_extra
            data = self.signing.sign(data, crc_extra, self.signing_now(), link_id=link.index)
        link.outbox.append(data)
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

    # --- time ----------------------------------------------------------------------------------------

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
                f"unk-cmd {c['unknown_commands']}"
                + (f" sig-rej {c['unsigned_refused'] + c['bad_signature'] + c['replayed'] + c['stale_signature']}"
                   if self.signing is not None else ""))

    # --- dispatch tables (each concern's, composed) -------------------------------------------------------

    _HANDLERS: dict[str, Callable] = {
        **SETPOINT_HANDLERS, **PARAM_HANDLERS, **STREAM_HANDLERS, **COMMAND_HANDLERS, **MISSION_HANDLERS,
        "TIMESYNC": _h_timesync, "SETUP_SIGNING": _h_setup_signing,
    }
    _COMMANDS: dict[int, Callable[..., Outcome]] = {**COMMANDS, **STREAM_COMMANDS}
