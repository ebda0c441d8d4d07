"""Missions from YAML: the shipped missions load, a valid file becomes the Mission it says, and every
kind of bad input is refused with the file, the line and the field named."""

from __future__ import annotations

import math
import re
import textwrap
from pathlib import Path

import numpy as np
import pytest

from companion.core.control import G_M_S2, HoldGains, ReferenceLimits, SaturationGains
from companion.core.field import CirclePath, FieldOptions, LinePath, Obstacle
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


@pytest.mark.parametrize("name", ["paper_circle", "paper_obstacles", "paper_experiment", "example_geodetic"])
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


def test_start_inside_an_obstacle(tmp_path):
    path = base_with(tmp_path, "end:", inline_obstacle(1, 1, 1.5))
    reported(path, line_of(path, "start:"), "start", "inside obstacles[0] 'X'", "1.41 m from its centre")


def test_start_inside_an_obstacle_margin(tmp_path):
    # 2.5 m from the centre: outside the radius 2, inside radius + margin 1.
    path = base_with(tmp_path, "end:", "  margin_m: 1\n" + inline_obstacle(2.5, 0, 2))
    reported(path, line_of(path, "start:"), "start", "inside", "field.margin_m", "3 m")


def test_start_at_the_circle_centre(tmp_path):
    path = base_with(tmp_path, "start: {east_m: 0, north_m: 0}", "start: {east_m: 40, north_m: 30}")
    reported(path, line_of(path, "start:"), "start", "circle's centre", "undefined")


def test_circle_path_passing_inside_an_obstacle(tmp_path):
    # The circle (40, 30) r 10 passes 1 m from (40, 19).
    path = base_with(tmp_path, "end:", inline_obstacle(40, 19, 2))
    line = line_of(path, "name: X")
    text = reported(
        path,
        line,
        "obstacles[0]",
        "circle path",
        f"{path}:{line_of(path, 'circle:')}",
        "1 m from this obstacle's centre",
    )
    assert "radius 2 m + field.margin_m 0.5 m = 2.5 m" in text  # the default field's margin


def test_circle_path_inside_an_obstacle_margin(tmp_path):
    path = base_with(tmp_path, "end:", "  margin_m: 0.5\n" + inline_obstacle(40, 17.8, 2))
    reported(
        path, line_of(path, "name: X"), "obstacles[0]", "circle path", "passes 2.2 m", "field.margin_m 0.5 m = 2.5 m"
    )


def test_line_path_passing_inside_an_obstacle(tmp_path):
    path = base_with(
        tmp_path,
        "  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
        "  line: {point: {east_m: 0, north_m: 10}, heading_deg: 90}",
    )
    path = write(tmp_path, path.read_text().replace("end:", inline_obstacle(20, 11, 2)))
    reported(path, line_of(path, "name: X"), "obstacles[0]", "line path", "1 m from this obstacle's centre")


def test_min_clearance_widens_the_keep_out(tmp_path):
    path = base_with(tmp_path, "end:", "limits: {min_clearance_m: 1.5}\n" + inline_obstacle(40, 18, 1))
    reported(path, line_of(path, "name: X"), "obstacles[0]", "limits.min_clearance_m", "passes 2 m")


def test_overlapping_obstacles(tmp_path):
    path = base_with(
        tmp_path,
        "end:",
        "obstacles:\n  - {name: A, centre: {east_m: 10, north_m: 0}, radius_m: 2}\n"
        "  - {name: B, centre: {east_m: 13, north_m: 0}, radius_m: 1.5}\nend:",
    )
    # radii 2 + 1.5 and the default field's margin of 0.5 m on each
    reported(path, line_of(path, "name: B"), "obstacles[1]", "overlaps obstacles[0] 'A'", "3 m apart", "4.5 m")


def test_obstacles_overlapping_only_through_the_margin(tmp_path):
    obstacles = (
        "obstacles:\n  - {name: A, centre: {east_m: 10, north_m: 0}, radius_m: 1.5}\n"
        "  - {name: B, centre: {east_m: 13.5, north_m: 0}, radius_m: 1.5}\nend:"
    )
    assert load_mission(base_with(tmp_path, "end:", "  margin_m: 0\n" + obstacles, "apart.yaml")).obstacles
    path = base_with(tmp_path, "end:", "  margin_m: 0.3\n" + obstacles)
    reported(path, line_of(path, "name: B"), "obstacles[1]", "overlaps", "field.margin_m")


def test_overlapping_obstacles_in_an_obstacle_file_alone(tmp_path):
    obstacles = write(
        tmp_path,
        """\
        obstacles:
          - {name: A, centre: {east_m: 0, north_m: 0}, radius_m: 2}
          - {name: B, centre: {east_m: 1, north_m: 1}, radius_m: 2}
        """,
        "obs.yaml",
    )
    reported(obstacles, 3, "obstacles[1]", "overlaps obstacles[0] 'A'", loader=load_obstacles)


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


def test_obstacle_too_tight_for_the_lean_limit(tmp_path):
    # 2^2 / (0.5 + 0.5) = 4 m/s^2 > 2.83 m/s^2; at 1.5 m it would be 2.67, feasible.
    path = base_with(tmp_path, "end:", "  margin_m: 0.5\n" + inline_obstacle(20, 5, 0.5))
    reported(
        path, line_of(path, "name: X"), "obstacles[0].radius_m", "Kv^2/R = 2^2/1 = 4 m/s^2", "radius_m + field.margin_m"
    )
    assert load_mission(base_with(tmp_path, "end:", inline_obstacle(20, 5, 1.5), "ok.yaml")).obstacles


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
