"""QGroundControl ``.plan`` files: the obstacles and the fence of a mission drawn in QGroundControl,
and a mission's obstacles and fence written for it.

A plan is JSON (QGroundControl's "Plan File Format"): ``{"fileType": "Plan", "version": 1,
"groundStation": "QGroundControl", "mission": {..., "items": [...], "plannedHomePosition": [lat, lon,
alt]}, "geoFence": {"circles": [{"circle": {"center": [lat, lon], "radius": m}, "inclusion": bool,
"version": 1}], "polygons": [{"polygon": [[lat, lon], ...], "inclusion": bool, "version": 1}],
"version": 2}, "rallyPoints": {"points": [...], "version": 2}}``.

Reading (a mission's ``obstacles: {plan: FILE.plan}``, :func:`read_plan`):

* each exclusion circle is an obstacle of that radius (named ``geoFence.circles[i]``), its centre
  converted to ENU metres through the mission's home (:mod:`companion.mission.placement`, the
  project's one geodetic conversion);
* an inclusion circle is the mission's fence, ``limits.fence.radius_m``: the fence is a circle
  around home, so an inclusion circle centred elsewhere becomes the largest circle around home
  inside it (radius minus the distance of its centre from home, noted in the log); several
  inclusion circles give the smallest such radius; home outside one is refused;
* an exclusion polygon is approximated by the one circle that covers it (centred at the middle of
  its vertices' extent, through the farthest vertex), noted in the log with how much larger it is;
* an inclusion polygon gives the largest circle about home inside it (the distance from home to its
  nearest edge), noted; home outside it is refused;
* the zones are converted by :func:`companion.mission.zones.zones_to_mission`, the same code that
  converts the autopilot's own fence;
* mission items, rally points and a breach-return point are ignored, noted in the log.

Problems are reported like a YAML file's: the .plan file, the line of the JSON item and its path
(``geoFence.circles[2].circle.radius``); the JSON is parsed a second time as YAML (JSON is YAML's
flow style) for the lines.

Writing (``companion export-plan``, :func:`plan_of`): the obstacles as exclusion circles, the fence
as an inclusion circle about home, home as ``plannedHomePosition``, and no mission items: the
companion flies the path itself in GUIDED/OFFBOARD, so a plan's waypoints would be a second,
different mission for the autopilot to fly in AUTO.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from companion.core.field import Obstacle
from companion.core.frames import GeodeticPoint, geodetic_from_ned, ned_from_enu
from companion.mission.errors import MissionError, MissionProblem
from companion.mission.model import Mission
from companion.mission.placement import _Frame, _Placed, _Position
from companion.mission.schema import _LAT, _LON, _OBSTACLE_RADIUS_MIN_M
from companion.mission.yaml_nodes import _TAG, _File, _describe, _line, _number, _read_file
from companion.mission.zones import Zone, zones_to_mission

log = logging.getLogger(__name__)

PLAN_FILE_VERSION = 1
GEOFENCE_VERSION = 2
FENCE_ITEM_VERSION = 1
RALLY_VERSION = 2
MISSION_VERSION = 2
MAV_AUTOPILOT_ARDUPILOTMEGA = 3  # mission.firmwareType: QGroundControl's offline planning for ArduPilot
MAV_TYPE_QUADROTOR = 2  # mission.vehicleType


@dataclass(frozen=True)
class PlanFence:
    """The fence radius a plan's inclusion circles give (metres, about home) and where it was read."""

    radius_m: float
    file: str
    line: int
    field: str


@dataclass(frozen=True)
class PlanContents:
    """What a plan gives a mission: obstacles (ENU metres from home), the fence, and the notes of
    what was approximated or ignored (also logged)."""

    obstacles: tuple[Obstacle, ...]
    fence: PlanFence | None
    notes: tuple[str, ...]


class _Json:
    """A JSON value's YAML node with its path, for reading and reporting."""

    def __init__(self, file: _File, node: Node, path: str):
        self.file, self.node, self.path = file, node, path

    @property
    def line(self) -> int:
        return _line(self.node)

    def report(self, message: str) -> None:
        self.file.report(self.line, self.path or "(top level)", message)

    def is_null(self) -> bool:
        return isinstance(self.node, ScalarNode) and self.node.tag == _TAG + "null"

    def get(self, key: str) -> _Json | None:
        if not isinstance(self.node, MappingNode):
            return None
        for k, v in self.node.value:
            if isinstance(k, ScalarNode) and k.value == key:
                return _Json(self.file, v, f"{self.path}.{key}" if self.path else key)
        return None

    def mapping(self) -> bool:
        if isinstance(self.node, MappingNode):
            return True
        self.report(f"expected a JSON object, got {_describe(self.node)}")
        return False

    def items(self) -> list[_Json] | None:
        if not isinstance(self.node, SequenceNode):
            self.report(f"expected a JSON array, got {_describe(self.node)}")
            return None
        return [_Json(self.file, n, f"{self.path}[{i}]") for i, n in enumerate(self.node.value)]

    def boolean(self) -> bool | None:
        if isinstance(self.node, ScalarNode) and self.node.tag == _TAG + "bool":
            return self.node.value.lower() == "true"
        self.report(f"expected true or false, got {_describe(self.node)}")
        return None

    def number(self, **spec: Any) -> float | None:
        return _number(self.file, self.node, self.path, **spec)

    def lat_lon(self) -> tuple[float, float] | None:
        """A ``[lat, lon]`` (or ``[lat, lon, alt]``) array, WGS-84 degrees."""
        values = self.items()
        if values is None:
            return None
        if len(values) not in (2, 3):
            self.report(f"expected [latitude, longitude] in degrees, got {len(values)} values")
            return None
        lat, lon = values[0].number(**_LAT.range), values[1].number(**_LON.range)
        return None if lat is None or lon is None else (lat, lon)


def _root(path: Path, name: str, problems: list[MissionProblem], unreadable=None) -> _Json | None:
    before = len(problems)
    file = _File(name, problems)
    try:
        json.loads(path.read_bytes().decode("utf-8-sig"))
    except (OSError, ValueError) as exc:  # unreadable, not UTF-8 or not JSON: reported below or here
        if isinstance(exc, json.JSONDecodeError):
            file.report(exc.lineno, "(syntax)", f"JSON syntax error: {exc.msg} (column {exc.colno})")
            return None
    node = _read_file(path, name, problems, unreadable)
    if node is None:
        if len(problems) == before:
            file.report(1, "(top level)", "the file is empty; a QGroundControl plan is a JSON object")
        return None
    root = _Json(file, node, "")
    if not root.mapping():
        return None
    kind = root.get("fileType")
    if kind is None or not (isinstance(kind.node, ScalarNode) and kind.node.value == "Plan"):
        (kind or root).report('not a QGroundControl plan: expected "fileType": "Plan"')
        return None
    return root


def _enu(frame: _Frame, at: _Json, lat_lon: tuple[float, float]) -> tuple[float, float] | None:
    return frame.enu(_Position(True, lat_lon[0], lat_lon[1], at.file, at.line, at.path))


def _plan_contents(
    path: Path, name: str, problems: list[MissionProblem], frame: _Frame, fence_allowed: bool, unreadable=None
) -> tuple[list[_Placed], PlanFence | None, list[str]]:
    """The obstacles, fence and notes of a plan, in the frame's ENU metres; problems reported."""
    root = _root(path, name, problems, unreadable)
    if root is None:
        return [], None, []
    notes: list[str] = []
    placed: list[_Placed] = []
    fence: PlanFence | None = None
    for key, what in (("mission", "items"), ("rallyPoints", "points")):
        section = root.get(key)
        entries = section.get(what) if section is not None else None
        if entries is not None and isinstance(entries.node, SequenceNode) and entries.node.value:
            notes.append(f"{name}: {len(entries.node.value)} {key}.{what} ignored (the companion flies the mission's path)")
    geofence = root.get("geoFence")
    if geofence is None or geofence.is_null() or not geofence.mapping():
        return placed, fence, notes
    version = geofence.get("version")
    if version is not None and not (isinstance(version.node, ScalarNode) and version.node.value == str(GEOFENCE_VERSION)):
        version.report(f"geoFence version {version.node.value if isinstance(version.node, ScalarNode) else '?'}: "
                       f"this reader knows version {GEOFENCE_VERSION} (lists of circles and polygons); open the plan in "
                       "a current QGroundControl and save it again")
        return placed, fence, notes
    if geofence.get("breachReturn") is not None:
        notes.append(f"{name}: geoFence.breachReturn ignored")
    zones: list[tuple[Zone, _Json, list[_Json], _Json]] = []  # zone, its item, its position nodes, its radius node
    circles = geofence.get("circles")
    for item in (circles.items() or []) if circles is not None else []:
        if not item.mapping():
            continue
        circle, inclusion = item.get("circle"), item.get("inclusion")
        if circle is None or inclusion is None:
            item.report("a fence circle needs 'circle': {center, radius} and 'inclusion'")
            continue
        if not circle.mapping():
            continue
        center, radius_item = circle.get("center"), circle.get("radius")
        if center is None or radius_item is None:
            circle.report("needs 'center': [latitude, longitude] and 'radius' (metres)")
            continue
        inclusive = inclusion.boolean()
        lat_lon = center.lat_lon()
        lo = 0.0 if inclusive else _OBSTACLE_RADIUS_MIN_M
        radius = radius_item.number(unit="m", lo=lo, lo_open=bool(inclusive))
        if inclusive is None or radius is None or lat_lon is None:
            continue
        zones.append((Zone(inclusive, (lat_lon,), radius, item.path), item, [center], radius_item))
    polygons = geofence.get("polygons")
    for item in (polygons.items() or []) if polygons is not None else []:
        if not item.mapping():
            continue
        vertices, inclusion = item.get("polygon"), item.get("inclusion")
        if vertices is None or inclusion is None:
            item.report("a fence polygon needs 'polygon': [[latitude, longitude], ...] and 'inclusion'")
            continue
        inclusive = inclusion.boolean()
        points = vertices.items()
        if inclusive is None or points is None:
            continue
        if len(points) < 3:
            vertices.report(f"a polygon needs 3 or more vertices, got {len(points)}")
            continue
        corners = [p.lat_lon() for p in points]
        if None in corners:
            continue
        zones.append((Zone(inclusive, tuple(corners), None, item.path), item, points, item))
    where = {id(z): (item, nodes, r) for z, item, nodes, r in zones}

    def enu(zone: Zone, i: int, lat: float, lon: float) -> tuple[float, float] | None:
        if inclusion_refused(zone):
            return None
        node = where[id(zone)][1][i]
        return _enu(frame, node, (lat, lon))

    def inclusion_refused(zone: Zone) -> bool:
        return zone.inclusion and not fence_allowed

    def report(zone: Zone, message: str) -> None:
        where[id(zone)][0].report(message)

    for z, item, _, _ in zones:
        if inclusion_refused(z):
            item.report("an inclusion zone is a fence, and an obstacle file has none: name this .plan from the "
                        "mission (obstacles: {plan: ...}) or remove the inclusion zone")
    contents = zones_to_mission([z for z, *_ in zones], enu, report, name)
    for obstacle, zone in contents.obstacles:
        item, _, radius_item = where[id(zone)]
        placed.append(_Placed(obstacle, item.file, item.line, item.path, radius_item.line))
    if contents.fence is not None:
        item = where[id(contents.fence[1])][0]
        fence = PlanFence(contents.fence[0], item.file.name, item.line, item.path)
    notes.extend(contents.notes)
    for note in notes:
        log.info(note)
    return placed, fence, notes


def read_plan(path: str | Path, home: GeodeticPoint) -> PlanContents:
    """The obstacles (ENU metres from ``home``), fence and notes of a QGroundControl plan file.
    Raises :class:`MissionError` naming the file, the line and the JSON item of each problem."""
    problems: list[MissionProblem] = []
    frame = _Frame(home, home, "")
    placed, fence, notes = _plan_contents(Path(path), str(path), problems, frame, fence_allowed=True)
    if problems:
        raise MissionError(problems)
    return PlanContents(tuple(p.obstacle for p in placed), fence, tuple(notes))


def _lat_lon(east_north_m: tuple[float, float], home: GeodeticPoint) -> list[float]:
    point = geodetic_from_ned(ned_from_enu(np.array([east_north_m[0], east_north_m[1], 0.0])), home)
    return [point.lat_deg, point.lon_deg]


def _circle(centre: list[float], radius_m: float, inclusion: bool) -> dict[str, Any]:
    return {"circle": {"center": centre, "radius": float(radius_m)}, "inclusion": inclusion, "version": FENCE_ITEM_VERSION}


def plan_of(mission: Mission, home: GeodeticPoint | None = None) -> dict[str, Any]:
    """The QGroundControl plan of a mission: its obstacles as exclusion circles, its fence as an
    inclusion circle about home, home as the planned home; ``home`` places a mission that has none
    (raises ValueError when neither is given)."""
    home = mission.home if mission.home is not None else home
    if home is None:
        raise ValueError(f"{mission.source}: the mission has no home; a plan is in latitude/longitude: give one")
    circles = [_circle(_lat_lon(o.centre_enu_m, home), o.radius_m, False) for o in mission.obstacles]
    circles.append(_circle([home.lat_deg, home.lon_deg], mission.limits.fence.radius_m, True))
    return _plan(circles, [], home, float(mission.limits.speed_max_m_s), float(mission.speed_m_s))


def plan_of_zones(zones: list[Zone], home: GeodeticPoint | None) -> dict[str, Any]:
    """A plan holding ``zones`` as they are (the autopilot's fence, downloaded), ``home`` (if known)
    as the planned home."""
    circles = [_circle(list(z.vertices_deg[0]), z.radius_m, z.inclusion) for z in zones if z.is_circle]
    polygons = [{"inclusion": z.inclusion, "polygon": [list(v) for v in z.vertices_deg], "version": FENCE_ITEM_VERSION}
                for z in zones if not z.is_circle]
    return _plan(circles, polygons, home, 5.0, 2.0)


def _plan(circles: list, polygons: list, home: GeodeticPoint | None, cruise_m_s: float, hover_m_s: float) -> dict[str, Any]:
    return {
        "fileType": "Plan",
        "geoFence": {"circles": circles, "polygons": polygons, "version": GEOFENCE_VERSION},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": cruise_m_s,
            "firmwareType": MAV_AUTOPILOT_ARDUPILOTMEGA,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": hover_m_s,
            "items": [],
            "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m] if home is not None else [0.0, 0.0, 0.0],
            "vehicleType": MAV_TYPE_QUADROTOR,
            "version": MISSION_VERSION,
        },
        "rallyPoints": {"points": [], "version": RALLY_VERSION},
        "version": PLAN_FILE_VERSION,
    }


def plan_text(mission: Mission, home: GeodeticPoint | None = None) -> str:
    """The plan as QGroundControl writes one: keys sorted, indented 4 spaces."""
    return json.dumps(plan_of(mission, home), indent=4, sort_keys=True) + "\n"
