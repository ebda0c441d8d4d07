"""Live edits of the obstacles and DO_ORBIT from a ground station: the pure pieces (the session's
command events and acknowledgements, the orbit decision, the file watch, what changed)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.app import live
from companion.app.orbit import INT32_MAX, orbit_mission
from companion.core.field import CirclePath, Obstacle
from companion.core.frames import GeodeticPoint, geodetic_from_ned, ned_from_enu
from companion.mavlink.session import GcsCommand
from companion.mission import load_mission
from tests.harness import session_with_autopilot

NAN = float("nan")
HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)

MISSION = """\
name: live
start: {east_m: 0, north_m: 0}
altitude_m: 10
yaw_deg: 90
path:
  circle: {centre: {east_m: 0, north_m: 8}, radius_m: 6, direction: counter-clockwise}
field: {gamma_per_m: 0.4, speed_m_s: 2.0, variant: default}
obstacles: obst.yaml
limits: {angle_max_deg: 30, speed_max_m_s: 5, fence: {radius_m: 150, alt_max_m: 60}}
end: {time_s: 40, action: hold}
"""
OBSTACLES = "obstacles:\n  - {name: A, centre: {east_m: -30, north_m: -30}, radius_m: 2}\n"


@pytest.fixture
def mission(tmp_path):
    (tmp_path / "m.yaml").write_text(MISSION)
    (tmp_path / "obst.yaml").write_text(OBSTACLES)
    return load_mission(tmp_path / "m.yaml")


# --- the session --------------------------------------------------------------------------------------


def test_a_command_for_the_companion_from_a_ground_station_is_an_event_and_others_are_ignored():
    s, _ = session_with_autopilot()
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    long_ = gcs.command_long_encode(1, 191, mavlink.MAV_CMD_DO_ORBIT, 0, -8, 2, 0, 0, NAN, NAN, NAN).pack(gcs)
    (ev,) = s.receive(long_)
    assert isinstance(ev, GcsCommand) and ev.command == mavlink.MAV_CMD_DO_ORBIT and ev.frame is None
    assert ev.params[:2] == (-8.0, 2.0) and math.isnan(ev.params[4]) and (ev.source_system, ev.source_component) == (255, 190)
    int_ = gcs.command_int_encode(1, 191, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_ORBIT, 0, 0,
                                  8, 2, 0, 0, 195105000, -991290000, 12).pack(gcs)
    (ev,) = s.receive(int_)
    assert ev.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT and ev.params[4:] == (195105000.0, -991290000.0, 12.0)
    ignored = s.counters.ignored
    for tc in (1, 0):  # for the autopilot, or broadcast: the autopilot's to answer
        assert s.receive(gcs.command_long_encode(1, tc, mavlink.MAV_CMD_DO_ORBIT, 0, 8, 2, 0, 0, 0, 0, 0).pack(gcs)) == []
    assert s.counters.ignored == ignored + 2
    # the acknowledgement goes to the sender
    ack = mavlink.MAVLink(None).parse_char(s.encode_command_ack(mavlink.MAV_CMD_DO_ORBIT, mavlink.MAV_RESULT_DENIED, 255, 190))
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (34, mavlink.MAV_RESULT_DENIED, 255, 190)
    assert ack.get_srcComponent() == 191 and ack.get_srcSystem() == 1


# --- the orbit decision --------------------------------------------------------------------------------


def test_an_orbit_by_latitude_and_longitude_with_the_sign_of_the_radius_as_its_sense(mission):
    centre = geodetic_from_ned(ned_from_enu(np.array([20.0, 10.0, 0.0])), HOME)
    d = orbit_mission(mission, (8, 2.5, 0, 3 * math.pi, centre.lat_deg, centre.lon_deg, HOME.alt_m + 12), None,
                      np.array([0.0, 2.0, 10.0]), HOME.alt_m, HOME, orbiting=False)
    assert d.result == mavlink.MAV_RESULT_ACCEPTED, d.text
    p = d.mission.path
    assert isinstance(p, CirclePath) and p.clockwise and p.radius_m == 8
    assert p.centre_enu_m == pytest.approx((20.0, 10.0), abs=1e-6)
    assert d.mission.speed_m_s == 2.5 and d.mission.altitude_m == pytest.approx(12.0)
    assert d.mission.end.laps == pytest.approx(1.5) and d.mission.end.time_s is None
    # the obstacles and limits stay; negative radius: counter-clockwise; NaN centre: here; NaN altitude: kept
    d2 = orbit_mission(mission, (-8, NAN, 0, 0, NAN, NAN, NAN), None, np.array([3.0, 4.0, 10.0]), HOME.alt_m, HOME, False)
    assert d2.result == mavlink.MAV_RESULT_ACCEPTED and not d2.mission.path.clockwise
    assert d2.mission.path.centre_enu_m == (3.0, 4.0) and d2.mission.altitude_m == 10 and d2.mission.speed_m_s == 2.0
    assert d2.mission.end.laps is None and d2.mission.obstacles == mission.obstacles
    # orbiting: NaN centre and radius keep the orbit's; COMMAND_INT's INT32_MAX is the NaN
    d3 = orbit_mission(d.mission, (NAN, 3, 0, 0, INT32_MAX, INT32_MAX, NAN), mavlink.MAV_FRAME_GLOBAL_INT,
                       np.array([0.0, 0.0, 10.0]), HOME.alt_m, HOME, True)
    assert d3.result == mavlink.MAV_RESULT_ACCEPTED and d3.mission.path == p and d3.mission.speed_m_s == 3


@pytest.mark.parametrize("params, frame, result, words", [
    ((2, 4, 0, 0, NAN, NAN, NAN), None, mavlink.MAV_RESULT_DENIED, "too tight for the lean limit"),
    ((20, 6, 0, 0, NAN, NAN, NAN), None, mavlink.MAV_RESULT_DENIED, "above limits.speed_max_m_s"),
    ((200, 2, 0, 0, NAN, NAN, NAN), None, mavlink.MAV_RESULT_DENIED, "outside the fence"),
    ((8, 2, 0, 0, INT32_MAX, INT32_MAX, 80), mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_RESULT_DENIED, "ceiling"),
    ((8, 2, 0, 0, 0, 0, NAN), mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_RESULT_UNSUPPORTED, "frame"),
])
def test_orbits_that_cannot_be_flown_are_denied_with_the_reason(mission, params, frame, result, words):
    d = orbit_mission(mission, params, frame, np.array([0.0, 2.0, 10.0]), HOME.alt_m, HOME, False)
    assert d.result == result and d.mission is None and words in d.text


def test_an_orbit_whose_centre_puts_the_vehicle_inside_an_obstacle_margin_is_denied(mission):
    near = mission.obstacles[0].centre_enu_m
    d = orbit_mission(mission, (8, 2, 0, 0, NAN, NAN, NAN), None, np.array([near[0] + 2.5, near[1], 10.0]),
                      HOME.alt_m, HOME, False)
    assert d.result == mavlink.MAV_RESULT_DENIED and "field margin" in d.text


# --- live edits ---------------------------------------------------------------------------------------


def test_the_watch_hands_on_a_change_once_it_has_settled_and_sees_a_file_replaced(tmp_path):
    f = tmp_path / "o.yaml"
    f.write_text("a")
    w = live.FileWatch([str(f)])
    assert w.poll() == []
    f.write_text("ab")  # being written
    assert w.poll() == []  # not settled yet
    assert w.poll() == [str(f)]  # the same over one more poll: taken
    assert w.poll() == []  # once
    tmp = tmp_path / "o.yaml.new"  # an editor writing a copy and renaming it over the file
    tmp.write_text("abc")
    os.replace(tmp, f)
    assert w.poll() == [] and w.poll() == [str(f)]
    f.unlink()  # gone for a moment: a change too (the loader says it cannot be read)
    assert w.poll() == [] and w.poll() == [str(f)]


def test_what_changed_in_words_and_what_a_live_edit_may_not_change(mission, tmp_path):
    a = Obstacle((1.0, 2.0), 2.0, "A")
    assert live.obstacles_difference((a,), (a,)) == ""
    moved = live.obstacles_difference((a,), (Obstacle((3.0, 2.0), 1.5, "A"), Obstacle((0.0, 0.0), 1.0)))
    assert moved == "A centre (1, 2) -> (3, 2), radius 2 -> 1.5 m; #2 added at (0, 0), radius 1 m"
    assert live.obstacles_difference((a,), ()) == "A removed"
    (tmp_path / "m.yaml").write_text(MISSION.replace("altitude_m: 10", "altitude_m: 12").replace("speed_m_s: 2.0", "speed_m_s: 2.5"))
    other = load_mission(tmp_path / "m.yaml")
    assert live.mission_difference(mission, other) == ["altitude_m", "speed_m_s"]
    (tmp_path / "m.yaml").write_text(MISSION.replace("obstacles: obst.yaml", "obstacles: [{name: Z, centre: {east_m: 9, north_m: 9}, radius_m: 1}]"))
    assert live.mission_difference(mission, load_mission(tmp_path / "m.yaml")) == []


def test_the_convergence_figures_of_a_path_flown_from_a_time():
    from companion.mission.report import segment_figures

    t = np.arange(0.0, 20.0, 0.02)
    err = np.where(t < 5, 8.0, 8.0 * np.exp(-(t - 5.0)))  # a new path at 5 s, converging from 8 m
    speed = np.full_like(t, 0.02)
    f = segment_figures(t, err, speed, 5.0)
    assert f["initial_path_error_m"] == 8.0 and f["flown_s"] == pytest.approx(14.98)
    assert f["t_within_0_5m_s"] == pytest.approx(math.log(16), abs=0.02)
    assert f["t_within_0_1m_s"] == pytest.approx(math.log(80), abs=0.02)
    assert f["path_error_max_m"] < 0.1 and f["speed_error_p50_m_s"] == 0.02
    assert segment_figures(t, err, speed, 30.0) is None
