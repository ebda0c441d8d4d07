"""Moving obstacles: the field with obstacles of constant velocity (companion.core.field), the
mission keys ``velocity`` and ``follow``, the traffic reports both ends of the link understand.

Pure properties of the math (derivatives along a trajectory against finite differences in
position and time together, the wall condition in the obstacle's frame for the velocity actually
commanded, the speed bound), the loader's refusals, the session's reading of ADSB_VEHICLE and of
another system's GLOBAL_POSITION_INT, and the simulator's ``--traffic`` reports in memory.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from companion.core import frames
from companion.core.field import MOVING_SHARE, CirclePath, FieldOptions, Follow, LinePath, Obstacle, VelocityField
from companion.mavlink.session import Traffic
from companion.mission import MissionError, load_mission
from tests.numerics import fd_weights
from tests.harness import session_with_autopilot

ROOT = Path(__file__).resolve().parents[1]
KV = 2.0
OPTIONS = {"published": FieldOptions.published(), "default": FieldOptions.default()}
STENCIL = np.arange(-3, 4)
WEIGHTS = [fd_weights(STENCIL, k) for k in (1, 2, 3)]


def crossing_field(options: FieldOptions, velocity=(0.0, 0.8), t0_s: float = 5.0) -> VelocityField:
    """East along a line, one obstacle crossing it northwards and a fixed one further on."""
    moving = Obstacle((25.0, -4.0), 1.5, "crossing", velocity_enu_m_s=velocity, t0_s=t0_s)
    fixed = Obstacle((45.0, 1.0), 1.5, "fixed")
    return VelocityField(LinePath((0.0, 0.0), 0.0), (moving, fixed), speed_m_s=KV, options=options)


def trajectory(state, h: np.ndarray) -> np.ndarray:
    p, v, a, j = state
    return p[None, :] + v[None, :] * h[:, None] + 0.5 * a[None, :] * h[:, None] ** 2 + j[None, :] * h[:, None] ** 3 / 6.0


def fd_derivatives(f: VelocityField, state, t_s: float, rungs: int = 10):
    """W's first three time derivatives along the trajectory *and* in time (the obstacle moves
    on while the vehicle does) by central differences at halving steps: (best estimate (3, 2),
    its error estimate (3,))."""
    steps = 0.05 * 2.0 ** -np.arange(rungs)
    est = np.empty((rungs, 3, 2))
    for i, h in enumerate(steps):
        offsets = STENCIL * h
        pts = trajectory(state, offsets)
        w = np.array([f.velocity_at(q, t_s + dt) for q, dt in zip(pts, offsets)])
        for k in range(3):
            est[i, k] = WEIGHTS[k] @ w / h ** (k + 1)
    ref, err = np.empty((3, 2)), np.empty(3)
    for k in range(3):
        diffs = np.abs(np.diff(est[:, k], axis=0)).max(axis=1)
        i = int(np.argmin(diffs))
        ref[k], err[k] = est[i + 1, k], diffs[i]
    return ref, err


def states_near(o: Obstacle, t_s: float, margin_m: float, seed: int):
    """States around a moving obstacle's position at t_s, outside its real wall (inside the
    margin too), moving at 2 m/s in random directions with random acceleration and jerk."""
    rng = np.random.default_rng(seed)
    c = np.array(o.centre_at(t_s))
    out = []
    for q in (1.02, 1.2, 1.6, 2.5):
        for ang in np.linspace(0.0, 2 * np.pi, 6, endpoint=False) + rng.uniform(0, 0.5):
            p = c + q * (o.radius_m + margin_m) * np.array([math.cos(ang), math.sin(ang)])
            th = rng.uniform(0, 2 * np.pi)
            out.append((p, 2.0 * np.array([math.cos(th), math.sin(th)]), rng.normal(size=2), rng.normal(size=2)))
    return out


@pytest.mark.parametrize("variant", ["published", "default"])
def test_derivatives_along_a_trajectory_past_a_moving_obstacle_match_finite_differences(variant):
    """The obstacle's centre is a jet in time: the field's derivatives are the total ones, the
    vehicle moving and the obstacle moving on; finite differences in both agree to 1e-6, and the
    obstacle's motion matters (the derivatives of the same field with the obstacle held where it
    is differ by far more)."""
    f = crossing_field(OPTIONS[variant])
    t_s = 9.0
    moving = f.obstacles[0]
    held = VelocityField(f.path, (Obstacle(moving.centre_at(t_s), moving.radius_m, "held"), f.obstacles[1]),
                         speed_m_s=KV, options=f.options)
    checked = differs = 0
    states = states_near(moving, t_s, f.options.margin_m, seed=3)
    for state in states:
        jet = f.evaluate(*state, time_s=t_s).unit_derivs[1:]
        ref, err = fd_derivatives(f, state, t_s)
        scale = np.maximum(np.linalg.norm(jet, axis=1), 1.0)
        rel, rel_err = np.abs(jet - ref).max(axis=1) / scale, err / scale
        assert np.all(rel <= 3 * rel_err + 1e-6), (state, rel, rel_err)
        if np.all(rel_err < 1e-6):
            checked += 1
            frozen = held.evaluate(*state).unit_derivs[1:]
            if np.abs(frozen[0] - jet[0]).max() > 1e-3:
                differs += 1
    assert checked >= 0.75 * len(states), (checked, len(states))
    assert differs >= 0.5 * checked, (differs, checked)


@pytest.mark.parametrize("variant", ["published", "default"])
def test_wall_condition_holds_in_the_obstacles_frame_for_the_commanded_velocity(variant):
    """On the field wall of a moving obstacle the commanded velocity Kv W relative to the obstacle
    has no normal component (the gap does not close), braking and slowing included; in the
    ground's frame it has one (the vehicle moves with the wall)."""
    rng = np.random.default_rng(7)
    options = OPTIONS[variant]
    worst_ground = 0.0
    for _ in range(40):
        speed = rng.uniform(0.05, 0.99) * MOVING_SHARE * KV
        heading = rng.uniform(-np.pi, np.pi)
        u = speed * np.array([math.cos(heading), math.sin(heading)])
        if rng.uniform() < 0.5:
            path = LinePath((0.0, rng.uniform(-5, 5)), rng.uniform(-np.pi, np.pi))
        else:
            path = CirclePath(tuple(rng.uniform(-15, 15, size=2)), rng.uniform(10, 25), clockwise=bool(rng.uniform() < 0.5))
        o = Obstacle(tuple(rng.uniform(-3, 3, size=2)), rng.uniform(0.5, 3.0), velocity_enu_m_s=tuple(u),
                     t0_s=rng.uniform(0, 10))
        f = VelocityField(path, (o,), speed_m_s=KV, options=options)
        t_s = o.t0_s + rng.uniform(-5, 5)
        c = np.array(o.centre_at(t_s))
        radius = o.radius_m + options.margin_m
        for ang in rng.uniform(0, 2 * np.pi, size=12):
            n = np.array([math.cos(ang), math.sin(ang)])
            p = c + radius * n
            for w in (f.velocity_at(p, t_s), f.unit_at(p, t_s)):
                assert abs((KV * w - u) @ n) < 1e-9, (o, t_s, ang)
            worst_ground = max(worst_ground, abs(KV * f.velocity_at(p, t_s) @ n))
    assert worst_ground > 0.1


def test_the_commanded_speed_stays_within_the_fields_speed():
    """|W| <= 1 everywhere round a moving obstacle (so Kv, already checked against the speed and
    lean limits, bounds the speed asked for), and W falls to the obstacle's own velocity (not to
    0) at the stagnation point of the relative flow."""
    for variant, options in OPTIONS.items():
        f = crossing_field(options, velocity=(0.0, 0.99 * MOVING_SHARE * KV))
        t_s = 10.0
        c = np.array(f.obstacles[0].centre_at(t_s))
        xs = np.linspace(-8, 8, 41)
        speeds = [np.hypot(*f.velocity_at(c + (x, y), t_s)) for x in xs for y in xs]
        assert max(speeds) <= 1.0 + 1e-12, variant


def test_far_from_a_moving_obstacle_the_field_is_the_paths_and_a_slow_one_is_a_fixed_one():
    f = crossing_field(FieldOptions.default(), velocity=(0.0, 0.9))
    alone = VelocityField(f.path, (), speed_m_s=KV, options=f.options)
    for p in ((-150.0, 3.0), (25.0, -150.0), (250.0, 10.0)):  # the doublet fades as (r/rho)^2
        np.testing.assert_allclose(f.velocity_at(p, 5.0), alone.velocity_at(p), atol=1e-3)
    slow = crossing_field(FieldOptions.default(), velocity=(0.0, 1e-9), t0_s=0.0)
    fixed = VelocityField(f.path, (Obstacle((25.0, -4.0), 1.5), slow.obstacles[1]), speed_m_s=KV, options=f.options)
    for p in ((22.0, -4.0), (25.0, -1.2), (27.0, -6.0), (20.0, 0.5)):
        np.testing.assert_allclose(slow.velocity_at(p, 0.0), fixed.velocity_at(p), atol=1e-7)


def test_a_moving_obstacle_is_never_merged_and_moves_with_its_time():
    moving = Obstacle((0.0, 0.0), 1.0, velocity_enu_m_s=(0.3, 0.0), t0_s=2.0)
    touching = Obstacle((1.5, 0.0), 1.0)
    f = VelocityField(LinePath((0.0, -10.0), 0.0), (moving, touching), options=FieldOptions.default())
    assert len(f.bodies) == 2 and not any(b.merged for b in f.bodies)
    assert moving.centre_at(12.0) == pytest.approx((3.0, 0.0))
    assert moving.clearance_m((3.0, 2.0), 12.0) == pytest.approx(1.0)
    assert moving.clearance_m((3.0, 2.0)) == pytest.approx(math.hypot(3.0, 2.0) - 1.0)  # no time: at t0


def test_an_obstacle_as_fast_as_half_the_fields_speed_is_refused():
    with pytest.raises(ValueError, match="can be evaded"):
        VelocityField(LinePath((0.0, 0.0), 0.0), (Obstacle((5.0, 5.0), 1.0, velocity_enu_m_s=(0.6, 0.8)),), speed_m_s=KV)
    VelocityField(LinePath((0.0, 0.0), 0.0), (Obstacle((5.0, 5.0), 1.0, velocity_enu_m_s=(0.59, 0.8)),), speed_m_s=KV)


# --- the mission keys -------------------------------------------------------------------------------

CROSSING = (ROOT / "missions" / "moving_crossing.yaml").read_text()
FOLLOW = (ROOT / "missions" / "moving_follow.yaml").read_text()


def problems_of(tmp_path: Path, text: str) -> list[str]:
    path = tmp_path / "m.yaml"
    path.write_text(text)
    with pytest.raises(MissionError) as info:
        load_mission(path)
    return str(info.value).splitlines()


def line_with(text: str, marker: str) -> int:
    return next(i for i, line in enumerate(text.splitlines(), start=1) if marker in line)


def test_the_shipped_moving_missions_load():
    crossing = load_mission(ROOT / "missions" / "moving_crossing.yaml")
    assert crossing.obstacles[0].velocity_enu_m_s == (0.0, 0.8) and crossing.moving
    started = crossing.with_epoch(6.5)
    assert started.obstacles[0].t0_s == 6.5 and started.obstacles[0].centre_at(7.5) == pytest.approx((25.0, -9.2))
    follow = load_mission(ROOT / "missions" / "moving_follow.yaml")
    assert follow.obstacles == () and follow.followed[0].follow == Follow(system_id=2)
    assert follow.unreported() == follow.followed
    heard = follow.with_report(Follow(system_id=2), (3.0, 4.0), (0.1, 0.2), 11.0)
    assert heard.unreported() == () and heard.obstacles[0].centre_at(12.0) == pytest.approx((3.1, 4.2))
    again = heard.with_report(Follow(system_id=2), (5.0, 4.0), (0.0, 0.0), 12.0)
    assert len(again.obstacles) == 1 and again.obstacles[0].centre_enu_m == (5.0, 4.0)
    assert heard.velocity_field().obstacles[0].radius_m == 1.5


def test_a_change_of_the_other_obstacles_in_flight_keeps_the_followed_ones_where_their_reports_put_them():
    """A live edit or a fence change is built from the files: without keeping_reports the followed
    obstacle (placed by reports only) would vanish until its next report."""
    follow = load_mission(ROOT / "missions" / "moving_follow.yaml")
    heard = follow.with_report(Follow(system_id=2), (3.0, 4.0), (0.1, 0.2), 11.0)
    edited = dataclasses.replace(follow, obstacles=(Obstacle((20.0, 5.0), 1.0, name="new"),))
    kept = edited.keeping_reports(heard)
    assert [o.name for o in kept.obstacles] == ["new", heard.obstacles[0].name]
    assert kept.obstacles[1].centre_at(12.0) == pytest.approx((3.1, 4.2))
    unfollowed = dataclasses.replace(edited, followed=())  # an edit that stops following it: gone
    assert unfollowed.keeping_reports(heard).obstacles == edited.obstacles


def test_loader_refuses_a_moving_obstacle_too_fast_to_evade(tmp_path):
    text = CROSSING.replace("velocity: {east_m_s: 0, north_m_s: 0.8}", "velocity: {east_m_s: 0.6, north_m_s: 0.8}")
    lines = problems_of(tmp_path, text)
    prefix = f"{tmp_path / 'm.yaml'}:{line_with(text, 'velocity:')}: obstacles[0].velocity: "
    assert any(p.startswith(prefix) and "1 m/s is not below 0.5 x field.speed_m_s = 1 m/s" in p for p in lines), lines


@pytest.mark.parametrize("old, new, field, words", [
    ("velocity: {east_m_s: 0, north_m_s: 0.8}", "velocity: {east_m_s: 0}", "obstacles[0].velocity.north_m_s", "required"),
    ("velocity: {east_m_s: 0, north_m_s: 0.8}", "velocity: {east_m_s: 0, north_m_s: fast}", "obstacles[0].velocity.north_m_s", "a number"),
    ("velocity: {east_m_s: 0, north_m_s: 0.8}", "velocity: {east_m_s: 0, north_m_s: 0.8}\n    follow: {system_id: 2}",
     "obstacles[0].centre", "not with follow"),
])
def test_loader_refuses_bad_velocities_naming_file_line_and_field(tmp_path, old, new, field, words):
    text = CROSSING.replace(old, new)
    lines = problems_of(tmp_path, text)
    assert any(f": {field}: " in p and words in p and p.startswith(str(tmp_path / "m.yaml") + ":") for p in lines), lines


@pytest.mark.parametrize("new, field, words", [
    ("follow: {system_id: 2, icao_address: 0xC0FFEE}", "obstacles[0].follow", "exactly one of system_id, icao_address"),
    ("follow: {}", "obstacles[0].follow", "got neither"),
    ("follow: {system_id: 300}", "obstacles[0].follow.system_id", "1, 255"),
    ("follow: {icao_address: 0x1000000}", "obstacles[0].follow.icao_address", "24-bit ICAO address"),
])
def test_loader_refuses_bad_follows_naming_file_line_and_field(tmp_path, new, field, words):
    text = FOLLOW.replace("follow: {system_id: 2}", new)
    lines = problems_of(tmp_path, text)
    line = line_with(text, "follow:")
    assert any(p.startswith(f"{tmp_path / 'm.yaml'}:{line}: {field}: ") and words in p for p in lines), lines
    assert not any("centre" in p for p in lines), lines  # a follow, even a bad one, needs no centre


def test_an_icao_follow_loads_and_the_start_check_stays_for_a_moving_obstacle(tmp_path):
    path = tmp_path / "icao.yaml"
    path.write_text(FOLLOW.replace("follow: {system_id: 2}", "follow: {icao_address: 0xC0FFEE}"))
    assert load_mission(path).followed[0].follow == Follow(icao_address=0xC0FFEE)
    text = CROSSING.replace("centre: {east_m: 25, north_m: -10}", "centre: {east_m: 1, north_m: 0}")
    assert any(": start: is inside obstacles[0]" in p for p in problems_of(tmp_path, text))
    # a moving obstacle beyond the fence is no problem (it crosses the fence as it moves)
    path.write_text(CROSSING.replace("centre: {east_m: 25, north_m: -10}", "centre: {east_m: 25, north_m: -85}"))
    assert load_mission(path).obstacles[0].centre_enu_m == (25.0, -85.0)


# --- the reports on the wire ------------------------------------------------------------------------


def test_the_session_reads_adsb_vehicle_and_another_systems_global_position_int():
    session, ap = session_with_autopilot(custom_mode=0)
    flags = mavlink2.ADSB_FLAGS_VALID_COORDS | mavlink2.ADSB_FLAGS_VALID_HEADING | mavlink2.ADSB_FLAGS_VALID_VELOCITY
    adsb = ap.adsb_vehicle_encode(0xC0FFEE, 195105000, -991290000, 1, 2245000, 9000, 80, 0, b"X", 14, 0, flags, 0)
    (event,) = session.receive(adsb.pack(ap))
    assert event.icao_address == 0xC0FFEE and event.system_id is None
    assert (event.lat_deg, event.lon_deg) == pytest.approx((19.5105, -99.129))
    assert (event.vel_north_m_s, event.vel_east_m_s) == pytest.approx((0.0, 0.8), abs=1e-12)  # course 90 deg: east
    no_velocity = ap.adsb_vehicle_encode(0xC0FFEE, 195105000, -991290000, 1, 0, 9000, 80, 0, b"X", 14, 0, 1, 0)
    assert session.receive(no_velocity.pack(ap)) == []
    other = mavlink2.MAVLink(None, srcSystem=2, srcComponent=1)
    gpi = other.global_position_int_encode(1000, 195105000, -991290000, 2245000, 5000, -30, 80, 0, 0)
    (event,) = session.receive(gpi.pack(other))
    assert isinstance(event, Traffic) and (event.system_id, event.icao_address) == (2, None)
    assert (event.lat_deg, event.lon_deg, event.vel_north_m_s, event.vel_east_m_s) == pytest.approx((19.5105, -99.129, -0.3, 0.8))
    # the autopilot's own GLOBAL_POSITION_INT is not traffic
    assert session.receive(ap.global_position_int_encode(1000, 0, 0, 0, 0, 0, 0, 0, 0).pack(ap)) == []


def test_the_simulators_traffic_is_reported_both_ways_at_its_rate_and_place():
    from sim.mavlink import SimConfig
    from sim.mavlink.endpoint import MavlinkVehicle
    from sim.mavlink.traffic import TrafficVehicle
    from tests.sim_support import MemClient, run_frames

    tv = TrafficVehicle.parse("east_m=30,north_m=-20,vel_north_m_s=0.8,start_s=1,system_id=7,icao=0xABCDEF")
    sim = MavlinkVehicle(SimConfig(traffic=(tv,)))
    client = MemClient(sim)
    run_frames(sim, 3.0, client)
    adsb, gpi = client.take("ADSB_VEHICLE"), [m for m in client.take("GLOBAL_POSITION_INT") if m.get_srcSystem() == 7]
    assert 11 <= len(adsb) <= 13 and len(gpi) == len(adsb)  # 4 Hz for 3 s
    assert all(m.get_srcSystem() == sim.sysid and m.ICAO_address == 0xABCDEF for m in adsb)
    home = SimConfig().home
    for m in gpi:
        t_s = m.time_boot_ms / 1000.0
        ned = frames.ned_from_geodetic(frames.GeodeticPoint(m.lat * 1e-7, m.lon * 1e-7, home.alt_m), home)
        assert (ned[1], ned[0]) == pytest.approx(tv.position_enu_m(t_s), abs=0.02)
        assert m.vx == (80 if t_s >= 1.0 else 0) and m.vy == 0
    moving = [m for m in adsb if m.hor_velocity > 0]
    assert moving and all(m.heading == 0 and m.hor_velocity == 80 for m in moving)  # due north


@pytest.mark.parametrize("text, words", [
    ("north_m=3", "east_m required"),
    ("east_m=1,north_m=2,speed=3", "KEY=VALUE"),
    ("east_m=1,north_m=x", "north_m must be a number"),
    ("east_m=1,north_m=2,system_id=0", "system_id"),
])
def test_traffic_specs_are_refused_naming_the_key(text, words):
    from sim.mavlink.traffic import TrafficVehicle

    with pytest.raises(ValueError, match=words):
        TrafficVehicle.parse(text)


# --- the flight's handling of reports -------------------------------------------------------------


class _Backend:
    """What Flight reads of a backend when a report arrives: the vehicle's status."""

    def __init__(self, home, sample) -> None:
        from companion.mavlink.session import VehicleStatus

        self.status = VehicleStatus(home=home, last_sample=sample)


def test_a_flight_places_a_followed_obstacle_by_each_report_and_waits_for_the_first(tmp_path):
    from companion.app.flight import Flight, FlyOptions
    from companion.mavlink.session import HomePosition, Sample

    mission = load_mission(ROOT / "missions" / "moving_follow.yaml")
    home = HomePosition(19.5105, -99.1290, 2240.0, np.zeros(3))
    sample = Sample(12_500, np.zeros(3), np.zeros(3), np.array([1.0, 0, 0, 0]), np.zeros(3))
    flight = Flight(mission, FlyOptions(connect="udpin:127.0.0.1:1", log_dir=tmp_path, warm_up=False),
                    backend=_Backend(home, sample))
    assert any("no GLOBAL_POSITION_INT of system 2 yet" in m for m in flight._missing())
    point = frames.geodetic_from_ned(np.array([-10.0, 25.0, -5.0]), frames.GeodeticPoint(19.5105, -99.1290, 2240.0))
    flight._on_traffic(Traffic(point.lat_deg, point.lon_deg, 0.8, 0.0, icao_address=0xC0FFEE))  # not followed
    assert flight._newest_mission().obstacles == ()
    flight._on_traffic(Traffic(point.lat_deg, point.lon_deg, 0.8, 0.0, system_id=2))
    (o,) = flight._newest_mission().obstacles
    assert o.centre_enu_m == pytest.approx((25.0, -10.0), abs=1e-3) and o.velocity_enu_m_s == pytest.approx((0.0, 0.8))
    assert o.t0_s == 12.5 and not any("GLOBAL_POSITION_INT" in m for m in flight._missing())
    # too fast to evade: taken just below half the field's speed
    flight._on_traffic(Traffic(point.lat_deg, point.lon_deg, 3.0, 0.0, system_id=2))
    (o,) = flight._newest_mission().obstacles
    assert math.hypot(*o.velocity_enu_m_s) == pytest.approx(0.99 * MOVING_SHARE * mission.speed_m_s)
    assert flight.traffic_reports == 2


def test_reports_that_stop_trip_the_hold_failsafe_after_the_timeout():
    from companion.app.flight import FOLLOW_TIMEOUT_S, followed_stale

    heard = Obstacle((0.0, 0.0), 1.0, "t", velocity_enu_m_s=(0.5, 0.0), t0_s=10.0, follow=Follow(system_id=2))
    fixed = Obstacle((5.0, 0.0), 1.0, t0_s=0.0)
    assert followed_stale((fixed, heard), 10.0 + FOLLOW_TIMEOUT_S) is None  # extrapolated until then
    tripped = followed_stale((fixed, heard), 10.1 + FOLLOW_TIMEOUT_S)
    assert tripped is not None and tripped.hand_to == "hold" and "system 2" in tripped.reason


def test_the_mavsdk_backend_refuses_a_mission_with_followed_obstacles(capsys):
    from companion.app.cli import main

    mission = str(ROOT / "missions" / "moving_follow.yaml")
    assert main(["fly", mission, "--connect", "udpin:127.0.0.1:9", "--backend", "mavsdk"]) == 2
    err = capsys.readouterr().err
    assert "traffic (system 2)" in err and "--backend pymavlink" in err
