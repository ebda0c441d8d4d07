"""QGroundControl .plan files: a mission's obstacles and fence exported as QGroundControl writes a
plan, read back through the mission's home to the centimetre, and every part of a plan a mission
cannot hold refused or approximated with the file, line and JSON item named."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import textwrap
from pathlib import Path

import pytest
from hypothesis import given, settings, strategies as st

from companion.app.cli import main
from companion.core.field import Obstacle
from companion.core.frames import GeodeticPoint
from companion.mission import MissionError, load_mission, load_obstacles
from companion.mission.qgc_plan import plan_of, plan_text, read_plan

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
PAPER_HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)  # the --home paper_obstacles.plan was written with


def test_committed_plan_is_what_export_plan_writes_now(tmp_path, capsys):
    out = tmp_path / "p.plan"
    assert main(["export-plan", str(MISSIONS / "paper_obstacles.yaml"), "--home", "19.5105,-99.1290,2240", "-o", str(out)]) == 0
    assert out.read_text() == (MISSIONS / "paper_obstacles.plan").read_text()


def test_mission_with_obstacles_from_the_plan_has_the_yaml_missions_obstacles_and_fence():
    from_yaml = load_mission(MISSIONS / "paper_obstacles.yaml")
    from_plan = load_mission(MISSIONS / "paper_obstacles_qgc.yaml")
    assert len(from_plan.obstacles) == len(from_yaml.obstacles) == 3
    for a, b in zip(from_yaml.obstacles, from_plan.obstacles):
        assert math.dist(a.centre_enu_m, b.centre_enu_m) < 0.01
        assert a.radius_m == b.radius_m
    assert from_plan.limits == from_yaml.limits  # the fence radius from the plan's inclusion circle
    assert from_plan.path == from_yaml.path


def test_plan_has_the_structure_qgroundcontrol_writes():
    plan = json.loads((MISSIONS / "paper_obstacles.plan").read_text())
    assert (plan["fileType"], plan["version"], plan["groundStation"]) == ("Plan", 1, "QGroundControl")
    assert set(plan) == {"fileType", "version", "groundStation", "mission", "geoFence", "rallyPoints"}
    assert plan["geoFence"]["version"] == 2 and plan["geoFence"]["polygons"] == []
    assert plan["rallyPoints"] == {"points": [], "version": 2}
    assert plan["mission"]["items"] == []
    assert plan["mission"]["plannedHomePosition"] == [19.5105, -99.129, 2240.0]
    circles = plan["geoFence"]["circles"]
    for c in circles:
        assert set(c) == {"circle", "inclusion", "version"} and c["version"] == 1
        assert set(c["circle"]) == {"center", "radius"} and len(c["circle"]["center"]) == 2
    assert [c["inclusion"] for c in circles] == [False, False, False, True]
    assert circles[-1]["circle"] == {"center": [19.5105, -99.129], "radius": 150.0}


@settings(max_examples=40, deadline=None)
@given(
    lat=st.floats(-80, 80),
    lon=st.floats(-179, 179),
    obstacles=st.lists(
        st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000), st.floats(0.1, 50)), min_size=0, max_size=8
    ),
    fence_m=st.floats(1, 5000),
)
def test_export_then_read_gives_the_same_obstacles_to_the_centimetre(tmp_path_factory, lat, lon, obstacles, fence_m):
    base = load_mission(MISSIONS / "paper_circle.yaml")
    home = GeodeticPoint(lat, lon, 100.0)
    mission = dataclasses.replace(
        base,
        home=home,
        obstacles=tuple(Obstacle((e, n), r) for e, n, r in obstacles),
        limits=dataclasses.replace(base.limits, fence=dataclasses.replace(base.limits.fence, radius_m=fence_m)),
    )
    path = tmp_path_factory.mktemp("plan") / "layout.plan"
    path.write_text(plan_text(mission))
    back = read_plan(path, home)
    assert len(back.obstacles) == len(obstacles)
    for (e, n, r), o in zip(obstacles, back.obstacles):
        assert math.dist((e, n), o.centre_enu_m) < 0.01
        assert o.radius_m == r
    assert back.fence is not None and abs(back.fence.radius_m - fence_m) < 0.01


MISSION = """\
home: {lat_deg: 47.0, lon_deg: 8.0}
start: {east_m: 0, north_m: 0}
altitude_m: 10
path:
  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}
obstacles: {plan: site.plan}
limits:
  fence: {alt_max_m: 60}
end: {time_s: 60}
"""
HOME = GeodeticPoint(47.0, 8.0, 0.0)


def _site(tmp_path: Path, circles=(), polygons=(), mission_items=(), rally=(), text: str | None = None) -> Path:
    plan = {
        "fileType": "Plan",
        "geoFence": {"circles": list(circles), "polygons": list(polygons), "version": 2},
        "groundStation": "QGroundControl",
        "mission": {"items": list(mission_items), "plannedHomePosition": [47.0, 8.0, 0], "version": 2},
        "rallyPoints": {"points": list(rally), "version": 2},
        "version": 1,
    }
    path = tmp_path / "site.plan"
    path.write_text(text if text is not None else json.dumps(plan, indent=4))
    return path


def _at(east_m: float, north_m: float) -> list[float]:
    from companion.core.frames import geodetic_from_ned
    import numpy as np

    p = geodetic_from_ned(np.array([north_m, east_m, 0.0]), HOME)
    return [p.lat_deg, p.lon_deg]


def _circle(east_m, north_m, radius_m, inclusion=False):
    return {"circle": {"center": _at(east_m, north_m), "radius": radius_m}, "inclusion": inclusion, "version": 1}


def _mission(tmp_path: Path, text: str = MISSION) -> Path:
    path = tmp_path / "mission.yaml"
    path.write_text(textwrap.dedent(text))
    return path


def _problems(path: Path, loader=load_mission) -> list[str]:
    with pytest.raises(MissionError) as info:
        loader(path)
    return [str(p) for p in info.value.problems]


def test_exclusion_circles_are_obstacles_and_the_inclusion_circle_the_fence(tmp_path):
    _site(tmp_path, [_circle(20, 0, 2), _circle(10, 20, 1.5), _circle(0, 0, 200, inclusion=True)])
    m = load_mission(_mission(tmp_path))
    assert [o.radius_m for o in m.obstacles] == [2, 1.5]
    assert math.dist(m.obstacles[1].centre_enu_m, (10, 20)) < 0.01
    assert abs(m.limits.fence.radius_m - 200) < 0.01 and m.limits.fence.alt_max_m == 60


def test_inclusion_circle_off_home_gives_the_circle_about_home_inside_it(tmp_path, caplog):
    _site(tmp_path, [_circle(30, 40, 150, inclusion=True), _circle(0, 0, 300, inclusion=True)])
    with caplog.at_level(logging.INFO, logger="companion.mission.qgc_plan"):
        m = load_mission(_mission(tmp_path))
    assert abs(m.limits.fence.radius_m - 100.0) < 0.01  # 150 m less the 50 m from home; the smaller of the two
    assert "centred 50.00 m from home" in caplog.text


def test_home_outside_an_inclusion_circle_is_refused_naming_the_item(tmp_path):
    path = _site(tmp_path, [_circle(0, 0, 2), _circle(300, 0, 100, inclusion=True)])
    (problem,) = _problems(_mission(tmp_path))
    # the item's line: the "{" opening the second circle, the line before its "circle" key
    line = [i for i, t in enumerate(path.read_text().splitlines(), 1) if '"circle": {' in t][1] - 1
    assert problem.startswith(f"{path}:{line}: geoFence.circles[1]: home lies outside this inclusion circle")


def test_bad_radius_names_the_plan_file_line_and_json_item(tmp_path):
    path = _site(tmp_path, [_circle(20, 0, 2), _circle(10, 20, 0.01)])
    problems = _problems(_mission(tmp_path))
    radius_line = next(i for i, t in enumerate(path.read_text().splitlines(), 1) if '"radius": 0.01' in t)
    assert problems == [f"{path}:{radius_line}: geoFence.circles[1].circle.radius: must be a number >= 0.1 (m), got 0.01"]


def test_exclusion_polygon_becomes_the_circle_covering_it(tmp_path, caplog):
    square = [_at(10, 10), _at(14, 10), _at(14, 14), _at(10, 14)]
    _site(tmp_path, polygons=[{"polygon": square, "inclusion": False, "version": 1}])
    with caplog.at_level(logging.INFO, logger="companion.mission.qgc_plan"):
        m = load_mission(_mission(tmp_path))
    (o,) = m.obstacles
    assert math.dist(o.centre_enu_m, (12, 12)) < 0.01 and abs(o.radius_m - math.sqrt(8)) < 0.01
    for e, n in ((10, 10), (14, 10), (14, 14), (10, 14)):  # every corner inside the circle
        assert math.dist(o.centre_enu_m, (e, n)) <= o.radius_m + 1e-6
    assert "approximated by the circle covering it" in caplog.text


def test_inclusion_polygon_gives_the_circle_about_home_inside_it(tmp_path, caplog):
    _site(tmp_path, polygons=[{"polygon": [_at(-400, -400), _at(400, -400), _at(0, 400)], "inclusion": True, "version": 1}])
    with caplog.at_level(logging.INFO, logger="companion.mission.qgc_plan"):
        m = load_mission(_mission(tmp_path))
    # the nearest edge, from (400, -400) to (0, 400), is 800 / sqrt(20) m from home
    assert abs(m.limits.fence.radius_m - 800 / math.sqrt(20)) < 0.05
    assert "geoFence.polygons[0]: inclusion polygon of 3 vertices: the fence is the circle around home" in caplog.text


def test_inclusion_polygon_with_home_outside_and_short_polygon_are_refused(tmp_path):
    _site(tmp_path, polygons=[
        {"polygon": [_at(100, 100), _at(300, 100), _at(200, 300)], "inclusion": True, "version": 1},
        {"polygon": [_at(10, 10), _at(12, 10)], "inclusion": False, "version": 1},
    ])
    problems = _problems(_mission(tmp_path))
    assert any("geoFence.polygons[0]: home lies outside this inclusion polygon" in p for p in problems)
    assert any("geoFence.polygons[1].polygon: a polygon needs 3 or more vertices, got 2" in p for p in problems)


def test_mission_items_and_rally_points_are_ignored_with_a_note(tmp_path, caplog):
    _site(tmp_path, [_circle(20, 0, 2)], mission_items=[{"type": "SimpleItem"}], rally=[[47.0, 8.0, 10]])
    with caplog.at_level(logging.INFO, logger="companion.mission.qgc_plan"):
        m = load_mission(_mission(tmp_path))
    assert len(m.obstacles) == 1 and m.limits.fence.radius_m == 150.0  # no inclusion circle: the default fence
    assert "1 mission.items ignored" in caplog.text and "1 rallyPoints.points ignored" in caplog.text


def test_json_syntax_error_and_a_file_that_is_not_a_plan(tmp_path):
    path = _site(tmp_path, text='{\n  "fileType": "Plan",\n  "geoFence": {,}\n}\n')
    assert _problems(_mission(tmp_path)) == [f"{path}:3: (syntax): JSON syntax error: Expecting property name enclosed in double quotes (column 16)"]
    _site(tmp_path, text='{"fileType": "Mission"}')
    assert 'not a QGroundControl plan: expected "fileType": "Plan"' in _problems(_mission(tmp_path))[0]
    (tmp_path / "site.plan").unlink()
    assert "obstacles.plan: cannot read the plan" in _problems(_mission(tmp_path))[0]


def test_an_old_geofence_version_is_refused_rather_than_read_as_empty(tmp_path):
    old = {"fileType": "Plan", "version": 1, "geoFence": {"polygon": [_at(0, 0), _at(9, 0), _at(0, 9)], "version": 1}}
    path = _site(tmp_path, text=json.dumps(old, indent=4))
    (problem,) = _problems(_mission(tmp_path))
    assert problem.startswith(f"{path}:") and "geoFence.version: geoFence version 1: this reader knows version 2" in problem


def test_a_plan_needs_the_missions_home(tmp_path):
    _site(tmp_path, [_circle(20, 0, 2)])
    problems = _problems(_mission(tmp_path, MISSION.replace("home: {lat_deg: 47.0, lon_deg: 8.0}\n", "")))
    assert problems == [f"{tmp_path / 'mission.yaml'}:5: obstacles.plan: a QGroundControl plan is in latitude/longitude: "
                        "add home: {lat_deg, lon_deg, alt_m} to the mission to place its obstacles"]


def test_fence_radius_given_twice_is_refused(tmp_path):
    _site(tmp_path, [_circle(0, 0, 200, inclusion=True)])
    text = MISSION.replace("fence: {alt_max_m: 60}", "fence: {radius_m: 150, alt_max_m: 60}")
    (problem,) = _problems(_mission(tmp_path, text))
    assert "limits.fence.radius_m: the fence radius is also given by the inclusion circle geoFence.circles[0]" in problem


def test_obstacle_file_may_name_a_plan_but_not_its_fence(tmp_path):
    _site(tmp_path, [_circle(20, 0, 2)])
    obstacles = tmp_path / "obstacles.yaml"
    obstacles.write_text("home: {lat_deg: 47.0, lon_deg: 8.0}\nobstacles: {plan: site.plan}\n")
    (o,) = load_obstacles(obstacles)
    assert math.dist(o.centre_enu_m, (20, 0)) < 0.01
    _site(tmp_path, [_circle(20, 0, 2), _circle(0, 0, 200, inclusion=True)])
    assert "an obstacle file has none" in _problems(obstacles, load_obstacles)[0]


def test_export_plan_needs_a_home_for_a_mission_without_one(capsys):
    assert main(["export-plan", str(MISSIONS / "paper_obstacles.yaml")]) == 2
    assert "has no home" in capsys.readouterr().err
    assert main(["export-plan", str(MISSIONS / "example_geodetic.yaml")]) == 0
    plan = json.loads(capsys.readouterr().out)
    assert plan["mission"]["plannedHomePosition"] == [19.5105, -99.129, 2240.0]
    with pytest.raises(ValueError):
        plan_of(load_mission(MISSIONS / "paper_circle.yaml"))
