"""Positions and obstacles: from what is written to ENU metres relative to the mission's home.

A position is written as local ``{east_m, north_m}`` metres or WGS-84 ``{lat_deg, lon_deg}``
(:class:`_Position`, read by :func:`_position`); a :class:`_Frame` turns it into (east, north)
metres relative to the target home, through :mod:`companion.core.frames`.  Obstacles come from an
inline list (:func:`_obstacle_list`) or an obstacle file (:func:`_obstacle_file`), each kept with
the file, line and field it was written at (:class:`_Placed`) for the messages of the checks.
Problems are reported to the file's problem list; unusable items are left out.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from companion.core.field import Follow, Obstacle
from companion.core.frames import GeodeticPoint, enu_from_ned, geodetic_from_ned, ned_from_enu, ned_from_geodetic
from companion.mission.errors import MissionProblem
from companion.mission.schema import (
    _GEODETIC,
    _GEODETIC_KEYS,
    _HOME,
    _LOCAL,
    _LOCAL_KEYS,
    _OBSTACLE,
    _FOLLOW,
    _OBSTACLE_FILE,
    _PLAN,
    _VELOCITY,
    _SENSES,
)
from companion.mission.yaml_nodes import _TAG, _File, _Map, _describe, _line, _mapping, _read_file

if TYPE_CHECKING:
    from companion.mission.qgc_plan import PlanFence



@dataclass(frozen=True)
class _Position:
    """A position as written: local (east, north) metres or geodetic (lat, lon) degrees."""

    geodetic: bool
    a: float  # east_m or lat_deg
    b: float  # north_m or lon_deg
    file: _File
    line: int
    field: str


def _position(file: _File, node: Node, field_path: str, line: int) -> _Position | None:
    where = "a position is {east_m, north_m} (metres from home) or {lat_deg, lon_deg} (WGS-84)"
    if not isinstance(node, MappingNode):
        file.report(line, field_path, f"expected a mapping: {where}; got {_describe(node)}")
        return None
    m = _Map(file, node, field_path, {**_LOCAL, **_GEODETIC}, line)
    local = [k for k in _LOCAL_KEYS if m.has(k)]
    geodetic = [k for k in _GEODETIC_KEYS if m.has(k)]
    if local and geodetic:
        file.report(line, field_path, f"mixes {', '.join(local)} with {', '.join(geodetic)}: {where}, not both")
        return None
    if not local and not geodetic:
        file.report(line, field_path, f"no coordinates: {where}")
        return None
    if local:
        east = m.value("east_m")
        north = m.value("north_m")
        return None if east is None or north is None else _Position(False, east, north, file, line, field_path)
    lat = m.value("lat_deg")
    lon = m.value("lon_deg")
    return None if lat is None or lon is None else _Position(True, lat, lon, file, line, field_path)


def _position_at(m: _Map, key: str, what: str) -> _Position | None:
    node = m.node(key)
    if node is None:
        m.missing(key, what)
        return None
    return _position(m.file, node, m.path(key), m.key_line(key))


def _home(m: _Map) -> GeodeticPoint | None:
    h = m.mapping("home", _HOME)
    if h is None:
        return None
    lat, lon, alt = h.value("lat_deg"), h.value("lon_deg"), h.value("alt_m")
    return None if lat is None or lon is None or alt is None else GeodeticPoint(lat, lon, alt)


class _Frame:
    """Turns written positions into ENU metres relative to the target home.

    ``local_home`` is the home the local positions were written relative to, ``target`` the home
    of the result; geodetic positions go through ``target`` (else ``local_home``)."""

    def __init__(self, target: GeodeticPoint | None, local_home: GeodeticPoint | None, hint: str):
        self.target = target
        self.local_home = local_home
        self.hint = hint

    def enu_at(self, m: _Map, key: str, what: str) -> tuple[float, float] | None:
        """The position written at ``m[key]`` (``what`` it is, for a missing-key message) in ENU
        metres, or None when it is missing or wrong (reported)."""
        p = _position_at(m, key, what)
        return self.enu(p) if p is not None else None

    def enu(self, p: _Position) -> tuple[float, float] | None:
        if p.geodetic:
            home = self.target if self.target is not None else self.local_home
            if home is None:
                p.file.report(p.line, p.field, f"a geodetic position needs a home: {self.hint}")
                return None
            return _enu_of_geodetic(GeodeticPoint(p.a, p.b, home.alt_m), home)
        if self.local_home is None or self.target is None or self.local_home == self.target:
            return (p.a, p.b)
        point = geodetic_from_ned(ned_from_enu(np.array([p.a, p.b, 0.0])), self.local_home)
        return _enu_of_geodetic(point, self.target)


def _enu_of_geodetic(point: GeodeticPoint, home: GeodeticPoint) -> tuple[float, float]:
    enu = enu_from_ned(ned_from_geodetic(point, home))
    return (float(enu[0]), float(enu[1]))


@dataclass(frozen=True)
class _Placed:
    """An obstacle with where it was written, for messages."""

    obstacle: Obstacle
    file: _File
    line: int
    field: str
    radius_line: int
    velocity_line: int = 1  # the line of its velocity (its radius' without one)

    @property
    def label(self) -> str:
        name = f" '{self.obstacle.name}'" if self.obstacle.name else ""
        return f"{self.field}{name} ({self.file.name}:{self.line})"


def _obstacle_list(file: _File, node: Node, field_path: str, frame: _Frame) -> list[_Placed]:
    if isinstance(node, ScalarNode) and node.tag == _TAG + "null":
        return []
    if not isinstance(node, SequenceNode):
        file.report(_line(node), field_path, f"expected a list of obstacles, got {_describe(node)}")
        return []
    placed: list[_Placed] = []
    names: dict[str, int] = {}
    for i, item in enumerate(node.value):
        item_path = f"{field_path}[{i}]"
        m = _mapping(file, item, item_path, _OBSTACLE, _line(item), empty_ok=False)
        if m is None:
            continue
        name = m.value("name")
        follow, velocity, bad = _motion(m)
        if m.has("follow"):  # (a bad follow is reported; a centre is not asked for either way)
            centre = None
            for key in ("centre", "velocity"):
                if m.has(key):
                    file.report(m.key_line(key), m.path(key), "not with follow: the reports of the system it follows give the "
                                "obstacle's position and velocity")
                    bad = True
        else:
            centre = _position_at(m, "centre", "the obstacle's centre, a position")
        radius = m.value("radius_m")
        sense = m.value("sense")
        if name:
            if name in names:
                file.report(
                    m.key_line("name"), m.path("name"), f"duplicate obstacle name '{name}' (also on line {names[name]})"
                )
            names[name] = m.key_line("name")
        enu = frame.enu(centre) if centre is not None else ((0.0, 0.0) if follow is not None else None)
        if bad or name is None or enu is None or radius is None or (m.has("sense") and sense is None):
            continue
        obstacle = Obstacle(enu, radius, name=name, sense=_SENSES.get(sense, 0), velocity_enu_m_s=velocity,
                            follow=follow)
        placed.append(_Placed(obstacle, file, _line(item), item_path, m.key_line("radius_m"),
                              m.key_line("velocity") if m.has("velocity") else m.key_line("radius_m")))
    return placed


def _motion(m: _Map) -> tuple[Follow | None, tuple[float, float], bool]:
    """An obstacle's ``follow`` (None: none) and ``velocity`` ((0, 0): none), and whether either
    was unusable (reported)."""
    follow, velocity, bad = None, (0.0, 0.0), False
    if m.has("velocity"):
        vm = m.mapping("velocity", _VELOCITY)
        values = (vm.value("east_m_s"), vm.value("north_m_s")) if vm is not None else (None, None)
        if None in values:
            bad = True
        else:
            velocity = (float(values[0]), float(values[1]))
    if m.has("follow"):
        fm = m.mapping("follow", _FOLLOW)
        if fm is None:
            return None, velocity, True
        system_id, icao = fm.value("system_id"), fm.value("icao_address")
        given = [k for k in _FOLLOW if fm.has(k)]
        if len(given) != 1:
            m.file.report(m.key_line("follow"), m.path("follow"),
                          f"give exactly one of {', '.join(_FOLLOW)}, got {', '.join(given) or 'neither'}")
            return None, velocity, True
        if system_id is None and icao is None:
            return None, velocity, True
        follow = Follow(system_id=system_id, icao_address=icao)
    return follow, velocity, bad


def _obstacle_file(
    path: Path,
    name: str,
    problems: list[MissionProblem],
    mission_home: GeodeticPoint | None,
    from_mission: bool,
    unreadable: Callable[[str], None] | None = None,
) -> list[_Placed]:
    """The obstacles of an obstacle file, in the mission's frame when ``from_mission``, else in
    the frame of the file's own home."""
    before = len(problems)
    root = _read_file(path, name, problems, unreadable)
    file = _File(name, problems)
    if root is None:
        if len(problems) == before:
            file.report(1, "(top level)", "the file is empty; an obstacle file is a mapping {obstacles: [...]}")
        return []
    top = _mapping(file, root, "", _OBSTACLE_FILE, _line(root), empty_ok=False)
    if top is None:
        return []
    top.value("description")
    home = _home(top)
    if top.has("home") and home is None:
        return []
    if from_mission:
        if home is not None and mission_home is None:
            file.report(
                top.key_line("home"),
                "home",
                "this obstacle file has its own home but the mission has none: give the mission a "
                "home so that the two frames can be related (the same one if the frames coincide)",
            )
            return []
        frame = _Frame(mission_home, home, "give this file or the mission a home")
    else:
        frame = _Frame(home, home, "give this obstacle file a home")
    node = top.node("obstacles")
    if node is None:
        top.missing("obstacles", "the list of obstacles, each {name, centre, radius_m, sense}")
        return []
    if isinstance(node, MappingNode):
        return _plan_at(top, path, frame, fence_allowed=False)[0]
    return _obstacle_list(file, node, "obstacles", frame)


def _plan_at(top: _Map, path: Path, frame: _Frame, fence_allowed: bool) -> tuple[list[_Placed], PlanFence | None]:
    """The obstacles and fence (a :class:`~companion.mission.qgc_plan.PlanFence` or None) of the
    QGroundControl plan named by ``obstacles: {plan: FILE}`` of the file at ``path``."""
    from companion.mission.qgc_plan import _plan_contents  # it reads positions through this module

    pm = top.mapping("obstacles", _PLAN)
    plan = pm.value("plan") if pm is not None else None
    if not plan:
        if pm is not None and plan == "":
            pm.file.report(pm.key_line("plan"), "obstacles.plan", "must name a .plan file")
        return [], None
    if frame.target is None and frame.local_home is None:
        pm.file.report(
            pm.key_line("plan"),
            "obstacles.plan",
            f"a QGroundControl plan is in latitude/longitude: {frame.hint} to place its obstacles",
        )
        return [], None
    target = Path(plan).expanduser()
    target = target if target.is_absolute() else path.parent / target

    def unreadable(reason: str) -> None:
        pm.file.report(pm.key_line("plan"), "obstacles.plan", f"cannot read the plan '{target}': {reason}")

    placed, fence, _ = _plan_contents(target, str(target), top.file.problems, frame, fence_allowed, unreadable)
    return placed, fence
