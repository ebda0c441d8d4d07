"""Backends: how ``companion fly`` talks to the autopilot.  Both give the app the same face.

:class:`PymavlinkBackend`  the sans-I/O :class:`~companion.mavlink.session.MavlinkSession` over a
                           :mod:`~companion.mavlink.link` transport: every packet is the companion's own.
:class:`MavsdkBackend`     MAVSDK's native (v4) asyncio binding (:mod:`companion.mavlink.mavsdk_backend`).

The face (what :mod:`companion.app.flight` uses):

``await open(url)``                 open the link (no waiting for the vehicle)
``await next_event()``              the next vehicle event (Heartbeat, Sample, ...), or None when the link closed;
                                    at most one Sample waits (:class:`EventQueue`): when the app
                                    falls behind it gets the newest, never a stale one
``has_event()`` / ``next_event_nowait()``  an event already waiting, taken without yielding to
                                    the event loop (so nothing newer can arrive in between)
``newest_sample_ms``                time_boot_ms of the newest sample received (None before one)
``await request_streams(rate_hz)``  ask for the telemetry the loop needs at the control rate
``await read_params(names)``        {name: value or None}
``await mission_transfer(t)``       run a mission-protocol Download/Upload (:mod:`~companion.mavlink.mission_protocol`)
                                    to its end (pymavlink backend only: the autopilot's fence)
``await set_mode(name)`` / ``arm()`` / ``takeoff(alt_m)``  True when the autopilot accepted it
                                    (``alt_m`` above home; each backend converts to what the
                                    firmware reads: PX4's NAV_TAKEOFF altitude is above sea level)
``send_attitude(time_boot_ms, quat_ned_frd, rate_frd_rad_s, thrust)``  one setpoint, now
``send_hold(time_boot_ms, climb_m_s=0)`` one velocity setpoint, straight up at climb_m_s (zero: the
                                     stream PX4 needs before OFFBOARD; a climb: a take-off in OFFBOARD)
``await stop_setpoints()``          make sure nothing keeps sending setpoints on our behalf
``heartbeat()``                     the companion's own heartbeat
``status``                          a VehicleStatus the *app* updates as it consumes events (so
                                    it never runs ahead of the events not yet handled)
``link_quality()``                  every sender's packets and sequence gaps (pymavlink backend)
``signing_problem()``               why nothing is taken when signing is the reason (pymavlink backend)
``counters`` (a LinkCounters; a backend may add fields), ``on_packet`` (callback(bytes) for the
tlog), ``await close()``
"""

from __future__ import annotations

import asyncio
import collections
import logging
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.mavlink import mission_protocol
from companion.mavlink.link import Transport, open_transport
from companion.mavlink.session import CommandAck, LinkCounters, MavlinkSession, ParamValue, Sample, VehicleStatus
from flowpilot.signing import SigningState

log = logging.getLogger(__name__)

CURRENT_MODE_ID = 436  # MAVLink's CURRENT_MODE (development dialect; PX4 1.15 streams it)

# The messages the control loop and the checks need, and the rates relative to the control rate.
STREAMS = (
    (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1.0),
    (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 1.0),
    (mavlink.MAVLINK_MSG_ID_GPS_RAW_INT, 0.04),
    (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 0.04),
    (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 0.02),
)


def mode_streams(firmware: str) -> tuple:
    """The fastest mode-change signal each autopilot offers, as (message id, rate share):
    ArduCopter honours a HEARTBEAT interval (a fifth of the control rate: 10 Hz at 50 Hz, so a
    mode change is seen within 0.1 s); PX4 refuses one (COMMAND_ACK result 4, heartbeats stay at
    1 Hz) but sends CURRENT_MODE on every ``vehicle_status`` change, at most at the rate asked
    for: asked at the control rate, a mode change is seen within one period."""
    if firmware == "px4":
        return ((CURRENT_MODE_ID, 1.0),)
    return ((mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0.2),)


class EventQueue:
    """The vehicle's events in arrival order, except that at most one :class:`Sample` waits: a
    newer Sample replaces the one the app has not taken yet (counted in
    ``counters.samples_skipped``) and takes its place behind the events that came before it.
    Heartbeats, acknowledgements, parameters and texts are never dropped nor reordered, so a
    mode change is still seen before any sample that arrived after it.  ``None`` (the link
    closed) is an event like the others."""

    _SAMPLE = object()  # the waiting sample's place in the queue

    def __init__(self, counters: LinkCounters) -> None:
        self.counters = counters
        self._items: collections.deque = collections.deque()
        self._sample: Sample | None = None
        self._ready = asyncio.Event()
        self.newest_sample_ms: int | None = None

    def put_nowait(self, event) -> None:
        if isinstance(event, Sample):
            if self.newest_sample_ms is None or event.time_boot_ms > self.newest_sample_ms:
                self.newest_sample_ms = event.time_boot_ms
            if self._sample is not None:
                self._items.remove(self._SAMPLE)
                self.counters.samples_skipped += 1
            self._sample = event
            self._items.append(self._SAMPLE)
        else:
            self._items.append(event)
        self._ready.set()

    def empty(self) -> bool:
        return not self._items

    def get_nowait(self):
        item = self._items.popleft()  # IndexError when empty
        if not self._items:
            self._ready.clear()
        if item is self._SAMPLE:
            item, self._sample = self._sample, None
        return item

    async def get(self):
        while not self._items:
            await self._ready.wait()
        return self.get_nowait()



class PymavlinkBackend:
    name = "pymavlink"

    def __init__(self, command_timeout_s: float = 1.0, retries: int = 3, signing_key: bytes | None = None) -> None:
        self.session = MavlinkSession(signing=SigningState(signing_key) if signing_key is not None else None)
        self.status = VehicleStatus()
        self.transport: Transport | None = None
        self.command_timeout_s = command_timeout_s
        self.retries = retries
        self.on_packet = None  # callback(bytes) for every packet sent or received
        self._events = EventQueue(self.session.counters)
        self._acks: dict[int, asyncio.Future] = {}
        self._params: dict[str, asyncio.Future] = {}
        self._reader: asyncio.Task | None = None
        self.last_refusal = ""  # what the last refused or unanswered command got
        self.last_attempts = 0  # how many times the last command was sent
        self.resent = 0  # requests of any kind that had to be sent again (the link loses packets)
        self._transfer = None  # the mission transfer under way (mission_transfer), fed the mission messages
        self._transfer_wake = asyncio.Event()

    @property
    def counters(self):
        return self.session.counters

    def link_quality(self) -> dict[str, dict]:
        """Every sender's packets and sequence gaps, "SYSTEM:COMPONENT" -> figures."""
        return self.session.link_quality()

    def autopilot_link(self):
        """The autopilot component's SequenceStats (None before it is known)."""
        return self.session.autopilot_quality()

    def signing_problem(self) -> str | None:
        """Why nothing the autopilot sends is taken, when signing is the reason (else None)."""
        c = self.session.counters
        if self.session.signing is None:
            if c.signed_unchecked and c.received:
                return (f"the autopilot signs its messages ({c.signed_unchecked} signed so far) and will refuse the "
                        "companion's unsigned commands: give --signing-key FILE with the vehicle's key")
            return None
        if c.received or not c.signing_refused:
            return None
        if c.bad_signature or c.stale_signature or c.replayed:
            return (f"the autopilot's messages are signed with another key ({c.bad_signature} with a bad signature, "
                    f"{c.stale_signature + c.replayed} with an old timestamp, none accepted): --signing-key does not "
                    "hold the vehicle's key")
        return (f"the autopilot does not sign its messages ({c.unsigned_refused} unsigned refused, none accepted): "
                "is signing set up on the vehicle (flowpilot-sim --signing-key FILE, MAVProxy signing setup)?")

    def messages_seen(self) -> dict[str, int]:
        """How many messages of each type the autopilot has sent so far (preflight names what is missing)."""
        return dict(self.session.seen)

    @property
    def newest_sample_ms(self) -> int | None:
        return self._events.newest_sample_ms

    async def open(self, url: str) -> None:
        self.transport = await open_transport(url)
        # signed: a datagram whose messages are all refused does not become where replies go
        self.transport.confirm_peers = self.session.signing is not None
        self._reader = asyncio.create_task(self._read(), name="mavlink-reader")

    async def _read(self) -> None:
        assert self.transport is not None
        while True:
            data = await self.transport.recv()
            if not data:
                self._events.put_nowait(None)
                return
            taken = self.session.counters.received
            events = self.session.receive(data, self.transport.last_received_s, datagram=self.transport.datagram)
            if self.session.counters.received != taken:  # the autopilot's: replies go there
                self.transport.confirm_sender()
            if self.on_packet is not None:
                for raw in self.session.take_raw():
                    self.on_packet(raw)
            else:
                self.session.take_raw()
            for event in events:
                if isinstance(event, mission_protocol.MISSION_EVENTS):
                    if self._transfer is not None:
                        for out in self._transfer.receive(event, time.monotonic()):
                            self._send(self.session.encode_mission(out))
                        self._transfer_wake.set()
                    continue
                if isinstance(event, CommandAck):
                    waiter = self._acks.get(event.command)
                    if waiter is not None and not waiter.done():
                        waiter.set_result(event)
                elif isinstance(event, ParamValue):
                    waiter = self._params.get(event.name)
                    if waiter is not None and not waiter.done():
                        waiter.set_result(event.value)
                self._events.put_nowait(event)

    async def next_event(self):
        return await self._events.get()

    def has_event(self) -> bool:
        """Whether an event is waiting (then :meth:`next_event_nowait` returns it without yielding)."""
        return not self._events.empty()

    def next_event_nowait(self):
        return self._events.get_nowait()

    def _send(self, packet: bytes) -> None:
        if self.transport is not None and self.transport.send(packet) and self.on_packet is not None:
            self.on_packet(packet)

    def heartbeat(self) -> None:
        self._send(self.session.encode_heartbeat())

    LOSSY_COMMAND_TRIES = 8  # a link losing half the packets each way acknowledges 9 commands in 10 by then

    async def _command(self, encode, command: int) -> bool:
        """Send a command, resending until a COMMAND_ACK arrives: up to `retries` times, or
        ``LOSSY_COMMAND_TRIES`` once any request of the session has needed a resend (the link loses
        packets; the commands the companion sends are safe to repeat: a mode, arming, a stream
        rate; a repeated NAV_TAKEOFF refused is handled by the take-off)."""
        loop = asyncio.get_running_loop()
        tries = self.LOSSY_COMMAND_TRIES if self.resent else self.retries
        for attempt in range(tries):
            self.last_attempts = attempt + 1
            self.resent += attempt > 0
            waiter = loop.create_future()
            self._acks[command] = waiter
            self._send(encode())
            try:
                ack = await asyncio.wait_for(waiter, self.command_timeout_s)
            except asyncio.TimeoutError:
                continue
            finally:
                self._acks.pop(command, None)
            if not ack.accepted:
                self.last_refusal = f"command {command} refused (MAV_RESULT {ack.result})"
                log.debug("%s", self.last_refusal)
            return ack.accepted
        self.last_refusal = f"command {command}: no COMMAND_ACK after {tries} tries"
        return False

    async def mission_transfer(self, transfer):
        """Run a :mod:`~companion.mavlink.mission_protocol` transfer (a Download or an Upload) to its
        end, resending on its timeouts; returns it, done or failed (its ``error``).  One at a time."""
        if self._transfer is not None:
            raise RuntimeError("a mission transfer is already under way")
        self._transfer = transfer
        try:
            for out in transfer.start(time.monotonic()):
                self._send(self.session.encode_mission(out))
            while not transfer.finished:
                self._transfer_wake.clear()
                try:
                    await asyncio.wait_for(self._transfer_wake.wait(), 0.1)
                except asyncio.TimeoutError:
                    pass
                for out in transfer.tick(time.monotonic()):
                    self._send(self.session.encode_mission(out))
        finally:
            self._transfer = None
            self.resent += transfer.resent
        return transfer

    async def request_streams(self, rate_hz: float) -> bool:
        ok = True
        for message_id, share in STREAMS + mode_streams(self.session.firmware):
            rate = max(rate_hz * share, 1.0)
            accepted = await self._command(
                lambda m=message_id, r=rate: self.session.encode_message_interval(m, r), mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
            )
            ok = ok and accepted
        return ok

    async def request_home(self) -> bool:
        return await self._command(
            lambda: self.session.encode_request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION), mavlink.MAV_CMD_REQUEST_MESSAGE
        )

    async def read_params(self, names, lossy_tries: int = 25) -> dict:
        """Each name's value (None: never answered).  Asked in rounds, every name still unanswered
        at once, a round per ``command_timeout_s``.  An autopilot does not answer a name it does
        not have, and a lossy link loses requests and answers: a name is given up after
        ``retries`` unanswered requests while no request of this session had to be sent again,
        after ``lossy_tries`` once one had (a command or a parameter answered only at a resend: a
        link losing half the packets each way answers a quarter of the requests, and 25
        unanswered in a row happen 0.08 % of the time)."""
        loop = asyncio.get_running_loop()
        out: dict = {name: None for name in names}
        asked = {name: 0 for name in names}
        while True:
            patience = lossy_tries if self.resent else self.retries
            missing = [n for n in names if out[n] is None and asked[n] < patience]
            if not missing:
                return out
            waiters = {n: loop.create_future() for n in missing}
            self._params.update(waiters)
            for n in missing:
                asked[n] += 1
                self._send(self.session.encode_param_read(n))
            try:
                await asyncio.wait(list(waiters.values()), timeout=self.command_timeout_s)
            finally:
                for n in missing:
                    self._params.pop(n, None)
            for n, w in waiters.items():
                if w.done() and not w.cancelled():
                    out[n] = w.result()
                    self.resent += asked[n] > 1

    async def set_mode(self, name: str) -> bool:
        return await self._command(lambda: self.session.encode_set_mode(name), mavlink.MAV_CMD_DO_SET_MODE)

    async def arm(self) -> bool:
        return await self._command(lambda: self.session.encode_arm(True), mavlink.MAV_CMD_COMPONENT_ARM_DISARM)

    async def takeoff(self, altitude_m: float) -> bool:
        """Take off to `altitude_m` above home, straight up from where the vehicle is
        (:meth:`MavlinkSession.encode_takeoff`): ArduCopter reads NAV_TAKEOFF's altitude relative
        to home, PX4 above mean sea level (home's altitude from HOME_POSITION added).  False when
        the autopilot refused it (the result code and its last error text, if any, are logged)."""
        target = altitude_m
        if self.session.firmware == "px4":
            target += self.status.home.alt_m if self.status.home is not None else 0.0
        return await self._command(lambda: self.session.encode_takeoff(target), mavlink.MAV_CMD_NAV_TAKEOFF)

    def send_attitude(self, time_boot_ms: int, quat_ned_frd, rate_frd_rad_s, thrust: float) -> None:
        self._send(self.session.encode_attitude_target(time_boot_ms, quat_ned_frd, rate_frd_rad_s, thrust))

    def send_command_ack(self, command: int, result: int, target_system: int, target_component: int) -> None:
        self._send(self.session.encode_command_ack(command, result, target_system, target_component))

    def send_statustext(self, severity: int, text: str) -> None:
        self._send(self.session.encode_statustext(severity, text))

    def send_hold(self, time_boot_ms: int, climb_m_s: float = 0.0) -> None:
        self._send(self.session.encode_position_hold_velocity(time_boot_ms, climb_m_s))

    async def stop_setpoints(self) -> None:
        """Nothing to stop: this backend sends a setpoint only when the app asks for one."""

    async def close(self) -> None:
        if self._reader is not None:
            self._reader.cancel()
            try:
                await self._reader
            except (asyncio.CancelledError, Exception):
                pass
        if self.transport is not None:
            self.transport.close()


MAVSDK_NO_SIGNING = ("MAVSDK-Python (v4) has no MAVLink 2 signing: it can neither sign what it sends nor refuse "
                     "unsigned messages; fly a signed link with --backend pymavlink")

MAVSDK_NO_TRAFFIC = ("the MAVSDK backend reads neither other systems' GLOBAL_POSITION_INT nor ADSB_VEHICLE (MAVSDK's "
                     "telemetry is the connected vehicle's own; its transponder plugin is not wired in): an obstacle "
                     "that follows another system needs --backend pymavlink")


def make_backend(name: str, signing_key: bytes | None = None):
    """The backend `name`; with a signing key it signs and checks every message (pymavlink
    only: ValueError for mavsdk, :data:`MAVSDK_NO_SIGNING`)."""
    if name == "pymavlink":
        return PymavlinkBackend(signing_key=signing_key)
    if name == "mavsdk":
        if signing_key is not None:
            raise ValueError(MAVSDK_NO_SIGNING)
        from companion.mavlink.mavsdk_backend import MavsdkBackend

        return MavsdkBackend()
    raise ValueError(f"unknown backend {name!r}: pymavlink or mavsdk")
