"""The JSON Schema of mission and obstacle files: generated from the loader's own rules, committed
under missions/ (so it cannot go stale), every shipped file valid against it, and the schema and
the loader agreeing on bad and edge files."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest
import yaml

from companion.app.cli import main
from companion.mission import MissionError, load_mission, load_obstacles
from companion.mission.json_schema import MISSION_SCHEMA_FILE, OBSTACLES_SCHEMA_FILE, mission_schema, obstacles_schema, schema_text
from tests.test_mission import BASE

MISSIONS = Path(__file__).resolve().parent.parent / "missions"
MARK = "# yaml-language-server: $schema="


def validator(schema: dict) -> jsonschema.Draft7Validator:
    jsonschema.Draft7Validator.check_schema(schema)
    return jsonschema.Draft7Validator(schema)


def schema_errors(schema: dict, text: str) -> list[str]:
    return [e.message for e in validator(schema).iter_errors(yaml.safe_load(text))]


@pytest.mark.parametrize("obstacles, name", [(False, MISSION_SCHEMA_FILE), (True, OBSTACLES_SCHEMA_FILE)])
def test_committed_schema_is_what_the_generator_writes_now(obstacles, name, capsys):
    committed = (MISSIONS / name).read_text()
    assert committed == schema_text(obstacles=obstacles), f"regenerate: companion schema{' --obstacles' * obstacles} > missions/{name}"
    assert main(["schema", *(["--obstacles"] if obstacles else [])]) == 0
    assert capsys.readouterr().out == committed


def _kind(path: Path) -> str:
    """mission, obstacles or campaign (a campaign spec has its own loader and no schema)."""
    data = yaml.safe_load(path.read_text())
    if "flights" in data:
        return "campaign"
    return "obstacles" if set(data) <= {"description", "home", "obstacles"} else "mission"


@pytest.mark.parametrize("path", sorted(MISSIONS.glob("*.yaml")), ids=lambda p: p.name)
def test_every_shipped_file_names_its_schema_and_is_valid_against_it(path):
    kind = _kind(path)
    first = path.read_text().splitlines()[0]
    if kind == "campaign":
        assert MARK not in first
        return
    expected = MISSION_SCHEMA_FILE if kind == "mission" else OBSTACLES_SCHEMA_FILE
    assert first == MARK + expected  # relative to the file: the schema lies beside it
    schema = json.loads((path.parent / expected).read_text())
    assert schema_errors(schema, path.read_text()) == []
    (load_mission if kind == "mission" else load_obstacles)(path)



# (what, the text replaced in BASE, its replacement): each makes a file both must refuse.
BAD = [
    ("wrong type: altitude", "altitude_m: 10", "altitude_m: ten"),
    ("wrong type: field a list", "field:\n  gamma_per_m: 0.4\n  speed_m_s: 2", "field: [1, 2]"),
    ("wrong type: smooth_blend", "speed_m_s: 2", "speed_m_s: 2\n  smooth_blend: 1"),
    ("wrong type: quoted number", "radius_m: 10", "radius_m: '10'"),
    ("unknown key at the top", "altitude_m: 10", "altitude_m: 10\naltitud_m: 10"),
    ("unknown key in a section", "speed_m_s: 2", "speed_m_s: 2\n  speed: 2"),
    ("unknown key in a position", "{east_m: 0, north_m: 0}", "{east_m: 0, north_m: 0, up_m: 1}"),
    ("out of range: radius 0", "radius_m: 10", "radius_m: 0"),
    ("out of range: vortex 2", "speed_m_s: 2", "speed_m_s: 2\n  vortex: 2"),
    ("out of range: angle 81", "time_s: 60", "time_s: 60\nlimits: {angle_max_deg: 81}"),
    ("out of range: rate 4 Hz", "time_s: 60", "time_s: 60\ncontrol: {rate_hz: 4}"),
    ("out of range: latitude", "{east_m: 0, north_m: 0}", "{lat_deg: 91, lon_deg: 0}\nhome: {lat_deg: 0, lon_deg: 0}"),
    ("out of range: seed", "time_s: 60", "time_s: 60\nsimulation: {seed: -1}"),
    ("not whole: seed", "time_s: 60", "time_s: 60\nsimulation: {seed: 1.5}"),
    ("bad enum: direction", "radius_m: 10}", "radius_m: 10, direction: anticlockwise}"),
    ("bad enum: saturators", "time_s: 60", "time_s: 60\ncontrol: {saturators: 5}"),
    ("bad enum: action", "time_s: 60", "time_s: 60\n  action: loiter"),
    ("bad enum: variant", "speed_m_s: 2", "speed_m_s: 2\n  variant: paper"),
    ("missing: start", "start: {east_m: 0, north_m: 0}\n", ""),
    ("missing: path", "path:\n  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}\n", ""),
    ("missing: circle radius", ", radius_m: 10}", "}"),
    ("missing: north_m", "{east_m: 0, north_m: 0}", "{east_m: 0}"),
    ("missing: home latitude", "altitude_m: 10", "altitude_m: 10\nhome: {lon_deg: 3}"),
    ("missing: end's laps and time", "  time_s: 60", "  action: hold"),
    ("both circle and line", "path:\n", "path:\n  line: {point: {east_m: 0, north_m: 0}, heading_deg: 0}\n"),
    ("mixed position", "{east_m: 0, north_m: 0}", "{east_m: 0, lat_deg: 0}\nhome: {lat_deg: 0, lon_deg: 0}"),
    ("empty name", "name: base", "name: ''"),
    ("wrong count: inertia", "time_s: 60", "time_s: 60\nvehicle: {inertia_kg_m2: [1, 1]}"),
    ("obstacle radius under 0.1", "time_s: 60", "time_s: 60\nobstacles: [{centre: {east_m: 20, north_m: 0}, radius_m: 0.05}]"),
    ("bad enum: sense", "time_s: 60", "time_s: 60\nobstacles: [{centre: {east_m: 20, north_m: 0}, radius_m: 1, sense: left}]"),
]

# Edge files both must accept: each value at the end of its range, or an optional form.
GOOD = [
    ("vortex just under 2", "speed_m_s: 2", "speed_m_s: 2\n  vortex: 1.999"),
    ("angle 80 and observer off", "time_s: 60", "time_s: 60\nlimits: {angle_max_deg: 80}\ncontrol: {observer_bandwidth_rad_s: 0}"),
    ("rate 5 and 400 Hz ends", "time_s: 60", "time_s: 60\ncontrol: {rate_hz: 400, recovery_tilt_share: 1, saturators: 4}"),
    ("field with no value", "field:\n  gamma_per_m: 0.4\n  speed_m_s: 2", "field:"),
    ("obstacles with no value", "time_s: 60", "time_s: 60\nobstacles:"),
    ("obstacle of radius 0.1 with a sense", "time_s: 60",
     "time_s: 60\nobstacles: [{name: pole, centre: {east_m: 20, north_m: 0}, radius_m: 0.1, sense: clockwise}]"),
    ("geodetic start with a home", "{east_m: 0, north_m: 0}", "{lat_deg: 19.5, lon_deg: -99.1}\nhome: {lat_deg: 19.5, lon_deg: -99.1}"),
    ("line path", "path:\n  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10}",
     "path:\n  line: {point: {east_m: 0, north_m: 5}, heading_deg: 90}"),
    ("laps and a published field", "speed_m_s: 2\nend:\n  time_s: 60", "speed_m_s: 2\n  variant: published\nend:\n  laps: 0.5\n  action: land"),
    ("simulation section", "time_s: 60", "time_s: 60\nsimulation: {fidelity: autopilot, autopilot: px4, seed: 0, wind_ned_m_s: [0, 1, 0]}"),
    ("no name (the file's)", "name: base\n", ""),
]


def _text(old: str, new: str) -> str:
    assert old in BASE, old
    return BASE.replace(old, new, 1)


def test_base_is_accepted_by_both(tmp_path):
    path = tmp_path / "base.yaml"
    path.write_text(BASE)
    assert load_mission(path).name == "base"
    assert schema_errors(mission_schema(), BASE) == []


@pytest.mark.parametrize("what, old, new", BAD, ids=[b[0] for b in BAD])
def test_bad_files_are_refused_by_both_the_loader_and_the_schema(tmp_path, what, old, new):
    text = _text(old, new)
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(MissionError):
        load_mission(path)
    assert schema_errors(mission_schema(), text), f"the schema accepts: {what}\n{text}"


@pytest.mark.parametrize("what, old, new", GOOD, ids=[g[0] for g in GOOD])
def test_edge_files_are_accepted_by_both(tmp_path, what, old, new):
    text = _text(old, new)
    path = tmp_path / "good.yaml"
    path.write_text(text)
    load_mission(path)
    assert schema_errors(mission_schema(), text) == []


def test_obstacle_file_schema_agrees_with_load_obstacles(tmp_path):
    good = "obstacles:\n  - {name: A, centre: {east_m: 4, north_m: 8}, radius_m: 2}\n"
    bad = {
        "no obstacles": "description: x\n",
        "unknown key": good + "fence: 3\n",
        "radius too small": "obstacles:\n  - {centre: {east_m: 4, north_m: 8}, radius_m: 0.01}\n",
        "obstacle without centre": "obstacles:\n  - {radius_m: 2}\n",
    }
    path = tmp_path / "obstacles.yaml"
    path.write_text(good)
    assert len(load_obstacles(path)) == 1
    assert schema_errors(obstacles_schema(), good) == []
    for what, text in bad.items():
        path.write_text(text)
        with pytest.raises(MissionError):
            load_obstacles(path)
        assert schema_errors(obstacles_schema(), text), what


def test_schema_defaults_are_the_dataclasses_defaults():
    from companion.core.field import FieldOptions
    from companion.mission.model import Fence, Limits

    props = mission_schema()["properties"]
    assert props["field"]["properties"]["vortex"]["default"] == FieldOptions.default().vortex
    assert props["limits"]["properties"]["angle_max_deg"]["default"] == Limits().angle_max_deg
    assert props["limits"]["properties"]["fence"]["properties"]["radius_m"]["default"] == Fence().radius_m
    assert props["limits"]["properties"]["angle_max_deg"]["maximum"] == 80.0


# Every key of a mission, each set to a valid value (the defaults where there is one).
FULL = """\
name: full
description: every key
home: {lat_deg: 19.5, lon_deg: -99.1, alt_m: 2240}
start: {east_m: 0, north_m: 0}
altitude_m: 10
yaw_deg: 90
path:
  circle: {centre: {east_m: 40, north_m: 30}, radius_m: 10, direction: counter-clockwise}
field: {gamma_per_m: 0.4, speed_m_s: 2, variant: default, vortex: 1.5, margin_m: 1, smooth_blend: false,
        brake_gain_per_s: 0.5, upstream_vortex: 2.5}
obstacles:
  - {name: A, centre: {east_m: 4, north_m: 8}, radius_m: 2, sense: clockwise}
control: {saturators: 3, k1_per_s: 2, k2_per_s: 2, k3_per_s: 2, k4_per_s: 2, b1_rad_s2: 0.08, b2_rad_s2: 0.2,
          b3_rad_s2: 0.4, b4_rad_s2: 0.8, kp_z_per_s2: 4, kv_z_per_s: 4, kp_yaw_per_s2: 4, kv_yaw_per_s: 4,
          climb_rate_max_m_s: 2.5, tilt_rate_max_rad_s: 10, tilt_accel_max_rad_s2: 100,
          observer_bandwidth_rad_s: 3, recovery_tilt_share: 0.5, rate_hz: 50}
vehicle: {mass_kg: 1.5, inertia_kg_m2: [0.03, 0.03, 0.05], drag_per_s: 0, drag_quadratic_per_m: 0}
limits: {angle_max_deg: 30, speed_max_m_s: 5, min_clearance_m: 0, telemetry_timeout_s: 0.5,
         fence: {radius_m: 150, alt_max_m: 60}}
end: {laps: 2, time_s: 60, action: hold}
simulation: {fidelity: paper, autopilot: ardupilot, wind_ned_m_s: [0, 1, 0], gust_std_m_s: 0, gust_time_constant_s: 3,
             sensor_noise: {pos_std_m: 0, vel_std_m_s: 0, att_std_rad: 0, rate_std_rad_s: 0}, seed: 0}
"""
CORRUPT = ["ten", -1, 0, 0.5, 1e9, True, None, [], {}, "3"]
# The words of the loader's per-field messages (type, range, enumeration, key): the schema's rules.
PER_FIELD = ("expected ", "must be one of", "must be a number", "must be a whole number", "unknown key", "required key")


def _leaves(value, path=()):
    if isinstance(value, dict):
        for k, v in value.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(value, list) and value and isinstance(value[0], (dict, list)):
        for i, v in enumerate(value):
            yield from _leaves(v, (*path, i))
    else:
        yield path


def test_the_schema_never_refuses_what_the_loader_accepts(tmp_path):
    """Each value of a full mission replaced by each of a set of wrong or edge values: whenever the
    loader accepts the file the schema does too, and whenever the schema refuses it the loader
    does (the loader refuses more: the cross-field checks)."""
    full = yaml.safe_load(FULL)
    check = validator(mission_schema())
    assert list(check.iter_errors(full)) == []
    path = tmp_path / "m.yaml"
    both_refuse = cross_field = 0
    for leaf in _leaves(full):
        for bad in CORRUPT:
            data = yaml.safe_load(FULL)
            parent = data
            for k in leaf[:-1]:
                parent = parent[k]
            parent[leaf[-1]] = bad
            path.write_text(yaml.safe_dump(data))
            schema_ok = not list(check.iter_errors(yaml.safe_load(path.read_text())))
            try:
                load_mission(path)
                loader_ok = True
            except MissionError as exc:
                loader_ok = False
                if schema_ok:  # only a rule of the whole mission may refuse what the schema accepts
                    per_field = [p for p in exc.problems if any(w in p.message for w in PER_FIELD)]
                    assert per_field == [], f"{leaf} = {bad!r}: a per-field rule the schema lacks: {per_field}"
                    cross_field += 1
            assert schema_ok or not loader_ok, f"the schema refuses what the loader accepts: {leaf} = {bad!r}"
            both_refuse += not schema_ok
    assert both_refuse > 500  # most corruptions are caught by the schema alone, in the editor
    assert 0 < cross_field < 30  # and the fence, the speed limit, the turn and the clearance by the loader
