"""The Flight of companion/app/flight.py against a scripted backend: preflight refusals and failsafes.

The backend here is a stand-in for this one module's unit tests (the end-to-end flights against
the simulator over UDP are in test_fly.py): it replays vehicle events and records what the
companion commanded."""

from __future__ import annotations

import asyncio
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

import companion.app.flight as app_module
import companion.app.takeoff as takeoff_module
from companion.core import frames
from companion.app import warmup
from companion.app.flight import Flight, FlyOptions
from companion.core.field import Obstacle
from companion.mavlink.session import (GpsStatus, Heartbeat, HomePosition, LandedState, LinkCounters, PrearmStatus,
                                       Sample, VehicleStatus)
from companion.mission import load_mission

ROOT = Path(__file__).resolve().parent.parent
ARDU = {"GUID_OPTIONS": 8.0, "ANGLE_MAX": 3000.0, "MOT_THST_HOVER": 0.52, "WPNAV_SPEED_UP": 250.0,
        "WPNAV_SPEED_DN": 150.0, "FENCE_ENABLE": 0.0, "FENCE_RADIUS": 300.0, "FENCE_ALT_MAX": 100.0}
GUIDED = 4


def heartbeat(mode: str = "GUIDED", armed: bool = True) -> Heartbeat:
    number = {"GUIDED": 4, "LOITER": 5, "LAND": 9, "STABILIZE": 0}[mode]
    return Heartbeat("ardupilot", mode, armed, mavlink.MAV_STATE_ACTIVE, number, 0)


def sample(t_ms: int, east: float = 0.0, north: float = 0.0, up: float = 10.0, v_east: float = 0.0) -> Sample:
    return Sample(t_ms, np.array([north, east, -up]), np.array([0.0, v_east, 0.0]),
                  frames.quat_from_euler(0.0, 0.0, np.pi / 2), np.zeros(3), received_s=0.0)


class ScriptedBackend:
    """Replays events; records setpoints and commands; accepts every command."""

    name = "scripted"

    def __init__(self, params=None) -> None:
        self.status = VehicleStatus()
        self.counters = LinkCounters()
        self.on_packet = None
        self.params = dict(ARDU if params is None else params)
        self.queue: asyncio.Queue = asyncio.Queue()
        self.setpoints: list = []
        self.modes: list[str] = []
        self.holds: list[float] = []  # send_hold's climb rates, in order
        self.stopped = 0
        self.script = None

    async def open(self, url):
        pass

    async def next_event(self):
        return await self.queue.get()

    async def request_streams(self, rate_hz):
        return True

    async def request_home(self):
        return True

    async def read_params(self, names):
        return {n: self.params.get(n) for n in names}

    async def set_mode(self, name):
        self.modes.append(name)
        self.queue.put_nowait(heartbeat(name, self.status.armed))
        return True

    async def arm(self):
        return True

    async def takeoff(self, alt):
        return True

    def send_attitude(self, t, q, w, thrust):
        self.setpoints.append((t, np.array(q), thrust))

    def send_hold(self, t, climb_m_s=0.0):
        self.holds.append(climb_m_s)

    async def stop_setpoints(self):
        self.stopped += 1

    def heartbeat(self):
        pass

    async def close(self):
        pass


def preamble(q: asyncio.Queue, east: float = 0.0, north: float = 0.0) -> None:
    q.put_nowait(heartbeat("GUIDED"))
    q.put_nowait(HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3)))
    q.put_nowait(GpsStatus(3, 12))
    q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_IN_AIR))
    q.put_nowait(sample(1000, east, north))


def on_the_ground(q: asyncio.Queue, up: float = 0.0) -> None:
    """A vehicle ready to arm, disarmed on the ground in STABILIZE, ``up`` metres above home."""
    q.put_nowait(heartbeat("STABILIZE", armed=False))
    q.put_nowait(PrearmStatus(True))
    q.put_nowait(HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3)))
    q.put_nowait(GpsStatus(3, 12))
    q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_ON_GROUND))
    q.put_nowait(sample(1000, up=up))


async def fly(mission, backend, feed, tmp_path, **options):
    warmup.flight_path(mission)  # compiled (or loaded) once per test session, outside the time limit
    flight = Flight(mission, FlyOptions(connect="udpin:127.0.0.1:1", log_dir=tmp_path, status_line=False,
                                        connect_timeout_s=2.0, **options), backend=backend)

    async def script():
        await feed(backend.queue)
        await asyncio.sleep(0.3)
        flight._interrupt.set()  # a flight left stood down waits for the pilot: end it as Ctrl-C would

    task = asyncio.ensure_future(script())
    report = await asyncio.wait_for(flight.run(), 30)
    task.cancel()
    return flight, report


def circle():
    return load_mission(ROOT / "missions" / "paper_circle.yaml")


def run(coro):
    return asyncio.run(coro)


# --- preflight ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params, expected",
    [
        ({**ARDU, "ANGLE_MAX": 2000.0}, "ANGLE_MAX is 20 deg but the mission's limits.angle_max_deg is 30"),
        ({**ARDU, "MOT_THST_HOVER": None}, "MOT_THST_HOVER is None: the thrust law needs the hover thrust"),
        ({**ARDU, "FENCE_ENABLE": 1.0, "FENCE_RADIUS": 50.0}, "larger than the vehicle's FENCE_RADIUS (50 m)"),
        # the climb-rate thrust divides by these: a negative speed turned a climb into a descent
        ({**ARDU, "GUID_OPTIONS": 0.0, "WPNAV_SPEED_UP": -100.0}, "WPNAV_SPEED_UP is -100 cm/s"),
        ({**ARDU, "GUID_OPTIONS": 0.0, "WPNAV_SPEED_DN": 1e-40}, "WPNAV_SPEED_DN is 1e-40 cm/s"),
        ({**ARDU, "GUID_OPTIONS": float("nan")}, "GUID_OPTIONS is nan: not a bitmask"),
    ],
)
def test_preflight_refuses_a_vehicle_that_does_not_fit(tmp_path, params, expected):
    async def feed(q):
        preamble(q)

    flight, report = run(fly(circle(), ScriptedBackend(params), feed, tmp_path))
    assert report["status"] == "refused" and expected in report["refused"]
    assert flight.backend.setpoints == [] and flight.backend.modes == []  # nothing commanded


def test_a_change_in_flight_is_refused_outside_the_fence_and_preflight_leaves_the_fence_to_the_failsafe():
    """placement_problems: the fence is checked for a change in flight (a shrunk fence, an orbit),
    not before arming (PX4 sets home again when it arms; the fence failsafe checks every sample)."""
    from companion.app.preflight import placement_problems

    mission = circle()
    outside = (mission.limits.fence.radius_m + 5.0, 0.0)
    assert any("outside the fence radius" in p for p in placement_problems(mission, outside))
    assert placement_problems(mission, outside, fence=False) == []
    assert placement_problems(mission, (0.0, 0.0)) == []


def test_preflight_refuses_a_vehicle_inside_an_obstacle_margin(tmp_path):
    mission = load_mission(ROOT / "missions" / "paper_experiment.yaml")

    async def feed(q):
        preamble(q, east=4.0, north=2.2)  # 1.8 m from the obstacle's centre: 0.3 m from its wall

    # the mission's home is the simulator's default home, so local positions agree
    flight, report = run(fly(mission, ScriptedBackend(), feed, tmp_path))
    assert report["status"] == "refused" and "inside the field margin 1 m" in report["refused"]


def test_climb_rate_mode_without_guid_options_bit_3(tmp_path):
    async def feed(q):
        preamble(q)
        for k in range(5):
            q.put_nowait(sample(1020 + 20 * k, up=9.0))  # 1 m low: climb
        q.put_nowait(heartbeat("LOITER"))

    flight, report = run(fly(circle(), ScriptedBackend({**ARDU, "GUID_OPTIONS": 0.0}), feed, tmp_path))
    assert flight.pre.thrust_mode == "climb"
    # 1 m low: the altitude law asks kp/kv * 1 = 1 m/s up, i.e. 0.5 + 0.5 * 1/2.5
    assert flight.backend.setpoints[-1][2] == pytest.approx(0.5 + 0.5 * 1.0 / 2.5, abs=1e-6)


# --- following and failsafes ----------------------------------------------------------------------


def test_one_setpoint_per_sample_and_none_for_a_repeated_instant(tmp_path):
    async def feed(q):
        preamble(q)
        for k in range(10):
            q.put_nowait(sample(1020 + 20 * k))
        q.put_nowait(sample(1200))  # the same instant again
        q.put_nowait(heartbeat("LOITER"))

    flight, _ = run(fly(circle(), ScriptedBackend(), feed, tmp_path))
    times = [t for t, _, _ in flight.backend.setpoints]
    # the sample seen in preflight is old by then; each of the ten after it is answered once
    assert times == [1020 + 20 * k for k in range(10)]


@pytest.mark.parametrize(
    "event, reason, hand_to",
    [
        (GpsStatus(1, 4), "position estimate bad: GPS fix type 1", "LAND"),
        (sample(1400, east=200.0), "outside the mission fence", "LOITER"),
        (sample(1400, east=0.0, v_east=6.0), "speed 6.00 m/s above limits.speed_max_m_s 5", "LOITER"),
    ],
)
def test_failsafes_stand_down_and_hand_the_vehicle_over(tmp_path, event, reason, hand_to):
    async def feed(q):
        preamble(q)
        for k in range(5):
            q.put_nowait(sample(1020 + 20 * k))
        q.put_nowait(event)
        for k in range(5):
            q.put_nowait(sample(1500 + 20 * k))  # after the failsafe: no more setpoints
        await asyncio.sleep(0.2)
        q.put_nowait(heartbeat("LOITER", armed=False))

    flight, report = run(fly(circle(), ScriptedBackend(), feed, tmp_path))
    assert report["status"] == "failsafe" and reason in report["failsafe"]
    assert flight.backend.modes == [hand_to] and flight.backend.stopped >= 1
    assert max(t for t, _, _ in flight.backend.setpoints) < 1400


def test_obstacle_margin_failsafe(tmp_path):
    mission = replace(circle(), obstacles=(Obstacle((3.0, 0.0), 1.0, "X"),),
                      limits=replace(circle().limits, min_clearance_m=0.5))

    async def feed(q):
        preamble(q)  # at (0, 0): 2 m from X's wall
        q.put_nowait(sample(1020, east=1.6))  # 0.4 m from the wall
        await asyncio.sleep(0.2)
        q.put_nowait(heartbeat("LOITER", armed=False))

    flight, report = run(fly(mission, ScriptedBackend(), feed, tmp_path))
    assert report["status"] == "failsafe" and "from obstacle 'X'" in report["failsafe"]
    assert flight.backend.modes == ["LOITER"]


def test_a_failing_setpoint_computation_is_a_failsafe(tmp_path, monkeypatch):
    def broken(*args, **kwargs):
        raise ZeroDivisionError("boom")

    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020))
        await asyncio.sleep(0.1)
        q.put_nowait(heartbeat("LOITER", armed=False))

    monkeypatch.setattr(app_module, "control_step", broken)
    flight, report = run(fly(circle(), ScriptedBackend(), feed, tmp_path))
    assert report["status"] == "failsafe" and "setpoint computation failed" in report["failsafe"]
    assert flight.backend.setpoints == [] and flight.backend.modes == ["LOITER"]


def test_after_a_failsafe_only_the_pilot_hands_control_back(tmp_path):
    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020, east=200.0))  # fence: failsafe, LOITER
        for k in range(3):
            q.put_nowait(sample(1040 + 20 * k))
        await asyncio.sleep(0.2)
        q.put_nowait(heartbeat("GUIDED"))  # the pilot selects GUIDED again
        for k in range(3):
            q.put_nowait(sample(1200 + 20 * k))
        await asyncio.sleep(0.2)
        q.put_nowait(heartbeat("LOITER"))  # and takes over for good

    flight, report = run(fly(circle(), ScriptedBackend(), feed, tmp_path))
    times = [t for t, _, _ in flight.backend.setpoints]
    assert 1040 not in times and 1060 not in times  # stood down
    assert {1200, 1220, 1240} <= set(times)  # engaged again by the pilot's hand-back
    assert flight.backend.modes == ["LOITER"]  # the companion selected GUIDED never
    # ended by Ctrl-C while stood down; the failsafe of the flight stays on record
    assert report["status"] == "interrupted" and len(report["failsafes"]) == 1
    assert "outside the mission fence" in report["failsafes"][0]


# --- a hand-back is the pilot's only after the companion's own command took effect ---------------


class LaggingBackend(ScriptedBackend):
    """As ScriptedBackend, but a commanded mode shows in the heartbeats only when the script says
    so: the autopilot's heartbeats from before the switch still arrive (delayed, reordered)."""

    async def set_mode(self, name):
        self.modes.append(name)
        return True


STALE_ORDERS = {
    # stale GUIDED heartbeats delayed behind the command, then the switch seen, then the pilot
    "delayed": ["hb GUIDED", "hb GUIDED", "s 1100", "s 1120", "hb LOITER", "s 1140"],
    # the stale heartbeats reordered behind later samples and other messages
    "reordered": ["s 1100", "gps", "hb GUIDED", "s 1120", "landed", "hb GUIDED", "s 1140", "hb GUIDED",
                  "hb LOITER", "s 1160"],
}


@pytest.mark.parametrize("order", sorted(STALE_ORDERS))
def test_a_stale_guided_heartbeat_after_a_failsafe_does_not_reengage(tmp_path, order):
    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020))
        q.put_nowait(sample(1040, east=200.0))  # fence: failsafe, LOITER commanded
        await asyncio.sleep(0.05)
        for item in STALE_ORDERS[order]:
            kind, _, arg = item.partition(" ")
            if kind == "hb":
                q.put_nowait(heartbeat(arg))
            elif kind == "s":
                q.put_nowait(sample(int(arg)))
            elif kind == "gps":
                q.put_nowait(GpsStatus(3, 12))
            else:
                q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_IN_AIR))
            await asyncio.sleep(0.01)
        await asyncio.sleep(0.1)
        q.put_nowait(heartbeat("GUIDED"))  # now the pilot hands control back
        for k in range(3):
            q.put_nowait(sample(1300 + 20 * k))
        await asyncio.sleep(0.1)
        q.put_nowait(heartbeat("LOITER"))

    flight, report = run(fly(circle(), LaggingBackend(), feed, tmp_path))
    times = [t for t, _, _ in flight.backend.setpoints]
    assert times[0] == 1020 and not [t for t in times if 1040 <= t < 1300], times  # no stale re-engagement
    assert {1300, 1320, 1340} <= set(times)  # the pilot's hand-back after the switch engages
    assert flight.backend.modes == ["LOITER"]
    assert len(report["failsafes"]) == 1


def test_no_hand_back_while_the_commanded_switch_was_never_seen(tmp_path):
    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020, east=200.0))  # fence: failsafe, LOITER commanded ...
        for k in range(5):  # ... but every heartbeat still says GUIDED (the switch not seen yet)
            await asyncio.sleep(0.02)
            q.put_nowait(heartbeat("GUIDED"))
            q.put_nowait(sample(1100 + 20 * k))

    flight, report = run(fly(circle(), LaggingBackend(), feed, tmp_path))
    assert flight.backend.setpoints == [] and report["phase"] == "aborted"  # ended by the interrupt only
    assert flight.authority.value == "commanded"


# --- end conditions ---------------------------------------------------------------------------------


def test_stood_down_and_disarmed_ends_the_flight(tmp_path):
    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020))
        q.put_nowait(heartbeat("LOITER"))  # the pilot takes over ...
        await asyncio.sleep(0.05)
        q.put_nowait(heartbeat("LOITER", armed=False))  # ... lands and disarms

    flight, report = run(fly(circle(), ScriptedBackend(), feed, tmp_path, handback_timeout_s=60.0))
    assert report["phase"] == "done" and report["status"] == "stood_down"  # ended by itself, not the interrupt
    assert flight.backend.modes == []


def test_failsafe_and_disarmed_ends_the_flight(tmp_path):
    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020, east=200.0))
        await asyncio.sleep(0.05)
        q.put_nowait(heartbeat("LOITER", armed=False))

    flight, report = run(fly(circle(), ScriptedBackend(), feed, tmp_path, handback_timeout_s=60.0))
    assert report["phase"] == "done" and report["status"] == "failsafe"


@pytest.mark.parametrize("takeover", ["pilot", "failsafe"])
def test_no_hand_back_within_the_timeout_ends_the_flight_leaving_the_mode(tmp_path, takeover):
    async def feed(q):
        preamble(q)
        q.put_nowait(sample(1020, east=200.0) if takeover == "failsafe" else heartbeat("LOITER"))
        for k in range(40):  # the vehicle keeps holding, armed, for 2 s: longer than the timeout
            await asyncio.sleep(0.05)
            q.put_nowait(heartbeat("LOITER"))
            q.put_nowait(sample(1100 + 20 * k))

    backend = ScriptedBackend()
    flight, report = run(fly(circle(), backend, feed, tmp_path, handback_timeout_s=0.5))
    assert report["phase"] == "done", report["phase"]  # by itself, before the script's interrupt
    assert report["status"] == ("failsafe" if takeover == "failsafe" else "stood_down")
    assert backend.modes == (["LOITER"] if takeover == "failsafe" else [])  # left in the mode it is in
    assert backend.status.armed


# --- preflight waits until the vehicle is ready ---------------------------------------------------


class PartialBackend(ScriptedBackend):
    """A vehicle that sends heartbeats but only some of what preflight waits for (the rest after
    ``late_s``, or never)."""

    def __init__(self, missing: str, late_s: float | None = None) -> None:
        super().__init__()
        self.missing, self.late_s = missing, late_s
        self.seen = {"HEARTBEAT": 1}

    def messages_seen(self):
        return dict(self.seen)

    async def play(self):
        q = self.queue
        start = asyncio.get_running_loop().time()
        k = 0
        while True:
            late = self.late_s is not None and asyncio.get_running_loop().time() - start >= self.late_s
            give = lambda what: self.missing != what or late  # noqa: E731
            q.put_nowait(heartbeat("STABILIZE", armed=False))
            if give("home"):
                q.put_nowait(HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3)))
            q.put_nowait(GpsStatus(3 if give("gps") else 1, 12))
            for name in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
                if give({"ATTITUDE_QUATERNION": "attitude", "LOCAL_POSITION_NED": "position"}[name]):
                    self.seen[name] = self.seen.get(name, 0) + 1
            if give("attitude") and give("position"):
                q.put_nowait(sample(1000 + 20 * k, up=0.0))
            k += 1
            await asyncio.sleep(0.05)


READY_CASES = {
    "attitude": "attitude (no ATTITUDE_QUATERNION yet)",
    "position": "local position (no LOCAL_POSITION_NED yet",
    "home": "home (no HOME_POSITION yet)",
    "gps": "GPS fix (fix type 1",
}


@pytest.mark.parametrize("missing", sorted(READY_CASES))
def test_preflight_refusal_names_exactly_what_is_missing(tmp_path, missing):
    backend = PartialBackend(missing)

    async def feed(q):
        player = asyncio.ensure_future(backend.play())
        await asyncio.sleep(1.5)
        player.cancel()

    flight, report = run(fly(circle(), backend, feed, tmp_path, ready_timeout_s=1.0))
    assert report["status"] == "refused", report
    refused = report["refused"]
    assert "not ready within 1 s" in refused and READY_CASES[missing] in refused, refused
    for other, text in READY_CASES.items():  # and nothing else is blamed
        if other != missing:
            assert text not in refused, refused


def test_preflight_waits_for_a_piece_that_comes_late(tmp_path, caplog):
    backend = PartialBackend("attitude", late_s=1.5)  # as PX4 SIH's attitude, 34 s after boot

    async def feed(q):
        player = asyncio.ensure_future(backend.play())
        await asyncio.sleep(2.5)
        player.cancel()

    caplog.set_level("INFO", logger="companion.fly")
    flight, report = run(fly(circle(), backend, feed, tmp_path, ready_timeout_s=10.0))
    assert report["refused"] is None and flight.config is not None  # preflight passed, then waited for the pilot
    waiting = [r.getMessage() for r in caplog.records if "still missing" in r.getMessage()]
    assert waiting and all("attitude (no ATTITUDE_QUATERNION yet)" in m for m in waiting)
    # once the first messages are in, attitude alone is named
    assert "local position" not in waiting[-1] and "home" not in waiting[-1] and "GPS" not in waiting[-1]
    assert any("the vehicle is ready after" in r.getMessage() for r in caplog.records)



class PrearmBackend(PartialBackend):
    """Everything a flight needs arrives, but the autopilot reports its pre-arm checks failing
    (as PX4 does for some seconds after its estimate arrives) until ``late_s``, or for ever."""

    def __init__(self, late_s: float | None = None) -> None:
        super().__init__("nothing", late_s)

    async def play(self):
        start = asyncio.get_running_loop().time()

        async def health():
            while True:
                late = self.late_s is not None and asyncio.get_running_loop().time() - start >= self.late_s
                self.queue.put_nowait(PrearmStatus(bool(late)))
                await asyncio.sleep(0.1)

        task = asyncio.ensure_future(health())
        try:
            await super().play()
        finally:
            task.cancel()


def test_a_companion_that_is_to_arm_waits_for_the_autopilots_pre_arm_checks(tmp_path):
    backend = PrearmBackend()

    async def feed(q):
        player = asyncio.ensure_future(backend.play())
        await asyncio.sleep(1.5)
        player.cancel()

    flight, report = run(fly(circle(), backend, feed, tmp_path, ready_timeout_s=1.0, arm=True, takeoff=True))
    assert report["status"] == "refused" and "pre-arm checks" in report["refused"], report
    for text in READY_CASES.values():  # nothing else is blamed
        assert text not in report["refused"], report["refused"]


def test_pre_arm_checks_do_not_hold_a_companion_that_does_not_arm(tmp_path):
    backend = PrearmBackend()  # the pilot arms: the autopilot's own checks are the pilot's business

    async def feed(q):
        player = asyncio.ensure_future(backend.play())
        await asyncio.sleep(1.5)
        player.cancel()

    flight, report = run(fly(circle(), backend, feed, tmp_path, ready_timeout_s=1.0))
    assert report["refused"] is None and flight.config is not None


def test_arming_waits_until_the_pre_arm_checks_pass(tmp_path, caplog):
    backend = PrearmBackend(late_s=2.5)

    async def feed(q):
        player = asyncio.ensure_future(backend.play())
        await asyncio.sleep(3.5)
        player.cancel()

    caplog.set_level("INFO", logger="companion.fly")
    flight, report = run(fly(circle(), backend, feed, tmp_path, ready_timeout_s=10.0, arm=True, takeoff=True))
    waiting = [r.getMessage() for r in caplog.records if "still missing" in r.getMessage()]
    assert waiting and all("pre-arm checks" in m for m in waiting), waiting
    ready = [r.getMessage() for r in caplog.records if "the vehicle is ready after" in r.getMessage()]
    assert ready and float(ready[0].split("after ")[1].split(" s")[0]) >= 2.0, ready  # not before the checks pass
    assert flight.config is not None


class RefusingArmBackend(ScriptedBackend):
    """Refuses the first ``refusals`` arm commands (as PX4 while its checks settle), then arms."""

    def __init__(self, refusals: int) -> None:
        super().__init__()
        self.refusals, self.arm_calls = refusals, 0
        self.last_refusal = ""

    async def arm(self):
        self.arm_calls += 1
        if self.arm_calls <= self.refusals:
            self.last_refusal = "command 400 refused (MAV_RESULT 1)"
            return False
        self.status.armed = True
        return True


def _arm_and_takeoff(tmp_path, backend):
    async def feed(q):
        on_the_ground(q, up=0.0)
        for k in range(60):
            await asyncio.sleep(0.05)
            q.put_nowait(heartbeat("GUIDED", armed=backend.status.armed))

    return run(fly(circle(), backend, feed, tmp_path, arm=True, takeoff=True))


def test_an_arming_refusal_is_retried_until_the_autopilot_arms(tmp_path, monkeypatch):
    monkeypatch.setattr(takeoff_module, "ARM_RETRY_S", 0.2)
    backend = RefusingArmBackend(refusals=3)
    flight, report = _arm_and_takeoff(tmp_path, backend)
    assert backend.arm_calls == 4  # refused three times, armed at the fourth
    assert report["refused"] is None, report


def test_arming_refused_for_the_whole_window_ends_the_takeoff_naming_the_refusal(tmp_path, monkeypatch):
    monkeypatch.setattr(takeoff_module, "ARM_RETRY_S", 0.2)
    monkeypatch.setattr(takeoff_module, "ARM_RETRY_WINDOW_S", 1.0)
    backend = RefusingArmBackend(refusals=1000)
    flight, report = _arm_and_takeoff(tmp_path, backend)
    assert report["phase"] == "aborted" and "arming refused" in report["refused"], report
    assert "MAV_RESULT 1" in report["refused"]
    assert 4 <= backend.arm_calls <= 8  # about one a 0.2 s for 1 s, not a tight loop


def test_the_takeoff_climb_is_measured_from_where_the_vehicle_stood(tmp_path, caplog):
    """PX4's local z at rest drifts from home's (+1.2 m here): the take-off to 10 m ends when the
    vehicle has climbed 10 m from the ground, at 8.8 m above home's z."""
    backend = RefusingArmBackend(refusals=0)

    async def feed(q):
        on_the_ground(q, up=-1.2)
        for k in range(1, 80):
            await asyncio.sleep(0.02)
            if k % 5 == 0:
                q.put_nowait(heartbeat("GUIDED", armed=backend.status.armed))
            if backend.status.armed:
                q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_IN_AIR))
            q.put_nowait(sample(1000 + 20 * k, up=min(8.8, -1.2 + 0.25 * k) if backend.status.armed else -1.2))

    caplog.set_level("INFO", logger="companion.fly")
    run(fly(circle(), backend, feed, tmp_path, arm=True, takeoff=True))
    moves = [r.getMessage() for r in caplog.records if "takeoff ->" in r.getMessage()]
    assert moves and moves[0].startswith("takeoff -> follow"), moves

class LostTakeoffAckBackend(ScriptedBackend):
    """A lossy link: arming is acknowledged but the heartbeats saying so come later through the
    event queue; NAV_TAKEOFF was carried out at its first try, whose COMMAND_ACK was lost, and its
    resend (``attempts``) refused, as ArduCopter refuses a take-off once flying."""

    def __init__(self, attempts: int) -> None:
        super().__init__()
        self.attempts = attempts
        self.last_attempts, self.last_refusal = 0, ""
        self.armed_acked = self.climbing = False

    async def arm(self):
        self.armed_acked = True  # status.armed is left to the heartbeats in the queue
        return True

    async def takeoff(self, alt):
        self.last_attempts = self.attempts
        self.climbing = self.attempts > 1  # with one try the refusal was real: no climb
        self.last_refusal = "command 22 refused (MAV_RESULT 4)"
        return False


def _lost_ack_takeoff(tmp_path, caplog, attempts: int) -> list[str]:
    backend = LostTakeoffAckBackend(attempts)

    async def feed(q):
        on_the_ground(q, up=0.0)
        up = 0.0
        for k in range(1, 80):
            await asyncio.sleep(0.02)
            if k % 5 == 0:
                q.put_nowait(heartbeat("GUIDED", armed=backend.armed_acked))
            if backend.climbing:
                up = min(10.0, up + 0.25)
                q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_IN_AIR))
            q.put_nowait(sample(1000 + 20 * k, up=up))

    caplog.set_level("INFO", logger="companion.fly")
    run(fly(circle(), backend, feed, tmp_path, arm=True, takeoff=True))
    return [r.getMessage() for r in caplog.records if "takeoff ->" in r.getMessage() or "resend" in r.getMessage()]


def test_a_takeoff_refused_on_a_resend_watches_the_climb(tmp_path, caplog):
    """The first NAV_TAKEOFF's acknowledgement lost, its resend refused: the vehicle is climbing,
    so the take-off goes on and ends in follow (a lossy link aborted it before, with the vehicle
    in the air)."""
    moves = _lost_ack_takeoff(tmp_path, caplog, attempts=3)
    assert any("refused on a resend" in m for m in moves), moves
    assert any(m.startswith("takeoff -> follow") for m in moves), moves


def test_a_takeoff_refused_at_its_first_try_ends_the_takeoff(tmp_path, caplog):
    moves = _lost_ack_takeoff(tmp_path, caplog, attempts=1)
    assert any(m.startswith("takeoff -> aborted: take-off refused") for m in moves), moves


PX4_PARAMS = {"MPC_THR_HOVER": 0.5, "MPC_TILTMAX_AIR": 45.0, "COM_OF_LOSS_T": 1.0, "MC_ROLLRATE_MAX": 220.0,
              "MC_PITCHRATE_MAX": 220.0, "MC_YAWRATE_MAX": 200.0}


def px4_heartbeat(mode: str, armed: bool) -> Heartbeat:
    return Heartbeat("px4", mode, armed, mavlink.MAV_STATE_ACTIVE, 0, 0)


class StalledTakeoffPx4(ScriptedBackend):
    """PX4 as SIH now and then is: NAV_TAKEOFF accepted, mode TAKEOFF, and no climb; the vehicle
    climbs only once it is in OFFBOARD with an upward velocity setpoint streaming."""

    def __init__(self) -> None:
        super().__init__(params=PX4_PARAMS)
        self.takeoffs = 0
        self.mode, self.armed = "LOITER", False  # the vehicle's own, which its heartbeats say

    def heartbeat_now(self) -> None:
        self.queue.put_nowait(px4_heartbeat(self.mode, self.armed))

    async def set_mode(self, name):
        self.modes.append(name)
        self.mode = name
        self.heartbeat_now()
        return True

    async def arm(self):
        self.armed = True
        self.heartbeat_now()
        return True

    async def takeoff(self, alt):
        self.takeoffs += 1
        self.mode = "TAKEOFF"
        self.heartbeat_now()
        return True


def test_a_px4_takeoff_that_does_not_leave_the_ground_is_flown_in_offboard(tmp_path, caplog, monkeypatch):
    """PX4 1.15 SIH held a vehicle in TAKEOFF at its arming height in about one flight in four
    (tests/test_sitl_px4.py, 60 s then aborted): after TAKEOFF_STALL_S with less than a metre
    climbed the companion streams upward velocity setpoints, selects OFFBOARD and climbs."""
    monkeypatch.setattr(takeoff_module, "TAKEOFF_STALL_S", 0.4)
    backend = StalledTakeoffPx4()

    async def feed(q):
        backend.heartbeat_now()
        q.put_nowait(PrearmStatus(True))
        q.put_nowait(HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3)))
        q.put_nowait(GpsStatus(3, 12))
        q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_ON_GROUND))
        up = 0.0
        for k in range(1, 1500):  # until the law has answered 20 samples (a loaded machine is slow to get there)
            await asyncio.sleep(0.02)
            if k % 10 == 0:
                backend.heartbeat_now()
            if backend.mode == "OFFBOARD" and backend.holds and backend.holds[-1] > 0:
                up = min(10.0, up + 0.5)
            q.put_nowait(sample(1000 + 20 * k, up=up))
            if len(backend.setpoints) >= 20:
                break

    caplog.set_level("INFO", logger="companion.fly")
    run(fly(circle(), backend, feed, tmp_path, arm=True, takeoff=True))
    messages = [r.getMessage() for r in caplog.records]
    assert backend.takeoffs == 1
    assert any("climbing in OFFBOARD at 1.0 m/s instead" in m for m in messages), messages
    assert backend.modes[:1] == ["OFFBOARD"], backend.modes
    climbs = [h for h in backend.holds if h > 0]
    assert len(climbs) >= 20 and all(h == takeoff_module.TAKEOFF_CLIMB_M_S for h in climbs)
    assert 0.0 in backend.holds[backend.holds.index(climbs[-1]):], "the climb ends in a zero-velocity setpoint"
    moves = [m for m in messages if "takeoff ->" in m]
    assert moves and moves[0].startswith("takeoff -> follow"), moves


class CountingBackend(ScriptedBackend):
    def __init__(self) -> None:
        super().__init__()
        self.calls: list[str] = []

    async def arm(self):
        self.calls.append("arm")
        return True

    async def takeoff(self, alt):
        self.calls.append("takeoff")
        return True


def test_a_restart_with_takeoff_over_a_vehicle_already_flying_takes_control_at_its_altitude(tmp_path, caplog):
    """`companion fly --arm --takeoff` run again after it was killed: the autopilot's failsafe holds
    the vehicle in the air (LOITER here).  No arming, no NAV_TAKEOFF (PX4 would climb from there,
    ArduCopter refuses): the control mode is selected and the flight goes on from that altitude."""
    backend = CountingBackend()

    async def feed(q):
        q.put_nowait(heartbeat("LOITER", armed=True))
        q.put_nowait(PrearmStatus(True))
        q.put_nowait(HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3)))
        q.put_nowait(GpsStatus(3, 12))
        q.put_nowait(LandedState(mavlink.MAV_LANDED_STATE_IN_AIR))
        q.put_nowait(sample(1000, up=9.8))
        for k in range(1, 40):
            await asyncio.sleep(0.02)
            q.put_nowait(sample(1000 + 20 * k, up=9.8))

    caplog.set_level("INFO", logger="companion.fly")
    run(fly(circle(), backend, feed, tmp_path, arm=True, takeoff=True))
    moves = [r.getMessage() for r in caplog.records if "takeoff ->" in r.getMessage() or "already flying" in r.getMessage()]
    assert backend.calls == [] and backend.modes[:1] == ["GUIDED"], (backend.calls, backend.modes)
    assert any("no take-off" in m for m in moves) and any(m.startswith("takeoff -> follow") for m in moves), moves


# --- home distance and rate limits ----------------------------------------------------------------


def test_home_distance_is_geodesic():
    mexico, canberra = frames.GeodeticPoint(19.4326, -99.1332, 2240.0), frames.GeodeticPoint(-35.2809, 149.1300, 580.0)
    assert frames.geodesic_distance_m(mexico, canberra) == pytest.approx(13_180e3, abs=10e3)
    assert frames.geodesic_distance_m(canberra, mexico) == pytest.approx(frames.geodesic_distance_m(mexico, canberra))
    near = frames.GeodeticPoint(19.4326 + 1e-3, -99.1332, 2240.0)  # 110.6 m north
    assert frames.geodesic_distance_m(mexico, near) == pytest.approx(110.6, abs=0.2)
    assert frames.geodesic_distance_m(mexico, mexico) == 0.0


def test_preflight_refuses_a_mission_homed_on_another_continent(tmp_path):
    mission = replace(circle(), home=frames.GeodeticPoint(19.4326, -99.1332, 2240.0))

    async def feed(q):
        q.put_nowait(heartbeat("GUIDED"))
        q.put_nowait(HomePosition(-35.2809, 149.1300, 580.0, np.zeros(3)))  # the vehicle is at Canberra
        q.put_nowait(GpsStatus(3, 12))
        q.put_nowait(sample(1000))

    flight, report = run(fly(mission, ScriptedBackend(), feed, tmp_path))
    assert report["status"] == "refused"
    distance_m = float(report["refused"].split("the vehicle's home is ")[1].split(" m")[0])
    assert distance_m == pytest.approx(13_178e3, abs=10e3)


def test_preflight_passes_the_vehicle_rate_limits_to_the_law(tmp_path):
    from companion.core.control import DEFAULT_RATE_MAX_FRD_RAD_S

    params = {**ARDU, "ATC_RATE_R_MAX": 180.0, "ATC_RATE_P_MAX": 0.0}  # yaw not stated, pitch 0 = no limit

    async def feed(q):
        preamble(q)

    flight, report = run(fly(circle(), ScriptedBackend(params), feed, tmp_path))
    assert flight.pre.rate_max_frd_rad_s == (pytest.approx(np.pi), None, None)
    assert flight.config.rate_max_frd_rad_s == pytest.approx((np.pi, *DEFAULT_RATE_MAX_FRD_RAD_S[1:]))
