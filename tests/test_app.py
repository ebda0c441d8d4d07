"""The Flight of companion/app.py against a scripted backend: preflight refusals and failsafes.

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

import companion.app as app_module
from companion import frames
from companion.app import Flight, FlyOptions
from companion.field import Obstacle
from companion.mavlink_session import GpsStatus, Heartbeat, HomePosition, LandedState, LinkCounters, Sample, VehicleStatus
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

    def send_hold(self, t):
        pass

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


async def fly(mission, backend, feed, tmp_path):
    flight = Flight(mission, FlyOptions(connect="udpin:127.0.0.1:1", log_dir=tmp_path, status_line=False,
                                        connect_timeout_s=2.0), backend=backend)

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
    ],
)
def test_preflight_refuses_a_vehicle_that_does_not_fit(tmp_path, params, expected):
    async def feed(q):
        preamble(q)

    flight, report = run(fly(circle(), ScriptedBackend(params), feed, tmp_path))
    assert report["status"] == "refused" and expected in report["refused"]
    assert flight.backend.setpoints == [] and flight.backend.modes == []  # nothing commanded


def test_preflight_refuses_a_vehicle_inside_an_obstacle_margin(tmp_path):
    mission = load_mission(ROOT / "missions" / "paper_experiment.yaml")

    async def feed(q):
        preamble(q, east=4.0, north=2.2)  # 1.8 m from the obstacle's centre: 0.3 m from its wall

    # the mission's home is the simulator's default home, so local positions agree
    flight, report = run(fly(mission, ScriptedBackend(), feed, tmp_path))
    assert report["status"] == "refused" and "inside the field margin 0.5 m" in report["refused"]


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
