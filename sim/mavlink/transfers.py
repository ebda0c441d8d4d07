"""Mission and fence transfers: MISSION_COUNT / MISSION_ITEM(_INT) uploads, MISSION_REQUEST_LIST /
MISSION_REQUEST(_INT) downloads, MISSION_ACK, MISSION_CLEAR_ALL.

Each link has its own transfer (:class:`MissionState`), moved by the table
:data:`MISSION_TRANSFERS`; an illegal move raises :class:`flowpilot.statemachine.IllegalTransition`,
which the endpoint counts in ``protocol_errors``.  The vehicle holds mission types 0 (mission),
1 (fence) and 2 (rally); others are answered MAV_MISSION_UNSUPPORTED.  An upload asks again for
the item it waits for every :data:`MISSION_RETRY_S` and is cancelled after
:data:`MISSION_TIMEOUT_S` of silence.  A download of the mission gives home as item 0 (as
ArduPilot).  The vehicle has one upload per mission type at a time, whatever the link: while one
is under way, downloads of that type and uploads by another system are refused
MAV_MISSION_DENIED (ArduPilot's MissionItemProtocol), and the items are asked for with
MISSION_REQUEST by ArduPilot, MISSION_REQUEST_INT by PX4.  A fence upload is checked item by item and becomes the vehicle's
:class:`sim.autopilot.fence.FenceZones` (:func:`fence_zones_from_items`) when complete.

Sources: ArduPilot libraries/GCS_MAVLink/MissionItemProtocol*.cpp (mission/fence transfers, 8 s
upload timeout).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from enum import Enum
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core.frames import GeodeticPoint, ned_from_geodetic
from flowpilot.statemachine import TransitionTable
from sim.autopilot.fence import (
    CMD_CIRCLE_EXCLUSION, CMD_CIRCLE_INCLUSION, CMD_POLY_EXCLUSION, CMD_POLY_INCLUSION, CMD_RETURN_POINT,
    FENCE_COMMANDS, FenceCircle, FencePolygon, FenceZones,
)
from sim.mavlink.setpoints import all_finite

if TYPE_CHECKING:
    from sim.mavlink.endpoint import Link

log = logging.getLogger(__name__)

M = mavlink2

MISSION_RETRY_S = 1.0
MISSION_TIMEOUT_S = 8.0  #: ArduPilot's upload timeout


# --- the transfer state machine ---------------------------------------------------------------------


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


# --- fences from mission items (pure) ------------------------------------------------------------------


def _fence_item_error(item: MissionItem) -> int | None:
    """A MAV_MISSION_RESULT for a fence item that cannot be accepted, else None."""
    if item.command not in FENCE_COMMANDS:
        return M.MAV_MISSION_UNSUPPORTED
    if not all_finite(item.param1, item.z):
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


# --- the endpoint's handlers ------------------------------------------------------------------------------


class MissionTransfersMixin:
    """The mission protocol of :class:`MavlinkVehicle`.  Uses the endpoint's ``missions``
    (mission type -> stored items), ``links``, ``vehicle`` (its time, home, origin and fence),
    ``_send`` and ``_for_us``."""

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

    def _request_item(self, link: Link, target: tuple[int, int], seq: int, mt: int) -> None:
        """Ask the uploader for item ``seq``: ArduPilot's MissionItemProtocol asks with MISSION_REQUEST
        (queued_request_send), PX4 with MISSION_REQUEST_INT; either is answered with MISSION_ITEM_INT."""
        if self.personality.name == "ardupilot":
            self._send(link, link.mav.mission_request_encode(*target, seq, mt))
        else:
            self._send(link, link.mav.mission_request_int_encode(*target, seq, mt))

    def _busy(self, link: Link, msg, mt: int, uploads_too: bool) -> bool:
        """Whether an upload of type ``mt`` is under way (on any link: the autopilot has one transfer
        per mission type): downloads are then refused, and uploads by another system (ArduPilot's
        MissionItemProtocol: MAV_MISSION_DENIED "until done or timeout"; PX4 keeps one transfer in
        progress across its links too).  Answered with MAV_MISSION_DENIED when busy."""
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        for other in self.links:
            ms = other.mission
            if ms.state is Transfer.RECEIVING and ms.mission_type == mt:
                if uploads_too and other is link and ms.peer == src:
                    continue  # the uploader starting again
                self._mission_ack(link, msg, M.MAV_MISSION_DENIED, mt)
                return True
        return False

    def _mission_move(self, link: Link, event: TransferEvent) -> None:
        link.mission.state = MISSION_TRANSFERS.next(link.mission.state, event)

    # --- uploads ------------------------------------------------------------------------------------

    def _h_mission_count(self, link: Link, msg) -> None:
        mt = self._supported_mission_type(link, msg)
        if mt is None:
            return
        if self._busy(link, msg, mt, uploads_too=True):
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
        self._request_item(link, (msg.get_srcSystem(), msg.get_srcComponent()), 0, mt)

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
        if scale != 1.0 and not (abs(msg.x * scale) < 2**31 and abs(msg.y * scale) < 2**31):
            # MISSION_ITEM's float x/y stored as MISSION_ITEM_INT's int32 (NaN fails too)
            self._mission_ack(link, msg, M.MAV_MISSION_INVALID_PARAM5_X if not abs(msg.x * scale) < 2**31
                              else M.MAV_MISSION_INVALID_PARAM6_Y, mt)
            self._mission_move(link, TransferEvent.FAIL)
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
            self._request_item(link, (msg.get_srcSystem(), msg.get_srcComponent()), len(ms.items), mt)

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

    def _mission_timeouts(self) -> None:
        """Re-request or cancel the uploads that wait (called every frame)."""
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
                self._request_item(link, (s, c), len(ms.items), ms.mission_type)

    # --- downloads ----------------------------------------------------------------------------------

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
        if mt is None or self._busy(link, msg, mt, uploads_too=False):
            return
        self._mission_move(link, TransferEvent.REQUEST_LIST)
        link.mission.mission_type = mt
        n = len(self._mission_items_for_download(mt))
        self._send(link, link.mav.mission_count_encode(msg.get_srcSystem(), msg.get_srcComponent(), n, mt))
        if n == 0:
            self._mission_move(link, TransferEvent.ACK)

    def _h_mission_request_int(self, link: Link, msg, as_int: bool = True) -> None:
        mt = self._supported_mission_type(link, msg)
        if mt is None or self._busy(link, msg, mt, uploads_too=False):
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

    # --- the rest -------------------------------------------------------------------------------------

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


MISSION_HANDLERS = {
    "MISSION_COUNT": MissionTransfersMixin._h_mission_count,
    "MISSION_ITEM_INT": MissionTransfersMixin._h_mission_item_int,
    "MISSION_ITEM": MissionTransfersMixin._h_mission_item,
    "MISSION_REQUEST_LIST": MissionTransfersMixin._h_mission_request_list,
    "MISSION_REQUEST_INT": MissionTransfersMixin._h_mission_request_int,
    "MISSION_REQUEST": MissionTransfersMixin._h_mission_request,
    "MISSION_ACK": MissionTransfersMixin._h_mission_ack,
    "MISSION_CLEAR_ALL": MissionTransfersMixin._h_mission_clear_all,
}
