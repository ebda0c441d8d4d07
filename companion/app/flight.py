"""``companion fly``: the asyncio application that flies a mission over MAVLink.

One :class:`Flight` per run.  Its tasks, in one ``asyncio.TaskGroup``:

* the **flight** itself: the mission phases of :mod:`companion.app.phases`, driven by the vehicle's
  events; in ``FOLLOWING`` every telemetry sample produces exactly one setpoint (so the same code
  runs in real time on a vehicle and at N times speed or in lockstep against the simulator), and
  a sample is never answered twice nor a setpoint resent;
* the companion's own **heartbeat** at 1 Hz;
* the **watchdog**: telemetry older than ``limits.telemetry_timeout_s`` while following is the
  stale-telemetry failsafe; no heartbeat for 3 s is a lost link;
* the **status line** (and a flush of both logs) twice a second.

Failsafes (each stands down and hands the vehicle to a mode, then waits for the pilot):

========================================  ============================================
telemetry stale (no sample for the         hold (LOITER): if the link is gone the mode
``telemetry_timeout_s``)                   request cannot arrive and ArduCopter's own
                                           GUID_TIMEOUT (3 s) levels the vehicle; it is
                                           sent again when heartbeats return still in
                                           GUIDED/OFFBOARD
no heartbeat for 3 s                       as above
position estimate bad (GPS fix < 3D, or     land (there is no position to hold)
a non-finite position)
outside the mission fence                   hold
a followed obstacle's reports stopped      hold: its position is extrapolated at its last
(none for ``FOLLOW_TIMEOUT_S``, 3 s)        velocity until then
closer to an obstacle's real wall than      hold
``limits.min_clearance_m``
faster than ``limits.speed_max_m_s``        hold
the setpoint computation failing            hold
========================================  ============================================

The pilot takes over: any mode change away from GUIDED (ArduCopter) / OFFBOARD (PX4), or a
disarm, stands the companion down at the sample it is seen (heartbeats are requested at a fifth
of the control rate, so within 0.1 s at 50 Hz); it never selects that mode again itself and
engages again only when the pilot selects it.  After the companion itself commanded a mode (a
failsafe's hold or land, the end action, Ctrl-C's hold), a GUIDED/OFFBOARD heartbeat counts as the
pilot's hand-back only once a heartbeat in another mode has shown the command's effect
(:data:`companion.app.phases.AUTHORITY`): heartbeats sent before the switch still say GUIDED.
Ctrl-C or SIGTERM while flying hands the vehicle to hold (LOITER) and exits.

Moving obstacles (:mod:`companion.core.field`): one of constant velocity is at its ``centre`` when
the follow phase first starts (t0, the engaging sample's time; a later engagement keeps it
moving from there).  One that follows another MAVLink system (``follow:``) is placed in the field
by each report of that system (its GLOBAL_POSITION_INT, or the ADSB_VEHICLE the autopilot
relays): centre, velocity and t0 = the newest sample's time at receipt, through
:meth:`Flight.change_mission` (applied at the next sample; the field extrapolates at constant
velocity in between, so its derivatives are exact there).  Preflight waits for a first report of
each (a vehicle is never engaged beside traffic it has not heard); reports that stop for
``FOLLOW_TIMEOUT_S`` trip the hold failsafe.

Before the link is opened every numba kernel of the flight path is compiled (or loaded from the
cache): :mod:`companion.app.warmup`.  Preflight then waits (``ready_timeout_s``, default 120 s) until
the vehicle gives everything a flight needs (heartbeat, attitude, local position, a 3D GPS fix,
home, a valid estimate), saying what is still missing; a refusal names exactly that.

End: after the end action; or, stood down or failed safe, as soon as the vehicle is disarmed
(landed), or when the pilot has not handed control back within ``handback_timeout_s`` (default
120 s), leaving the vehicle in the mode it is in; or Ctrl-C / SIGTERM.

Changes in flight, each through :meth:`Flight.change_mission` (applied at the next sample, the
law's state kept) and listed in the report's ``changes`` (vehicle time, source, what, accepted):

* ``--watch-obstacles`` (off by default): edits of the obstacles in the mission file or its
  obstacle file (:mod:`companion.app.live`), loaded by the mission loader; a file that does not
  load, an edit of anything else in the mission file, or obstacles that would put the vehicle
  inside a field margin are refused with the reason (file:line for the loader's) and the old set
  is kept;
* MAV_CMD_DO_ORBIT addressed to the companion (its system, component 191; COMMAND_LONG or
  COMMAND_INT) while following (:mod:`companion.app.orbit`): a circle in place of the path,
  flown until the pilot, another DO_ORBIT, or param 4's angle (then the mission's end action);
  the laps count from the orbit's start.  Answered with COMMAND_ACK (ACCEPTED, DENIED,
  TEMPORARILY_REJECTED when not following, UNSUPPORTED for other commands) and a STATUSTEXT to
  the sender.  Commands for the autopilot (component 1) or broadcast (component 0) are the
  autopilot's: the companion ignores them (PX4 would switch to its own Orbit mode on one for it,
  and the companion then stands down as for any mode change).

Logs (``--log-dir``, default ``logs/``): ``<mission>-<time>.tlog`` (every packet both ways),
``<mission>-<time>.csv`` (the controller's internals, :mod:`companion.app.flightlog`) and
``progress.json`` (laps and time flown, so a restarted companion resumes where it stopped); all
flushed every second.
"""

from __future__ import annotations

import asyncio
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from companion.app.flightlog import FlightLogWriter, columns_from_rows, field_meta, record_row
from companion.app.preflight import (Preflight, PreflightError, fit_vehicle, mission_state, parameter_names,
                                    placement_problems, thrust_setpoint, traffic_enu)
from companion.app.takeoff import TakeoffMixin
from companion.core.control import LawState, VehicleState, control_step, engaged_config, hold_share, with_windward
from companion.core.field import MOVING_SHARE
from companion.mavlink.backends import make_backend
from companion.app import live
from companion.app.orbit import orbit_mission
from companion.core.frames import GeodeticPoint
from companion.mavlink.session import GcsCommand, GpsStatus, Heartbeat, Sample, Traffic
from companion.mission import Mission, MissionError, load_mission
from companion.app.phases import (AUTHORITY, CONTROL_MODE, END_ACTION_MODE, HOLD_MODE, LAND_MODE, PHASES, Authority, Ev,
                              Failsafe, ModeEv, Phase, check_position, check_wind)
from companion.mission.progress import Progress, advance, end_reached
from companion.mission.report import Status, flight_report, segment_figures
from companion.mavlink.tlog import TlogWriter

log = logging.getLogger("companion.fly")

LINK_TIMEOUT_S = 3.0
FOLLOW_TIMEOUT_S = 3.0  # a followed obstacle unheard this long (field clock): hold
SIGNING_GRACE_S = 2.0  # connecting: refused packets only, this long, and the key is named as the reason
MAX_STEP_S = 0.1  # the longest step the law integrates at once (5 periods at 50 Hz; stable for its observer)
MAX_GAP_S = 1.0  # a longer gap between answered samples restarts the law
END_TIMEOUT_S = 180.0
READY_TIMEOUT_S = 120.0  # ArduCopter SITL: LOCAL_POSITION_NED after ~41 s; PX4 SIH: attitude after ~34 s
HANDBACK_TIMEOUT_S = 120.0
_READY_LOG_S = 10.0  # how often the still-missing pieces are logged while preflight waits
_HOME_REQUEST_S = 5.0
_ESTIMATOR_MESSAGES = 10  # of each, arrived without a valid sample between them: the estimator's doing


def followed_stale(obstacles, time_s: float, timeout_s: float = FOLLOW_TIMEOUT_S) -> Failsafe | None:
    """The hold failsafe when an obstacle that follows another system has had no report for more
    than ``timeout_s`` at ``time_s`` (the field's clock; its t0 is its last report's time)."""
    for o in obstacles:
        if o.follow is not None and time_s - o.t0_s > timeout_s:
            return Failsafe(f"no report of {o.follow} (obstacle {o.name or '(unnamed)'}) for "
                            f"{time_s - o.t0_s:.1f} s (FOLLOW_TIMEOUT_S {timeout_s:g})")
    return None


@dataclass(frozen=True)
class FlyOptions:
    connect: str
    backend: str = "pymavlink"
    arm: bool = False
    takeoff: bool = False
    log_dir: Path = Path("logs")
    report: Path | None = None
    connect_timeout_s: float = 30.0
    status_line: bool = True
    check_only: bool = False
    ready_timeout_s: float = READY_TIMEOUT_S  # preflight waits this long for the vehicle to be ready
    handback_timeout_s: float = HANDBACK_TIMEOUT_S  # stood down / failsafe: wait this long for the pilot
    warm_up: bool = True  # compile the kernels before the link is opened (companion.app.warmup)
    signing_key: bytes | None = field(default=None, repr=False)  # MAVLink 2 signing (flowpilot.signing)
    watch_obstacles: bool = False  # apply edits of the obstacles in the mission / obstacle file in flight (live)
    obstacles_from_fence: bool = False  # the obstacles and fence are the autopilot's fence (companion.app.fence)
    fence_poll_s: float = 2.0  # with obstacles_from_fence: how often the fence is downloaded to notice a change


def _fmt(v: float, nd: int = 2) -> str:
    return "-" if v is None or not math.isfinite(v) else f"{v:.{nd}f}"


class Flight(TakeoffMixin):
    def __init__(self, mission: Mission, options: FlyOptions, backend=None) -> None:
        self.mission = mission
        self.options = options
        if mission.followed and backend is None and options.backend == "mavsdk":
            from companion.mavlink.backends import MAVSDK_NO_TRAFFIC

            raise ValueError(MAVSDK_NO_TRAFFIC)
        self.backend = backend or make_backend(options.backend, options.signing_key)
        self.phase = Phase.CONNECTING
        self.pre = Preflight()
        self.rows: list = []
        self.progress = Progress()
        self.law: LawState | None = None
        self.config = None
        self.failsafe: Failsafe | None = None
        self.status_reason = ""
        self.end_status: Status | None = None
        self._last_sample_wall = time.monotonic()
        self._last_heartbeat_wall = time.monotonic()
        self._last_time_ms: int | None = None
        self._interrupt = asyncio.Event()
        self._samples_window: list[float] = []
        self._last_row = None
        self._takeoff_mode_set = False
        self._pending_change: tuple[Mission, str, bool, bool] | None = None  # change_mission(): applied at the next sample
        self._epoch_set = False  # obstacles of constant velocity placed at their centre at t0 (first engagement)
        self.traffic_reports = 0  # reports of followed obstacles applied
        self.changes: list[dict] = []  # every change asked in flight (live edits, DO_ORBIT, the fence): when, what, taken or not
        self._file_mission = mission  # the mission as its files last gave it (live edits are compared with it)
        self._orbit: tuple[float, str] | None = None  # the orbit flown: (vehicle time it started, s; what)
        self._watch_files: live.FileWatch | None = None
        self._fence_items: list | None = None  # the autopilot's fence last seen (obstacles_from_fence)
        self.fence_notes: list[str] = []  # what the fence's conversion approximated or ignored
        self._engaged_at = 0.0
        self._windward_m = (0.0, 0.0)  # the field's wind margin, measured at the last engagement
        self._end_deadline = math.inf  # when the end action stops being waited for
        self._handback_deadline = math.inf  # stood down / failsafe: when waiting for the pilot ends
        self.authority = Authority.PILOT  # who chose the mode the heartbeats show (phases.AUTHORITY)
        self.missing: list[str] = []  # preflight: what the vehicle does not give yet
        self.latencies_s: list[float] = []  # sample received -> its setpoint sent
        self.lags_ms: list[float] = []  # newest sample's time_boot_ms - the answered one's, when answering
        self.failsafes: list[str] = []  # every failsafe of the flight, in order
        stamp = time.strftime("%Y%m%d-%H%M%S")
        base = Path(options.log_dir) / f"{mission.name}-{stamp}"
        self.tlog_path = base.with_suffix(".tlog")
        self.csv_path = base.with_suffix(".csv")
        self.progress_path = Path(options.log_dir) / "progress.json"
        self._progress_lock = threading.Lock()
        self._progress_final = False
        self.tlog: TlogWriter | None = None
        self.csv: FlightLogWriter | None = None

    # --- phase bookkeeping -------------------------------------------------------------------

    def _move(self, event: Ev, why: str = "") -> None:
        new = PHASES.next(self.phase, event)
        log.info("%s -> %s%s", self.phase.value, new.value, f": {why}" if why else "")
        self.phase = new
        if new in (Phase.STOOD_DOWN, Phase.FAILSAFE):
            self._handback_deadline = time.monotonic() + self.options.handback_timeout_s
        if new is Phase.STOOD_DOWN:
            self.end_status = Status.STOOD_DOWN

    def _mode_commanded(self) -> None:
        """The companion is about to command a mode: heartbeats in GUIDED/OFFBOARD no longer read as
        the pilot's choice until one in another mode shows the command took effect."""
        self.authority = AUTHORITY.next(self.authority, ModeEv.COMMANDED)

    def _mode_seen(self, hb: Heartbeat) -> None:
        control = CONTROL_MODE.get(self.pre.firmware)
        if control is None:
            return
        event = ModeEv.CONTROL_SEEN if hb.mode == control else ModeEv.OTHER_SEEN
        new = AUTHORITY.next(self.authority, event)
        if new is not self.authority:
            log.debug("mode authority: %s -> %s (heartbeat in %s)", self.authority.value, new.value, hb.mode)
        elif event is ModeEv.CONTROL_SEEN and new is Authority.COMMANDED:
            log.info("a heartbeat in %s from before the commanded switch took effect: not a hand-back", hb.mode)
        self.authority = new

    # --- frames -----------------------------------------------------------------------------

    def _state(self, s: Sample) -> VehicleState:
        """The vehicle in the mission's frame: ENU from the mission's home."""
        return mission_state(self.pre, s)

    # --- the run ------------------------------------------------------------------------------

    async def run(self) -> dict:
        loop = asyncio.get_running_loop()
        if self.options.warm_up:
            # before the link opens and before the signal handlers (Ctrl-C stops a compile at once):
            # nothing is compiled once the vehicle can be armed (companion.app.warmup says why not later)
            from companion.app import warmup
            from flowpilot.compiled import run_with_notice

            run_with_notice(lambda: warmup.flight_path(self.mission), warmup.MESSAGE, warmup.log)
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, self._on_signal, sig)
            except (NotImplementedError, RuntimeError):
                pass
        if not self.options.check_only:
            self.tlog = TlogWriter(self.tlog_path)
            self.backend.on_packet = self.tlog.write
        try:
            try:
                await self.backend.open(self.options.connect)
            except (OSError, ValueError) as e:
                log.error("cannot open %s: %s", self.options.connect, e)
                self.status_reason = f"cannot open {self.options.connect}: {e}"
                self._move(Ev.LINK_LOST, "no link")
                return self.report()
            if not hasattr(self.backend, "send_command_ack"):
                log.info("the %s backend takes no commands from a ground station: a DO_ORBIT for the companion "
                         "goes unanswered (the pymavlink backend answers it)", self.backend.name)
            async with asyncio.TaskGroup() as tg:
                main = tg.create_task(self._flight(), name="flight")
                aux = [
                    tg.create_task(self._heartbeat(), name="heartbeat"),
                    tg.create_task(self._watchdog(), name="watchdog"),
                    tg.create_task(self._status(), name="status"),
                ]
                if self.options.watch_obstacles:
                    aux.append(tg.create_task(self._watch(), name="watch"))
                if self.options.obstacles_from_fence and not self.options.check_only:
                    aux.append(tg.create_task(self._fence_watch(), name="fence"))
                await main  # (which sets _over: the aux loops end by themselves too, since a cancel that
                for t in aux:  # lands as an awaited acknowledgement arrives is lost in asyncio.wait_for, 3.11)
                    t.cancel()
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                try:
                    loop.remove_signal_handler(sig)
                except (NotImplementedError, RuntimeError):
                    pass
            await self.backend.close()
            if self.tlog is not None:
                self.tlog.close()
            if self.csv is not None:
                self.csv.close()
            if self.options.status_line and sys.stderr.isatty():
                sys.stderr.write("\n")
            self._log_link()
        return self.report()

    def _log_link(self) -> None:
        c = self.backend.counters
        if getattr(c, "signing_refused", 0) or getattr(c, "spoofed_heartbeats", 0):
            log.warning("signing refused %d messages: %d unsigned, %d bad signature, %d replayed, %d stale; "
                        "%d heartbeats claiming to be the autopilot", c.signing_refused, c.unsigned_refused,
                        c.bad_signature, c.replayed, c.stale_signature, c.spoofed_heartbeats)
        for sender, q in (getattr(self.backend, "link_quality", lambda: {})() or {}).items():
            log.info("link from %s: %d received, %d lost (%s %%), %d duplicates, %d late", sender, q["received"],
                     q["lost"], q["loss_pct"], q["duplicates"], q["late"])

    def _on_signal(self, sig) -> None:
        log.warning("%s received", signal.Signals(sig).name)
        self._interrupt.set()

    _over = False  # the flight task has returned: the auxiliary tasks stop

    async def _heartbeat(self) -> None:
        while not self._over:
            self.backend.heartbeat()
            await asyncio.sleep(1.0)

    async def _watchdog(self) -> None:
        timeout = self.mission.limits.telemetry_timeout_s
        while not self._over:
            await asyncio.sleep(min(0.05, timeout / 4))
            if self.phase is not Phase.FOLLOWING:
                continue
            now = time.monotonic()
            if now - self._last_heartbeat_wall > LINK_TIMEOUT_S:
                await self._trip(Failsafe(f"no heartbeat for {LINK_TIMEOUT_S:g} s (link lost)"), Ev.LINK_LOST)
            elif now - self._last_sample_wall > timeout:
                await self._trip(Failsafe(f"telemetry stale: no sample for {now - self._last_sample_wall:.2f} s "
                                          f"(limits.telemetry_timeout_s {timeout:g})"))

    async def _status(self) -> None:
        tty = sys.stderr.isatty()
        last_line = 0.0
        while not self._over:
            await asyncio.sleep(0.5)
            if self.tlog is not None:
                self.tlog.flush()
            if self.csv is not None:
                self.csv.flush()
            await asyncio.to_thread(self._save_progress)
            if not self.options.status_line:
                continue
            line = self.status_text()
            if tty:
                sys.stderr.write("\r" + line[:160].ljust(160))
                sys.stderr.flush()
            elif time.monotonic() - last_line >= 5.0:
                last_line = time.monotonic()
                log.info("%s", line)

    def status_text(self) -> str:
        st = self.backend.status
        now = time.monotonic()
        self._samples_window = [t for t in self._samples_window if now - t < 1.0]
        text = f"{self.phase.value:<10} {st.mode or '-':<8} {'armed' if st.armed else 'disarmed'}"
        if self.phase in (Phase.CONNECTING, Phase.PREFLIGHT) and self.missing:
            return text + " | waiting for: " + ", ".join(self.missing) + self._link_text()
        if self.phase in (Phase.STOOD_DOWN, Phase.FAILSAFE) and math.isfinite(self._handback_deadline):
            text += f" | waiting for the pilot to select {CONTROL_MODE.get(self.pre.firmware, '-')}: " \
                    f"{max(0.0, self._handback_deadline - now):.0f} s left"
        row = self._last_row
        if row is not None:
            text += (f" | E {row[2]:7.2f} N {row[3]:7.2f} U {row[4]:6.2f} | path err {_fmt(row[24])} m"
                     f" | speed err {_fmt(row[22], 3)} m/s")
            if self.mission.obstacles:
                text += f" | obstacle {_fmt(row[47])} m"
        text += f" | {len(self._samples_window)} Hz | laps {self.progress.laps:.2f}"
        return text + self._link_text()

    def _link_text(self) -> str:
        """The autopilot link's recent loss (sequence gaps) and, with signing, what was refused."""
        text = ""
        stats = getattr(self.backend, "autopilot_link", lambda: None)()
        if stats is not None and stats.recent_quality is not None:
            text += f" | loss {100.0 * (1.0 - stats.recent_quality):.0f} %"
        refused = getattr(self.backend.counters, "signing_refused", 0)
        if refused:
            text += f" | refused {refused} (signing)"
        return text

    # --- the flight ---------------------------------------------------------------------------

    async def _next(self, timeout_s: float | None = None):
        """The next vehicle event, or "interrupt", or None (link closed / timeout)."""
        if not self._interrupt.is_set() and getattr(self.backend, "has_event", lambda: False)():
            # an event already waiting is taken at once: no hop through the event loop, in which
            # newer telemetry could arrive and make this sample stale before it is answered
            event = self.backend.next_event_nowait()
            self._note(event)
            return event
        get = asyncio.ensure_future(self.backend.next_event())
        stop = asyncio.ensure_future(self._interrupt.wait())
        done, _ = await asyncio.wait({get, stop}, timeout=timeout_s, return_when=asyncio.FIRST_COMPLETED)
        if get in done:
            stop.cancel()
            event = get.result()
            self._note(event)
            return event
        get.cancel()
        if stop in done:
            return "interrupt"
        stop.cancel()
        return "timeout"

    def _note(self, event) -> None:
        if event is not None:
            self.backend.status.apply(event)
        now = time.monotonic()
        if isinstance(event, Heartbeat):
            self._last_heartbeat_wall = now
            self._mode_seen(event)
        elif isinstance(event, Sample):
            self._last_sample_wall = now
            self._samples_window.append(now)
        elif isinstance(event, Traffic):
            self._on_traffic(event)

    async def _flight(self) -> None:
        try:
            await self._connect()
            await self._preflight()
            if self.options.check_only:
                return
            self._open_logs()
            await self._fly()
        except PreflightError as e:
            log.error("refused: %s", e)
            self.status_reason = str(e)
            if self.phase is Phase.PREFLIGHT:
                self._move(Ev.PREFLIGHT_FAILED, "refused")
            elif self.phase is Phase.CONNECTING:
                self._move(Ev.LINK_LOST, "no autopilot")
        finally:
            self._over = True

    async def _connect(self) -> None:
        log.info("connecting to %s (%s backend%s)", self.options.connect, self.backend.name,
                 ", signed" if self.options.signing_key is not None else "")
        started = time.monotonic()
        deadline = started + self.options.connect_timeout_s
        self.missing = ["heartbeat"]
        signing_problem = getattr(self.backend, "signing_problem", lambda: None)
        while True:
            # in slices of a second: packets the signing rules refuse make no event to wake this up
            event = await self._next(max(0.0, min(1.0, deadline - time.monotonic())))
            if event == "interrupt":
                self._move(Ev.INTERRUPT)
                raise PreflightError("interrupted while connecting")  # phase is ABORTED already
            problem = signing_problem()
            if problem is not None and time.monotonic() - started >= SIGNING_GRACE_S:
                raise PreflightError(f"{self.options.connect}: {problem}")
            if event == "timeout" and time.monotonic() < deadline:
                continue
            if event in (None, "timeout"):
                raise PreflightError(
                    f"no autopilot heartbeat on {self.options.connect} within {self.options.connect_timeout_s:g} s: "
                    "is the vehicle on, and is the connection string right (udpin: to listen, udpout:/tcp: to reach it)?"
                    + (f" ({problem})" if problem else "")
                )
            if isinstance(event, Heartbeat):
                problem = signing_problem()
                if problem is not None:
                    raise PreflightError(f"{self.options.connect}: {problem}")
                self.pre.firmware = event.firmware
                log.info("autopilot found: %s, mode %s, %s", event.firmware, event.mode,
                         "armed" if event.armed else "disarmed")
                self._move(Ev.CONNECTED)
                return

    async def _wait_for(self, predicate, timeout_s: float, what: str):
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate():
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            event = await self._next(left)
            if event == "interrupt":
                log.warning("interrupted while %s", what)
                await self._interrupted()
                return False
            if event is None:
                return False
            if self.phase is Phase.TAKEOFF and isinstance(event, Heartbeat) and self._takeoff_taken_over(event):
                log.warning("the pilot took control during take-off (mode %s): standing down", event.mode)
                self._move(Ev.MODE_LOST, f"mode {event.mode}")
                return False

    async def _preflight(self) -> None:
        fw = self.pre.firmware
        if fw not in CONTROL_MODE:
            raise PreflightError(f"the autopilot is neither ArduPilot nor PX4 ({fw}); flowpilot flies those two")
        rate = self.mission.control_rate_hz
        log.info("requesting telemetry at %g Hz", rate)
        if not await self.backend.request_streams(rate):
            log.warning("the autopilot did not accept every SET_MESSAGE_INTERVAL; carrying on with what arrives")
        params = await self.backend.read_params(parameter_names(fw))
        self.pre.params = params
        log.info("parameters: %s", ", ".join(f"{k}={_fmt(v, 3) if v is not None else 'missing'}" for k, v in params.items()))
        st = self.backend.status
        ready = await self._wait_ready()
        if self.phase is not Phase.PREFLIGHT:
            raise PreflightError("interrupted")
        problems = []
        if not ready:
            problems.append(f"the vehicle was not ready within {self.options.ready_timeout_s:g} s (--ready-timeout): "
                            f"missing {'; '.join(self.missing)}")
        if ready and self.options.obstacles_from_fence:
            await self._mission_from_fence()
        problems += fit_vehicle(self.pre, params, self.mission, st.home)
        if st.last_sample is not None and st.home is not None:
            problems += placement_problems(self._newest_mission(), self._state(st.last_sample).pos_enu_m, fence=False)
        if problems:
            raise PreflightError("; ".join(problems))
        self.config = self._controller_config(self.mission)
        log.info("preflight ok: %s, thrust as %s", fw,
                 f"normalised thrust (hover {self.pre.hover_thrust_norm:.3f})" if self.pre.thrust_mode == "thrust"
                 else "a climb rate")
        self._move(Ev.PREFLIGHT_OK)

    def _controller_config(self, mission: Mission):
        """The law's configuration for ``mission`` on this vehicle (what preflight read), with the
        wind margin measured at the last engagement."""
        config = mission.controller_config(
            output="attitude", hover_thrust_norm=self.pre.hover_thrust_norm,
            tilt_compensated_thrust=not self.pre.autopilot_boosts, rate_max_frd_rad_s=self.pre.rate_max_frd_rad_s)
        return with_windward(config, self._windward_m)

    def change_mission(self, mission: Mission, why: str, restart_progress: bool = False, quiet: bool = False) -> None:
        """Fly ``mission`` (already validated) from the next sample on: its field, obstacles, fence
        and limits replace the present ones, the law's state is kept.  The one way anything changes
        what is flown during a flight; the change is logged with ``why`` (at DEBUG with ``quiet``:
        the reports of followed obstacles, up to 10 a second).  ``restart_progress``: the laps and
        time flown count from then (a new path with its own end)."""
        pending = self._pending_change
        if pending is not None:  # what a pending change asked for stays asked (announced, restarted)
            restart_progress = restart_progress or pending[2]
            if not pending[3]:
                why, quiet = (pending[1], False) if quiet else (f"{pending[1]}; {why}", False)
        self._pending_change = (mission, why, restart_progress, quiet)

    def _newest_mission(self) -> Mission:
        """The mission as it will be flown from the next sample (a change pending included)."""
        return self._pending_change[0] if self._pending_change is not None else self.mission

    def _apply_pending_change(self, t_s: float | None = None) -> None:
        if self._pending_change is None:
            return
        mission, why, restart, quiet = self._pending_change
        self._pending_change = None
        self.mission = mission
        if self.config is not None:
            self.config = self._controller_config(mission)
        if restart:
            self.progress = Progress()
        log.log(logging.DEBUG if quiet else logging.INFO, "mission changed%s: %s",
                f" at t = {t_s:.2f} s" if t_s is not None else "", why)
        for c in reversed(self.changes):
            if c["accepted"] and c.get("applied_t_s") is None:
                c["applied_t_s"] = None if t_s is None else round(t_s, 3)
                if c["source"].startswith("DO_ORBIT"):
                    self._orbit = (t_s, c["what"])
                break

    def _on_traffic(self, tr: Traffic) -> None:
        """A report of another vehicle: the obstacle following it moves there (see the module
        docstring); reports of vehicles no obstacle follows are ignored."""
        mission = self._newest_mission()
        followed = [o.follow for o in mission.followed
                    if (tr.system_id is not None and o.follow.system_id == tr.system_id)
                    or (tr.icao_address is not None and o.follow.icao_address == tr.icao_address)]
        st = self.backend.status
        if not followed or st.home is None or st.last_sample is None:
            return
        if not all(math.isfinite(v) for v in (tr.lat_deg, tr.lon_deg, tr.vel_north_m_s, tr.vel_east_m_s)):
            return
        centre, velocity = traffic_enu(self.pre, st.home, tr.lat_deg, tr.lon_deg, tr.vel_north_m_s, tr.vel_east_m_s)
        speed, share = float(np.hypot(*velocity)), MOVING_SHARE * mission.speed_m_s
        if speed >= share:  # the field cannot evade it: kept at the last velocity it can (and logged)
            log.warning("%s moves at %.2f m/s, not below %.2f m/s (%g of field.speed_m_s): taken at %.2f m/s",
                        followed[0], speed, share, MOVING_SHARE, 0.99 * share)
            velocity = velocity * (0.99 * share / speed)
        t_s = st.last_sample.time_boot_ms / 1000.0
        first = not any(o.follow == followed[0] for o in mission.obstacles)
        self.change_mission(mission.with_report(followed[0], centre, velocity, t_s),
                            f"{followed[0]} at E {centre[0]:.1f} N {centre[1]:.1f}, {speed:.2f} m/s"
                            + (" (its first report)" if first else ""), quiet=not first)
        self.traffic_reports += 1

    def _record(self, source: str, what: str, accepted: bool) -> None:
        row = self._last_row
        self.changes.append({"t_s": None if row is None else round(float(row[0]), 3), "source": source,
                             "what": what, "accepted": accepted, "applied_t_s": None})

    def _position_enu_m(self):
        s = self.backend.status.last_sample
        return None if s is None or self.config is None else self._state(s).pos_enu_m

    # --- commands from a ground station (MAV_CMD_DO_ORBIT) ----------------------------------------

    def _on_command(self, cmd: GcsCommand) -> None:
        """A command addressed to the companion: DO_ORBIT while following (companion.app.orbit);
        anything else MAV_RESULT_UNSUPPORTED; a DO_ORBIT when not following TEMPORARILY_REJECTED.
        The COMMAND_ACK goes to the sender, the reason in the log and in a STATUSTEXT."""
        from pymavlink.dialects.v20 import ardupilotmega as mavlink

        sender = f"{cmd.source_system}:{cmd.source_component}"
        if cmd.command != mavlink.MAV_CMD_DO_ORBIT:
            result, text = mavlink.MAV_RESULT_UNSUPPORTED, f"command {cmd.command} from {sender}: not supported"
        elif self.phase is not Phase.FOLLOWING:
            result, text = mavlink.MAV_RESULT_TEMPORARILY_REJECTED, f"DO_ORBIT refused: not following ({self.phase.value})"
        else:
            st = self.backend.status
            home = st.home
            origin = self.mission.home or (GeodeticPoint(home.lat_deg, home.lon_deg, home.alt_m) if home else None)
            decision = orbit_mission(self.mission, cmd.params, cmd.frame, self._position_enu_m(),
                                     home.alt_m if home else 0.0, origin, self._orbit is not None)
            result, text = decision.result, decision.text
            if decision.mission is not None:
                self._record(f"DO_ORBIT from {sender}", text, True)
                self.change_mission(decision.mission, text, restart_progress=True)
            else:
                self._record(f"DO_ORBIT from {sender}", text, False)
        (log.info if result == mavlink.MAV_RESULT_ACCEPTED else log.warning)("%s (from %s)", text, sender)
        ack = getattr(self.backend, "send_command_ack", None)
        if ack is not None:
            ack(cmd.command, result, cmd.source_system, cmd.source_component)
            self.backend.send_statustext(mavlink.MAV_SEVERITY_INFO if result == mavlink.MAV_RESULT_ACCEPTED
                                         else mavlink.MAV_SEVERITY_WARNING, text)

    # --- live edits of the obstacles (companion.app.live) -------------------------------------------

    def _watched(self) -> list[str]:
        return [self.mission.source] + ([self._file_mission.obstacle_source] if self._file_mission.obstacle_source else [])

    async def _watch(self) -> None:
        self._watch_files = live.FileWatch(self._watched())
        log.info("watching %s for obstacle changes", " and ".join(self._watch_files.paths))
        while not self._over:
            await asyncio.sleep(live.POLL_S)
            changed = self._watch_files.poll()
            if changed:
                self._live_edit(changed)

    def _live_edit(self, changed: list[str]) -> None:
        """The watched files changed: load them again (the loader, all its checks); apply a change
        of the obstacles alone, refuse anything else, keep the old set on any refusal."""
        source = ", ".join(changed) + " changed"
        try:
            new = load_mission(self._file_mission.source)
        except MissionError as e:
            for p in e.problems:
                log.error("live edit refused (the obstacles flown are kept): %s", p)
            self._record(source, "refused: " + "; ".join(str(p) for p in e.problems), False)
            return
        other = live.mission_difference(self._file_mission, new)
        if other:
            what = f"refused: {', '.join(other)} changed in flight; only obstacles may change (nothing applied)"
            log.error("live edit of %s %s", self._file_mission.source, what)
            self._record(source, what, False)
            return
        what = live.obstacles_difference(self._file_mission.obstacles, new.obstacles)
        if not what:
            log.info("%s: no change to the obstacles", source)
            self._file_mission = new
            return
        flown = self._newest_mission()
        candidate = replace(flown, obstacles=new.obstacles, followed=new.followed,
                            obstacle_source=new.obstacle_source).keeping_reports(flown).changed_in_flight(flown)
        pos = self._position_enu_m()
        problems = placement_problems(candidate, pos) if pos is not None else []
        if problems:
            what = f"refused ({what}): " + "; ".join(problems)
            log.error("live edit %s (the obstacles flown are kept)", what)
            self._record(source, what, False)
            return
        self._file_mission = new
        if self._watch_files is not None and self._watch_files.paths != self._watched():
            self._watch_files.watch(self._watched())
        self._record(source, what, True)
        self.change_mission(candidate, f"obstacles: {what} ({source})")

    # --- the autopilot's fence as the obstacles (--obstacles-from-fence) -----------------------------

    def _fence_home(self):
        from companion.core.frames import GeodeticPoint

        if self.mission.home is not None:
            return self.mission.home
        h = self.backend.status.home
        return GeodeticPoint(h.lat_deg, h.lon_deg, h.alt_m)

    async def _mission_from_fence(self) -> None:
        """Preflight: the obstacles and fence are the autopilot's fence (refused when it cannot be flown)."""
        from companion.app import fence

        try:
            items = await fence.download(self.backend)
            mission, notes = fence.mission_with_fence(self._file_mission, items, self._fence_home())
        except (RuntimeError, fence.FenceProblem) as e:
            raise PreflightError(f"--obstacles-from-fence: {e}") from None
        self._fence_items, self.mission, self.fence_notes = items, mission, notes
        for note in notes:
            log.info("%s", note)
        log.info("obstacles from the autopilot's fence: %s -> %d obstacle(s), fence %.2f m", fence.describe(items),
                 len(mission.obstacles), mission.limits.fence.radius_m)

    async def _fence_watch(self) -> None:
        """Download the fence every ``fence_poll_s`` (what notices a ground station's change on both
        ArduPilot and PX4: README "Obstacles from the autopilot's fence"); a change that can be
        flown from where the vehicle is goes to :meth:`change_mission`, one that cannot is refused
        and logged, the obstacles flown staying as they were."""
        from companion.app import fence

        while not self._over:
            await asyncio.sleep(self.options.fence_poll_s)
            if self._over or self.config is None or self._fence_items is None:
                continue
            try:
                items = await fence.download(self.backend)
            except RuntimeError as e:
                log.warning("the fence could not be read (%s): the obstacles stay as they are", e)
                continue
            old = self._fence_items
            if len(items) == len(old) and all(a.same(b) for a, b in zip(items, old)):
                continue
            self._fence_items = items
            st = self.backend.status
            try:
                mission, notes = fence.mission_with_fence(self._file_mission, items, self._fence_home())
                problems = (placement_problems(mission, self._state(st.last_sample).pos_enu_m)
                            if st.last_sample is not None else [])
            except fence.FenceProblem as e:
                problems = e.problems
            if problems:
                why = "; ".join(problems)
                self._record("the autopilot's fence", f"refused ({fence.describe(items)}): {why}", False)
                log.error("the autopilot's fence changed (%s) and cannot be flown: %s; the obstacles flown stay as "
                          "they were", fence.describe(items), why)
                continue
            for note in notes:
                log.info("%s", note)
            flown = self._newest_mission()  # (its path may be a DO_ORBIT's, its followed obstacles reported)
            mission = replace(flown, obstacles=mission.obstacles,
                              limits=mission.limits).keeping_reports(flown).changed_in_flight(flown)
            why = (f"the autopilot's fence changed: {fence.describe(items)} -> {len(mission.obstacles)} obstacle(s), "
                   f"fence {mission.limits.fence.radius_m:.2f} m")
            self._record("the autopilot's fence", why, True)
            self.change_mission(mission, why)

    def _missing(self) -> list[str]:
        """What the vehicle does not give yet that a flight needs, each named as a user would
        look for it (empty: ready)."""
        st = self.backend.status
        out = []
        if time.monotonic() - self._last_heartbeat_wall > LINK_TIMEOUT_S:
            out.append(f"heartbeat (none for more than {LINK_TIMEOUT_S:g} s)")
        if st.last_sample is None:
            seen_of = getattr(self.backend, "messages_seen", None)
            seen = seen_of() if seen_of is not None else None
            if seen is None:
                out.append("attitude or local position (no ATTITUDE_QUATERNION with LOCAL_POSITION_NED yet)")
            else:
                attitude, position = seen.get("ATTITUDE_QUATERNION", 0), seen.get("LOCAL_POSITION_NED", 0)
                if not attitude:
                    out.append("attitude (no ATTITUDE_QUATERNION yet)")
                if not position:
                    out.append("local position (no LOCAL_POSITION_NED yet: the estimator has no origin)")
                if min(attitude, position) >= _ESTIMATOR_MESSAGES:  # (fewer: the first sample may be queued still)
                    out.append("estimator (LOCAL_POSITION_NED and ATTITUDE_QUATERNION arrive but give no valid sample)")
        if st.gps_fix is None:
            out.append("GPS fix (no GPS_RAW_INT yet)")
        elif st.gps_fix < 3:
            out.append(f"GPS fix (fix type {st.gps_fix}; 3 is a 3D fix)")
        if st.home is None:
            out.append("home (no HOME_POSITION yet)")
        for o in self._newest_mission().unreported():
            how = "GLOBAL_POSITION_INT" if o.follow.system_id is not None else "ADSB_VEHICLE"
            out.append(f"traffic (no {how} of {o.follow} yet, which obstacle {o.name or '(unnamed)'} follows)")
        if self.options.arm and not st.armed:
            # the companion is to arm: an autopilot whose own checks fail would refuse (PX4 does
            # for some seconds after its estimate arrives)
            if not st.sys_status_seen:
                out.append("pre-arm checks (no SYS_STATUS yet)")
            elif st.prearm_ok is False:
                out.append("pre-arm checks (SYS_STATUS reports them failing; the autopilot's messages say why)")
        return out

    async def _wait_ready(self) -> bool:
        """Wait (at most ``ready_timeout_s``) until nothing is :meth:`_missing`; the live status and
        the log (every few seconds, and at each change) say what still is.  False on a timeout or
        an interrupt."""
        timeout_s = self.options.ready_timeout_s
        started = time.monotonic()
        deadline = started + timeout_s
        next_log, next_home = started + _READY_LOG_S, started + _HOME_REQUEST_S
        said: list[str] | None = None
        await self.backend.request_home()
        st = self.backend.status
        while True:
            self.missing = self._missing()
            now = time.monotonic()
            if not self.missing:
                if said:
                    log.info("the vehicle is ready after %.1f s", now - started)
                return True
            # (the first second only drains what queued up while the parameters were read)
            if now - started >= 1.0 and (self.missing != said or now >= next_log):
                log.info("waiting for the vehicle to be ready (%.0f s of %g s): still missing %s", now - started,
                         timeout_s, "; ".join(self.missing))
                said, next_log = list(self.missing), now + _READY_LOG_S
            if now >= deadline:
                return False
            if st.home is None and now >= next_home:
                next_home = now + _HOME_REQUEST_S
                await self.backend.request_home()  # ArduCopter has a home only once its EKF has an origin
            event = await self._next(max(0.0, min(1.0, deadline - now)))
            if event == "interrupt":
                log.warning("interrupted while waiting for the vehicle to be ready")
                await self._interrupted()
                return False
            if event is None:
                raise PreflightError("the link closed during preflight")

    def _open_logs(self) -> None:
        meta = {
            "mission": self.mission.name,
            "source": self.mission.source,
            "mode": "fly",
            "backend": self.backend.name,
            "connect": self.options.connect,
            "firmware": self.pre.firmware,
            "thrust_mode": self.pre.thrust_mode,
            "control_rate_hz": self.mission.control_rate_hz,
            "saturators": self.config.gains.saturators,
            **field_meta(self.config.field),
        }
        self.csv = FlightLogWriter(self.csv_path, meta)
        log.info("logging to %s and %s", self.tlog_path, self.csv_path)
        self._load_progress()

    # --- progress kept across restarts --------------------------------------------------------

    def _load_progress(self) -> None:
        try:
            data = json.loads(self.progress_path.read_text())
        except (OSError, ValueError):
            return
        if data.get("mission") == self.mission.name and data.get("source") == self.mission.source and not data.get("done"):
            self.progress = Progress(laps=float(data.get("laps", 0.0)), follow_time_s=float(data.get("follow_time_s", 0.0)))
            log.info("resuming %s: %.2f laps and %.1f s already flown", self.mission.name, self.progress.laps,
                     self.progress.follow_time_s)

    def _save_progress(self, done: bool = False) -> None:
        """progress.json, written beside it, on disk, then renamed over it: a crash leaves the old
        or the new file.  The periodic save runs in a worker thread (its fsync waits on the disk,
        tens of milliseconds while the machine writes back other files, and must never fall
        between a sample and its setpoint); the lock and the latch keep a late periodic save from
        replacing the final one."""
        if self.csv is None:
            return
        with self._progress_lock:
            if self._progress_final:
                return
            data = {"mission": self.mission.name, "source": self.mission.source, "laps": self.progress.laps,
                    "follow_time_s": self.progress.follow_time_s, "done": done, "log": str(self.csv_path)}
            tmp = self.progress_path.with_suffix(".tmp")
            try:
                with open(tmp, "w", encoding="utf-8") as f:
                    f.write(json.dumps(data))
                    f.flush()
                    os.fsync(f.fileno())
                os.replace(tmp, self.progress_path)
            except OSError as e:
                log.debug("progress not saved: %s", e)
            self._progress_final = done

    # --- engaged flight -------------------------------------------------------------------------

    def _ready_to_engage(self) -> bool:
        return self.backend.status.mode == CONTROL_MODE[self.pre.firmware] and self._airborne()

    async def _fly(self) -> None:
        fw = self.pre.firmware
        if self._ready_to_engage():
            self._move(Ev.PILOT_ENGAGED, f"the vehicle is already flying in {CONTROL_MODE[fw]}")
            self._engage()
        elif self.options.arm and self.options.takeoff:
            self._move(Ev.AUTO_TAKEOFF, "--arm --takeoff")
            if not await self._takeoff():
                return
        else:
            log.info("waiting for the pilot: arm, take off and select %s (the companion commands nothing)", CONTROL_MODE[fw])
        while self.phase not in (Phase.DONE, Phase.ABORTED):
            wait_s = 0.5
            if self.phase in (Phase.STOOD_DOWN, Phase.FAILSAFE):
                left_s = self._handback_deadline - time.monotonic()
                if left_s <= 0:
                    self._move(Ev.HANDBACK_TIMEOUT, f"the pilot did not select {CONTROL_MODE[fw]} within "
                               f"{self.options.handback_timeout_s:g} s (--handback-timeout): leaving the vehicle "
                               f"in {self.backend.status.mode}")
                    continue
                wait_s = min(wait_s, left_s)
            event = await self._next(wait_s)
            if event == "interrupt":
                await self._interrupted()
                return
            if event is None:
                log.error("the link closed")
                if self.phase is Phase.FOLLOWING:
                    await self._trip(Failsafe("link closed"), Ev.LINK_LOST)
                if self.phase not in (Phase.DONE, Phase.ABORTED):
                    self._move(Ev.LINK_LOST, "link closed")
                return
            if event == "timeout":
                if self.phase is Phase.ENDING:
                    await self._check_end_done()
                continue
            await self._dispatch(event)

    async def _dispatch(self, event) -> None:
        fw = self.pre.firmware
        st = self.backend.status
        control_mode = CONTROL_MODE[fw]
        if isinstance(event, Heartbeat):
            if self.phase is Phase.FOLLOWING and (event.mode != control_mode or not event.armed):
                why = f"mode {event.mode}" if event.mode != control_mode else "disarmed"
                log.warning("the pilot took control (%s): standing down, no more setpoints", why)
                self._move(Ev.MODE_LOST, why)
                await self.backend.stop_setpoints()
            elif self.phase in (Phase.STOOD_DOWN, Phase.FAILSAFE) and not event.armed:
                self._move(Ev.DISARMED, f"disarmed in {event.mode}: landed, nothing left to wait for")
            elif self.phase is Phase.FAILSAFE and self._failsafe_mode_unacked is not None:
                await self._repeat_failsafe_mode(event)
            elif (self.phase in (Phase.STOOD_DOWN, Phase.FAILSAFE) and self.authority is Authority.PILOT
                  and self._ready_to_engage()):
                if self.phase is Phase.FAILSAFE and self.failsafe is not None:
                    log.info("the pilot handed control back after the failsafe (%s)", self.failsafe.reason)
                self._move(Ev.HANDED_BACK, f"the pilot selected {control_mode}")
                self._engage()
            elif self.phase is Phase.WAITING and self._ready_to_engage():
                self._move(Ev.PILOT_ENGAGED, f"armed, airborne, {control_mode}")
                self._engage()
            elif self.phase is Phase.ENDING:
                await self._check_end_done()
        elif isinstance(event, GcsCommand):
            self._on_command(event)
        elif isinstance(event, GpsStatus):
            if self.phase is Phase.FOLLOWING and event.fix_type < 3:
                await self._trip(Failsafe(f"position estimate bad: GPS fix type {event.fix_type}", hand_to="land"))
        elif isinstance(event, Sample):
            if self.phase is Phase.FOLLOWING:
                await self._control(event)
            elif self.phase is Phase.WAITING and fw == "px4" and st.armed:
                self.backend.send_hold(event.time_boot_ms)  # PX4 accepts OFFBOARD only with a stream
            elif self.phase is Phase.WAITING and self._ready_to_engage():
                self._move(Ev.PILOT_ENGAGED, f"armed, airborne, {control_mode}")
                self._engage(answer_from_s=event.received_s)  # this sample is the newest: answered
                await self._control(event)

    def _engage(self, answer_from_s: float | None = None) -> None:
        """Start the law at the newest sample.  Samples received before ``answer_from_s`` (default:
        now) are stale and not answered; engaging on a sample passes its own receipt time, so that
        sample is answered (a lockstep simulator waits for it)."""
        st = self.backend.status
        s = st.last_sample
        state = self._state(s)
        self.config = engaged_config(self.config, state)  # the wind margin, measured holding station
        self._windward_m = self.config.field.windward_m
        if any(self._windward_m):
            log.info("wind: holding station takes %.0f %% of the lean limit's tilt; the field keeps %.2f m more off "
                     "the windward walls (field.wind_margin_m %g)", 100.0 * hold_share(state, self.config),
                     float(np.hypot(*self._windward_m)), self.config.field.options.wind_margin_m)
        self.law = LawState.engage(state, self.config)
        self._last_time_ms = None
        mission = self._newest_mission()
        if not self._epoch_set and any(o.moving and o.follow is None for o in mission.obstacles):
            self.change_mission(mission.with_epoch(s.time_boot_ms / 1000.0),
                                f"the obstacles of constant velocity start from their centres at t0 = {s.time_boot_ms / 1000.0:.2f} s")
        self._epoch_set = True
        self._engaged_at = time.perf_counter() if not answer_from_s else answer_from_s
        self._last_sample_wall = time.monotonic()
        self.failsafe = None
        self.end_status = None
        self._handback_deadline = math.inf
        log.info("engaged at E %.1f N %.1f: following %s", *state.pos_enu_m[:2], self.mission.name)

    async def _control(self, s: Sample) -> None:
        if s.received_s and s.received_s < self._engaged_at:
            return  # queued while the companion was busy engaging (take-off, mode change): too old
        newest_ms = getattr(self.backend, "newest_sample_ms", None)
        if newest_ms is not None and newest_ms > s.time_boot_ms:
            # a newer sample arrived between this one leaving the queue and now (a busy loop):
            # it waits in the queue and is answered instead
            self.backend.counters.samples_skipped += 1
            return
        period = 1.0 / self.mission.control_rate_hz
        first = self._last_time_ms is None  # the first tick since engaging
        if first:
            dt = period
        else:
            dt = (s.time_boot_ms - self._last_time_ms) / 1000.0
            if dt <= 0:
                return  # not a new instant
            if dt > MAX_GAP_S:  # a gap (the vehicle was elsewhere): start the law afresh
                self.law = LawState.engage(self._state(s), self.config)
                dt = period
            # a shorter gap (samples lost, or the companion starved of CPU at a speedup) keeps the
            # law's state: its observer and reference integrate over at most MAX_STEP_S at once
            dt = min(dt, MAX_STEP_S)
        self._last_time_ms = s.time_boot_ms
        self._apply_pending_change(s.time_boot_ms / 1000.0)
        state = self._state(s)
        # the failsafes a sample can trip are checked before it is answered: no setpoint is sent
        # from outside the fence, too close to an obstacle or too fast
        lim = self.mission.limits
        speed = float(np.hypot(*state.vel_enu_m_s[:2]))
        time_s = s.time_boot_ms / 1000.0
        clearances = [(o.name or str(o.centre_enu_m), o.clearance_m(state.pos_enu_m, time_s)) for o in self.mission.obstacles]
        tripped = check_position(state.pos_enu_m, speed, lim.fence.radius_m, lim.fence.alt_max_m, lim.speed_max_m_s,
                                 clearances, lim.min_clearance_m)
        tripped = tripped or followed_stale(self.mission.obstacles, time_s)
        if tripped is not None:
            await self._trip(tripped)
            return
        try:
            out, law = control_step(self.config, self.law, state, dt, time_s)
            thrust = thrust_setpoint(self.pre, out)  # what is sent: the climb rate's level on ArduCopter
            finite = np.all(np.isfinite(out.quat_ned_frd)) and np.all(np.isfinite(out.rate_frd_rad_s)) and math.isfinite(thrust)
            if not finite:
                raise FloatingPointError("non-finite setpoint")
        except Exception as e:  # noqa: BLE001 - any failure of the computation is a failsafe
            await self._trip(Failsafe(f"setpoint computation failed: {e!r}"))
            return
        windy = check_wind(out.hold_share, lim.wind_hold_share_max) if first else None
        if windy is not None:
            await self._trip(windy)
            return
        self.law = law
        self.backend.send_attitude(s.time_boot_ms, out.quat_ned_frd, out.rate_frd_rad_s, thrust)
        if s.received_s:
            self.latencies_s.append(time.perf_counter() - s.received_s)
        newest_ms = getattr(self.backend, "newest_sample_ms", None)
        if newest_ms is not None:
            self.lags_ms.append(float(newest_ms - s.time_boot_ms))
        row = record_row(s.time_boot_ms / 1000.0, "follow", state, out, self.config.field)
        self._last_row = row
        self.rows.append(row)
        if self.csv is not None:
            self.csv.append(row)
        self.progress = advance(self.progress, self.mission.path, state.pos_enu_m, dt)
        if end_reached(self.mission.end, self.progress):
            await self._end()

    async def _trip(self, failsafe: Failsafe, event: Ev = Ev.FAILSAFE) -> None:
        if self.phase not in (Phase.FOLLOWING, Phase.TAKEOFF):
            return
        self.failsafe = failsafe
        self.failsafes.append(failsafe.reason)
        mode = (LAND_MODE if failsafe.hand_to == "land" else HOLD_MODE)[self.pre.firmware]
        log.error("FAILSAFE: %s: standing down and handing the vehicle to %s", failsafe.reason, mode)
        self._move(event, failsafe.reason)
        self.end_status = Status.FAILSAFE
        await self.backend.stop_setpoints()
        self._mode_commanded()
        if not await self.backend.set_mode(mode):
            log.error("the autopilot did not acknowledge %s; its own failsafes apply; asking again while "
                      "its heartbeats still say %s", mode, CONTROL_MODE[self.pre.firmware])
            self._failsafe_mode_unacked = mode

    _failsafe_mode_unacked: str | None = None  # the failsafe's mode, while its command went unanswered
    _failsafe_mode_next_s = 0.0

    async def _repeat_failsafe_mode(self, hb: Heartbeat) -> None:
        """The failsafe's mode command was lost (the link was down): once heartbeats come again
        and still show the control mode, it is sent again, at most once a second, until the
        vehicle shows another mode (that one, or the pilot's)."""
        mode = self._failsafe_mode_unacked
        if hb.mode != CONTROL_MODE[self.pre.firmware]:
            self._failsafe_mode_unacked = None
            return
        now = time.monotonic()
        if now < self._failsafe_mode_next_s:
            return
        self._failsafe_mode_next_s = now + 1.0
        log.warning("the link is back and the vehicle is still in %s: selecting %s again", hb.mode, mode)
        if await self.backend.set_mode(mode):
            log.info("%s acknowledged", mode)
            self._failsafe_mode_unacked = None

    async def _end(self) -> None:
        action = self.mission.end.action
        mode = END_ACTION_MODE[self.pre.firmware][action]
        log.info("end of the mission (%.2f laps, %.1f s): %s (%s)", self.progress.laps, self.progress.follow_time_s, action, mode)
        self._move(Ev.END_REACHED, action)
        self.end_status = Status.COMPLETED
        await self.backend.stop_setpoints()
        self._mode_commanded()
        if not await self.backend.set_mode(mode):
            log.error("the autopilot refused %s", mode)
        self._end_deadline = time.monotonic() + END_TIMEOUT_S
        await self._check_end_done()

    async def _check_end_done(self) -> None:
        st = self.backend.status
        if self.phase is Phase.ENDING:
            action = self.mission.end.action
            if action == "hold" and st.mode == END_ACTION_MODE[self.pre.firmware]["hold"]:
                self._move(Ev.END_DONE, "holding")
            elif action != "hold" and not st.armed:
                self._move(Ev.END_DONE, "landed and disarmed")
            elif time.monotonic() > self._end_deadline:
                self._move(Ev.END_DONE, "end action still running; the autopilot carries on")
            if self.phase is Phase.DONE:
                self._save_progress(done=True)

    async def _interrupted(self) -> None:
        if self.phase in (Phase.FOLLOWING, Phase.TAKEOFF):
            mode = HOLD_MODE[self.pre.firmware]
            log.warning("interrupted while flying: handing the vehicle to %s (hold position) and exiting", mode)
            await self.backend.stop_setpoints()
            self._mode_commanded()
            if not await self.backend.set_mode(mode):
                log.error("the autopilot did not acknowledge %s", mode)
        if self.end_status in (None, Status.STOOD_DOWN):
            self.end_status = Status.INTERRUPTED
        if self.phase not in (Phase.DONE, Phase.ABORTED):
            self._move(Ev.INTERRUPT)

    # --- the report ---------------------------------------------------------------------------

    def latency_ms(self) -> dict | None:
        """Median, 99th percentile and maximum of sample received -> setpoint sent, milliseconds."""
        if not self.latencies_s:
            return None
        ms = np.array(self.latencies_s) * 1e3
        return {"median": round(float(np.median(ms)), 4), "p99": round(float(np.percentile(ms, 99)), 4),
                "max": round(float(np.max(ms)), 4), "samples": len(ms)}

    def sample_age_ms(self) -> dict | None:
        """How old each answered sample was when its setpoint left, milliseconds (median, p99, max):
        ``since_received`` from its arrival at the companion (the socket's timestamp on UDP) to
        its setpoint; ``behind_newest`` the vehicle time (time_boot_ms) between it and the newest
        sample the companion had received by then (0 when the newest is always the one answered)."""
        def stats(values) -> dict | None:
            if not len(values):
                return None
            v = np.asarray(values, dtype=float)
            return {"median": round(float(np.median(v)), 4), "p99": round(float(np.percentile(v, 99)), 4),
                    "max": round(float(np.max(v)), 4)}
        if not self.latencies_s and not self.lags_ms:
            return None
        return {"since_received": stats(np.array(self.latencies_s) * 1e3), "behind_newest": stats(self.lags_ms),
                "answered": len(self.latencies_s)}

    def orbit_figures(self) -> dict | None:
        """How the vehicle converged onto the orbit (report.segment_figures from the orbit's start)."""
        if self._orbit is None or self._orbit[0] is None or not self.rows:
            return None
        cols = columns_from_rows(self.rows)
        figures = segment_figures(cols["t_s"], cols["path_error_m"], cols["speed_error_m_s"], self._orbit[0])
        return {"what": self._orbit[1], **figures} if figures else None

    def report(self) -> dict:
        if self.end_status is not None:
            status = self.end_status
        elif self.status_reason and not self.rows:
            status = Status.REFUSED
        elif self.phase is Phase.STOOD_DOWN:
            status = Status.STOOD_DOWN
        else:
            status = Status.INCOMPLETE
        extra = {
            "mission": self.mission.name,
            "mode": "fly",
            "backend": self.backend.name,
            "phase": self.phase.value,
            "laps": round(self.progress.laps, 3),
            "failsafe": self.failsafe.reason if self.failsafe else None,
            "failsafes": list(self.failsafes),
            "windward_m": [round(float(x), 4) for x in self._windward_m],  # the wind margin of the last engagement
            "refused": self.status_reason or None,
            "link": dict(self.backend.counters.__dict__),
            "link_quality": getattr(self.backend, "link_quality", lambda: None)(),
            "signed": self.options.signing_key is not None,
            "latency_ms": self.latency_ms(),
            "sample_age_ms": self.sample_age_ms(),
            "samples_skipped": getattr(self.backend.counters, "samples_skipped", 0),
            "log": str(self.csv_path) if self.csv is not None else None,
            "tlog": str(self.tlog_path) if self.tlog is not None else None,
            "changes": list(self.changes),
            "orbit": self.orbit_figures(),
        }
        if not self.rows:
            return {"status": status.value, "completed": False, **extra}
        return flight_report(columns_from_rows(self.rows), status, extra)
