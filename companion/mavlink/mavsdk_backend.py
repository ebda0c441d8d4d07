"""The MAVSDK backend of ``companion fly``: the face of :mod:`companion.mavlink.backends` over MAVSDK 4's
native binding (``mavsdk`` 4.x, ctypes over ``libcmavsdk``; not the gRPC MAVSDK-Python).

What MAVSDK does and what is ours
---------------------------------
MAVSDK owns the socket, the MAVLink parser, the companion's heartbeat, command retries and the
parameter protocol.  It identifies as a companion computer (``ComponentType.COMPANION_COMPUTER``,
heartbeat type MAV_TYPE_ONBOARD_CONTROLLER) with component id 191 (MAV_COMP_ID_ONBOARD_COMPUTER,
MAVSDK's default would be 195) and system id 1 (MAVSDK's default for a companion: a vehicle whose
autopilot is not system 1 needs that changed here; the pymavlink backend adopts the autopilot's).

Connection URLs are those of the pymavlink backend (:func:`companion.mavlink.link.parse_url`), translated
by :func:`mavsdk_url`: ``udpin:H:P`` -> ``udpin://H:P``, ``udpout:H:P`` -> ``udpout://H:P``,
``tcp:H:P`` -> ``tcpout://H:P``, ``tcpin:H:P`` -> ``tcpin://H:P``, ``/dev/ttyX,B`` ->
``serial:///dev/ttyX:B``.

Events (the same objects as :mod:`companion.mavlink.session`'s, in the order MAVSDK delivers
them on its callback thread; ``status`` is updated by the app as it consumes them):

=================  ==============================================================================
Heartbeat          ``MavlinkDirect.subscribe_message("HEARTBEAT")`` of the autopilot component: the
                   raw base_mode/custom_mode, so the mode is named as pymavlink names it
                   (:func:`~companion.mavlink.session.mode_name`), not as MAVSDK's FlightMode (which
                   calls ArduCopter's GUIDED "OFFBOARD" and BRAKE "HOLD")
Sample             ``Telemetry.position_velocity_ned`` (LOCAL_POSITION_NED) +
                   ``attitude_quaternion`` + ``attitude_angular_velocity_body`` (both from one
                   ATTITUDE_QUATERNION), paired by :class:`~companion.mavlink.session.StreamPairer` as the
                   pymavlink backend pairs them (each position with the attitude nearest in
                   time, whatever the offset between the streams).  At most one sample waits
                   for the app (:class:`~companion.mavlink.backends.EventQueue`).  The quaternion
                   carries the autopilot's time (``timestamp_us`` = time_boot_ms x 1000); MAVSDK 4's
                   position carries none, so each position callback is matched, by its values, to
                   the LOCAL_POSITION_NED the incoming interception saw on the wire, whose
                   time_boot_ms it takes.  (Pairing by arrival instead would lock onto the wrong
                   phase: seen here, a position paired with the previous instant's attitude, a
                   whole period late.)  ``received_s`` is when MAVSDK received the later of the two.
                   ATTITUDE also feeds MAVSDK's angular velocity; only the rates that follow a
                   quaternion are used.
GpsStatus          ``Telemetry.gps_info`` (GPS_RAW_INT; MAVSDK's FixType numbers are GPS_FIX_TYPE's)
LandedState        ``Telemetry.landed_state`` (EXTENDED_SYS_STATE; same numbers as MAV_LANDED_STATE)
HomePosition       ``Telemetry.home`` (HOME_POSITION: lat, lon, AMSL altitude, local NED)
StatusText         ``Telemetry.status_text`` (severity = 7 - MAVSDK's StatusTextType)
ParamValue         one per parameter :meth:`MavsdkBackend.read_params` read
=================  ==============================================================================

Commands: ``set_mode`` is MAV_CMD_DO_SET_MODE through ``MavlinkDirect.send_command`` with the
numbers pymavlink uses (MAVSDK has no "set mode by name", and its FlightMode HOLD, what
``Offboard.stop()`` selects, is BRAKE on ArduCopter and AUTO.LOITER on PX4, not the LOITER the app
asks for); ``arm`` is ``Action.arm``; ``takeoff`` is ``Action.set_takeoff_altitude`` +
``Action.takeoff`` on ArduPilot and NAV_TAKEOFF through ``MavlinkDirect`` on PX4 (see
:meth:`MavsdkBackend.takeoff`: MAVSDK's PX4 take-off writes the parameter MIS_TAKEOFF_ALT);
``read_params`` is ``Param.get_param_float`` then ``get_param_int`` (ArduPilot's
GUID_OPTIONS and ANGLE_MAX are integers to MAVSDK); ``request_home`` is MAV_CMD_REQUEST_MESSAGE
HOME_POSITION; ``request_streams`` sets ``Telemetry.set_rate_*`` (LOCAL_POSITION_NED and
ATTITUDE_QUATERNION at the control rate, GPS_RAW_INT and EXTENDED_SYS_STATE at 4 % of it) and,
with MAV_CMD_SET_MESSAGE_INTERVAL, the mode signal of :func:`companion.mavlink.backends.mode_streams`:
HEARTBEAT at a fifth of the control rate on ArduPilot (its own is 1 Hz), CURRENT_MODE at the
control rate on PX4 (which refuses a heartbeat rate); a CURRENT_MODE with a new mode is a
Heartbeat event, as in the pymavlink backend.

Setpoints through the offboard API
----------------------------------
``send_attitude`` is ``Offboard.set_attitude(Attitude(roll_deg, pitch_deg, yaw_deg,
thrust_value))`` with the Euler angles of the quaternion (:func:`companion.core.frames.euler_from_quat`);
MAVSDK turns them back into the same quaternion (Z-Y-X, float32: exact to ~1e-7 away from
pitch +-90 deg) and sends SET_ATTITUDE_TARGET with type_mask 7.  MAVSDK 4 has no quaternion
variant, and ``set_attitude_rate`` would carry the rates without the attitude, so what is lost
against the pymavlink backend is **the body-rate feed-forward** (sent as "ignore") and **the
sample's time_boot_ms** (MAVSDK stamps its own clock).  ``thrust`` is clamped to 0..1 as MAVSDK
documents it; its meaning is the app's (normalised thrust on PX4 and on ArduCopter with
GUID_OPTIONS bit 3, else ArduCopter's climb-rate demand, 0.5 = hold altitude).  ``send_hold`` is
``Offboard.set_velocity_ned`` of zero with the current heading (MAVSDK does not ignore yaw there:
zero would turn the vehicle north).

MAVSDK resends the last setpoint by itself, and this backend does not let it.  Once a setpoint is
set, MAVSDK's offboard plugin sends it again every 50 ms (``SEND_INTERVAL_S``) until the plugin is
stopped, in every mode, on both autopilots; a new setpoint only pushes the next resend 50 ms
later.  What MAVSDK 4 does by itself:

* ``Offboard.start()`` selects OFFBOARD on PX4 and **GUIDED on ArduCopter** (DO_SET_MODE 4; MAVSDK
  maps GUIDED to its FlightMode OFFBOARD), so offboard does work on ArduPilot.
* ``Offboard.stop()`` stops the resending **and changes the mode**: AUTO.LOITER on PX4, BRAKE on
  ArduCopter.  Unusable for a stand-down: the pilot's mode choice would be overridden, and the
  app's own hand-back mode (LOITER, LAND, RTL) would race it.
* On its own it stops only some time after a heartbeat shows another mode.  Measured against the
  simulator (real time, 50 setpoints at 50 Hz, then no more calls and a switch to LOITER):
  MAVSDK 4.1 went on sending the last SET_ATTITUDE_TARGET for 2.3 s, 46 messages, on ArduCopter
  and on PX4 alike, with or without ``Offboard.start()``; while the mode stays GUIDED/OFFBOARD
  (the telemetry-loss case) it never stops.

So (1) every setpoint leaving MAVSDK passes this backend's outgoing-message filter
(``mavsdk_subscribe_outgoing_messages_json``, MAVSDK's message interception: a false return drops
the message before it reaches the link): a SET_ATTITUDE_TARGET / SET_POSITION_TARGET_* leaves
only as the answer to a ``send_attitude`` / ``send_hold`` call not yet answered, with that call's
content (MAVSDK's quaternion of the Euler angles, the thrust, the yaw), and within
``ADMIT_MAX_AGE_S`` (0.1 s) of the call; MAVSDK's resends, and the second copy it sends when a
setpoint type is first set, are dropped and counted in ``counters.resends_dropped``.  So at most
one message per call ever reaches the vehicle, whatever MAVSDK's timer does.  (2)
``stop_setpoints`` destroys the offboard plugin, which stops its resend timer without a mode change
(a plugin is made afresh on the next setpoint).  The app never calls ``Offboard.start()``: it
selects GUIDED/OFFBOARD itself through ``set_mode``.  Hence stand-down, failsafes, telemetry loss
and Ctrl-C leave nothing being sent on the companion's behalf, as with the pymavlink backend.

Logs and counters
-----------------
MAVSDK does not hand out raw packets on a network connection, but its interception sees every
message both ways as JSON (name, ids, fields); ``on_packet`` gets each one re-encoded with
pymavlink (MAVLink 2, same ids and fields; sequence numbers are the re-encoder's, signing and
unknown messages are not kept, and fields pymavlink's dialect lacks are dropped), so the tlog
holds the flight as MAVSDK saw it, in both directions, MAVSDK's own heartbeats and command retries
included and the dropped resends excluded.  ``counters``: ``received`` (messages from the
autopilot component), ``ignored`` (from anything else, or before the autopilot's first heartbeat),
``sent`` (messages that left), ``samples``, ``resends_dropped``; ``bad_packets`` counts only
non-finite telemetry values (MAVSDK drops packets with a bad CRC without saying so).

What this backend cannot do that the pymavlink one does: body-rate feed-forward; the sample's own
time_boot_ms on the setpoint; bad-CRC counts; an own system id learned from the autopilot; a
bit-exact tlog; a MAVLink-level latency as low (every message crosses MAVSDK's threads and two
Python callbacks: about 0.6-0.8 ms median from reception to setpoint against 0.4 ms, measured
on the simulator at 5x on two cores).  ``heartbeat()`` is a no-op: MAVSDK
sends the companion's 1 Hz heartbeat itself from the moment the connection is open.
"""

from __future__ import annotations

import asyncio
import collections
import ctypes
import json
import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from mavsdk.cmavsdk_loader import _cmavsdk_lib
from mavsdk.component_type import ComponentType
from mavsdk.enums import ForwardingOption
from mavsdk.exceptions import ConnectionError as MavsdkConnectionError
from mavsdk.logging import LogLevel, log_subscribe, log_unsubscribe
from mavsdk.mavsdk import Configuration, Mavsdk
from mavsdk.plugins.action import Action, ActionResult
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectResult, MavlinkMessage
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardError, VelocityNedYaw
from mavsdk.plugins.param import Param, ParamError, ParamResult
from mavsdk.plugins.telemetry import Telemetry, TelemetryResult
from mavsdk.types import InterceptJsonCallback
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.frames import euler_from_quat, quat_from_euler
from companion.mavlink.link import parse_url
from companion.mavlink.backends import EventQueue, mode_streams
from companion.mavlink.session import (
    COMPANION_COMPONENT, GpsStatus, Heartbeat, HomePosition, LandedState, LinkCounters, ParamValue,
    StatusText, StreamPairer, prearm_status, VehicleStatus, current_mode_heartbeat, firmware_of, mode_name,
)

log = logging.getLogger(__name__)
_mavsdk_log = logging.getLogger("companion.mavsdk")

SETPOINT_MESSAGES = frozenset({"SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"})
COMMAND_TIMEOUT_S = 10.0  # MAVSDK retries and times out by itself (about 1.5 s); this only bounds a lost callback
_NOT_AUTOPILOTS = {mavlink.MAV_TYPE_GCS, mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_TYPE_GIMBAL,
                   mavlink.MAV_TYPE_CAMERA, mavlink.MAV_TYPE_ADSB}
ADMIT_MAX_AGE_S = 0.1  # a setpoint that could not leave MAVSDK within this of its call is stale: dropped
_Q_MATCH = 1e-4  # a setpoint message must carry its call's quaternion, thrust or yaw to this
_POS_FIELDS = ("x", "y", "z", "vx", "vy", "vz")


def mavsdk_url(url: str) -> str:
    """MAVSDK's connection URL for a pymavlink/MAVProxy one (see the module docstring)."""
    ep = parse_url(url)
    if ep.kind == "serial":
        return f"serial://{ep.device}:{ep.baud}"
    scheme = {"udpin": "udpin", "udpout": "udpout", "tcp": "tcpout", "tcpin": "tcpin"}[ep.kind]
    return f"{scheme}://{ep.host}:{ep.port}"


@dataclass
class MavsdkCounters(LinkCounters):
    """:class:`LinkCounters` plus the setpoint resends of MAVSDK's offboard plugin that were dropped."""

    resends_dropped: int = 0


@dataclass(frozen=True)
class _Admit:
    """A setpoint call whose message has not left yet: the message's name and the content it must
    carry (what MAVSDK makes of the call's values), and when the call was made."""

    name: str
    at_s: float  # time.perf_counter() of the call
    quat: tuple = ()  # SET_ATTITUDE_TARGET: (w, x, y, z) as MAVSDK computes it
    thrust: float = 0.0
    yaw_rad: float = 0.0  # SET_POSITION_TARGET_LOCAL_NED (the hold, or a climb straight up)
    down_m_s: float = 0.0  # its vz (float32, as MAVSDK sends it)

    def matches(self, name: str, fields: dict) -> bool:
        if name != self.name:
            return False
        try:
            if name == "SET_ATTITUDE_TARGET":
                q = np.asarray(fields["q"], dtype=float)
                e = np.asarray(self.quat)
                return (min(np.max(np.abs(q - e)), np.max(np.abs(q + e))) < _Q_MATCH
                        and abs(float(fields["thrust"]) - self.thrust) < _Q_MATCH)
            velocity = [float(fields[k]) for k in ("vx", "vy", "vz")]
            dyaw = math.remainder(float(fields["yaw"]) - self.yaw_rad, 2 * math.pi)
            return velocity == [0.0, 0.0, self.down_m_s] and abs(dyaw) < _Q_MATCH
        except (KeyError, TypeError, ValueError):
            return False


# --- MAVSDK's message interception (in libcmavsdk's C API, not wrapped by the Python package) ---------


def _bind_interception():
    """(subscribe_in, unsubscribe_in, subscribe_out, unsubscribe_out, callback type) from libcmavsdk."""
    names = ("mavsdk_subscribe_incoming_messages_json", "mavsdk_unsubscribe_incoming_messages_json",
             "mavsdk_subscribe_outgoing_messages_json", "mavsdk_unsubscribe_outgoing_messages_json")
    lib = _cmavsdk_lib
    missing = [n for n in names if not hasattr(lib, n)]
    if missing:
        raise RuntimeError(f"this libcmavsdk lacks {', '.join(missing)}: the MAVSDK backend needs MAVSDK's message "
                           "interception to keep MAVSDK from resending stale setpoints; use mavsdk 4.1 or the pymavlink "
                           "backend")
    funcs = [getattr(lib, n) for n in names]
    for sub, unsub in (funcs[0:2], funcs[2:4]):
        sub.argtypes = [ctypes.c_void_p, InterceptJsonCallback, ctypes.c_void_p]
        sub.restype = ctypes.c_void_p
        unsub.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        unsub.restype = None
    return (*funcs, InterceptJsonCallback)


class _Reencoder:
    """MAVSDK's JSON view of a message -> MAVLink 2 bytes (pymavlink's ardupilotmega dialect)."""

    def __init__(self) -> None:
        self._mav = mavlink.MAVLink(None)
        self._classes = {cls.msgname: cls for cls in mavlink.mavlink_map.values()}

    def encode(self, name: str, system_id: int, component_id: int, fields_json: str) -> bytes | None:
        cls = self._classes.get(name)
        if cls is None:
            return None
        fields = json.loads(fields_json)
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
        args = []
        for fname, ftype in zip(cls.fieldnames, cls.fieldtypes):
            value, n = fields.get(fname), lengths.get(fname, 0)
            real = ftype in ("float", "double")
            if ftype == "char":
                value = (value or "").encode("latin-1", errors="replace") if n else (value or "")
            elif n:
                items = list(value or [])[:n]
                items += [None] * (n - len(items))
                value = [(math.nan if v is None else float(v)) if real else int(v or 0) for v in items]
            elif value is None:
                value = math.nan if real else 0
            else:
                value = float(value) if real else int(value)
            args.append(value)
        msg = cls(*args)
        self._mav.srcSystem, self._mav.srcComponent = system_id & 0xFF, component_id & 0xFF
        data = msg.pack(self._mav)
        self._mav.seq = (self._mav.seq + 1) % 256
        return bytes(data)


# --- the backend ---------------------------------------------------------------------------------------


class MavsdkBackend:
    """See the module docstring."""

    name = "mavsdk"

    def __init__(self) -> None:
        self.status = VehicleStatus()
        self.counters = MavsdkCounters()
        self.on_packet = None  # callback(bytes) for every message sent or received (re-encoded)
        self._events = EventQueue(self.counters)
        self._loop: asyncio.AbstractEventLoop | None = None
        self._mavsdk = None
        self._system = None
        self._telemetry = self._action = self._direct = self._param = None
        self._offboard = None
        self._autopilot_wait = None
        self._attached = asyncio.Event()
        self._closed = False
        self._intercepts: list = []  # (unsubscribe, handle)
        self._c_callbacks: list = []  # ctypes trampolines kept alive
        # the autopilot: learned from its first heartbeat by the incoming interceptor
        self._target: tuple[int, int] | None = None
        self._firmware = "other"
        # setpoint filter (outgoing interceptor, on MAVSDK's sender thread)
        self._admit_lock = threading.Lock()
        self._admits: collections.deque[_Admit] = collections.deque(maxlen=64)  # calls not yet on the wire
        # sample pairing (loop thread)
        self._pairer = StreamPairer()
        self._att = None  # (time_boot_ms, (w, x, y, z), (p, q, r) or None until its rates arrive)
        self._last_heartbeat: Heartbeat | None = None
        # LOCAL_POSITION_NED as the receive thread intercepted them, oldest first: (time_boot_ms,
        # values, perf_counter s); MAVSDK's position callback carries no time, so it is matched here
        self._pos_stamps: collections.deque = collections.deque(maxlen=64)
        self._pos_stamps_lock = threading.Lock()
        self._att_rx_s: dict[int, float] = {}  # ATTITUDE_QUATERNION receive time by time_boot_ms
        self._yaw_rad = 0.0
        # tlog: messages queued by the interceptors, re-encoded on the loop thread
        self._tlog_queue: collections.deque = collections.deque()
        self._drain_pending = False
        self._reencoder = _Reencoder()

    # --- threads -> loop -----------------------------------------------------------------------

    def _post(self, fn, *args) -> None:
        """Run fn(*args) on the event loop (called from MAVSDK's threads)."""
        loop = self._loop
        if loop is None or self._closed:
            return
        try:
            loop.call_soon_threadsafe(fn, *args)
        except RuntimeError:  # the loop is closed: nothing left to tell
            pass

    def _emit(self, event) -> None:
        if not self._closed:
            self._events.put_nowait(event)

    async def _mavsdk_call(self, start, what: str):
        """Start one of MAVSDK's *_async calls (``start(callback)``) and await its callback's arguments."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()

        def done(*args):  # MAVSDK's callback thread
            self._post(lambda: fut.done() or fut.set_result(args))

        try:
            start(done)
            return await asyncio.wait_for(fut, COMMAND_TIMEOUT_S)
        except asyncio.TimeoutError:
            log.warning("MAVSDK did not answer %s within %g s", what, COMMAND_TIMEOUT_S)
        except Exception as e:  # noqa: BLE001 - a MAVSDK call that fails is a refusal, logged
            log.warning("MAVSDK %s failed: %s", what, e)
        return None

    # --- open / close --------------------------------------------------------------------------

    async def open(self, url: str) -> None:
        self._loop = asyncio.get_running_loop()
        connection = mavsdk_url(url)
        sub_in, unsub_in, sub_out, unsub_out, callback_type = _bind_interception()
        log_subscribe(_forward_mavsdk_log)
        config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        config.component_id = COMPANION_COMPONENT
        self._mavsdk = Mavsdk(config)
        for sub, unsub, fn in ((sub_in, unsub_in, self._on_incoming), (sub_out, unsub_out, self._on_outgoing)):
            cb = callback_type(fn)
            self._c_callbacks.append(cb)
            self._intercepts.append((unsub, sub(self._mavsdk._handle, cb, None)))
        try:
            await self._loop.run_in_executor(
                None, self._mavsdk.add_any_connection_with_handle_and_forwarding, connection, ForwardingOption.OFF)
        except MavsdkConnectionError as e:
            await self.close()
            raise OSError(f"cannot open {url} (MAVSDK {connection}): {e}") from e
        log.debug("MAVSDK %s on %s", self._mavsdk.version(), connection)
        self._autopilot_wait = self._mavsdk.first_autopilot_async(-1.0, lambda system: self._post(self._attach, system))

    def _attach(self, system) -> None:
        """The autopilot is known to MAVSDK: make the plugins and subscribe (loop thread)."""
        if self._closed or system is None or self._system is not None:
            return
        self._system = system
        self._telemetry, self._action = Telemetry(system), Action(system)
        self._direct, self._param = MavlinkDirect(system), Param(system)
        t, post = self._telemetry, self._post
        t.subscribe_position_velocity_ned(lambda d, _: post(self._on_position, d))
        t.subscribe_attitude_quaternion(lambda d, _: post(self._on_quaternion, d))
        t.subscribe_attitude_angular_velocity_body(lambda d, _: post(self._on_rates, d))
        t.subscribe_gps_info(lambda d, _: post(self._emit, GpsStatus(int(d.fix_type), int(d.num_satellites))))
        t.subscribe_landed_state(lambda d, _: post(self._emit, LandedState(int(d))))
        t.subscribe_home(lambda d, _: post(self._on_home, d))
        t.subscribe_status_text(lambda d, _: post(self._emit, StatusText(7 - int(d.type), d.text)))
        self._direct.subscribe_message("HEARTBEAT", lambda m, _: post(self._on_heartbeat, m))
        self._direct.subscribe_message("SYS_STATUS", lambda m, _: post(self._on_sys_status, m))
        try:
            self._direct.subscribe_message("CURRENT_MODE", lambda m, _: post(self._on_current_mode, m))
        except Exception as e:  # noqa: BLE001 - a MAVSDK without the message: heartbeats only
            log.debug("MAVSDK cannot subscribe to CURRENT_MODE: %s", e)
        self._attached.set()
        log.debug("MAVSDK found the autopilot, system %d", system.get_system_id())

    async def close(self) -> None:
        if self._closed:
            return
        self._stop_offboard()
        self._closed = True
        m, self._mavsdk = self._mavsdk, None
        if m is not None:
            if self._autopilot_wait is not None:
                m.cancel_first_autopilot(self._autopilot_wait)
            for unsub, handle in self._intercepts:
                unsub(m._handle, handle)
            self._intercepts.clear()
            await asyncio.get_running_loop().run_in_executor(None, m.destroy)
        log_unsubscribe()
        self._drain()
        self._events.put_nowait(None)

    # --- interception (MAVSDK's receive and sender threads) ------------------------------------

    def _on_incoming(self, msg, _user_data) -> int:
        try:
            name = msg.message_name.decode()
            ids = (msg.system_id, msg.component_id)
            if self._target is None and name == "HEARTBEAT":
                fields = json.loads(msg.fields_json)
                if fields.get("type") not in _NOT_AUTOPILOTS and fields.get("autopilot") != mavlink.MAV_AUTOPILOT_INVALID:
                    self._target = ids
                    self._firmware = firmware_of(int(fields.get("autopilot", 0)))
            if ids == self._target:
                self.counters.received += 1
                if name == "LOCAL_POSITION_NED":
                    f = json.loads(msg.fields_json)
                    stamp = (int(f["time_boot_ms"]), tuple(float(f[k]) for k in _POS_FIELDS), time.perf_counter())
                    with self._pos_stamps_lock:
                        self._pos_stamps.append(stamp)
                elif name == "ATTITUDE_QUATERNION":
                    rx = self._att_rx_s
                    rx[int(json.loads(msg.fields_json)["time_boot_ms"])] = time.perf_counter()
                    if len(rx) > 64:
                        del rx[next(iter(rx))]
            else:
                self.counters.ignored += 1
            self._queue_tlog(name, msg.system_id, msg.component_id, msg.fields_json)
        except Exception:  # noqa: BLE001 - never raise into MAVSDK
            log.exception("incoming message not logged")
        return 1

    def _on_outgoing(self, msg, _user_data) -> int:
        try:
            name = msg.message_name.decode()
            if name in SETPOINT_MESSAGES:
                fields = json.loads(msg.fields_json)
                passed = self._take_admit(name, fields)
                if not passed:
                    self.counters.resends_dropped += 1
                    if log.isEnabledFor(logging.DEBUG):
                        log.debug("dropped %s %s", name, msg.fields_json)
                    return 0
            self.counters.sent += 1
            self._queue_tlog(name, msg.system_id, msg.component_id, msg.fields_json)
            return 1
        except Exception:  # noqa: BLE001 - never raise into MAVSDK; an unchecked setpoint does not leave
            log.exception("outgoing message filter failed")
            return 0

    def _take_admit(self, name: str, fields: dict) -> bool:
        """Whether this setpoint message is the answer to a call not yet on the wire (and not
        older than ``ADMIT_MAX_AGE_S``); that call and any before it are then used up."""
        now = time.perf_counter()
        with self._admit_lock:
            while self._admits and now - self._admits[0].at_s > ADMIT_MAX_AGE_S:
                self._admits.popleft()
            for i, admit in enumerate(self._admits):
                if admit.matches(name, fields):
                    for _ in range(i + 1):
                        self._admits.popleft()
                    return True
        return False

    def _queue_tlog(self, name: bytes | str, system_id: int, component_id: int, fields_json: bytes) -> None:
        if self.on_packet is None:
            return
        self._tlog_queue.append((name, system_id, component_id, fields_json))
        if not self._drain_pending:
            self._drain_pending = True
            self._post(self._drain)

    def _drain(self) -> None:
        self._drain_pending = False
        while self._tlog_queue:
            name, sysid, compid, fields_json = self._tlog_queue.popleft()
            if self.on_packet is None:
                continue
            try:
                packet = self._reencoder.encode(name, sysid, compid, fields_json.decode())
            except Exception as e:  # noqa: BLE001 - one message the dialect cannot hold
                log.debug("%s not re-encoded for the tlog: %s", name, e)
                continue
            if packet is not None:
                self.on_packet(packet)

    # --- events (loop thread) ------------------------------------------------------------------

    def _on_heartbeat(self, msg) -> None:
        if (msg.system_id, msg.component_id) != self._target:
            return
        f = json.loads(msg.fields_json)
        base, custom = int(f.get("base_mode", 0)), int(f.get("custom_mode", 0))
        hb = Heartbeat(firmware=self._firmware, mode=mode_name(self._firmware, base, custom),
                       armed=bool(base & mavlink.MAV_MODE_FLAG_SAFETY_ARMED),
                       system_status=int(f.get("system_status", 0)), custom_mode=custom, base_mode=base)
        self._last_heartbeat = hb
        self._emit(hb)

    def _on_sys_status(self, msg) -> None:
        if (msg.system_id, msg.component_id) != self._target:
            return
        f = json.loads(msg.fields_json)
        self._emit(prearm_status(int(f.get("onboard_control_sensors_present", 0)),
                                 int(f.get("onboard_control_sensors_health", 0))))

    def _on_current_mode(self, msg) -> None:
        """PX4's CURRENT_MODE (see :mod:`companion.mavlink.session`): a mode change before the
        next 1 Hz heartbeat."""
        if (msg.system_id, msg.component_id) != self._target:
            return
        custom = int(json.loads(msg.fields_json).get("custom_mode", 0))
        hb = current_mode_heartbeat(self._last_heartbeat, custom)
        if hb is not None:
            self._last_heartbeat = hb
            self._emit(hb)

    def _on_position(self, d) -> None:
        values = (d.position.north_m, d.position.east_m, d.position.down_m,
                  d.velocity.north_m_s, d.velocity.east_m_s, d.velocity.down_m_s)
        if not all(math.isfinite(v) for v in values):
            self.counters.bad_packets += 1
            return
        stamp = self._position_stamp(values)
        if stamp is None:
            log.debug("a position MAVSDK delivered was not seen on the wire: no time for it, skipped")
            return
        self._samples(self._pairer.push_position(stamp[0], values, stamp[2]))

    def _position_stamp(self, values) -> tuple | None:
        """The intercepted LOCAL_POSITION_NED these callback values came from (the oldest that
        matches; older unmatched ones were not delivered and are dropped)."""
        with self._pos_stamps_lock:
            for i, stamp in enumerate(self._pos_stamps):
                if all(math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6) for a, b in zip(stamp[1], values)):
                    for _ in range(i + 1):
                        self._pos_stamps.popleft()
                    return stamp
        return None

    def _on_quaternion(self, q) -> None:
        values = (q.w, q.x, q.y, q.z)
        if not all(math.isfinite(v) for v in values) or abs(math.hypot(*values) - 1.0) > 0.01:
            self.counters.bad_packets += 1
            self._att = None
            return
        # MAVSDK calls the angular-velocity callback of this same message next
        self._att = (int(q.timestamp_us) // 1000, values, None)
        self._yaw_rad = float(euler_from_quat(np.array(values))[2])

    def _on_rates(self, w) -> None:
        if self._att is None or self._att[2] is not None:
            return  # not the ATTITUDE_QUATERNION's (ATTITUDE feeds MAVSDK's angular velocity too)
        values = (w.roll_rad_s, w.pitch_rad_s, w.yaw_rad_s)
        if not all(math.isfinite(v) for v in values):
            self.counters.bad_packets += 1
            self._att = None
            return
        t_att, quat = self._att[0], self._att[1]
        self._att = (t_att, quat, values)
        received_s = self._att_rx_s.get(t_att, time.perf_counter())
        self._samples(self._pairer.push_attitude(t_att, tuple(quat) + tuple(values), received_s))

    def _samples(self, samples) -> None:
        """Samples paired as :class:`~companion.mavlink.session.StreamPairer` pairs them (the same
        rule as the pymavlink backend)."""
        for sample in samples:
            self.counters.samples += 1
            self._emit(sample)

    def _on_home(self, h) -> None:
        if not (math.isfinite(h.latitude_deg) and math.isfinite(h.longitude_deg)):
            return
        local = [h.local_north_m, h.local_east_m, h.local_down_m]
        local = [v if math.isfinite(v) else 0.0 for v in local]
        self._emit(HomePosition(h.latitude_deg, h.longitude_deg, h.absolute_altitude_m, np.array(local)))

    async def next_event(self):
        return await self._events.get()

    def has_event(self) -> bool:
        """Whether an event is waiting (then :meth:`next_event_nowait` returns it without yielding)."""
        return not self._events.empty()

    def next_event_nowait(self):
        return self._events.get_nowait()

    @property
    def newest_sample_ms(self) -> int | None:
        return self._events.newest_sample_ms

    # --- commands ------------------------------------------------------------------------------

    async def _ready(self) -> bool:
        if self._system is None and not self._closed:
            try:
                await asyncio.wait_for(self._attached.wait(), COMMAND_TIMEOUT_S)
            except asyncio.TimeoutError:
                return False
        return self._system is not None and not self._closed

    async def _command_long(self, command: int, *params: float) -> bool:
        """COMMAND_LONG through MavlinkDirect.send_command (MAVSDK retries it); True when accepted."""
        if not await self._ready():
            return False
        sysid, compid = self._target or (self._system.get_system_id(), 1)
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        p = [v if math.isfinite(v) else None for v in p]  # MAVSDK's JSON writes NaN as null
        fields = {"target_system": sysid, "target_component": compid, "command": command, "confirmation": 0,
                  **{f"param{i + 1}": v for i, v in enumerate(p)}}
        message = MavlinkMessage("COMMAND_LONG", 0, 0, sysid, compid, json.dumps(fields))
        out = await self._mavsdk_call(lambda cb: self._direct.send_command_async(message, cb), f"command {command}")
        if out is None:
            return False
        result, ack = out[0], out[1]
        if result != MavlinkDirectResult.SUCCESS:
            log.debug("command %d: %s", command, result.name)
            return False
        return int(json.loads(ack.fields_json or "{}").get("result", -1)) == mavlink.MAV_RESULT_ACCEPTED

    async def _run_action(self, start, what: str) -> bool:
        if not await self._ready():
            return False
        out = await self._mavsdk_call(start, what)
        if out is None or out[0] != ActionResult.SUCCESS:
            log.debug("%s: %s", what, out[0].name if out else "no answer")
            return False
        return True

    async def request_streams(self, rate_hz: float) -> bool:
        if not await self._ready():
            return False
        t = self._telemetry
        ok = True
        for setter, share in ((t.set_rate_position_velocity_ned_async, 1.0), (t.set_rate_attitude_quaternion_async, 1.0),
                              (t.set_rate_gps_info_async, 0.04), (t.set_rate_landed_state_async, 0.04)):
            rate = max(rate_hz * share, 1.0)
            out = await self._mavsdk_call(lambda cb, s=setter, r=rate: s(r, cb), setter.__name__)
            ok = ok and out is not None and out[0] == TelemetryResult.SUCCESS
        # HEARTBEAT on ArduPilot, CURRENT_MODE on PX4; SYS_STATUS for the pre-arm check
        for message_id, share in (*mode_streams(self._firmware), (mavlink.MAVLINK_MSG_ID_SYS_STATUS, 0.02)):
            rate = max(rate_hz * share, 1.0)
            ok = await self._command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate) and ok
        return ok

    async def request_home(self) -> bool:
        return await self._command_long(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)

    async def read_params(self, names) -> dict:
        out = {name: None for name in names}
        if not await self._ready():
            return out
        loop = asyncio.get_running_loop()
        for name in names:
            value = await loop.run_in_executor(None, self._get_param, name)
            out[name] = value
            if value is not None:
                self._emit(ParamValue(name, value))
        return out

    def _get_param(self, name: str) -> float | None:
        """Blocking (an executor thread): the parameter as a float whether it is a float or an int."""
        try:
            return float(self._param.get_param_float(name))
        except ParamError as e:
            if e.result != ParamResult.WRONG_TYPE:
                log.debug("parameter %s: %s", name, e.result.name)
                return None
        try:
            return float(self._param.get_param_int(name))
        except ParamError as e:
            log.debug("parameter %s: %s", name, e.result.name)
            return None

    async def set_mode(self, name: str) -> bool:
        try:
            if self._firmware == "px4":
                params = mavutil.px4_map[name]
            else:
                number = {v: k for k, v in mavutil.mode_mapping_acm.items()}[name]
                params = (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        except KeyError:
            log.error("no mode %r on %s", name, self._firmware)
            return False
        return await self._command_long(mavlink.MAV_CMD_DO_SET_MODE, *params)

    async def arm(self) -> bool:
        return await self._run_action(lambda cb: self._action.arm_async(cb), "arm")

    async def takeoff(self, altitude_m: float) -> bool:
        """Take off to ``altitude_m`` above home (the face's unit): MAV_CMD_NAV_TAKEOFF carries it
        as each firmware reads it, above home on ArduPilot, above mean sea level on PX4 (home's
        altitude from HOME_POSITION added).

        ArduPilot: ``Action.set_takeoff_altitude`` (MAVSDK only keeps it) and ``Action.takeoff``
        (NAV_TAKEOFF with param7 = that altitude; MAVSDK selects GUIDED first if it is not).  PX4:
        NAV_TAKEOFF with param7 = ``altitude_m`` through MavlinkDirect, as the pymavlink backend sends
        it, because MAVSDK's PX4 take-off altitude is the parameter MIS_TAKEOFF_ALT: a lasting change
        of the vehicle's configuration made by ``set_takeoff_altitude``, and then a NAV_TAKEOFF
        without an altitude."""
        if self._firmware == "px4":
            nan = math.nan
            amsl = float(altitude_m) + (self.status.home.alt_m if self.status.home is not None else 0.0)
            return await self._command_long(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, amsl)
        if not await self._run_action(lambda cb: self._action.set_takeoff_altitude_async(float(altitude_m), cb),
                                      "set_takeoff_altitude"):
            return False
        return await self._run_action(lambda cb: self._action.takeoff_async(cb), "takeoff")

    # --- setpoints -----------------------------------------------------------------------------

    def _offboard_plugin(self):
        if self._offboard is None and self._system is not None and not self._closed:
            self._offboard = Offboard(self._system)
        return self._offboard

    def _set(self, admit: _Admit, call) -> None:
        offboard = self._offboard_plugin()
        if offboard is None:
            return
        with self._admit_lock:
            self._admits.append(admit)
        try:
            call(offboard)
        except OffboardError as e:
            with self._admit_lock:
                if admit in self._admits:
                    self._admits.remove(admit)
            log.warning("MAVSDK refused the setpoint: %s", e)

    def send_attitude(self, time_boot_ms: int, quat_ned_frd, rate_frd_rad_s, thrust: float) -> None:
        """One attitude setpoint now (``time_boot_ms`` and ``rate_frd_rad_s`` cannot travel: see the
        module docstring)."""
        roll, pitch, yaw = euler_from_quat(np.asarray(quat_ned_frd, dtype=float))
        # what MAVSDK will send: its Z-Y-X quaternion of the float32 degrees
        r, p, y = (math.radians(float(np.float32(math.degrees(a)))) for a in (roll, pitch, yaw))
        thrust_value = min(max(float(thrust), 0.0), 1.0)
        admit = _Admit("SET_ATTITUDE_TARGET", time.perf_counter(), quat=tuple(quat_from_euler(r, p, y)),
                       thrust=float(np.float32(thrust_value)))
        attitude = Attitude(math.degrees(roll), math.degrees(pitch), math.degrees(yaw), thrust_value)
        self._set(admit, lambda o: o.set_attitude(attitude))

    def send_hold(self, time_boot_ms: int, climb_m_s: float = 0.0) -> None:
        """A velocity setpoint straight up at ``climb_m_s`` (zero: hold) at the current heading."""
        yaw_deg = math.degrees(self._yaw_rad)
        admit = _Admit("SET_POSITION_TARGET_LOCAL_NED", time.perf_counter(),
                       yaw_rad=math.radians(float(np.float32(yaw_deg))), down_m_s=float(np.float32(-float(climb_m_s))))
        self._set(admit, lambda o: o.set_velocity_ned(VelocityNedYaw(0.0, 0.0, -float(climb_m_s), yaw_deg)))

    def _stop_offboard(self) -> None:
        with self._admit_lock:
            self._admits.clear()
        offboard, self._offboard = self._offboard, None
        if offboard is not None:
            offboard.destroy()  # stops MAVSDK's resend timer; unlike Offboard.stop(), no mode change

    async def stop_setpoints(self) -> None:
        """Stop MAVSDK's resending of the last setpoint (without touching the mode)."""
        self._stop_offboard()

    def heartbeat(self) -> None:
        """Nothing to do: MAVSDK sends the companion's heartbeat (1 Hz) by itself."""


def _forward_mavsdk_log(level, message: str, file: str | None, line: int) -> bool:
    """MAVSDK's own log lines into Python logging (debug/info as debug); True: not printed by MAVSDK."""
    py_level = {LogLevel.WARN: logging.WARNING, LogLevel.ERROR: logging.ERROR}.get(level, logging.DEBUG)
    _mavsdk_log.log(py_level, "%s", message)
    return True
