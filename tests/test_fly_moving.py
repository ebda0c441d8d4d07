"""Moving obstacles end to end: the simulator (``--lockstep``) and ``companion fly`` as
subprocesses on loopback UDP, real MAVLink bytes.

Two short flights east along a line at 2 m/s: one past an obstacle of constant velocity
(missions/moving_crossing.yaml) and one past an obstacle that follows the simulator's second
vehicle (``--traffic``, MAVLink system 2, missions/moving_follow.yaml).  Both obstacles cross the
line where a vehicle flying it straight would meet them.  Asserted from the flight log: the
flight completes, the vehicle never enters the moving obstacle (its wall distance measured
against where the obstacle was at each sample: the mission's own motion, or the traffic's true
track in the simulator), it did have to turn aside, and the speed error while evading.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from companion.app.flightlog import read_flight_log
from companion.mission import load_mission
from tests.harness import ROOT, fly, free_port, simulator

MISSIONS = ROOT / "missions"
TRAFFIC = "east_m=25,north_m=-10,vel_north_m_s=0.8,start_s=7,system_id=2"
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", autouse=True)
def kernels_compiled():
    """Both sides' kernels in the on-disk cache before the processes start (see test_fly.py)."""
    from companion.app import warmup
    from sim.mavlink import SimConfig
    from sim.runner import warm_up

    warm_up(SimConfig())
    warmup.flight_path(load_mission(MISSIONS / "moving_crossing.yaml"))


def flown(tmp_path, mission: str, *sim_args: str):
    port = free_port()
    # --lockstep-link 0: simulated time stays at 0 until the companion speaks, so the follow phase
    # starts at the same simulated time (6.8 s) whatever the machine's load, and the traffic's
    # start (start_s=7) meets the vehicle at the line
    with simulator("--listen", f"udpout:127.0.0.1:{port}", "--lockstep", "--lockstep-link", "0", "--param",
                   "GUID_OPTIONS=8", *sim_args,
                   log_path=tmp_path / "sim.out"):
        rc, report, out = fly(MISSIONS / mission, f"udpin:127.0.0.1:{port}", tmp_path, "--arm", "--takeoff")
    assert report.get("status") == "completed", out[-3000:]
    assert rc == 0
    c = read_flight_log(report["log"]).columns
    return report, out, c


def encounter(c, centre_at, radius_m: float, t0_s: float) -> dict:
    """The figures of the pass: the closest wall distance against the obstacle's position at each
    sample, how close a vehicle flying the line straight at 2 m/s would have come, how far the
    vehicle turned aside, and the speed error while within three radii of the wall."""
    t, east, north = c["t_s"], c["east_m"], c["north_m"]
    centres = np.array([centre_at(ti) for ti in t])
    wall = np.hypot(east - centres[:, 0], north - centres[:, 1]) - radius_m
    straight = np.hypot(2.0 * (t - t0_s) - centres[:, 0], -centres[:, 1]) - radius_m
    near = wall < 3 * radius_m
    vel_err = np.hypot(c["vel_east_m_s"] - c["vel_des_east_m_s"], c["vel_north_m_s"] - c["vel_des_north_m_s"])
    return {"closest_wall_m": float(wall.min()), "straight_closest_wall_m": float(straight.min()),
            "largest_aside_m": float(np.abs(north).max()), "near_s": float(near.sum() * np.median(np.diff(t))),
            "speed_error_max_near_m_s": float(np.abs(c["speed_error_m_s"][near]).max()),
            "velocity_error_max_near_m_s": float(vel_err[near].max()), "log_wall_m": c["clearance_m"], "wall_m": wall}


def engaged_at_s(out: str) -> float:
    return float(re.search(r"start from their centres at t0 = ([0-9.]+) s", out).group(1))


def test_an_obstacle_of_constant_velocity_crossing_the_path_is_flown_round(tmp_path):
    report, out, c = flown(tmp_path, "moving_crossing.yaml")
    t0 = engaged_at_s(out)
    assert t0 == pytest.approx(c["t_s"][0], abs=0.05)
    obstacle = load_mission(MISSIONS / "moving_crossing.yaml").with_epoch(t0).obstacles[0]
    e = encounter(c, obstacle.centre_at, obstacle.radius_m, t0)
    print({k: v for k, v in e.items() if not isinstance(v, np.ndarray)})
    assert e["straight_closest_wall_m"] < -1.0  # flown straight, the vehicle would have been hit
    assert e["closest_wall_m"] > 0.5  # never inside: the wall is 1.5 m from the centre
    assert e["largest_aside_m"] > 1.0 and e["near_s"] > 3.0
    np.testing.assert_allclose(e["log_wall_m"], e["wall_m"], atol=1e-6)  # the log's clearance is the moving one
    assert report["min_clearance_m"] == pytest.approx(e["closest_wall_m"], abs=1e-3)
    assert e["velocity_error_max_near_m_s"] < 0.5


def test_an_obstacle_following_the_simulators_traffic_is_flown_round(tmp_path):
    from sim.mavlink.traffic import TrafficVehicle

    report, out, c = flown(tmp_path, "moving_follow.yaml", "--traffic", TRAFFIC)
    assert "system 2 at E 25.0 N -10.0, 0.00 m/s (its first report)" in out, out[-3000:]  # heard before moving
    assert out.count("mission changed") == 1  # the reports at 4 Hz are applied at DEBUG
    traffic = TrafficVehicle.parse(TRAFFIC)
    radius = load_mission(MISSIONS / "moving_follow.yaml").followed[0].radius_m
    e = encounter(c, traffic.position_enu_m, radius, c["t_s"][0])
    print({k: v for k, v in e.items() if not isinstance(v, np.ndarray)})
    assert e["straight_closest_wall_m"] < -1.0
    assert e["closest_wall_m"] > 0.5
    assert e["largest_aside_m"] > 1.0 and e["near_s"] > 3.0
    # the field's obstacle is where the traffic is (reports at 4 Hz, degE7, extrapolated between)
    assert np.abs(e["log_wall_m"] - e["wall_m"]).max() < 0.05
    assert e["velocity_error_max_near_m_s"] < 0.5
