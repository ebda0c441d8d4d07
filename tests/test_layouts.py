"""Hard layouts flown offline: each must complete its lap without touching an obstacle.

The cases of the README's "Any obstacle layout" (bench/layout_cases.py sweeps them): an obstacle
slightly to one side of the approach (the offsets where the earlier default field, vortex 1.5 and
margin 0.5 alone, never reached the circle or collided), a 1.5 m gap between two obstacles on the
approach, an obstacle whose wall is 0.7-1.7 m outside the circle on the last part of the approach,
overlapping obstacles across the path, a pole (0.2 m) on the path, and a large obstacle ringed
by small ones, all one body.  Autopilot fidelity
(emulated ArduCopter and PX4), 2 m/s, the default field, each flight ended by its lap or its time
cap.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from companion.app.simulate import SimulationSetup, simulate
from companion.core.control import VehicleModel
from companion.core.field import (CRAWL_FLIP_S, CirclePath, Obstacle, VelocityField, nudged_route_cost_s,
                                  route_crawl_s, route_time_limit_s)
from companion.mission import load_mission
from companion.mission.model import EndCondition, Fence, Limits, Mission

CIRCLE = CirclePath((30.0, 0.0), 5.0)

CASES = {
    "offset -1.35 m": (Obstacle((15.0, -1.35), 2.0),),
    "offset -1.0 m": (Obstacle((15.0, -1.0), 2.0),),
    "offset -0.65 m": (Obstacle((15.0, -0.65), 2.0),),
    "gap of 1.5 m on the axis": (Obstacle((15.0, 2.75), 2.0), Obstacle((15.0, -2.75), 2.0)),
    "gap of 1.5 m, 1 m aside": (Obstacle((15.0, 3.75), 2.0), Obstacle((15.0, -1.75), 2.0)),
    "wall 0.7 m outside the circle": (Obstacle((20.3, 0.0), 2.0),),
    "wall 1.2 m outside the circle, 1 m aside": (Obstacle((19.8, 1.0), 2.0),),
    "overlapping pair across the path": (Obstacle((25.0, 1.0), 1.5), Obstacle((25.5, -1.0), 1.5)),
    "pole on the path": (Obstacle((30.0, 5.0), 0.2),),
    # one body whose largest disc lies inside the hull of the three small ones round it (the hull
    # was once taken as the large disc alone, and the small ones stood out of it)
    "large obstacle ringed by three small ones": (
        Obstacle((17.0, 0.0), 3.5), Obstacle((17.0, 6.0), 0.75), Obstacle((11.804, -3.0), 0.75), Obstacle((22.196, -3.0), 0.75)),
}


def mission(obstacles) -> Mission:
    return Mission(
        name="layout", source="test", path=CIRCLE, obstacles=obstacles, start_enu_m=(0.0, 0.0), altitude_m=10.0,
        vehicle=VehicleModel(drag_per_s=0.37, drag_quadratic_per_m=0.022),
        limits=Limits(fence=Fence(radius_m=200.0)), end=EndCondition(laps=1.0, time_s=None),
    )


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
@pytest.mark.parametrize("case", list(CASES))
def test_hard_layout_is_flown_round_and_the_lap_completed(case, autopilot):
    report = simulate(mission(CASES[case]), SimulationSetup(fidelity="autopilot", autopilot=autopilot,
                                                             record_rows=False)).report
    assert report["status"] == "completed", report
    assert report["min_clearance_m"] > 0.0 and report["laps"] >= 1.0
    assert report["max_tilt_deg"] <= 33.0  # the lean limit (30 deg) and the attitude loop's overshoot


def completed_lap(m: Mission, min_clearance_m: float) -> dict:
    """Fly a mission file's own setup (its simulation: section) and assert that it completed its
    lap with more than ``min_clearance_m`` to every wall; returns the report."""
    report = simulate(m, SimulationSetup.from_mission(m, record_rows=False)).report
    assert report["status"] == "completed", report
    assert report["min_clearance_m"] > min_clearance_m and report["laps"] >= 1.0
    return report


def plain_field(m: Mission) -> VelocityField:
    """A mission's field with every body's sense from the attractive field alone (none planned)."""
    return VelocityField(m.path, tuple(dataclasses.replace(o, sense=0) for o in m.obstacles), m.gamma_per_m,
                         m.speed_m_s, m.field_options)


HELD = sorted((Path(__file__).parent / "data" / "held_layouts").glob("*.yaml"))


@pytest.mark.parametrize("path", HELD, ids=[p.stem for p in HELD])
def test_random_layouts_that_once_held_a_vehicle_are_flown(path):
    """Three of the eight campaign flights held at the stagnation point that the upstream
    circulation lifts off a body's wall where the vortex opposed the attractive field (paper
    fidelity, emulated ArduCopter and PX4, each with its wind, gusts and noise): with the sense
    taken from the attractive field's own turning round the body, each completes its lap, clear
    of the walls."""
    m = load_mission(path)
    body = min(m.velocity_field().bodies, key=lambda b: b.clearance_m(m.path.closest_point_enu_m(b.centre_enu_m)))
    assert body.merged and body.sense == -m.path.direction  # the body beside which it was held
    completed_lap(m, min_clearance_m=0.0)


WIND_STARTS = sorted((Path(__file__).parent / "data" / "wind_starts").glob("*.yaml"))


@pytest.mark.parametrize("path", WIND_STARTS, ids=[p.stem for p in WIND_STARTS])
def test_a_start_beside_a_wall_in_strong_wind_holds_off_it(path):
    """Random layouts whose start is 1 m from a wall, in 3.7-5 m/s of wind on the emulated PX4:
    the flight starts held against the wind, as the autopilot holds it before it hands over, and
    the law engages taking that hold for unaccelerated (its disturbance estimate what holds the
    tilt); the vehicle keeps off the wall and completes its lap."""
    m = load_mission(path)
    result = simulate(m, SimulationSetup.from_mission(m, record_rows=False))
    first = result.flown["t_s"] <= 3.0
    assert np.nanmin(result.flown["clearance_m"][first]) > 0.5
    assert result.report["status"] == "completed" and result.report["min_clearance_m"] > 0.0, result.report


BUMPS = sorted((Path(__file__).parent / "data" / "speed_bumps").glob("*.yaml"))
# (where the vehicle was before the bump, east/north m): the route it flew into the wall
BUMP_STARTS = {"flight_00877": (-3.04, -14.43), "flight_00978": (0.51, 7.42)}


def _speed_along_the_field(m, start_enu_m, duration_s: float = 4.0, dt_s: float = 0.02) -> np.ndarray:
    """The speed asked for along the route of a vehicle that tracks the field exactly from a start."""
    f = m.velocity_field()
    p = np.array(start_enu_m, dtype=float)
    out = []
    for _ in range(int(duration_s / dt_s)):
        v = f.speed_m_s * f.velocity_at(p)
        out.append(float(np.hypot(*v)))
        p = p + dt_s * v
    return np.array(out)


@pytest.mark.parametrize("path", BUMPS, ids=[p.stem for p in BUMPS])
def test_the_braking_asks_for_no_speed_bump_before_a_bend(path):
    """Two campaign layouts whose vehicles collided: beside merged bodies (at an S-bend's inflection
    in one, on a hull's short straight wall between two arcs in the other) the braking's probes,
    0.5 m east and north, saw little bending, and the speed asked for rose by half and fell again
    within half a metre; the vehicle, tilted 24-26 deg to speed up, reached 3 m/s where the field
    then asked 0.4-0.9 m/s.  Looking a metre ahead along the flow and behind it, the speed asked
    for along the route rises and falls again by no more than 0.1 m/s, and the flight completes,
    clear of the walls."""
    m = load_mission(path)
    speed = _speed_along_the_field(m, BUMP_STARTS[path.stem])
    bump = max(min(s - speed[: i + 1].min(), s - speed[i:].min()) for i, s in enumerate(speed))
    assert bump < 0.1, (bump, speed[::10])
    completed_lap(m, min_clearance_m=0.3)


LONG_WAY = sorted((Path(__file__).parent / "data" / "long_way").glob("*.yaml"))


@pytest.mark.parametrize("path", LONG_WAY, ids=[p.stem for p in LONG_WAY])
def test_the_senses_the_route_asks_for_take_the_short_way_round(path):
    """Campaign layouts (paper fidelity, emulated PX4 and ArduCopter, each with its wind, gusts and
    noise) in which the vehicle, with every body's sense from the attractive field alone, was led
    round the far side of large merged bodies at the braking's floor (or held on one's straight
    wall) and did not fly its lap by the time cap.  The ideal route from the start crawled there
    for 31-53 s; the mission's field flips the senses that save crawl (members of the flipped
    bodies get the sense as their own), and the flight completes its lap, clear of the walls,
    within 60 % of the cap."""
    m = load_mission(path)
    field = m.velocity_field()
    plain = plain_field(m)
    flipped = [b for b, p in zip(field.bodies, plain.bodies) if b.sense != p.sense]
    assert flipped and all(field.obstacles[i].sense == b.sense for b in flipped for i in b.members)
    assert route_crawl_s(plain, m.start_enu_m) >= 30.0
    assert route_crawl_s(field, m.start_enu_m) <= route_crawl_s(plain, m.start_enu_m) - 10.0
    report = completed_lap(m, min_clearance_m=0.3)
    assert report["duration_s"] < 0.6 * report["time_cap_s"], report


SADDLE = Path(__file__).parent / "data" / "saddle" / "flight_s3_00968.yaml"


def test_a_flip_whose_saving_is_a_saddle_ride_is_not_kept():
    """Seed 3's flight 968 (paper fidelity): a pole on the circle joins the merged body beside it,
    which then reaches across the circle.  The attractive field turns round it clockwise, and the
    ideal route that way rode the wall's streamline into the saddle where the flow leaves the wall
    and stood there (87.6 s of crawl against 76.4 counter-clockwise), so the planner flipped the
    body; counter-clockwise, the flow circulates between the wall and the circle and the vehicle
    was held there until the time cap (0.80 laps).  Nudged off the wall where it stands still,
    as tracking error moves a vehicle, the clockwise route flies its lap and the
    counter-clockwise one does not: the flip is not kept, and the flight completes its lap."""
    m = load_mission(SADDLE)
    field = m.velocity_field()
    plain = plain_field(m)
    merged = [i for i, b in enumerate(plain.bodies) if len(b.members) == 7]
    assert len(merged) == 1 and plain.bodies[merged[0]].sense == -1.0
    assert field.bodies[merged[0]].sense == -1.0
    cw = np.array([b.sense for b in plain.bodies])
    ccw = cw.copy()
    ccw[merged[0]] = 1.0
    # as the route stands: the flip saves more than CRAWL_FLIP_S
    assert route_crawl_s(plain, m.start_enu_m, ccw) <= route_crawl_s(plain, m.start_enu_m, cw) - CRAWL_FLIP_S
    # nudged off the saddle: clockwise flies its lap, counter-clockwise is held
    limit = route_time_limit_s(plain, m.start_enu_m)
    assert nudged_route_cost_s(plain, m.start_enu_m, cw) < CRAWL_FLIP_S + 40.0 < limit
    assert nudged_route_cost_s(plain, m.start_enu_m, ccw) >= limit
    completed_lap(m, min_clearance_m=0.5)


def test_a_flip_that_costs_the_nudged_route_less_than_it_saves_is_kept():
    """Seed 4's flight 798 (paper fidelity, one merged body of ten obstacles): flipped, the route
    crawls 19 s less (68.2 to 49.0 s) and the nudged route 17 s more (10.0 to 26.6 s).  The nudge
    judges no flip alone: the flip is kept, and the flight completes its lap.  (Refused where the
    nudged route crawled ``CRAWL_FLIP_S`` longer, the vehicle went 0.05 m into a wall.)"""
    m = load_mission(Path(__file__).parent / "data" / "saddle" / "flight_s4_00798.yaml")
    plain = plain_field(m)
    assert len(plain.bodies) == 1
    kept = np.array([plain.bodies[0].sense])
    flip = -kept
    saving = route_crawl_s(plain, m.start_enu_m, kept) - route_crawl_s(plain, m.start_enu_m, flip)
    cost = nudged_route_cost_s(plain, m.start_enu_m, flip) - nudged_route_cost_s(plain, m.start_enu_m, kept)
    assert CRAWL_FLIP_S < cost < saving, (cost, saving)
    assert m.velocity_field().bodies[0].sense == flip[0]
    completed_lap(m, min_clearance_m=0.3)


ROUTE_LAP = Path(__file__).parent / "data" / "route_lap"


def test_the_route_is_followed_a_lap_past_where_it_reaches_the_path():
    """Seed 5's flight 925 (paper fidelity): the route round a body's north side spends the
    approach-and-a-lap counted from the start on its detour and stops just short of the sink
    beside the circle that held the vehicle (17.6 s of crawl: nothing was flipped, 0.67 laps).
    Followed a lap past where it first reaches the circle, it crawls there (and nudged it does not
    fly its lap); the body is flipped, and the flight completes its lap."""
    m = load_mission(ROUTE_LAP / "flight_s5_00925.yaml")
    plain = plain_field(m)
    merged = [i for i, b in enumerate(plain.bodies) if b.members == (0, 3, 4)]
    assert len(merged) == 1
    as_drawn = np.array([b.sense for b in plain.bodies])
    flipped = as_drawn.copy()
    flipped[merged[0]] *= -1.0
    assert route_crawl_s(plain, m.start_enu_m, as_drawn) >= 40.0
    assert nudged_route_cost_s(plain, m.start_enu_m, as_drawn) >= route_time_limit_s(plain, m.start_enu_m)
    assert nudged_route_cost_s(plain, m.start_enu_m, flipped) < CRAWL_FLIP_S + 10.0
    assert [b.sense for b in m.velocity_field().bodies] == list(flipped)
    completed_lap(m, min_clearance_m=0.5)


def test_a_flip_whose_nudged_route_does_not_fly_its_lap_is_not_kept():
    """Seed 4's flight 500 (paper fidelity, 3.2 m/s of wind): the flip of a merged body saves 17 s
    of crawl, but from the circle's foot the flipped body's circulation draws the route off the
    circle into a sink, where the nudged route is held too: the flip is not kept (it was, and the
    vehicle was held there, 0.54 laps), and the flight completes its lap."""
    m = load_mission(ROUTE_LAP / "flight_s4_00500.yaml")
    plain = plain_field(m)
    merged = [i for i, b in enumerate(plain.bodies) if len(b.members) == 8]
    assert len(merged) == 1
    as_drawn = np.array([b.sense for b in plain.bodies])
    flipped = as_drawn.copy()
    flipped[merged[0]] *= -1.0
    assert route_crawl_s(plain, m.start_enu_m, flipped) <= route_crawl_s(plain, m.start_enu_m, as_drawn) - CRAWL_FLIP_S
    assert nudged_route_cost_s(plain, m.start_enu_m, flipped) >= route_time_limit_s(plain, m.start_enu_m)
    assert nudged_route_cost_s(plain, m.start_enu_m, as_drawn) < route_time_limit_s(plain, m.start_enu_m)
    assert [b.sense for b in m.velocity_field().bodies] == list(as_drawn)
    completed_lap(m, min_clearance_m=0.5)


def test_a_start_given_to_simulate_plans_the_route_from_there():
    """``SimulationSetup.start_enu_m`` flies the mission from another start, and the field's senses
    are those of the route from that start: from the shipped start of seed 2's flight 43 the
    route flips the two merged bodies beside its approach; from a start 12 m east of the circle's
    centre, clear of them, the field keeps the senses the attractive field gives."""
    m = load_mission(Path(__file__).parent / "data" / "long_way" / "flight_s2_00043.yaml")
    here = simulate(m, SimulationSetup.from_mission(m, record_rows=False, duration_s=1.0)).meta
    other_start = (m.path.centre_enu_m[0] + 12.0, m.path.centre_enu_m[1])
    other = dataclasses.replace(m, start_enu_m=other_start)
    there = simulate(m, SimulationSetup.from_mission(m, record_rows=False, duration_s=1.0, start_enu_m=other_start)).meta
    assert [o["sense"] for o in here["obstacles"]] == [o.sense for o in m.velocity_field().obstacles]
    assert [o["sense"] for o in there["obstacles"]] == [o.sense for o in other.velocity_field().obstacles]
    assert any(o["sense"] != 0 for o in here["obstacles"]) and all(o["sense"] == 0 for o in there["obstacles"])


WIND_WALLS = sorted((Path(__file__).parent / "data" / "wind_walls").glob("*.yaml"))


@pytest.mark.parametrize("path", WIND_WALLS, ids=[p.stem for p in WIND_WALLS])
def test_flying_upwind_along_a_wall_at_the_lean_limit_the_vehicle_slows_and_keeps_off_it(path):
    """Campaign layouts on the emulated PX4 in 3.3 and 4.4 m/s of wind (with gusts and noise) in
    which the vehicle flew upwind along a wall with its tilt on the lean limit and drifted into
    the wall.  With the forward part of the command given up first and the speed governor slowing
    the field, each completes its lap more than 0.3 m off the walls, the governor having asked
    for less than 0.9 of the field's speed; with no lean reserve (the speed asked for never
    falls) the vehicle still hits the wall."""
    m = load_mission(path)
    report = completed_lap(m, min_clearance_m=0.3)
    assert report["min_speed_share"] < 0.9, report
    unreserved = simulate(m, SimulationSetup.from_mission(m, record_rows=False, lean_reserve_share=0.0)).report
    assert unreserved["status"] == "collided" and unreserved["min_speed_share"] == 1.0, unreserved


def test_in_gusts_beyond_what_the_airframe_holds_the_wind_margin_keeps_the_vehicle_off_windward_walls():
    """Seed 2's flight 35: in 4.8 m/s of wind (gusts of 0.86 m/s) holding station takes 96 % of the
    emulated PX4's lean limit, and in the gusts the vehicle, flying upwind away from a body, was
    blown back for seconds at the lean limit.  With the wind margin measured at engagement (the
    field's walls about 0.9 m farther upwind) it completes its lap more than 0.3 m off the walls;
    without it (``field.wind_margin_m: 0``) it is blown into the body's windward wall."""
    m = load_mission(Path(__file__).parent / "data" / "wind_gusts" / "flight_s2_00035.yaml")
    report = completed_lap(m, min_clearance_m=0.3)
    margin = math.hypot(*report["windward_m"])
    assert 0.8 < margin <= 1.0, report["windward_m"]
    wind_east, wind_north = m.simulation.wind_ned_m_s[1], m.simulation.wind_ned_m_s[0]
    assert report["windward_m"][0] * wind_east + report["windward_m"][1] * wind_north < 0.0  # upwind
    plain = dataclasses.replace(m, field_options=dataclasses.replace(m.field_options, wind_margin_m=0.0))
    unmargined = simulate(plain, SimulationSetup.from_mission(plain, record_rows=False)).report
    assert unmargined["status"] == "collided" and unmargined["windward_m"] == [0.0, 0.0], unmargined


def test_a_wind_beyond_what_the_airframe_holds_station_in_is_not_followed():
    """Seed 2's flight 690: in 4.2 m/s of wind (gusts of 0.9 m/s) the emulated PX4's trim takes
    112 % of the lean limit.  The wind check at engagement ends the flight at once with the
    failsafe that lands it, naming the wind; with the check lifted the vehicle is followed and
    blown into a wall."""
    m = load_mission(Path(__file__).parent / "data" / "wind_beyond" / "flight_s2_00690.yaml")
    report = simulate(m, SimulationSetup.from_mission(m, record_rows=False)).report
    assert report["status"] == "failsafe" and report["duration_s"] == 0.0, report
    assert report["failsafe"].startswith("wind: holding station takes") and report["max_hold_share"] >= 1.0
    lifted = dataclasses.replace(m, limits=dataclasses.replace(m.limits, wind_hold_share_max=2.0))
    flown = simulate(lifted, SimulationSetup.from_mission(lifted, record_rows=False)).report
    assert flown["status"] == "collided", flown
