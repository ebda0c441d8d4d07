"""The client side of MAVLink's mission protocol, sans-I/O: downloading and uploading the
autopilot's fence (MAV_MISSION_TYPE_FENCE) or any other mission type.

A transfer (:class:`Download`, :class:`Upload`) owns no socket and no clock: ``start(now_s)``,
``receive(message, now_s)`` and ``tick(now_s)`` return the messages to send (:class:`RequestList`,
:class:`RequestItem`, :class:`Count`, :class:`ItemOut`, :class:`Ack`, which
:meth:`companion.mavlink.session.MavlinkSession.encode_mission` turns into bytes); what arrives is
given as :class:`MissionCountIn`, :class:`MissionItemIn`, :class:`MissionRequestIn` and
:class:`MissionAckIn` (the session's events).  The state moves by the table :data:`TRANSFERS`
(an illegal move raises :class:`flowpilot.statemachine.IllegalTransition`).

Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT for each item in turn ->
MISSION_ITEM_INT; MISSION_ACK (accepted) when all are in.  Upload: MISSION_COUNT -> the autopilot
asks for each item (MISSION_REQUEST_INT, or MISSION_REQUEST as ArduPilot's MissionItemProtocol
sends) -> MISSION_ITEM_INT; the autopilot's MISSION_ACK ends it.

Loss: a request unanswered for ``timeout_s`` is sent again, ``tries`` times in all (QGroundControl's
PlanManager: 1.5 s, 5 tries); items that arrive twice or out of turn are ignored (counted in
``duplicates``).  In an upload the autopilot drives the resends (ArduPilot asks again every
second, PX4 likewise): the client answers every request, the same item again when asked again,
and an autopilot NACK of MAV_MISSION_INVALID_SEQUENCE (an item answered twice arrived after the
autopilot moved on) is not an error.  Any other NACK ends the transfer (``error`` names the
result: MAV_MISSION_DENIED is ArduPilot's answer to a download while another link uploads).  The
last MISSION_ACK of an upload lost leaves ``done`` False with ``error`` saying so: read the fence
back to know.

Sources: MAVLink mission protocol (mavlink.io/en/services/mission.html); ArduPilot
libraries/GCS_MAVLink/MissionItemProtocol.cpp; PX4 src/modules/mavlink/mavlink_mission.cpp.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from flowpilot.statemachine import TransitionTable

MISSION_TYPE_FENCE = mavlink.MAV_MISSION_TYPE_FENCE
ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
TIMEOUT_S = 1.5  #: QGroundControl's PlanManager ack timeout
TRIES = 5  #: QGroundControl's PlanManager retry count


def result_name(result: int) -> str:
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(result)
    return entry.name if entry is not None else f"MAV_MISSION_RESULT {result}"


@dataclass(frozen=True)
class Item:
    """A MISSION_ITEM_INT's content (x/y: latitude/longitude degrees * 1e7)."""

    command: int
    frame: int = mavlink.MAV_FRAME_GLOBAL
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0

    def same(self, other: Item) -> bool:
        """Equal as stored by an autopilot: params in float32, positions in 1e-7 degrees."""
        f = lambda v: float(np.float32(v))  # noqa: E731
        return (self.command == other.command and self.x == other.x and self.y == other.y
                and all(f(a) == f(b) for a, b in ((self.param1, other.param1), (self.param2, other.param2),
                                                   (self.param3, other.param3), (self.param4, other.param4),
                                                   (self.z, other.z))))


# --- what the client sends ---------------------------------------------------------------------------


@dataclass(frozen=True)
class RequestList:
    mission_type: int


@dataclass(frozen=True)
class RequestItem:
    seq: int
    mission_type: int


@dataclass(frozen=True)
class Count:
    count: int
    mission_type: int


@dataclass(frozen=True)
class ItemOut:
    seq: int
    item: Item
    mission_type: int


@dataclass(frozen=True)
class Ack:
    result: int
    mission_type: int


# --- what the autopilot sends (the session's events) ----------------------------------------------------


@dataclass(frozen=True)
class MissionCountIn:
    count: int
    mission_type: int


@dataclass(frozen=True)
class MissionItemIn:
    seq: int
    item: Item
    mission_type: int


@dataclass(frozen=True)
class MissionRequestIn:
    seq: int
    mission_type: int


@dataclass(frozen=True)
class MissionAckIn:
    result: int
    mission_type: int


MISSION_EVENTS = (MissionCountIn, MissionItemIn, MissionRequestIn, MissionAckIn)


# --- the state machine -----------------------------------------------------------------------------------


class State(Enum):
    IDLE = "idle"
    LISTING = "listing"  # download: REQUEST_LIST sent, waiting for COUNT
    REQUESTING = "requesting"  # download: REQUEST_INT sent, waiting for that item
    COUNTED = "counted"  # upload: COUNT sent, waiting for the first request
    SERVING = "serving"  # upload: answering requests, waiting for more or the ACK
    DONE = "done"
    FAILED = "failed"


class Event(Enum):
    START_DOWNLOAD = "start download"
    START_UPLOAD = "start upload"
    COUNT = "MISSION_COUNT"
    LAST_ITEM = "last item in"
    REQUEST = "MISSION_REQUEST(_INT)"
    ACCEPTED = "MISSION_ACK accepted"
    NACK = "MISSION_ACK refused"
    GIVE_UP = "no answer after every try"


_S, _E = State, Event
TRANSFERS = TransitionTable("mission client", {
    (_S.IDLE, _E.START_DOWNLOAD): _S.LISTING,
    (_S.IDLE, _E.START_UPLOAD): _S.COUNTED,
    (_S.LISTING, _E.COUNT): _S.REQUESTING,
    (_S.LISTING, _E.LAST_ITEM): _S.DONE,  # a count of zero
    (_S.LISTING, _E.NACK): _S.FAILED,
    (_S.LISTING, _E.GIVE_UP): _S.FAILED,
    (_S.REQUESTING, _E.LAST_ITEM): _S.DONE,
    (_S.REQUESTING, _E.NACK): _S.FAILED,
    (_S.REQUESTING, _E.GIVE_UP): _S.FAILED,
    (_S.COUNTED, _E.REQUEST): _S.SERVING,
    (_S.COUNTED, _E.ACCEPTED): _S.DONE,  # a count of zero
    (_S.COUNTED, _E.NACK): _S.FAILED,
    (_S.COUNTED, _E.GIVE_UP): _S.FAILED,
    (_S.SERVING, _E.REQUEST): _S.SERVING,
    (_S.SERVING, _E.ACCEPTED): _S.DONE,
    (_S.SERVING, _E.NACK): _S.FAILED,
    (_S.SERVING, _E.GIVE_UP): _S.FAILED,
})


@dataclass
class _Transfer:
    mission_type: int = MISSION_TYPE_FENCE
    timeout_s: float = TIMEOUT_S
    tries: int = TRIES
    state: State = State.IDLE
    error: str = ""
    resent: int = 0  # requests sent again (a lost request or answer)
    duplicates: int = 0  # messages that came twice or out of turn, ignored
    _deadline_s: float = 0.0
    _left: int = 0
    _last: list = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.state is State.DONE

    @property
    def finished(self) -> bool:
        return self.state in (State.DONE, State.FAILED)

    def _move(self, event: Event) -> None:
        self.state = TRANSFERS.next(self.state, event)

    def _send(self, out: list, now_s: float) -> list:
        """Send ``out``, to be sent again after ``timeout_s`` of silence (``tries`` times in all)."""
        self._last, self._deadline_s, self._left = out, now_s + self.timeout_s, self.tries - 1
        return list(out)

    def _progress(self, now_s: float) -> None:
        self._deadline_s, self._left = now_s + self.timeout_s, self.tries - 1

    def _fail(self, event: Event, why: str) -> list:
        self._move(event)
        self.error = why
        return []

    def _mine(self, msg) -> bool:
        return getattr(msg, "mission_type", self.mission_type) == self.mission_type

    def tick(self, now_s: float) -> list:
        """What to send again now (the answer waited for is ``timeout_s`` late), or nothing."""
        if self.finished or now_s < self._deadline_s:
            return []
        if self._left <= 0:
            return self._fail(Event.GIVE_UP, self._silence())
        self._left -= 1
        self._deadline_s = now_s + self.timeout_s
        self.resent += bool(self._last)
        return list(self._last)

    def _silence(self) -> str:
        return f"no answer from the autopilot after {self.tries} tries {self.timeout_s:g} s apart ({self.state.value})"


@dataclass
class Download(_Transfer):
    """Download the autopilot's items of ``mission_type``; ``items`` once ``done``."""

    items: list = field(default_factory=list)
    count: int = -1

    def start(self, now_s: float) -> list:
        self._move(Event.START_DOWNLOAD)
        return self._send([RequestList(self.mission_type)], now_s)

    def receive(self, msg, now_s: float) -> list:
        if self.state is State.IDLE or self.finished or not self._mine(msg):
            return []
        if isinstance(msg, MissionAckIn) and msg.result != ACCEPTED:
            return self._fail(Event.NACK, f"the autopilot refused the download: {result_name(msg.result)}")
        if isinstance(msg, MissionCountIn):
            if self.state is not State.LISTING:
                self.duplicates += msg.count == self.count  # the answer to a list sent again
                if msg.count != self.count:  # the fence changed during the download: start over
                    self.count, self.items = msg.count, []
                    return self._send([RequestItem(0, self.mission_type)], now_s) if msg.count else self._finish()
                return []
            self.count = msg.count
            if msg.count == 0:
                return self._finish()
            self._move(Event.COUNT)
            return self._send([RequestItem(0, self.mission_type)], now_s)
        if isinstance(msg, MissionItemIn) and self.state is State.REQUESTING:
            if msg.seq != len(self.items):
                self.duplicates += 1
                return []
            self.items.append(msg.item)
            if len(self.items) == self.count:
                return self._finish()
            return self._send([RequestItem(len(self.items), self.mission_type)], now_s)
        return []

    def _finish(self) -> list:
        self._move(Event.LAST_ITEM)
        return [Ack(ACCEPTED, self.mission_type)]


@dataclass
class Upload(_Transfer):
    """Upload ``items`` as the autopilot's ``mission_type``."""

    items: list = field(default_factory=list)
    sent: set = field(default_factory=set)  # the sequence numbers answered at least once

    @property
    def unacknowledged(self) -> bool:
        """Failed for want of the last MISSION_ACK only: every item was sent (read back to know)."""
        return self.state is State.FAILED and bool(self.items) and len(self.sent) == len(self.items) and \
            self.error.startswith("every item sent")

    def start(self, now_s: float) -> list:
        self._move(Event.START_UPLOAD)
        return self._send([Count(len(self.items), self.mission_type)], now_s)

    def receive(self, msg, now_s: float) -> list:
        if self.state is State.IDLE or self.finished or not self._mine(msg):
            return []
        if isinstance(msg, MissionAckIn):
            if msg.result == ACCEPTED:
                if self.state is State.SERVING and len(self.sent) < len(self.items):
                    return self._fail(Event.NACK, f"the autopilot accepted after {len(self.sent)} of "
                                                  f"{len(self.items)} items")
                self._move(Event.ACCEPTED)
                return []
            if msg.result == mavlink.MAV_MISSION_INVALID_SEQUENCE and self.state is State.SERVING:
                self.duplicates += 1  # an item answered twice reached it after it moved on
                return []
            return self._fail(Event.NACK, f"the autopilot refused the upload: {result_name(msg.result)}")
        if isinstance(msg, MissionRequestIn):
            if not 0 <= msg.seq < len(self.items):
                return self._fail(Event.NACK, f"the autopilot asked for item {msg.seq} of {len(self.items)}")
            self._move(Event.REQUEST)
            self.duplicates += msg.seq in self.sent
            self.sent.add(msg.seq)
            out = [ItemOut(msg.seq, self.items[msg.seq], self.mission_type)]
            # the autopilot asks again itself: after the first request the client only waits
            self._last = []
            self._progress(now_s)
            return out
        return []

    def _silence(self) -> str:
        if self.state is State.SERVING and len(self.sent) == len(self.items):
            return "every item sent, no MISSION_ACK from the autopilot: read the fence back to know whether it took it"
        return super()._silence()
