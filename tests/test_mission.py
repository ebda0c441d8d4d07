"""Missions from YAML: the shipped missions load, a valid file becomes the Mission it says, and every
kind of bad input is refused with the file, the line and the field named."""

from __future__ import annotations

import dataclasses
import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from companion.core.control import G_M_S2, HoldGains, ReferenceLimits, SaturationGains
from companion.core.field import CirclePath, FieldOptions, Follow, LinePath, Obstacle
from companion.core.frames import GeodeticPoint, enu_from_ned, ned_from_geodetic
from companion.mission import MissionError, MissionProblem, load_mission, load_obstacles

MISSIONS = Path(__file__).resolve().parent.parent / "missions"

# A valid mission every bad case below starts from; each case changes one or two lines.
BASE = """\
name: base
start: {east_m: 0, north_m: 0}
altitude_m: 10
path:
  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}
field:
  gamma_per_m: 0.4
  speed_m_s: 2
end:
  time_s: 60
"""


def write(tmp_path: Path, text: str, name: str = "mission.yaml") -> Path:
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def line_of(path: Path, marker: str) -> int:
    """1-based line of the first line of a file containing ``marker``."""
    for number, line in enumerate(path.read_text().splitlines(), start=1):
        if marker in line:
            return number
    raise AssertionError(f"{marker!r} not in {path}")


def errors(path: Path, loader=load_mission) -> MissionError:
    with pytest.raises(MissionError) as info:
        loader(path)
    return info.value


def reported(path: Path, line: int, field: str, *words: str, file: Path | None = None, loader=load_mission) -> str:
    """Assert that loading ``path`` fails with a message line ``FILE:LINE: FIELD: ...`` holding
    ``words``; return that line."""
    err = errors(path, loader)
    prefix = f"{file if file is not None else path}:{line}: {field}: "
    lines = [text for text in str(err).splitlines() if text.startswith(prefix)]
    assert lines, f"no problem starting {prefix!r} in:\n{err}"
    for word in words:
        assert word in lines[0], f"{word!r} not in {lines[0]!r}"
    return lines[0]


def base_with(tmp_path: Path, old: str, new: str, name: str = "mission.yaml") -> Path:
    assert old in BASE
    return write(tmp_path, BASE.replace(old, new, 1), name)


# --- the shipped missions -------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper_circle", "paper_obstacles", "paper_experiment", "example_geodetic",
                                  "polygon_rounded", "ellipse"])
def test_shipped_missions_load_and_build_a_controller(name):
    mission = load_mission(MISSIONS / f"{name}.yaml")
    assert mission.name == name
    assert mission.description
    field = mission.velocity_field()
    v = field.unit_at(mission.start_enu_m)
    assert np.linalg.norm(v) == pytest.approx(1.0)
    config = mission.controller_config("attitude")
    assert config.altitude_m == mission.altitude_m
    assert config.angle_max_rad == pytest.approx(math.radians(mission.limits.angle_max_deg))


def test_paper_circle_is_section_6_1():
    m = load_mission(MISSIONS / "paper_circle.yaml")
    assert "6.1" in m.description
    assert m.start_enu_m == (0.0, 0.0)
    assert m.path == CirclePath((40.0, 30.0), 10.0, clockwise=False)
    assert (m.gamma_per_m, m.speed_m_s, m.altitude_m) == (0.4, 2.0, 10.0)
    assert m.gains == SaturationGains()  # Table 1
    assert (m.gains.k2_per_s, m.gains.k3_per_s, m.gains.k4_per_s) == (2.0, 2.0, 2.0)
    assert (m.gains.b2_rad_s2, m.gains.b3_rad_s2, m.gains.b4_rad_s2) == (0.2, 0.4, 0.8)
    assert (m.end.time_s, m.end.laps, m.end.action) == (60.0, None, "hold")
    assert m.obstacles == ()


def test_paper_obstacles_reads_the_fig4_obstacle_file():
    m = load_mission(MISSIONS / "paper_obstacles.yaml")
    assert "6.2" in m.description
    assert m.path == load_mission(MISSIONS / "paper_circle.yaml").path
    assert m.obstacles == load_obstacles(MISSIONS / "obstacles_fig4.yaml")
    assert [(o.name, o.centre_enu_m, o.radius_m) for o in m.obstacles] == [
        ("A", (4.0, 8.0), 2.0),
        ("B", (16.0, 8.0), 2.0),
        ("C", (22.0, 20.0), 2.0),
    ]


def test_the_mission_s_field_is_built_once_and_a_changed_mission_builds_its_own():
    """Its bodies, hulls and senses are built once and shared by every use of the mission (the
    loader's checks, the time cap, the law's configuration); another mission, or other options,
    get their own."""
    m = load_mission(MISSIONS / "paper_obstacles.yaml")
    field = m.velocity_field()
    assert m.velocity_field() is field and m.velocity_field(m.field_options) is field
    assert m.controller_config("attitude").field is field
    published = m.velocity_field(FieldOptions.published())
    assert published is not field and published.options == FieldOptions.published()
    moved = dataclasses.replace(m, obstacles=m.obstacles[:1])
    assert [o.name for o in moved.velocity_field().obstacles] == ["A"] and len(field.obstacles) == 3


def test_paper_experiment_is_section_6_3():
    m = load_mission(MISSIONS / "paper_experiment.yaml")
    assert "6.3" in m.description
    assert m.home == GeodeticPoint(19.5105, -99.1290, 2240.0)
    assert m.path == CirclePath((12.0, 12.0), 3.0)
    assert m.obstacles == (Obstacle((4.0, 4.0), 1.5, name="virtual"),)
    assert m.altitude_m == 5.0
    assert (m.end.laps, m.end.time_s, m.end.action) == (2.0, None, "land")


def test_geodetic_example_positions_are_converted_through_home():
    m = load_mission(MISSIONS / "example_geodetic.yaml")
    assert m.home is not None
    assert m.start_enu_m == pytest.approx((0.0, 0.0), abs=1e-6)
    # The centre was written about 40 m east and 30 m north of home.
    assert m.path.centre_enu_m == pytest.approx((40.0, 30.0), abs=0.05)
    ned = ned_from_geodetic(GeodeticPoint(19.5107709, -99.1286191, m.home.alt_m), m.home)
    assert m.path.centre_enu_m == pytest.approx(tuple(enu_from_ned(ned)[:2]), abs=1e-9)
    assert m.obstacles[0].centre_enu_m == pytest.approx((10.0, 5.0), abs=0.05)
    assert m.obstacles[0].sense == -1 and m.path.clockwise


# --- a valid file becomes the Mission it says -----------------------------------------------------

FULL = """\
name: full
description: every key given
home: {lat_deg: 45.5, lon_deg: 7.25, alt_m: 300}
start: {east_m: -3, north_m: 4}
altitude_m: 12.5
yaw_deg: 45
path:
  circle: {centre: {east_m: 20, north_m: -10}, radius_m: 8, direction: clockwise}
field:
  gamma_per_m: 0.5
  speed_m_s: 1.5
  variant: published
  vortex: 0.5
  margin_m: 0.25
  smooth_blend: true
obstacles:
  - {name: A, centre: {east_m: 5, north_m: 0}, radius_m: 1.5, sense: clockwise}
  - {centre: {east_m: 8, north_m: 9}, radius_m: 1}
control:
  saturators: 4
  k1_per_s: 0.4
  k2_per_s: 2.5
  k3_per_s: 3
  k4_per_s: 3.5
  b1_rad_s2: 0.05
  b2_rad_s2: 0.25
  b3_rad_s2: 0.5
  b4_rad_s2: 1.0
  kp_z_per_s2: 5
  kv_z_per_s: 6
  kp_yaw_per_s2: 7
  kv_yaw_per_s: 8
  climb_rate_max_m_s: 1.5
  tilt_rate_max_rad_s: 9
  tilt_accel_max_rad_s2: 90
  rate_hz: 100
limits:
  angle_max_deg: 35
  speed_max_m_s: 4
  min_clearance_m: 0.3
  telemetry_timeout_s: 0.8
  fence: {radius_m: 80, alt_max_m: 40}
end:
  laps: 1.5
  time_s: 90
  action: return
"""


def test_valid_mission_fields_match_the_yaml(tmp_path):
    m = load_mission(write(tmp_path, FULL))
    assert (m.name, m.description, m.source) == ("full", "every key given", str(tmp_path / "mission.yaml"))
    assert m.home == GeodeticPoint(45.5, 7.25, 300.0)
    assert m.start_enu_m == (-3.0, 4.0)
    assert (m.altitude_m, m.yaw_deg) == (12.5, 45.0)
    assert m.path == CirclePath((20.0, -10.0), 8.0, clockwise=True)
    assert (m.gamma_per_m, m.speed_m_s) == (0.5, 1.5)
    assert m.field_options == FieldOptions(vortex=0.5, margin_m=0.25, smooth_blend=True)
    assert m.obstacles == (
        Obstacle((5.0, 0.0), 1.5, name="A", sense=-1),
        Obstacle((8.0, 9.0), 1.0, name="", sense=0),
    )
    assert m.gains == SaturationGains(0.4, 2.5, 3.0, 3.5, 0.05, 0.25, 0.5, 1.0, saturators=4)
    assert m.hold == HoldGains(5.0, 6.0, 7.0, 8.0, 1.5)
    assert m.reference_limits == ReferenceLimits(9.0, 90.0)
    assert m.control_rate_hz == 100.0
    assert (m.limits.angle_max_deg, m.limits.speed_max_m_s, m.limits.min_clearance_m) == (35.0, 4.0, 0.3)
    assert m.limits.telemetry_timeout_s == 0.8
    assert (m.limits.fence.radius_m, m.limits.fence.alt_max_m) == (80.0, 40.0)
    assert (m.end.laps, m.end.time_s, m.end.action) == (1.5, 90.0, "return")

    config = m.controller_config("torque")
    assert config.gains.saturators == 4
    assert config.heading_enu_rad == pytest.approx(math.radians(45.0))  # yaw 45 (NE) is ENU 45 too
    assert config.field.options == m.field_options
    assert np.all(np.isfinite(config.field.unit_at((0.0, 0.0))))


def test_omitted_keys_take_the_documented_defaults(tmp_path):
    m = load_mission(
        write(
            tmp_path,
            """\
            start: {east_m: 0, north_m: 0}
            altitude_m: 10
            path:
              circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}
            """,
            "minimal.yaml",
        )
    )
    assert m.name == "minimal" and m.description == "" and m.home is None
    assert (m.yaw_deg, m.gamma_per_m, m.speed_m_s, m.control_rate_hz) == (90.0, 0.4, 2.0, 50.0)
    assert m.field_options == FieldOptions.default()
    assert (m.gains, m.hold, m.reference_limits) == (SaturationGains(), HoldGains(), ReferenceLimits())
    assert m.end.time_s == 60.0 and m.end.laps is None and m.end.action == "hold"
    assert m.path.clockwise is False and m.obstacles == ()


def test_published_variant_and_overrides(tmp_path):
    published = load_mission(base_with(tmp_path, "  speed_m_s: 2\n", "  speed_m_s: 2\n  variant: published\n"))
    assert published.field_options == FieldOptions.published()
    tuned = load_mission(
        base_with(tmp_path, "  speed_m_s: 2\n", "  speed_m_s: 2\n  variant: published\n  margin_m: 0.5\n")
    )
    assert tuned.field_options == FieldOptions(vortex=0.0, margin_m=0.5, smooth_blend=False)


def test_line_path_heading_is_mavlink_clockwise_from_north(tmp_path):
    path = base_with(
        tmp_path,
        "  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}\n",
        "  line: {point: {east_m: 0, north_m: 10}, heading_deg: 0}\n",
    )
    m = load_mission(path)
    assert isinstance(m.path, LinePath)
    assert m.path.point_enu_m == (0.0, 10.0)
    assert m.path.heading_enu_rad == pytest.approx(math.pi / 2)  # due north
    assert m.path.tangent((5.0, 0.0)) == pytest.approx([0.0, 1.0])


def test_yaml_anchors_merges_and_exponent_numbers_are_accepted(tmp_path):
    path = write(
        tmp_path,
        """\
        start: &origin {east_m: 0, north_m: 0}
        altitude_m: 1e1
        path:
          circle:
            <<: {radius_m: 99, direction: clockwise}
            centre: {east_m: 40, north_m: 30}
            radius_m: 10
        obstacles:
          - {centre: {<<: *origin, east_m: 10}, radius_m: 1.5}
        """,
    )
    m = load_mission(path)
    assert m.altitude_m == 10.0  # YAML 1.1 reads 1e1 as text; a user means ten
    assert m.path == CirclePath((40.0, 30.0), 10.0, clockwise=True)  # own keys beat merged ones
    assert m.obstacles[0].centre_enu_m == (10.0, 0.0)


@pytest.mark.timeout(30)
def test_a_mapping_merged_many_times_over_loads_at_once(tmp_path):
    # each anchor merges the one before twice: merged naively, 2**30 copies of the two keys
    anchors = ["  - &l0 {east_m: 1, north_m: 2}"] + [f"  - &l{i} {{<<: [*l{i - 1}, *l{i - 1}]}}" for i in range(1, 31)]
    path = write(tmp_path, "anchors:\n" + "\n".join(anchors) + "\n" + BASE.replace("{east_m: 0, north_m: 0}", "*l30"))
    err = errors(path)
    assert [p.field for p in err.problems] == ["anchors"]  # the unknown key only: start read as (1, 2)


@pytest.mark.parametrize("opener, closer", [("[", "]"), ("{a: ", "}"), ("- ", "")])
def test_a_document_nested_too_deeply_is_reported_on_its_line(tmp_path, opener, closer):
    path = write(tmp_path, BASE + "description:\n  " + opener * 5000 + "1" + closer * 5000 + "\n")
    reported(path, line_of(path, "description") + 1, "(syntax)", "nested too deeply")


def test_a_character_yaml_refuses_is_reported_on_its_line(tmp_path):
    path = base_with(tmp_path, "altitude_m: 10", "altitude_m: 10\x00")
    line = reported(path, line_of(path, "altitude_m"), "(syntax)", "U+0000", "not allowed")
    assert str(errors(path)).splitlines() == [line]  # one problem, on one line


@pytest.mark.parametrize("key, field", [("''", "''"), ("' '", "' '"), ('"a\\nb"', "'a\\nb'")])
def test_an_unknown_key_with_no_visible_name_is_quoted(tmp_path, key, field):
    path = base_with(tmp_path, "altitude_m: 10", f"altitude_m: 10\n{key}: 1")
    line = reported(path, line_of(path, key), field, f"unknown key {field}")
    assert "\n" not in line and line in str(errors(path)).splitlines()


def test_obstacle_file_with_its_own_home_is_re_expressed_in_the_mission_frame(tmp_path):
    home = GeodeticPoint(19.5105, -99.1290, 2240.0)
    write(
        tmp_path,
        """\
        home: {lat_deg: 19.5105, lon_deg: -99.1289048, alt_m: 2240}
        obstacles:
          - {name: local, centre: {east_m: 0, north_m: 20}, radius_m: 1.5}
          - {name: geo, centre: {lat_deg: 19.5106, lon_deg: -99.1290}, radius_m: 1.5}
        """,
        "obstacles.yaml",
    )
    mission = write(
        tmp_path,
        """\
        home: {lat_deg: 19.5105, lon_deg: -99.1290, alt_m: 2240}
        start: {east_m: 0, north_m: 0}
        altitude_m: 10
        path:
          circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}
        obstacles: obstacles.yaml
        """,
    )
    local, geo = load_mission(mission).obstacles
    # The obstacle file's home is about 10 m east of the mission's.
    assert local.centre_enu_m == pytest.approx((10.0, 20.0), abs=0.05)
    expected = enu_from_ned(ned_from_geodetic(GeodeticPoint(19.5106, -99.1290, 2240.0), home))[:2]
    assert geo.centre_enu_m == pytest.approx(tuple(expected), abs=1e-6)
    # Alone, the file is in the frame of its own home.
    assert load_obstacles(tmp_path / "obstacles.yaml")[0].centre_enu_m == (0.0, 20.0)


# --- the error report -----------------------------------------------------------------------------


def test_mission_error_is_a_value_error_listing_file_line_field_message(tmp_path):
    path = base_with(tmp_path, "altitude_m: 10", "altitude_m: -1\nyaw_deg: north")
    err = errors(path)
    assert isinstance(err, ValueError)
    assert all(isinstance(p, MissionProblem) for p in err.problems)
    lines = str(err).splitlines()
    assert len(lines) == len(err.problems) == 2
    for text, problem in zip(lines, err.problems):
        assert re.fullmatch(rf"{re.escape(str(path))}:\d+: [\w.\[\]]+: .+", text)
        assert text == f"{problem.file}:{problem.line}: {problem.field}: {problem.message}"


def test_all_problems_of_a_file_are_reported_together(tmp_path):
    path = write(
        tmp_path,
        """\
        start: {east_m: 0}
        altitude_m: 0
        path:
          circle: {centre: {east_m: 40, north_m: 30}, radius_m: ten, direction: up}
        field: {gamma_per_m: -1, speed_m_s: 2, vortex: 5}
        end: {action: stop}
        """,
    )
    fields = [p.field for p in errors(path).problems]
    assert fields == [
        "start.north_m",
        "altitude_m",
        "path.circle.radius_m",
        "path.circle.direction",
        "field.gamma_per_m",
        "field.vortex",
        "end.action",
        "end",
    ]


# --- syntax and structure -------------------------------------------------------------------------


def test_yaml_syntax_error_names_its_line(tmp_path):
    path = base_with(tmp_path, "  gamma_per_m: 0.4", "  gamma_per_m: [0.4")
    line = line_of(path, "speed_m_s")  # where the parser finds the unclosed list
    reported(path, line, "(syntax)", "YAML syntax error", f"line {line_of(path, 'gamma_per_m')}")


def test_tab_indentation_is_explained(tmp_path):
    path = base_with(tmp_path, "  speed_m_s: 2", "\tspeed_m_s: 2")
    reported(path, line_of(path, "speed_m_s"), "(syntax)", "tabs")


def test_top_level_must_be_a_mapping(tmp_path):
    path = write(tmp_path, "- start\n- path\n")
    reported(path, 1, "(top level)", "expected a mapping", "got a list")


def test_empty_file_is_reported(tmp_path):
    path = write(tmp_path, "# nothing yet\n")
    reported(path, 1, "(top level)", "empty")


def test_unreadable_mission_file_is_reported(tmp_path):
    reported(tmp_path / "absent.yaml", 1, "(file)", "cannot read")


def test_unknown_key_suggests_the_closest_known_key(tmp_path):
    path = base_with(tmp_path, "radius_m: 10", "radius: 10")
    reported(
        path, line_of(path, "radius: 10"), "path.circle.radius", "unknown key 'radius'", "did you mean 'radius_m'?"
    )
    path = base_with(tmp_path, "altitude_m: 10", "altitude_m: 10\naltitdue_m: 10")
    reported(path, line_of(path, "altitdue"), "altitdue_m", "did you mean 'altitude_m'?")


def test_duplicate_key_is_reported_with_both_lines(tmp_path):
    path = base_with(tmp_path, "altitude_m: 10", "altitude_m: 10\naltitude_m: 12")
    reported(
        path, line_of(path, "altitude_m: 12"), "altitude_m", "duplicate", f"line {line_of(path, 'altitude_m: 10')}"
    )


# --- types ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, new, marker, field, words",
    [
        ("altitude_m: 10", "altitude_m: ten", "altitude_m", "altitude_m", ["expected a number > 0", "'ten'"]),
        ("altitude_m: 10", 'altitude_m: "10"', "altitude_m", "altitude_m", ["quoted", "without quotes"]),
        ("  speed_m_s: 2", "  speed_m_s: true", "speed_m_s", "field.speed_m_s", ["expected a number", "boolean"]),
        (
            "  speed_m_s: 2",
            "  speed_m_s: 2\n  smooth_blend: 1",
            "smooth_blend",
            "field.smooth_blend",
            ["true or false"],
        ),
        ("{east_m: 40, north_m: 30}", "[40, 30]", "circle", "path.circle.centre", ["expected a mapping", "got a list"]),
        ("  time_s: 60", "  time_s: [60]", "time_s", "end.time_s", ["expected a number", "a list"]),
        ("  gamma_per_m: 0.4\n  speed_m_s: 2\n", "  - 0.4\n", "field:", "field", ["expected a mapping", "a list"]),
        ("name: base", "name: {first: base}", "name:", "name", ["expected text", "a mapping"]),
    ],
)
def test_wrong_types_are_reported(tmp_path, old, new, marker, field, words):
    path = base_with(tmp_path, old, new)
    reported(path, line_of(path, marker), field, *words)


# --- required fields ------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, field",
    [
        ("start: {east_m: 0, north_m: 0}\n", "start"),
        ("altitude_m: 10\n", "altitude_m"),
        ("path:\n  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}\n", "path"),
    ],
)
def test_missing_required_fields(tmp_path, old, field):
    path = base_with(tmp_path, old, "")
    reported(path, 1, field, f"required key '{field}' is missing")


def test_missing_nested_field_names_the_mapping_line(tmp_path):
    path = base_with(tmp_path, ", radius_m: 10}", "}")
    reported(path, line_of(path, "circle:"), "path.circle.radius_m", "required key 'radius_m' is missing", "> 0")


def test_path_must_be_exactly_one_shape(tmp_path):
    path = base_with(
        tmp_path, "radius_m: 10}\n", "radius_m: 10}\n  line: {point: {east_m: 0, north_m: 0}, heading_deg: 0}\n"
    )
    reported(path, line_of(path, "path:"), "path", "both circle and line", "exactly one")


# --- values out of range --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "old, new, field, words",
    [
        ("radius_m: 10", "radius_m: 0", "path.circle.radius_m", ["> 0", "got 0"]),
        ("radius_m: 10", "radius_m: .inf", "path.circle.radius_m", ["finite"]),
        ("speed_m_s: 2", "speed_m_s: -2", "field.speed_m_s", ["> 0", "got -2"]),
        ("speed_m_s: 2", "speed_m_s: .nan", "field.speed_m_s", ["finite"]),
        ("gamma_per_m: 0.4", "gamma_per_m: 0", "field.gamma_per_m", ["> 0"]),
        ("gamma_per_m: 0.4", "gamma_per_m: -.inf", "field.gamma_per_m", ["finite"]),
        ("altitude_m: 10", "altitude_m: 0", "altitude_m", ["> 0"]),
        ("altitude_m: 10", "altitude_m: -5", "altitude_m", ["> 0"]),
        ("speed_m_s: 2", "speed_m_s: 2\n  vortex: 2", "field.vortex", ["[0, 2)", "stagnation"]),
        ("speed_m_s: 2", "speed_m_s: 2\n  margin_m: -0.1", "field.margin_m", [">= 0"]),
    ],
)
def test_non_positive_or_non_finite_values_are_refused(tmp_path, old, new, field, words):
    path = base_with(tmp_path, old, new)
    key = field.rsplit(".", 1)[-1]
    reported(path, line_of(path, key + ":"), field, *words)


@pytest.mark.parametrize(
    "text, field, words",
    [
        ("limits: {angle_max_deg: 85}", "limits.angle_max_deg", ["[5, 80]"]),
        ("control: {rate_hz: 2}", "control.rate_hz", ["[5, 400]"]),
        ("control: {k2_per_s: 0}", "control.k2_per_s", ["> 0", "1/s"]),
        ("limits: {fence: {radius_m: 0}}", "limits.fence.radius_m", ["> 0"]),
        ("start: {lat_deg: 91, lon_deg: 0}", "start.lat_deg", ["[-90, 90]"]),
        ("start: {lat_deg: 0, lon_deg: 181}", "start.lon_deg", ["[-180, 180]"]),
    ],
)
def test_limits_of_other_values(tmp_path, text, field, words):
    key = text.split(":")[0]
    lines = [line for line in BASE.splitlines() if not line.startswith(key + ":")]
    path = write(tmp_path, "home: {lat_deg: 0, lon_deg: 0}\n" + "\n".join(lines) + "\n" + text + "\n")
    reported(path, line_of(path, text), field, *words)


@pytest.mark.parametrize(
    "old, new, field, allowed",
    [
        (
            "radius_m: 10}",
            "radius_m: 10, direction: anticlockwise}",
            "path.circle.direction",
            "counter-clockwise | clockwise",
        ),
        ("speed_m_s: 2", "speed_m_s: 2\n  variant: improved", "field.variant", "default | published"),
        ("time_s: 60", "time_s: 60\n  action: loiter", "end.action", "hold | land | return"),
        ("end:", "control: {saturators: 2}\nend:", "control.saturators", "3 | 4"),
        ("end:", "control: {saturators: 3.5}\nend:", "control.saturators", "3 | 4"),
    ],
)
def test_bad_enumerations_list_what_is_allowed(tmp_path, old, new, field, allowed):
    path = base_with(tmp_path, old, new)
    key = field.rsplit(".", 1)[-1]
    reported(path, line_of(path, key + ":"), field, "must be one of", allowed)


# --- positions ------------------------------------------------------------------------------------


def test_position_with_both_kinds_of_coordinate(tmp_path):
    path = base_with(
        tmp_path, "start: {east_m: 0, north_m: 0}", "start: {east_m: 0, north_m: 0, lat_deg: 1, lon_deg: 2}"
    )
    reported(path, line_of(path, "start:"), "start", "mixes", "not both")


def test_position_with_no_coordinates(tmp_path):
    path = base_with(tmp_path, "start: {east_m: 0, north_m: 0}", "start: {}")
    reported(path, line_of(path, "start:"), "start", "no coordinates", "{east_m, north_m}", "{lat_deg, lon_deg}")


def test_position_with_half_a_coordinate_pair(tmp_path):
    path = base_with(tmp_path, "{east_m: 40, north_m: 30}", "{lat_deg: 1}")
    reported(path, line_of(path, "circle:"), "path.circle.centre.lon_deg", "required key 'lon_deg' is missing")


def test_geodetic_position_needs_home(tmp_path):
    path = base_with(tmp_path, "start: {east_m: 0, north_m: 0}", "start: {lat_deg: 19.5, lon_deg: -99.1}")
    reported(path, line_of(path, "start:"), "start", "needs a home", "home:")


# --- obstacle files -------------------------------------------------------------------------------


def test_missing_obstacle_file_is_reported_where_it_is_named(tmp_path):
    path = base_with(tmp_path, "end:", "obstacles: nowhere.yaml\nend:")
    reported(path, line_of(path, "obstacles:"), "obstacles", "cannot read the obstacle file", "nowhere.yaml")


def test_unreadable_obstacle_file_is_reported(tmp_path):
    (tmp_path / "a_directory.yaml").mkdir()
    path = base_with(tmp_path, "end:", "obstacles: a_directory.yaml\nend:")
    reported(path, line_of(path, "obstacles:"), "obstacles", "cannot read the obstacle file")


def test_problems_inside_an_obstacle_file_name_that_file_and_its_lines(tmp_path):
    obstacles = write(
        tmp_path,
        """\
        obstacles:
          - {name: A, centre: {east_m: 10, north_m: 11}, radius_m: 2}
          - {name: B, centre: {east_m: 18, north_m: 10}, radius: 2}
          - {name: C, centre: {lat_deg: 19.5, lon_deg: -99.1}, radius_m: 2}
        """,
        "obs.yaml",
    )
    path = base_with(tmp_path, "end:", "obstacles: obs.yaml\nend:")
    reported(path, 3, "obstacles[1].radius", "did you mean 'radius_m'?", file=obstacles)
    reported(path, 3, "obstacles[1].radius_m", "missing", file=obstacles)
    reported(path, 4, "obstacles[2].centre", "needs a home", file=obstacles)


def test_obstacle_file_must_be_a_mapping_with_obstacles(tmp_path):
    obstacles = write(tmp_path, "- {centre: {east_m: 1, north_m: 1}, radius_m: 1}\n", "obs.yaml")
    reported(obstacles, 1, "(top level)", "expected a mapping", file=obstacles, loader=load_obstacles)
    obstacles = write(tmp_path, "description: none\n", "obs.yaml")
    reported(obstacles, 1, "obstacles", "required key 'obstacles' is missing", file=obstacles, loader=load_obstacles)


def test_obstacle_file_syntax_error_names_the_obstacle_file(tmp_path):
    obstacles = write(tmp_path, "obstacles:\n  - {centre: {east_m: 1, north_m: 1}, radius_m: 1\n", "obs.yaml")
    path = base_with(tmp_path, "end:", "obstacles: obs.yaml\nend:")
    err = errors(path)
    assert str(err).startswith(f"{obstacles}:3: (syntax): YAML syntax error")


def test_duplicate_obstacle_names_are_refused(tmp_path):
    obstacles = write(
        tmp_path,
        """\
        obstacles:
          - {name: A, centre: {east_m: 10, north_m: 11}, radius_m: 1}
          - {name: A, centre: {east_m: 20, north_m: 11}, radius_m: 1}
        """,
        "obs.yaml",
    )
    reported(obstacles, 3, "obstacles[1].name", "duplicate obstacle name 'A'", "line 2", loader=load_obstacles)


def test_obstacle_file_home_needs_a_mission_home(tmp_path):
    obstacles = write(tmp_path, "home: {lat_deg: 1, lon_deg: 2}\nobstacles: []\n", "obs.yaml")
    path = base_with(tmp_path, "end:", "obstacles: obs.yaml\nend:")
    reported(path, 1, "home", "mission has none", file=obstacles)


# --- the mission as a whole -----------------------------------------------------------------------


def inline_obstacle(east: float, north: float, radius: float, name: str = "X") -> str:
    return f"obstacles:\n  - {{name: {name}, centre: {{east_m: {east}, north_m: {north}}}, radius_m: {radius}}}\nend:"


def inline_obstacles(*items: tuple[str, float, float, float]) -> str:
    """An inline obstacle list of (name, east, north, radius), followed by ``end:`` (for base_with)."""
    rows = "".join(
        f"  - {{name: {n}, centre: {{east_m: {e}, north_m: {no}}}, radius_m: {r}}}\n" for n, e, no, r in items
    )
    return "obstacles:\n" + rows + "end:"


def near_mission(tmp_path: Path, *obstacles, start=(0, 0), extra: str = "", name: str = "near.yaml"):
    """A mission for short flights: from ``start`` to the circle of centre (10, 0) m, radius 5 m (its
    nearest point 5 m east of the origin), flown counter-clockwise at 2 m/s."""
    text = (
        f"start: {{east_m: {start[0]}, north_m: {start[1]}}}\naltitude_m: 10\n"
        "path:\n  circle: {centre: {east_m: 10, north_m: 0}, radius_m: 5}\n" + extra + inline_obstacles(*obstacles)
        + "\n  time_s: 60\n"
    )
    return load_mission(write(tmp_path, text, name))


def fly_clear(mission, seconds: float = 20.0) -> np.ndarray:
    """Fly the mission offline (autopilot fidelity): assert that it never touches an obstacle and
    comes within 0.5 m of the path; return the path error (m) of every sample."""
    from companion.app.simulate import SimulationSetup, simulate

    result = simulate(mission, SimulationSetup(fidelity="autopilot", duration_s=seconds))
    assert not result.report["collided"] and result.report["min_clearance_m"] > 0.0, result.report
    path_error = np.asarray(result.columns["path_error_m"])
    assert path_error.min() < 0.5, f"never within 0.5 m of the path: {result.report}"
    return path_error


def test_start_inside_an_obstacle(tmp_path):
    path = base_with(tmp_path, "end:", inline_obstacle(1, 1, 1.5))
    reported(path, line_of(path, "start:"), "start", "inside obstacles[0] 'X'", "1.41 m from its centre")


def test_start_inside_the_failsafe_clearance(tmp_path):
    # 2.5 m from the centre: outside the radius 2, inside radius + min_clearance_m 1.
    path = base_with(tmp_path, "end:", "limits: {min_clearance_m: 1}\n" + inline_obstacle(2.5, 0, 2))
    reported(
        path,
        line_of(path, "start:"),
        "start",
        f"inside obstacles[0] 'X' ({path}:{line_of(path, 'name: X')})",
        "radius 2 m + limits.min_clearance_m 1 m = 3 m",
    )


def test_start_inside_the_field_margin_is_flown_out_of(tmp_path):
    # 2.5 m from the centre: outside the radius 2, inside the field's radius 2 + margin 1.
    assert load_mission(base_with(tmp_path, "end:", "  margin_m: 1\n" + inline_obstacle(2.5, 0, 2))).obstacles
    # 0.1 m from the wall, inside the default margin of 0.5 m, the obstacle between the start and the path.
    mission = near_mission(tmp_path, ("X", 2.1, 0, 2))
    assert mission.obstacles[0].clearance_m(mission.start_enu_m) == pytest.approx(0.1)
    fly_clear(mission)


def test_start_at_the_circle_centre(tmp_path):
    path = base_with(tmp_path, "start: {east_m: 0, north_m: 0}", "start: {east_m: 40, north_m: 30}")
    reported(path, line_of(path, "start:"), "start", "circle's centre", "undefined")


def test_circle_path_through_an_obstacle_is_flown_round(tmp_path):
    # The circle (40, 30) r 10 passes 1 m from (40, 19), and 0.2 m inside the field margin of (40, 17.8).
    assert load_mission(base_with(tmp_path, "end:", inline_obstacle(40, 19, 2))).obstacles
    assert load_mission(base_with(tmp_path, "end:", "  margin_m: 0.5\n" + inline_obstacle(40, 17.8, 2))).obstacles
    # Half a lap after the nearest point of the circle, an obstacle sits on the path: the vehicle
    # leaves the path round it (field radius 2.5 m) and rejoins it.
    mission = near_mission(tmp_path, ("X", 15, 0, 1.5))
    path_error = fly_clear(mission, seconds=30.0)
    passing = int(np.argmax(path_error[len(path_error) // 4 :])) + len(path_error) // 4
    assert path_error[passing] > 1.5
    assert path_error[passing:].min() < 0.5


def test_line_path_through_an_obstacle_loads(tmp_path):
    path = base_with(
        tmp_path,
        "  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
        "  line: {point: {east_m: 0, north_m: 10}, heading_deg: 90}",
    )
    path = write(tmp_path, path.read_text().replace("end:", inline_obstacle(20, 11, 2)))
    assert load_mission(path).obstacles[0].centre_enu_m == (20.0, 11.0)


def test_min_clearance_keeps_the_start_not_the_path_away(tmp_path):
    # The path passes 2 m from the centre, inside radius 1 + min_clearance_m 1.5: flown round.
    path = base_with(tmp_path, "end:", "limits: {min_clearance_m: 1.5}\n" + inline_obstacle(40, 18, 1))
    assert load_mission(path).limits.min_clearance_m == 1.5


def test_overlapping_obstacles_are_one_body(tmp_path):
    mission = load_mission(
        base_with(
            tmp_path, "end:", inline_obstacles(("A", 10, 0, 2), ("B", 13, 0, 1.5), ("C", 30, 5, 1))
        )
    )
    assert [b.members for b in mission.velocity_field().bodies] == [(0, 1), (2,)]
    # Two overlapping obstacles on the approach, flown round as one.
    mission = near_mission(tmp_path, ("A", 3, 0.5, 1), ("B", 4, -0.5, 1))
    assert [b.members for b in mission.velocity_field().bodies] == [(0, 1)]
    fly_clear(mission)


def test_obstacles_overlapping_only_through_the_margin_load(tmp_path):
    # 0.5 m apart: their field discs overlap with a margin of 0.3 m, and are one body.
    obstacles = inline_obstacles(("A", 10, 0, 1.5), ("B", 13.5, 0, 1.5))
    assert load_mission(base_with(tmp_path, "end:", "  margin_m: 0\n" + obstacles, "apart.yaml")).obstacles
    mission = load_mission(base_with(tmp_path, "end:", "  margin_m: 0.3\n" + obstacles))
    assert [b.members for b in mission.velocity_field().bodies] == [(0, 1)]


def test_overlapping_obstacles_in_an_obstacle_file_alone_load(tmp_path):
    obstacles = write(
        tmp_path,
        """\
        obstacles:
          - {name: A, centre: {east_m: 0, north_m: 0}, radius_m: 2}
          - {name: B, centre: {east_m: 1, north_m: 1}, radius_m: 2}
        """,
        "obs.yaml",
    )
    assert [o.name for o in load_obstacles(obstacles)] == ["A", "B"]


def test_circle_wholly_inside_an_obstacle(tmp_path):
    path = base_with(tmp_path, "end:", inline_obstacle(40, 30, 12))
    reported(
        path,
        line_of(path, "circle:"),
        "path.circle",
        "lies wholly inside obstacles",
        f"obstacles[0] 'X' ({path}:{line_of(path, 'name: X')})",
    )


def test_circle_wholly_inside_two_obstacles(tmp_path):
    # Each of the two covers half of the circle of radius 2; together they cover all of it.
    path = write(
        tmp_path,
        BASE.replace("radius_m: 10", "radius_m: 2").replace("  speed_m_s: 2\n", "  speed_m_s: 2\n  margin_m: 0.5\n").replace(
            "end:", inline_obstacles(("A", 39, 30, 2.5), ("B", 41, 30, 2.5), ("C", 20, 0, 1))
        ),
    )
    text = reported(path, line_of(path, "circle:"), "path.circle", "wholly inside obstacles")
    assert f"obstacles[0] 'A' ({path}:{line_of(path, 'name: A')})" in text
    assert f"obstacles[1] 'B' ({path}:{line_of(path, 'name: B')})" in text and "'C'" not in text
    # With B moved off, part of the circle is free: flown round A.
    moved = path.read_text().replace("east_m: 41, north_m: 30", "east_m: 41, north_m: 10")
    assert load_mission(write(tmp_path, moved, "ok.yaml"))


def test_line_flown_wholly_inside_an_obstacle(tmp_path):
    # 5 s at 2 m/s from the foot of the start (0, 10): the stretch from (0, 10) to (10, 10).
    path = base_with(
        tmp_path,
        "  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
        "  line: {point: {east_m: 0, north_m: 10}, heading_deg: 90}",
    )
    text = path.read_text().replace("time_s: 60", "time_s: 5").replace("end:", inline_obstacle(5, 10, 6))
    path = write(tmp_path, text)
    reported(path, line_of(path, "line:"), "path.line", "wholly inside obstacles", "flown in end.time_s (5 s)")


def test_circle_wholly_inside_a_merged_body(tmp_path):
    # A and B, 0.8 m apart, their field discs (radius 3 m) overlapping, are flown round as one: the
    # convex hull of the two discs; the circle path lies inside it, clear of both obstacles.
    circle = BASE.replace("{east_m: 40, north_m: 30}, radius_m: 10", "{east_m: 40, north_m: 31.5}, radius_m: 0.8")
    path = write(
        tmp_path,
        circle.replace("speed_m_s: 2", "speed_m_s: 1.4").replace(
            "end:", inline_obstacles(("A", 37.6, 30, 2), ("B", 42.4, 30, 2))
        ),
    )
    text = reported(path, line_of(path, "circle:"), "path.circle", "wholly inside the body of", "flown round as one")
    a, b = line_of(path, "name: A"), line_of(path, "name: B")
    assert f"obstacles[0] 'A' ({path}:{a}) and obstacles[1] 'B' ({path}:{b})" in text
    assert "the convex hull of their field discs" in text and "wholly inside obstacles" not in text
    # raised 1 m, the circle leaves the hull (its top is 3 m above the centres): accepted
    assert load_mission(write(tmp_path, path.read_text().replace("north_m: 31.5", "north_m: 32.5"), "ok.yaml"))


def test_circle_wholly_inside_an_obstacle_field_disc(tmp_path):
    # Radius 1.2 m + margin 0.5 m = 1.7 m round the centre of a circle of radius 1.45 m.
    path = write(
        tmp_path,
        BASE.replace("radius_m: 10", "radius_m: 1.45").replace("  speed_m_s: 2\n", "  speed_m_s: 2\n  margin_m: 0.5\n").replace(
            "end:", inline_obstacle(40, 30, 1.2)
        ),
    )
    reported(path, line_of(path, "circle:"), "path.circle", "wholly inside the field disc of obstacles[0] 'X'", "1.7 m")
    # The published field has no margin: the circle is clear of the obstacle's disc.
    text = path.read_text().replace("  margin_m: 0.5\n", "  variant: published\n")
    published = write(tmp_path, text, "p.yaml")
    assert load_mission(published).obstacles


def test_start_inside_a_merged_body_is_flown_out_of(tmp_path):
    # A and B, 0.8 m apart, their field discs (radius 1.5 m) overlapping, are one body, a circle of
    # radius 2.9 m about the origin; the start is inside it, west of the gap, outside both discs.
    mission = near_mission(tmp_path, ("A", 0, 1.4, 1), ("B", 0, -1.4, 1), start=(-2.0, 0))
    (body,) = mission.velocity_field().bodies
    assert body.members == (0, 1) and math.dist(body.centre_enu_m, mission.start_enu_m) < body.radius_m
    # the braking stays low for a metre after the hull's bend: within 0.5 m of the path from 20.0 s
    fly_clear(mission, seconds=25.0)


def test_speed_above_the_speed_limit(tmp_path):
    path = base_with(tmp_path, "end:", "limits: {speed_max_m_s: 1.5}\nend:")
    reported(path, line_of(path, "speed_m_s"), "field.speed_m_s", "2 m/s is above limits.speed_max_m_s = 1.5 m/s")


def test_circle_too_tight_for_the_lean_limit(tmp_path):
    # 3^2 / 2 = 4.5 m/s^2 > 0.5 g tan(30 deg) = 2.83 m/s^2.
    path = write(tmp_path, BASE.replace("radius_m: 10", "radius_m: 2").replace("speed_m_s: 2", "speed_m_s: 3"))
    limit = 0.5 * G_M_S2 * math.tan(math.radians(30))
    text = reported(
        path,
        line_of(path, "radius_m"),
        "path.circle.radius_m",
        "Kv^2/R = 3^2/2 = 4.5 m/s^2",
        "0.5 g tan",
        f"{limit:.3g}",
    )
    assert f"field.speed_m_s to <= {math.floor(math.sqrt(limit * 2) * 100) / 100:g}" in text
    assert "radius_m >= 3.18" in text and "limits.angle_max_deg" in text


def test_small_obstacles_load(tmp_path):
    # 2^2 / (0.5 + 0.5) = 4 m/s^2 > 0.5 g tan(30 deg) = 2.83 m/s^2: tighter than the lean limit
    # allows at 2 m/s; the field adapts (describe_layout says how).
    assert load_mission(base_with(tmp_path, "end:", "  margin_m: 0.5\n" + inline_obstacle(20, 5, 0.5))).obstacles
    pole = load_mission(base_with(tmp_path, "end:", inline_obstacle(20, 5, 0.1), "pole.yaml"))
    assert pole.obstacles[0].radius_m == 0.1
    for radius in (0.05, 0):
        path = base_with(tmp_path, "end:", inline_obstacle(20, 5, radius), "thin.yaml")
        reported(path, line_of(path, "name: X"), "obstacles[0].radius_m", ">= 0.1")
    # A pole of radius 0.2 m head on across the approach.
    fly_clear(near_mission(tmp_path, ("P", 2.5, 0, 0.2)))


def test_published_variant_accepts_the_same_layouts(tmp_path):
    obstacles = inline_obstacles(("A", 10, 0, 2), ("B", 13, 0, 1.5), ("P", 20, 5, 0.1), ("X", 40, 19, 2))
    mission = load_mission(base_with(tmp_path, "end:", "  variant: published\n" + obstacles))
    bodies = mission.velocity_field().bodies
    assert [b.members for b in bodies] == [(0,), (1,), (2,), (3,)]
    assert [b.radius_m for b in bodies] == [2.0, 1.5, 0.1, 2.0]  # exactly as published: no margin, no floor
    # The circle itself must still be flyable at the lean limit: 3^2 / 2 = 4.5 m/s^2 > 2.83 m/s^2.
    tight = BASE.replace("radius_m: 10", "radius_m: 2").replace("speed_m_s: 2", "speed_m_s: 3\n  variant: published")
    path = write(tmp_path, tight, "tight.yaml")
    reported(path, line_of(path, "radius_m"), "path.circle.radius_m", "too tight for the lean limit")


def test_a_speed_near_the_float_range_is_reported_not_overflowed(tmp_path):
    path = base_with(tmp_path, "  speed_m_s: 2", "  speed_m_s: 1.5e300")  # Kv^2 overflows to inf
    reported(path, line_of(path, "speed_m_s"), "field.speed_m_s", "above limits.speed_max_m_s")
    line = reported(path, line_of(path, "radius_m"), "path.circle.radius_m", "too tight", "lower field.speed_m_s")
    assert "make radius_m" not in line  # no radius is wide enough


@pytest.mark.parametrize("old, new, field", [
    ("radius_m: 10}", "radius_m: 1e300}", "path.circle"),  # 2 pi R / 5 cm: more points than numpy can hold
    ("  time_s: 60", "  time_s: 1e300", "end.time_s"),  # a line flown for 1e300 s at 1e300 m/s: an infinite stretch
])
def test_a_path_of_any_length_is_checked_with_a_bounded_number_of_points(tmp_path, old, new, field):
    text = BASE.replace(old, new)
    if field == "end.time_s":
        text = text.replace("circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
                            "line: {point: {east_m: 40, north_m: 30}, heading_deg: 45}").replace(
                            "speed_m_s: 2", "speed_m_s: 1e300")
    path = write(tmp_path, text)
    reported(path, line_of(path, new.strip()), field, "outside the fence")


def test_a_larger_lean_limit_allows_the_tighter_turn(tmp_path):
    path = write(
        tmp_path,
        BASE.replace("radius_m: 10", "radius_m: 2").replace("speed_m_s: 2", "speed_m_s: 3")
        + "limits: {angle_max_deg: 45}\n",
    )
    assert load_mission(path).path.radius_m == 2.0  # 4.5 m/s^2 <= 0.5 g tan(45 deg) = 4.9


def test_end_with_neither_laps_nor_time(tmp_path):
    path = base_with(tmp_path, "  time_s: 60", "  action: land")
    reported(path, line_of(path, "end:"), "end", "neither laps nor time_s")


def test_laps_need_a_circle(tmp_path):
    path = base_with(
        tmp_path,
        "  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
        "  line: {point: {east_m: 0, north_m: 0}, heading_deg: 0}",
    )
    path = write(tmp_path, path.read_text().replace("time_s: 60", "time_s: 60\n  laps: 1"))
    reported(path, line_of(path, "laps"), "end.laps", "a line path ends by time_s")


def test_start_outside_the_fence(tmp_path):
    path = base_with(tmp_path, "start: {east_m: 0, north_m: 0}", "start: {east_m: 200, north_m: 0}")
    reported(path, line_of(path, "start:"), "start", "200 m from home", "limits.fence.radius_m = 150 m")


def test_circle_outside_the_fence(tmp_path):
    path = base_with(tmp_path, "end:", "limits: {fence: {radius_m: 55}}\nend:")
    reported(path, line_of(path, "circle:"), "path.circle", "reaches 60 m from home", "limits.fence.radius_m = 55 m")


def test_line_flown_past_the_fence(tmp_path):
    path = base_with(
        tmp_path,
        "  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
        "  line: {point: {east_m: 0, north_m: 0}, heading_deg: 90}",
    )
    # 60 s at 2 m/s due east: 120 m, inside 150; 100 s: 200 m, outside; the fence is reached at 75 s.
    assert load_mission(path).path.heading_enu_rad == pytest.approx(0.0)
    path = write(tmp_path, path.read_text().replace("time_s: 60", "time_s: 100"))
    reported(path, line_of(path, "time_s"), "end.time_s", "200 m from home", "end by 75 s")


def test_obstacle_outside_the_fence(tmp_path):
    path = base_with(tmp_path, "end:", inline_obstacle(149, 0, 2))
    reported(path, line_of(path, "name: X"), "obstacles[0]", "151 m from home", "fence")


def test_altitude_above_the_fence_ceiling(tmp_path):
    path = base_with(tmp_path, "altitude_m: 10", "altitude_m: 70")
    reported(path, line_of(path, "altitude_m"), "altitude_m", "70 m is not below the fence ceiling", "60 m")


# --- no input escapes as anything but a MissionError ----------------------------------------------

GARBAGE = [
    "",
    "[]",
    "{}",
    "null",
    "-1",
    "0",
    "x",
    '"1"',
    "1e999",
    "9" * 400,
    "!!binary aGk=",
    "!custom 3",
    "2001-01-01",
    "*undefined",
    "[1, {a: 2}]",
    "yes",
    "{east_m: 1, north_m: 2}",
    ".nan",
    "'",
    "@",
]


@pytest.mark.parametrize("garbage", GARBAGE)
def test_any_corrupted_value_gives_a_mission_or_a_mission_error(tmp_path, garbage):
    lines = FULL.splitlines()
    for i, line in enumerate(lines):
        if ": " not in line:
            continue
        key = line.split(": ", 1)[0]
        text = "\n".join(lines[:i] + [f"{key}: {garbage}"] + lines[i + 1 :]) + "\n"
        path = write(tmp_path, text)
        try:
            load_mission(path)
        except MissionError as err:
            assert err.problems
            for problem in err.problems:
                assert problem.file == str(path)
                assert 1 <= problem.line <= len(lines) + 1
                assert problem.field and problem.message


# --- observer and vehicle sections ----------------------------------------------------------------


def test_observer_and_vehicle_sections_load(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text(
        "start: {east_m: 0, north_m: 0}\naltitude_m: 10\n"
        "path: {circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}}\n"
        "control: {observer_bandwidth_rad_s: 0}\n"
        "vehicle: {mass_kg: 1.2, inertia_kg_m2: [0.01, 0.02, 0.03], drag_per_s: 0.3, drag_quadratic_per_m: 0.02}\n"
    )
    m = load_mission(f)
    assert m.observer_bandwidth_rad_s == 0.0
    assert m.vehicle.mass_kg == 1.2 and m.vehicle.inertia_kg_m2 == (0.01, 0.02, 0.03)
    cfg = m.controller_config("attitude")
    assert cfg.vehicle.drag_per_s == 0.3 and cfg.observer_bandwidth_rad_s == 0.0


def test_vehicle_inertia_must_be_three_numbers(tmp_path):
    f = tmp_path / "m.yaml"
    f.write_text(
        "start: {east_m: 0, north_m: 0}\naltitude_m: 10\n"
        "path: {circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}}\n"
        "vehicle:\n  inertia_kg_m2: [0.01, 0.02]\n  drag_per_s: -1\n"
    )
    with pytest.raises(MissionError) as e:
        load_mission(f)
    text = str(e.value)
    assert "m.yaml:5: vehicle.inertia_kg_m2: expected a list of 3 numbers" in text
    assert "m.yaml:6: vehicle.drag_per_s" in text


# --- what the field does with the layout ----------------------------------------------------------


def test_describe_layout_names_bodies_tight_obstacles_braking_and_the_path(tmp_path):
    from companion.mission.layout import describe_layout

    # A and B overlap on the approach; P, a pole, stands on the circle; Q is clear of everything.
    mission = near_mission(tmp_path, ("A", 3, 0.5, 1), ("B", 4, -0.5, 1), ("P", 15, 0, 0.2), ("Q", 10, 12, 2))
    mission = dataclasses.replace(mission, field_options=FieldOptions(vortex=1.5, margin_m=0.5, merge_gap_m=0.0, brake_gain_per_s=0.7))
    lines = describe_layout(mission)
    text = "\n".join(lines)
    assert lines[0].startswith("field: adapted to the layout") and "field.brake_gain_per_s = 0.7 1/s" in lines[0]
    assert "body 1: obstacles[0] 'A' and obstacles[1] 'B', flown round as one" in text
    assert "body 2: obstacles[2] 'P', field radius 0.7 m centred (15, 0)" in text
    assert "body 3: obstacles[3] 'Q', field radius 2.5 m centred (10, 12)" in text
    tight = [line for line in lines if "tighter than a turn" in line]
    assert [line.split(":")[0] for line in tight] == ["obstacles[2] 'P'"]
    assert tight[0].startswith("obstacles[2] 'P': field radius 0.2 + field.margin_m 0.5 = 0.7 m, tighter than a turn at 2 m/s allows (Kv^2/R = 5.71 m/s^2 > a = 2.83 m/s^2")
    assert tight[0].endswith("the speed slows round it, to about sqrt(a R) = 1.41 m/s")
    on_path = [line for line in lines if line.startswith("on the path")]
    assert [line.split(":")[1].strip().split(" (")[0] for line in on_path] == ["body 1", "body 2"]
    assert on_path[1].endswith(
        "passes 0 m from its centre, inside its field radius 0.7 m; the vehicle leaves the path round it and rejoins it"
    )


def test_a_mission_changed_in_flight_keeps_the_senses_flown_and_does_not_follow_the_route(monkeypatch):
    """A change in flight (an edit, the fence, a DO_ORBIT) keeps each unchanged obstacle's sense as
    flown, the route's included, gives a moved one the attractive field's, keeps an obstacle's own
    sense, and never follows the route again (it would run in the control loop); a mission with
    followed obstacles does not follow it either, so their first report changes no sense."""
    import companion.mission.model as model_mod

    flown = load_mission(Path(__file__).parent / "data" / "long_way" / "flight_00747.yaml")
    flown_senses = [o.sense for o in flown.velocity_field().obstacles]
    assert flown_senses != [0] * len(flown_senses)  # the route set some
    calls = []
    monkeypatch.setattr(model_mod, "plan_senses", lambda *a: calls.append(a) or a[0])
    moved = dataclasses.replace(flown.obstacles[5], centre_enu_m=(8.5, -24.0))
    changed = dataclasses.replace(flown, obstacles=flown.obstacles[:5] + (moved,)).changed_in_flight(flown)
    assert not changed.route_senses
    assert [o.sense for o in changed.obstacles] == flown_senses[:5] + [0]
    assert [o.sense for o in changed.velocity_field().obstacles] == flown_senses[:5] + [0]
    again = dataclasses.replace(changed, name="again").changed_in_flight(changed)
    assert [o.sense for o in again.obstacles] == flown_senses[:5] + [0]
    own = dataclasses.replace(flown.obstacles[0], sense=-1)
    assert dataclasses.replace(flown, obstacles=(own,) + flown.obstacles[1:]).changed_in_flight(flown).obstacles[0].sense == -1
    follows = dataclasses.replace(flown, followed=(Obstacle((90.0, 90.0), 1.0, "f", follow=Follow(system_id=2)),))
    assert all(o.sense == 0 for o in follows.velocity_field().obstacles)
    assert calls == []
    dataclasses.replace(flown, name="fresh").velocity_field()  # a mission flown from its start does follow it
    assert len(calls) == 1


def test_describe_layout_says_which_way_the_field_turns_round_each_body_and_which_the_route_chose():
    """A campaign layout whose route turns two merged bodies the other way (tests/data/long_way):
    their lines say so; a body whose sense the attractive field chose, or an obstacle gives, says
    only which way."""
    from companion.mission.layout import describe_layout

    mission = load_mission(Path(__file__).parent / "data" / "long_way" / "flight_00747.yaml")
    bodies = [line for line in describe_layout(mission) if line.startswith("body ")]
    route = " (for the route from the start: the other way, the ideal route crawls round it for 10 s or more longer)"
    assert bodies[0].startswith("body 1: obstacles[0] 'o1' and obstacles[4] 'o5'")
    assert bodies[0].endswith("; the field turns round it counter-clockwise" + route)
    assert bodies[1].startswith("body 2: obstacles[1] 'o2', obstacles[2] 'o3' and obstacles[3] 'o4'")
    assert bodies[1].endswith("; the field turns round it clockwise" + route)
    assert bodies[2].endswith("; the field turns round it counter-clockwise")
    given = dataclasses.replace(mission, obstacles=tuple(dataclasses.replace(o, sense=-1) for o in mission.obstacles))
    assert all(line.endswith("; the field turns round it clockwise") for line in describe_layout(given) if line.startswith("body "))


def test_describe_layout_of_the_published_field_and_of_no_obstacles(tmp_path):
    from companion.mission.layout import describe_layout

    mission = near_mission(tmp_path, ("P", 15, 0, 0.2), ("Q", 10, 12, 2), extra="field: {variant: published}\n")
    lines = describe_layout(mission)
    assert lines[0].startswith("field: the published variant, not adapted")
    assert [line.split(":")[0] for line in lines if "tighter than a turn" in line] == ["obstacles[0] 'P'"]
    assert not any("slows round it" in line for line in lines)
    assert "on the path: body 1 (obstacles[0] 'P')" in "\n".join(lines)
    assert describe_layout(load_mission(MISSIONS / "paper_circle.yaml"))[1:] == ["obstacles: none"]
    shipped = describe_layout(load_mission(MISSIONS / "paper_obstacles.yaml"))
    assert shipped[-1] == "on the path: nothing (the path is clear of every body's field disc)"
    # The default variant's field as it stands: one line per body it flies round.
    mission = near_mission(tmp_path, ("A", 3, 0.5, 1), ("B", 4, -0.5, 1), ("P", 15, 0, 0.2), name="d.yaml")
    bodies = mission.velocity_field().bodies
    assert [b.members for b in bodies][0] == (0, 1)  # overlapping: one body in any case
    lines = describe_layout(mission)
    assert len([line for line in lines if line.startswith("body ")]) == len(bodies)
    assert f"on the path: body {len(bodies)} (obstacles[2] 'P')" in "\n".join(lines)


def test_check_command_prints_the_layout(tmp_path, capsys):
    from companion.app.cli import main

    from companion.mission.layout import describe_layout

    mission = near_mission(tmp_path, ("A", 3, 0.5, 1), ("B", 4, -0.5, 1), ("P", 15, 0, 0.2))
    assert main(["check", str(tmp_path / "near.yaml")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"{tmp_path / 'near.yaml'}: ok")
    assert out[1:] == ["  " + line for line in describe_layout(mission)]
    assert out[2].startswith("  body 1: obstacles[0] 'A' and obstacles[1] 'B', flown round as one")
