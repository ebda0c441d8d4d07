"""The simulator's event loop: transports in, frames of simulated time, pacing, status, shutdown.

:class:`SimRunner` owns the clock.  Each turn it advances the sans-I/O
:class:`sim.mavlink.MavlinkVehicle` by one frame (20 ms, or 10 ms while a link wants telemetry
faster than 50 Hz), sends what the frame produced on every link, and then paces:

* **real time / speed N** (:class:`Pacing` ``speed``): the frame ends at wall time
  start + simulated time / N; ``speed = inf`` runs as fast as the CPU allows (yielding to the
  transports between frames).
* **lockstep** (``lockstep=True``): after sending a frame's telemetry, wait until the lockstep
  peer (:attr:`sim.mavlink.MavlinkVehicle.lockstep_peer`) has sent at least one message received
  after that frame's telemetry went out, then advance the next frame.  If the peer sends nothing
  for ``grace_s`` of wall time, stop waiting and run in real time (``speed`` times it) until it
  sends a setpoint again (so connecting, arming and take-off, driven by commands rather than by
  answers to frames, run at that pace, and a paused client never deadlocks).  A frame whose telemetry did not reach the
  peer whole (the link's faults lost, damaged or held back some of it) may leave it nothing to
  answer and is not waited for: it lasts its own duration of wall time, so an outage lasts as
  long for the peer's clocks (its failsafe timers) as for the vehicle.  Before any
  peer is known, run in real time; with a named peer (``--lockstep-link``), simulated time stays
  at 0 until that link's first message (heartbeats still go out every wall second).  With a peer
  that answers every frame with one datagram (or one write), the flight depends only on the seed
  and on what the peer sends: same seed, same flight.

The lockstep pacing states are a transition table (:data:`LOCKSTEP_STATES`).

Before it serves links, ``python -m sim`` runs :func:`warm_up`: a throwaway copy of the vehicle,
driven in memory through what a flight asks of it, so that every numba kernel (plant, attitude
and position controllers, environment) is compiled, or loaded from the cache, before a client
can arm the vehicle; a kernel compiled in flight would stall the simulator for tens of seconds.

Messages are handled the moment they arrive (between frames), and replies (COMMAND_ACK,
PARAM_VALUE, ...) are sent at once.  On stop (SIGINT/SIGTERM, or :meth:`SimRunner.stop`) the
transports are closed and the link counters logged.
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
import sys
import time
from dataclasses import dataclass, replace
from enum import Enum
from typing import Callable

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as M

from sim.mavlink import MavlinkVehicle, SimConfig
from flowpilot.statemachine import TransitionTable
from sim.mavlink.faults import FaultyPipe, LinkFaults
from sim.mavlink.transports import LinkUrl, Transport, make_transport

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Pacing:
    """speed: simulated seconds per wall second (math.inf: as fast as possible); lockstep: pace
    by the lockstep peer instead (speed then paces only the frames without a peer: before one is
    known, or while it is silent); grace_s: wall seconds to wait for the peer (0.2: a frame the
    peer leaves unanswered stalls the vehicle's telemetry for well under a companion's 0.5 s
    telemetry timeout; at 0.5 the two ran out together and the companion's failsafe tripped)."""

    speed: float = 1.0
    lockstep: bool = False
    grace_s: float = 0.2

    def __post_init__(self) -> None:
        if not self.speed > 0.0:
            raise ValueError(f"Pacing.speed must be > 0, got {self.speed}")
        if not self.grace_s > 0.0:
            raise ValueError(f"Pacing.grace_s must be > 0, got {self.grace_s}")


class Lock(Enum):
    NO_PEER = "no peer yet: real time"
    AWAIT_NAMED = "named peer not heard yet: time stopped"
    LOCKSTEP = "lockstep"
    FREE = "peer silent: real time"


class LockEvent(Enum):
    PEER_KNOWN = "a peer was detected"
    PEER_MESSAGE = "the peer sent a message"
    PEER_SILENT = "the peer was silent for the grace time"


LOCKSTEP_STATES = TransitionTable("lockstep", {
    (Lock.NO_PEER, LockEvent.PEER_KNOWN): Lock.LOCKSTEP,
    (Lock.AWAIT_NAMED, LockEvent.PEER_MESSAGE): Lock.LOCKSTEP,
    (Lock.LOCKSTEP, LockEvent.PEER_MESSAGE): Lock.LOCKSTEP,
    (Lock.LOCKSTEP, LockEvent.PEER_SILENT): Lock.FREE,
    (Lock.FREE, LockEvent.PEER_MESSAGE): Lock.LOCKSTEP,
})


class SimRunner:
    """Runs a :class:`MavlinkVehicle` on real transports (see the module docstring)."""

    def __init__(self, sim: MavlinkVehicle, urls: list[LinkUrl], pacing: Pacing = Pacing(),
                 status_every_s: float = 1.0, status_out=None,
                 faults: dict[int | None, LinkFaults] | None = None, fault_seed: int = 0) -> None:
        self.sim = sim
        self.urls = urls
        self.faults = faults or {}  # by link index; None: every link without its own
        self.fault_seed = fault_seed
        self._pipes: dict[int, tuple[FaultyPipe | None, FaultyPipe | None]] = {}
        self.pacing = pacing
        self.status_every_s = status_every_s
        self._status_out = status_out
        self.transports: list[Transport] = []
        self._links: list[int] = []
        self._stop = asyncio.Event()
        self._peer_waiter: asyncio.Future | None = None
        self._lock = Lock.NO_PEER
        if pacing.lockstep and sim.lockstep_peer is not None:
            self._lock = Lock.AWAIT_NAMED
        self.frames = 0
        self.wall_start = 0.0

    # --- transports --------------------------------------------------------------------------

    def _on_data_for(self, index: int) -> Callable[[bytes], bool]:
        def on_data(data: bytes) -> bool:
            """Hand the vehicle what arrived; False when signing refused all of it (so a udpin
            link does not turn to its sender)."""
            sim = self.sim
            link = sim.links[index]
            before = link.messages_received
            incoming = self._pipes.get(index, (None, None))[0]
            if incoming is None:
                sim.receive(index, data)
            else:  # a faulty link: what arrives now, if anything, is what the faults let through
                incoming.push(data, sim.vehicle.time_s)
                for packet in incoming.pop_due(sim.vehicle.time_s):
                    sim.receive(index, packet)
            self._flush()
            taken = sim.signing is None or link.messages_received != before or incoming is not None
            # the lockstep peer answered when it sent something, whether or not the link lost or
            # holds it back
            answered = link.messages_received != before or incoming is not None
            if index != sim.lockstep_peer or not answered:
                return taken
            if self._lock is Lock.LOCKSTEP and self._awaiting:
                # the peer answered the frame: the next one, right here (no task switch per frame)
                self._awaiting = False
                self._lockstep_frame()
            else:
                w = self._peer_waiter
                if w is not None and not w.done():
                    w.set_result(True)
            return taken
        return on_data

    def _on_reset_for(self, index: int) -> Callable[[], None]:
        def on_reset() -> None:
            self.sim.reset_link(index)
        return on_reset

    def _flush(self) -> bool:
        """Send what every link has queued (through its faults); True when something went to the
        lockstep peer and its link lost or damaged none of what it was given."""
        now_s = self.sim.vehicle.time_s
        to_peer = False
        for index, tr in zip(self._links, self.transports):
            chunks = self.sim.data_to_send(index)
            outgoing = self._pipes.get(index, (None, None))[1]
            intact = True
            if outgoing is not None:
                spoiled = outgoing.counters.spoiled
                for chunk in chunks:
                    outgoing.push(chunk, now_s)
                chunks = outgoing.pop_due(now_s)
                intact = outgoing.counters.spoiled == spoiled
            if chunks:
                tr.send(chunks)
                to_peer |= index == self.sim.lockstep_peer and intact
        return to_peer

    def _deliver_delayed(self) -> None:
        """Hand the vehicle what the faulty links have held back until now."""
        now_s = self.sim.vehicle.time_s
        for index, (incoming, _) in self._pipes.items():
            if incoming is not None:
                for packet in incoming.pop_due(now_s):
                    self.sim.receive(index, packet)

    async def start(self) -> list[str]:
        """Open every transport; returns their descriptions (what the CLI prints)."""
        for url in self.urls:
            index = self.sim.add_link(url.text, datagram=url.datagram)
            faults = self.faults.get(len(self._links), self.faults.get(None))
            if faults is not None:
                self._pipes[index] = faults.pipes(self.fault_seed * 1000 + len(self._links))
            tr = make_transport(url, self._on_data_for(index), self._on_reset_for(index))
            await tr.start()
            self._links.append(index)
            self.transports.append(tr)
        return [tr.describe() for tr in self.transports]

    def stop(self) -> None:
        self._stop.set()
        for w in (self._peer_waiter, self._lockstep_exit):
            if w is not None and not w.done():
                w.set_result(False)

    def close(self) -> None:
        for tr in self.transports:
            tr.close()
        for link in self.sim.links:
            log.info("link %d %s: %s", link.index, link.name, link.counters.snapshot())
            for direction, pipe in zip(("in", "out"), self._pipes.get(link.index, (None, None))):
                if pipe is not None:
                    log.info("link %d %s faults %s: %s", link.index, link.name, direction, pipe.counters.snapshot())

    # --- the loop ------------------------------------------------------------------------------

    def _lock_event(self, event: LockEvent) -> None:
        new = LOCKSTEP_STATES.next(self._lock, event)
        if new is not self._lock:
            log.info("lockstep: %s -> %s (%s)", self._lock.value, new.value, event.value)
        self._lock = new

    async def _wait_peer(self, timeout_s: float) -> bool:
        """True when the peer sent something before the timeout (or stop was asked)."""
        loop = asyncio.get_running_loop()
        w = loop.create_future()
        self._peer_waiter = w
        timer = loop.call_later(timeout_s, lambda: w.done() or w.set_result(False))
        try:
            return await w
        finally:
            timer.cancel()
            self._peer_waiter = None

    async def _pace_real_time(self, speed: float) -> None:
        loop = asyncio.get_running_loop()
        if speed == math.inf:  # as fast as possible: look at the transports every millisecond
            now = loop.time()
            if now - self._last_yield >= 0.001:
                self._last_yield = now
                await asyncio.sleep(0)
            return
        target = self._wall0 + (self.sim.vehicle.time_s - self._sim0) / speed
        delay = target - loop.time()
        if delay < -0.25:  # far behind (a slow machine, a stopped debugger): do not burst to catch up
            self._wall0 -= delay
            delay = 0.0
        if delay > 0.001:
            await asyncio.sleep(delay)
        else:
            await asyncio.sleep(0)

    def _rebase(self) -> None:
        self._wall0 = asyncio.get_running_loop().time()
        self._sim0 = self.sim.vehicle.time_s

    async def run(self) -> None:
        """Run until :meth:`stop`."""
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self.stop)
            except (NotImplementedError, RuntimeError):
                pass
        self.wall_start = time.monotonic()
        self._next_status = loop.time() + self.status_every_s
        self._rebase()
        try:
            if self.pacing.lockstep:
                await self._run_lockstep()
            else:
                while not self._stop.is_set():
                    self._frame()
                    await self._pace_real_time(self.pacing.speed)
        finally:
            self.close()

    def _frame(self) -> bool:
        """One frame of simulated time; True when its telemetry reached the lockstep peer."""
        self._deliver_delayed()
        self.sim.step_frame()
        self.frames += 1
        to_peer = self._flush()
        now = asyncio.get_running_loop().time()
        if now >= self._next_status:
            self._next_status = now + self.status_every_s
            self._status()
        return to_peer

    # --- lockstep ----------------------------------------------------------------------------------

    async def _run_lockstep(self) -> None:
        loop = asyncio.get_running_loop()
        sim = self.sim
        while not self._stop.is_set():
            lock = self._lock
            if lock is Lock.LOCKSTEP:
                # frames are now stepped by the peer's answers (_on_data_for) until it falls silent
                self._lockstep_exit = loop.create_future()
                self._lockstep_frame()
                watchdog = loop.call_later(self._watch_s, self._watchdog)
                try:
                    await self._lockstep_exit
                finally:
                    watchdog.cancel()
                    for handle in (self._watchdog_handle, self._next_frame):
                        if handle is not None:
                            handle.cancel()
                    self._next_frame = None
                    self._awaiting = False
                continue
            if lock is Lock.AWAIT_NAMED:
                peer = sim.links[sim.lockstep_peer]
                if peer.messages_received == 0:
                    sim.send_heartbeats()  # simulated time stays at 0, but clients can find us
                    self._flush()
                    await self._wait_peer(1.0)
                    continue
                self._lock_event(LockEvent.PEER_MESSAGE)
                continue
            if lock is Lock.NO_PEER and sim.lockstep_peer is not None:
                self._lock_event(LockEvent.PEER_KNOWN)
                continue
            if lock is Lock.FREE and sim.links[sim.lockstep_peer].setpoints_received != self._free_mark:
                self._lock_event(LockEvent.PEER_MESSAGE)
                continue
            self._frame()  # no peer yet, or a silent one: real time, or Pacing.speed times it
            await self._pace_real_time(self.pacing.speed)

    def _lockstep_frame(self) -> None:
        """Advance one frame, send it, and wait (without blocking) for the peer's answer.  A frame
        whose telemetry did not reach the peer whole (lost, damaged, held back or blacked out by
        the link's faults) may leave it nothing to answer: that frame lasts its own duration of
        wall time, so an outage lasts as long for the peer's clocks (its failsafe timers) as for
        the vehicle."""
        self._next_frame = None
        loop = asyncio.get_running_loop()
        if self._frame():
            self._awaiting = True
            self._awaiting_since = loop.time()
        else:
            self._next_frame = loop.call_later(self.sim.frame_s, self._lockstep_frame)

    @property
    def _watch_s(self) -> float:
        return min(0.05, self.pacing.grace_s / 4.0)

    def _watchdog(self) -> None:
        """Every few tens of ms while in lockstep: has the peer been silent for the grace time?"""
        loop = asyncio.get_running_loop()
        exit_ = self._lockstep_exit
        if exit_ is None or exit_.done():
            return
        if self._stop.is_set():
            exit_.set_result(None)
            return
        now = loop.time()
        if self._awaiting and now - self._awaiting_since >= self.pacing.grace_s:
            log.debug("lockstep: no answer to frame %d (t %.2f s)", self.frames, self.sim.vehicle.time_s)
            self._lock_event(LockEvent.PEER_SILENT)
            self._free_mark = self.sim.links[self.sim.lockstep_peer].setpoints_received
            self._rebase()
            exit_.set_result(None)
            return
        if now >= self._next_status:
            self._next_status = now + self.status_every_s
            self._status()
        self._watchdog_handle = loop.call_later(self._watch_s, self._watchdog)

    _free_mark = 0  # the peer's setpoints received when it fell silent
    _last_yield = 0.0
    _awaiting = False
    _awaiting_since = 0.0
    _lockstep_exit: asyncio.Future | None = None
    _watchdog_handle = None
    _next_frame: asyncio.TimerHandle | None = None  # after a frame the peer had nothing to answer: the next

    def _status(self) -> None:
        wall = time.monotonic() - self.wall_start
        factor = self.sim.vehicle.time_s / wall if wall > 0 else 0.0
        line = f"{self.sim.status_line()}  x{factor:5.1f}"
        out = self._status_out
        if out is not None and getattr(out, "isatty", lambda: False)():
            out.write("\r" + line[:200] + "\x1b[K")
            out.flush()
        else:
            log.info("%s", line)


class _WarmUpClient:
    """The few MAVLink messages the warm-up sends, packed with pymavlink alone (the simulator
    stands without the companion's MAVLink edge)."""

    def __init__(self, target_system: int, px4: bool) -> None:
        self.mav = M.MAVLink(None, srcSystem=255, srcComponent=M.MAV_COMP_ID_ONBOARD_COMPUTER)
        self.target, self.px4 = (target_system, M.MAV_COMP_ID_AUTOPILOT1), px4

    def _pack(self, msg) -> bytes:
        data = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return data

    def command(self, command: int, *params: float) -> bytes:
        p = list(params) + [0.0] * (7 - len(params))
        return self._pack(self.mav.command_long_encode(*self.target, command, 0, *p))

    def set_mode(self, name: str) -> bytes:
        if self.px4:
            return self.command(M.MAV_CMD_DO_SET_MODE, *mavutil.px4_map[name])
        number = {v: k for k, v in mavutil.mode_mapping_acm.items()}[name]
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)

    def heartbeat(self) -> bytes:
        return self._pack(self.mav.heartbeat_encode(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
                                                    M.MAV_STATE_ACTIVE))

    def hold(self, time_ms: int) -> bytes:
        ignore = 0b110111000111  # velocity only (zero), no position, acceleration or yaw
        return self._pack(self.mav.set_position_target_local_ned_encode(
            time_ms, *self.target, M.MAV_FRAME_LOCAL_NED, ignore, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))

    def attitude(self, time_ms: int, quat, rates, thrust: float, type_mask: int) -> bytes:
        return self._pack(self.mav.set_attitude_target_encode(time_ms, *self.target, type_mask, list(quat), *rates,
                                                               thrust))


def warm_up(config: SimConfig) -> int:
    """Compile ahead: fly a throwaway vehicle built from ``config`` (same personality, parameters,
    wind and noise) in memory, as a companion and a pilot would: telemetry at 50 Hz, arming,
    take-off, the zero-velocity stream, GUIDED/OFFBOARD, attitude setpoints with and without body
    rates, hold, return and land.  Nothing goes on any real link.  Returns the frames simulated."""
    endpoint = MavlinkVehicle(replace(config, lockstep_link=None, signing_key=None))  # (the client signs nothing)
    link = endpoint.add_link("warm-up", datagram=True)
    px4 = config.personality.name == "px4"
    client = _WarmUpClient(endpoint.sysid, px4)
    frames = 0

    def exchange(data: bytes | None = None) -> None:
        if data is not None:
            endpoint.receive(link, data)
        for _ in endpoint.data_to_send(link):
            pass  # what the vehicle answers is not needed: only that it ran

    def time_ms() -> int:
        return int(endpoint.vehicle.time_s * 1000.0) & 0xFFFFFFFF

    def fly(seconds: float, each_frame: Callable[[int], bytes | None] = lambda k: None) -> None:
        nonlocal frames
        for k in range(max(1, int(round(seconds / 0.02)))):
            endpoint.step_frame()
            frames += 1
            exchange(each_frame(k))
            if frames % 50 == 0:
                exchange(client.heartbeat())

    exchange(client.heartbeat())
    fly(0.1)
    for mid in (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, M.MAVLINK_MSG_ID_HEARTBEAT,
                M.MAVLINK_MSG_ID_GPS_RAW_INT, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, M.MAVLINK_MSG_ID_SYS_STATUS,
                M.MAVLINK_MSG_ID_ATTITUDE, M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, M.MAVLINK_MSG_ID_ATTITUDE_TARGET):
        exchange(client.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, mid, 1e6 / 50.0))
    exchange(client.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION))
    fly(config.gps_fix_delay_s + 1.0)  # the GPS fix: the vehicle can arm
    if not px4:
        exchange(client.set_mode("GUIDED"))
    exchange(client.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
    nan = float("nan")
    exchange(client.command(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan if px4 else 0, nan if px4 else 0,
                            config.home.alt_m + 10.0 if px4 else 10.0))
    fly(10.0)
    fly(1.0, lambda k: client.hold(time_ms()))
    exchange(client.set_mode("OFFBOARD" if px4 else "GUIDED"))

    def setpoint(k: int) -> bytes:
        roll = 0.1 * math.sin(0.2 * k)
        quat = (math.cos(roll / 2.0), math.sin(roll / 2.0), 0.0, 0.0)
        mask = 0 if k % 2 else 0b111  # with body rates and without: each path the setpoint takes
        return client.attitude(time_ms(), quat, (0.02 * math.cos(0.2 * k), 0.01, -0.01), 0.5, mask)

    fly(2.0, setpoint)
    for mode, seconds in (("LOITER", 1.0), ("RTL", 2.0), ("LAND", 3.0)):
        exchange(client.set_mode(mode))
        fly(seconds)
    return frames


def run_forever(sim: MavlinkVehicle, urls: list[LinkUrl], pacing: Pacing, announce: Callable[[list[str]], None],
                status_every_s: float = 1.0, faults: dict[int | None, LinkFaults] | None = None,
                fault_seed: int = 0) -> None:
    """Start the runner in a fresh event loop and run until SIGINT/SIGTERM."""

    async def main() -> None:
        runner = SimRunner(sim, urls, pacing, status_every_s, status_out=sys.stderr, faults=faults, fault_seed=fault_seed)
        described = await runner.start()
        announce(described)
        await runner.run()

    asyncio.run(main())
