"""Loading: :func:`load_mission` and :func:`load_obstacles`, the two entry points of the package.

Each section of a mission file has its reader (path, field, control, vehicle, limits, end,
obstacles), which returns the dataclass it describes or None with its problems reported;
:func:`_build_mission` assembles the :class:`~companion.mission.model.Mission` when no problem was
found and runs the whole-mission checks (:mod:`.checks`) on it.  The loaders raise one
:class:`~companion.mission.errors.MissionError` with every problem (:func:`load_mission` sorts
them by file, in the order the files were first reported, then by line).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

from yaml.nodes import MappingNode, ScalarNode, SequenceNode

from companion.core.control import HoldGains, ReferenceLimits, SaturationGains, VehicleModel
from companion.core.field import (
    CirclePath,
    EllipsePath,
    FieldOptions,
    LinePath,
    Obstacle,
    RoundedPolygonPath,
    rounded_polygon_problems,
)
from companion.core.field import Path as Path_
from companion.core.frames import GeodeticPoint, heading_enu_from_yaw_ned
from companion.mission.checks import _Read, _check_mission
from companion.mission.errors import MissionError, MissionProblem
from companion.mission.model import EndCondition, Fence, Limits, Mission, turn_accel_m_s2
from companion.mission.placement import (
    _Frame,
    _Placed,
    _home,
    _obstacle_file,
    _obstacle_list,
    _plan_at,
    _position,
)
from companion.mission.qgc_plan import PlanFence
from companion.mission.simulation import _read_simulation
from companion.mission.schema import (
    _CIRCLE,
    _CONTROL,
    _DIRECTIONS,
    _ELLIPSE,
    _END,
    _FENCE,
    _FIELD,
    _HOLD_KEYS,
    _LIMITS,
    _LINE,
    _PATH_KEYS,
    _REFERENCE_KEYS,
    _ROUNDED_POLYGON,
    _SATURATION_KEYS,
    _TOP,
    _TOP_KEYS,
    _VARIANTS,
    _VEHICLE,
)
from companion.mission.yaml_nodes import _TAG, _File, _Map, _describe, _line, _mapping, _read_file


def _display(path: str | os.PathLike) -> str:
    return os.fspath(path)


def load_obstacles(path: str | os.PathLike) -> tuple[Obstacle, ...]:
    """The obstacles of an obstacle file (a mapping ``{obstacles: [...]}``, optionally with its own
    ``home:`` for geodetic positions).  Positions are ENU metres relative to that home.  Checks each
    obstacle; obstacles may overlap (the field flies round them as one).  Raises :class:`MissionError`."""
    problems: list[MissionProblem] = []
    placed = _obstacle_file(Path(path), _display(path), problems, None, from_mission=False)
    if problems:
        raise MissionError(problems)
    return tuple(p.obstacle for p in placed)


def load_mission(path: str | os.PathLike) -> Mission:
    """The mission of a YAML file (schema in :mod:`companion.mission`), validated.  Raises
    :class:`MissionError` listing every problem found, each with file, line and field."""
    problems: list[MissionProblem] = []
    mission = _build_mission(Path(path), _display(path), problems)
    if problems or mission is None:
        order = {problems[0].file: 0} if problems else {}
        for p in problems:
            order.setdefault(p.file, len(order))
        raise MissionError(sorted(problems, key=lambda p: (order[p.file], p.line)))
    return mission


_PATH_CHOICES = (
    "circle: {centre, radius_m, direction}, line: {point, heading_deg}, "
    "rounded_polygon: {vertices, corner_radius_m, direction} or ellipse: {centre, semi_major_m, semi_minor_m, heading_deg, direction}"
)


def _read_path(top: _Map, frame: _Frame, read: _Read, turn_radius_m: float | None) -> Path_ | None:
    """The path; ``turn_radius_m`` is the smallest radius the vehicle can turn at the mission's
    speed (None when the speed or the lean limit could not be read): a rounded polygon's default
    corner radius."""
    p = top.mapping("path", _PATH_KEYS, required=_PATH_CHOICES)
    if p is None:
        return None
    given = [k for k in _PATH_KEYS if p.has(k)]
    if len(given) != 1:
        if len(given) == 2:
            what = f"both {given[0]} and {given[1]}"
        elif given:
            what = ", ".join(given[:-1]) + " and " + given[-1]
        else:
            what = "none of " + ", ".join(_PATH_KEYS)
        top.file.report(p.line, "path", f"has {what}: give exactly one, {_PATH_CHOICES}")
        return None
    if given == ["circle"]:
        read.circle = c = p.mapping("circle", _CIRCLE, required="")
        if c is None:
            return None
        centre = frame.enu_at(c, "centre", "the circle's centre, a position")
        radius = c.value("radius_m")
        direction = c.value("direction")
        if centre is None or radius is None or direction is None:
            return None
        return CirclePath(centre, radius, clockwise=_DIRECTIONS[direction])
    if given == ["rounded_polygon"]:
        return _read_rounded_polygon(p, frame, read, turn_radius_m)
    if given == ["ellipse"]:
        read.ellipse = e = p.mapping("ellipse", _ELLIPSE, required="")
        if e is None:
            return None
        centre = frame.enu_at(e, "centre", "the ellipse's centre, a position")
        major, minor, heading, direction = (e.value(k) for k in ("semi_major_m", "semi_minor_m", "heading_deg", "direction"))
        if None not in (major, minor) and minor > major:
            top.file.report(e.key_line("semi_minor_m"), "path.ellipse.semi_minor_m",
                            f"{minor:g} m is longer than semi_major_m {major:g} m: the minor semi-axis is the shorter "
                            "(swap them and turn heading_deg by 90)")
            return None
        if None in (centre, major, minor, heading, direction):
            return None
        return EllipsePath(centre, major, minor, heading_enu_from_yaw_ned(math.radians(heading)),
                           clockwise=_DIRECTIONS[direction])
    read.line = ln = p.mapping("line", _LINE, required="")
    if ln is None:
        return None
    point = frame.enu_at(ln, "point", "a point of the line, a position")
    heading = ln.value("heading_deg")
    if point is None or heading is None:
        return None
    return LinePath(point, heading_enu_from_yaw_ned(math.radians(heading)))


def _read_rounded_polygon(p: _Map, frame: _Frame, read: _Read, turn_radius_m: float | None) -> RoundedPolygonPath | None:
    read.polygon = m = p.mapping("rounded_polygon", _ROUNDED_POLYGON, required="")
    if m is None:
        return None
    file = m.file
    node = m.node("vertices")
    if node is None:
        m.missing("vertices", "the polygon's corners, a list of at least 3 positions")
        return None
    if not isinstance(node, SequenceNode):
        file.report(m.key_line("vertices"), m.path("vertices"), f"expected a list of positions, got {_describe(node)}")
        return None
    lines = [_line(item) for item in node.value]
    vertices = []
    for i, item in enumerate(node.value):
        pos = _position(file, item, f"{m.path('vertices')}[{i}]", lines[i])
        vertices.append(frame.enu(pos) if pos is not None else None)
    radius = m.value("corner_radius_m")
    direction = m.value("direction")
    if None in vertices or direction is None or (m.has("corner_radius_m") and radius is None):
        return None
    defaulted = radius is None
    if defaulted:
        if turn_radius_m is None:
            return None
        radius = turn_radius_m
    problems = rounded_polygon_problems(vertices, radius)
    for index, message in problems:
        if defaulted and "corner_radius_m" in message:
            message += (f" (corner_radius_m is not given: {radius:g} m, the smallest turn at field.speed_m_s; "
                        "or lower the speed)")
        if index is None:
            file.report(m.key_line("vertices"), m.path("vertices"), message)
        else:
            file.report(lines[index], f"{m.path('vertices')}[{index}]", message)
    if problems:
        return None
    return RoundedPolygonPath(tuple(vertices), radius, clockwise=_DIRECTIONS[direction])


def _read_field(fm: _Map) -> tuple[float | None, float | None, FieldOptions | None]:
    gamma = fm.value("gamma_per_m")
    speed = fm.value("speed_m_s")
    variant = fm.value("variant")
    base = _VARIANTS[variant]() if variant is not None else FieldOptions.default()
    # the variant's own options are the defaults of the keys that override them
    own = {
        k: fm.value(k, default=getattr(base, k))
        for k in ("vortex", "margin_m", "smooth_blend", "brake_gain_per_s", "upstream_vortex", "wind_margin_m")
    }
    if variant is None or None in own.values():
        return gamma, speed, None
    return gamma, speed, dataclasses.replace(base, **own)


def _read_control(
    cm: _Map,
) -> tuple[SaturationGains | None, HoldGains | None, ReferenceLimits | None, float | None, float | None, float | None,
           float | None]:
    saturation = {k: cm.value(k) for k in ("saturators", *_SATURATION_KEYS)}
    hold = {k: cm.value(k) for k in _HOLD_KEYS}
    reference = {k: cm.value(k) for k in _REFERENCE_KEYS}
    return (
        None if None in saturation.values() else SaturationGains(**saturation),
        None if None in hold.values() else HoldGains(**hold),
        None if None in reference.values() else ReferenceLimits(**reference),
        cm.value("observer_bandwidth_rad_s"),
        cm.value("rate_hz"),
        cm.value("recovery_tilt_share"),
        cm.value("lean_reserve_share"),
    )


def _read_vehicle(vm: _Map) -> VehicleModel | None:
    parts = {k: vm.value(k) for k in _VEHICLE}
    return None if None in parts.values() else VehicleModel(**{**parts, "inertia_kg_m2": tuple(parts["inertia_kg_m2"])})


def _read_limits(lm: _Map) -> Limits | None:
    parts = {k: lm.value(k) for k in ("angle_max_deg", "speed_max_m_s", "min_clearance_m", "telemetry_timeout_s",
                                      "wind_hold_share_max")}
    fence = None
    fm = lm.section("fence", _FENCE)
    if fm is not None:
        radius, ceiling = fm.value("radius_m"), fm.value("alt_max_m")
        fence = None if None in (radius, ceiling) else Fence(radius, ceiling)
    if fence is None or None in parts.values():
        return None
    return Limits(**parts, fence=fence)


def _read_end(top: _Map, read: _Read) -> EndCondition | None:
    if not top.has("end"):
        return EndCondition()
    read.end = em = top.mapping("end", _END)
    if em is None:
        return None
    laps, time_s, action = em.value("laps"), em.value("time_s"), em.value("action")
    if not em.has("laps") and not em.has("time_s"):
        top.file.report(
            em.line,
            "end",
            "gives neither laps nor time_s: give at least one (with both, the first reached ends the mission)",
        )
        return None
    if action is None or (em.has("laps") and laps is None) or (em.has("time_s") and time_s is None):
        return None
    return EndCondition(laps=laps, time_s=time_s, action=action)


def _read_obstacles(
    top: _Map, path: Path, home: GeodeticPoint | None, frame: _Frame
) -> tuple[list[_Placed], PlanFence | None, str | None]:
    """The mission's obstacles (inline, from an obstacle file, or from a QGroundControl plan), the
    fence a plan's inclusion circles give, and the obstacle file's name (None: not from one)."""
    node = top.node("obstacles")
    if node is None:
        return [], None, None
    if isinstance(node, MappingNode):
        return (*_plan_at(top, path, frame, fence_allowed=True), None)
    if not (isinstance(node, ScalarNode) and node.tag == _TAG + "str"):
        return _obstacle_list(top.file, node, "obstacles", frame), None, None
    target = Path(node.value).expanduser()
    target = target if target.is_absolute() else path.parent / target

    def unreadable(reason: str) -> None:
        top.file.report(
            _line(node),
            "obstacles",
            f"cannot read the obstacle file '{_display(target)}': {reason}; give a path "
            "relative to this mission file, or an inline list of obstacles",
        )

    return _obstacle_file(target, _display(target), top.file.problems, home, True, unreadable), None, _display(target)


def _build_mission(path: Path, name: str, problems: list[MissionProblem]) -> Mission | None:
    root = _read_file(path, name, problems)
    file = _File(name, problems)
    if root is None:
        if not problems:
            file.report(1, "(top level)", f"the file is empty; a mission is a mapping with keys {', '.join(_TOP_KEYS)}")
        return None
    top = _mapping(file, root, "", _TOP, _line(root), empty_ok=False)
    if top is None:
        return None
    read = _Read(top)

    mission_name = top.text("name", path.stem)
    if mission_name == "":
        file.report(top.key_line("name"), "name", "must not be empty (omit it to use the file name)")
    description = top.value("description")
    home = _home(top)
    if top.has("home") and home is None:
        return None  # every position depends on it; its own problems are reported
    frame = _Frame(home, home, "add home: {lat_deg, lon_deg, alt_m} to the mission")
    start = frame.enu_at(top, "start", "where the vehicle starts following, {east_m, north_m} or {lat_deg, lon_deg}")
    altitude = top.value("altitude_m")
    yaw = top.value("yaw_deg")
    fm = read.field_map = top.section("field", _FIELD)
    gamma, speed, options = _read_field(fm) if fm is not None else (None, None, None)
    cm = top.section("control", _CONTROL)
    gains, hold, reference, observer, rate, recovery, reserve = _read_control(cm) if cm is not None else (None,) * 7
    vm = top.section("vehicle", _VEHICLE)
    vehicle = _read_vehicle(vm) if vm is not None else None
    lm = top.section("limits", _LIMITS)
    limits = _read_limits(lm) if lm is not None else None
    turn_radius = None
    if speed is not None and limits is not None and math.isfinite(speed * speed * 100.0):
        turn_radius = math.ceil(speed * speed / turn_accel_m_s2(limits.angle_max_deg) * 100.0) / 100.0
    path_shape = _read_path(top, frame, read, turn_radius)
    end = _read_end(top, read)
    placed, plan_fence, obstacle_source = _read_obstacles(top, path, home, frame)
    simulation = _read_simulation(top)
    if plan_fence is not None and limits is not None:
        fence_map = lm.node("fence")
        if isinstance(fence_map, MappingNode) and any(k.value == "radius_m" for k, _ in fence_map.value):
            file.report(
                lm.key_line("fence"),
                "limits.fence.radius_m",
                f"the fence radius is also given by the inclusion circle {plan_fence.field} of "
                f"{plan_fence.file} (line {plan_fence.line}): give it in one place",
            )
        else:
            limits = dataclasses.replace(limits, fence=dataclasses.replace(limits.fence, radius_m=plan_fence.radius_m))
    if problems:
        return None

    mission = Mission(
        name=mission_name,
        source=name,
        path=path_shape,
        obstacles=tuple(p.obstacle for p in placed if p.obstacle.follow is None),
        followed=tuple(p.obstacle for p in placed if p.obstacle.follow is not None),
        start_enu_m=start,
        altitude_m=altitude,
        yaw_deg=yaw,
        gamma_per_m=gamma,
        speed_m_s=speed,
        field_options=options,
        gains=gains,
        hold=hold,
        reference_limits=reference,
        observer_bandwidth_rad_s=observer,
        recovery_tilt_share=recovery,
        lean_reserve_share=reserve,
        vehicle=vehicle,
        control_rate_hz=rate,
        limits=limits,
        end=end,
        home=home,
        description=description,
        simulation=simulation,
        obstacle_source=obstacle_source,
    )
    _check_mission(mission, read, [p for p in placed if p.obstacle.follow is None], file)
    return None if problems else mission
