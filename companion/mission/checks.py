"""The whole-mission checks: those that relate the parts of a built mission to each other.

:func:`_check_mission` takes a :class:`~companion.mission.model.Mission` whose every field is
valid, the mappings its parts were read from (:class:`_Read`, for lines) and its obstacles with
where they were written; it reports each problem (the start inside an obstacle, a path that cannot
be reached, speed, the path's tightest turn against the lean limit, fence) at the item a user would change,
naming the other item's file and line in the message, and returns nothing.  Obstacles on the path,
overlapping or too small to turn round at the mission's speed are not problems: the field flies
round them (:func:`companion.core.field.field_bodies`; :mod:`.layout` says how).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from companion.core.control import G_M_S2
from companion.core.field import MOVING_SHARE, CirclePath, LinePath, Obstacle
from companion.mission.layout import _at, _path_samples_enu_m
from companion.mission.model import TURN_LEAN_SHARE as _LEAN_SHARE, Mission
from companion.mission.placement import _Placed
from companion.mission.schema import _ANGLE_MAX_DEG
from companion.mission.yaml_nodes import _File, _Map


_CENTRE_TOLERANCE_M = 1e-3


@dataclass
class _Read:
    """The mappings the parts of a mission were read from, for the whole-mission checks' lines."""

    top: _Map
    circle: _Map | None = None
    line: _Map | None = None
    polygon: _Map | None = None
    ellipse: _Map | None = None
    field_map: _Map | None = None
    end: _Map | None = None


# per shape: the _Read attribute of its mapping, how messages name it, and the key that sets its
# tightest turn (the radius the lean-limit check is about)
_SHAPES = {
    "circle": ("circle", "the circle", "radius_m"),
    "line": ("line", "the line", None),
    "rounded_polygon": ("polygon", "the rounded polygon", "corner_radius_m"),
    "ellipse": ("ellipse", "the ellipse", "semi_minor_m"),
}


def _path_map(read: _Read, path) -> _Map | None:
    return getattr(read, _SHAPES[path.shape][0])


def _covering(inside_each: list[np.ndarray]) -> list[int] | None:
    """The regions (indices) that hold some sample, when every sample lies inside one of them;
    else None.  ``inside_each[i]`` says, per sample, whether it is (strictly) inside region i."""
    covered = np.zeros(len(inside_each[0]) if inside_each else 0, dtype=bool)
    holding = []
    for i, inside in enumerate(inside_each):
        if inside.any():
            covered |= inside
            holding.append(i)
    return holding if holding and covered.all() else None


def _inside_discs(samples: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> list[np.ndarray]:
    return [np.hypot(samples[:, 0] - c[0], samples[:, 1] - c[1]) < r for c, r in zip(centres, radii)]


def _check_path_reachable(mission: Mission, read: _Read, placed: Sequence[_Placed], file: _File) -> None:
    """The path must leave some point outside the obstacles, and outside the bodies the field flies
    round (an obstacle's field disc, or the hull of a merged group): the field pushes the
    vehicle out of them, so a path wholly inside them can never be reached."""
    samples = _path_samples_enu_m(mission)
    placed = [p for p in placed if not p.obstacle.moving]  # a moving one covers a part only for a while
    if samples is None or not placed:
        return
    closed = mission.path.closed
    where = _path_map(read, mission.path)
    line = where.line if where is not None else 1
    field_path = f"path.{mission.path.shape}"
    what = _SHAPES[mission.path.shape][1] if closed else f"the stretch of line flown in end.time_s ({mission.end.time_s:g} s)"
    labels = [p.label for p in placed]
    centres = np.array([p.obstacle.centre_enu_m for p in placed], dtype=float)
    radii = np.array([p.obstacle.radius_m for p in placed], dtype=float)
    covering = _covering(_inside_discs(samples, centres, radii))
    if covering is not None:
        file.report(
            line,
            field_path,
            f"lies wholly inside obstacles: every point of {what} is inside "
            f"{_and(labels[i] for i in covering)}; no part of the path can be flown: move the path "
            "(or part of it) out of the obstacles, or shrink them",
        )
        return
    bodies = [b for b in mission.bodies if not any(mission.obstacles[i].moving for i in b.members)]
    covering = _covering([b.clearances_m(samples) < 0.0 for b in bodies])
    if covering is None:
        return
    described = []
    for i in covering:
        body = bodies[i]
        if body.merged:
            described.append(
                f"the body of {_and(labels[j] for j in body.members)}, flown round as one (their "
                f"field discs overlap or leave gaps under {mission.field_options.merge_gap_m:g} m): the "
                "convex hull of their field discs"
            )
        else:
            described.append(f"the field disc of {labels[body.members[0]]}, of radius {body.radius_m:.3g} m")
    file.report(
        line,
        field_path,
        f"lies wholly inside {_and(described)}: the field flies round it and pushes the vehicle out "
        f"of it, so no point of {what} can be reached; move the path (or part of it) out of it, or "
        "the obstacles apart",
    )


def _and(items) -> str:
    items = list(items)
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


def _check_mission(mission: Mission, read: _Read, placed: Sequence[_Placed], file: _File) -> None:
    """The checks that relate parts of a mission (listed in :mod:`companion.mission`)."""
    clearance = mission.limits.min_clearance_m

    def keep_text(o: Obstacle) -> str:
        if clearance > 0:
            return f"radius {o.radius_m:g} m + limits.min_clearance_m {clearance:g} m"
        return f"radius {o.radius_m:g} m"

    start = mission.start_enu_m
    path = mission.path
    circle = path if isinstance(path, CirclePath) else None

    # start: outside every obstacle's wall by the failsafe's clearance (inside the field's margin
    # is flown: the field pushes the vehicle out of an obstacle's field disc)
    for p in placed:
        o = p.obstacle
        distance = math.dist(start, o.centre_enu_m)
        if distance < o.radius_m + clearance:
            file.report(
                read.top.key_line("start"),
                "start",
                f"is inside {p.label}: {distance:.3g} m from its centre, less than its {keep_text(o)} = "
                f"{o.radius_m + clearance:.3g} m; start outside every obstacle",
            )
    if circle is not None and math.dist(start, circle.centre_enu_m) < _CENTRE_TOLERANCE_M:
        file.report(
            read.top.key_line("start"),
            "start",
            "is at the circle's centre, where the direction to the circle is undefined; "
            "start anywhere else (off the centre by more than 1 mm)",
        )

    # moving obstacles: slower than the vehicle by enough to be evaded (core.field.MOVING_SHARE)
    too_fast = False
    for p in placed:
        o = p.obstacle
        moving = math.hypot(*o.velocity_enu_m_s)
        if moving >= MOVING_SHARE * mission.speed_m_s:
            too_fast = True
            p.file.report(
                p.velocity_line,
                f"{p.field}.velocity",
                f"{moving:.3g} m/s is not below {MOVING_SHARE:g} x field.speed_m_s = {MOVING_SHARE * mission.speed_m_s:.3g} m/s: "
                "an obstacle as fast as the vehicle cannot be evaded (the field needs the vehicle's speed relative "
                "to the obstacle to get round it); slow the obstacle or raise field.speed_m_s",
            )

    # the path must be reachable
    if not too_fast:
        _check_path_reachable(mission, read, placed, file)

    # speed
    speed = mission.speed_m_s
    speed_line = read.field_map.key_line("speed_m_s") if read.field_map else 1
    if speed > mission.limits.speed_max_m_s:
        file.report(
            speed_line,
            "field.speed_m_s",
            f"{speed:g} m/s is above limits.speed_max_m_s = {mission.limits.speed_max_m_s:g} m/s; "
            "lower the speed or raise the limit",
        )

    # lean limit: a steady turn of radius R at speed Kv needs Kv^2/R of lateral acceleration.
    angle = mission.limits.angle_max_deg
    a_max = _LEAN_SHARE * G_M_S2 * math.tan(math.radians(angle))
    formula = f"Kv^2/R <= 0.5 g tan(limits.angle_max_deg) = 0.5 x {G_M_S2:g} x tan({angle:g} deg) = {a_max:.3g} m/s^2"

    def lean_advice(radius: float, what: str, key_for=lambda r: r) -> str:
        speed_ok = math.sqrt(a_max * radius)
        angle_ok = math.degrees(math.atan(speed * speed / radius / (_LEAN_SHARE * G_M_S2)))
        options = [f"lower field.speed_m_s to <= {math.floor(speed_ok * 100) / 100:g} m/s"]
        radius_ok = speed * speed / a_max  # inf for a speed near the float range: no radius helps
        if math.isfinite(radius_ok) and math.isfinite(key_for(radius_ok)):
            options.append(f"make {what} >= {math.ceil(key_for(radius_ok) * 100) / 100:g} m")
        if angle_ok <= _ANGLE_MAX_DEG:
            options.append(f"raise limits.angle_max_deg to >= {math.ceil(angle_ok * 10) / 10:g} deg")
        return ", ".join(options[:-1]) + " or " + options[-1]

    shape = path.shape
    key = _SHAPES[shape][2]
    where = _path_map(read, path)
    if key is not None and speed * speed / path.min_turn_radius_m > a_max:
        radius = path.min_turn_radius_m
        need = speed * speed / radius
        line = where.key_line(key) if where else 1
        if shape == "ellipse":
            major = path.semi_major_m
            detail = (f"its tightest turn, b^2/a = {path.semi_minor_m:g}^2/{major:g} = {radius:.4g} m at the ends of "
                      f"the major axis, needs Kv^2/R = {speed:g}^2/{radius:.4g} = {need:.3g} m/s^2")
            advice = lean_advice(radius, key, lambda r: math.sqrt(major * r))
        else:
            detail = f"Kv^2/R = {speed:g}^2/{radius:g} = {need:.3g} m/s^2"
            advice = lean_advice(radius, key)
        file.report(line, f"path.{shape}.{key}",
                    f"too tight for the lean limit at this speed: {detail}, but {formula}; {advice}")

    # fence
    fence = mission.limits.fence
    fence_text = f"limits.fence.radius_m = {fence.radius_m:g} m"
    if math.hypot(*start) > fence.radius_m:
        file.report(
            read.top.key_line("start"),
            "start",
            f"is {math.hypot(*start):.4g} m from home, outside the fence ({fence_text})",
        )
    if path.closed:
        reach = path.reach_m((0.0, 0.0))
        if reach > fence.radius_m:
            what = _SHAPES[shape][1].removeprefix("the ")
            file.report(
                where.line if where else 1,
                f"path.{shape}",
                f"reaches {reach:.4g} m from home, outside the fence ({fence_text}); move the {what} "
                "closer to home, shrink it, or enlarge the fence",
            )
    elif isinstance(path, LinePath) and read.line is not None:
        _check_line(mission, path, read, file, fence_text)
    for p in placed:
        o = p.obstacle
        if o.moving:
            continue  # it crosses the fence as it moves: not the mission's to keep inside
        reach = math.hypot(*o.centre_enu_m) + o.radius_m
        if reach > fence.radius_m:
            p.file.report(p.line, p.field, f"reaches {reach:.4g} m from home, outside the fence ({fence_text})")
    if mission.altitude_m >= fence.alt_max_m:
        file.report(
            read.top.key_line("altitude_m"),
            "altitude_m",
            f"{mission.altitude_m:g} m is not below the fence ceiling limits.fence.alt_max_m = "
            f"{fence.alt_max_m:g} m; fly lower or raise the ceiling",
        )


def _check_line(mission: Mission, path: LinePath, read: _Read, file: _File, fence_text: str) -> None:
    """A line leaves any fence: it must end by time, and the stretch flown (from the foot of the
    start on the line, ``end.time_s`` at ``speed_m_s``) must lie inside the fence."""
    end = mission.end
    end_line = read.end.line if read.end else 1
    if end.laps is not None:
        file.report(
            read.end.key_line("laps") if read.end else 1,
            "end.laps",
            "laps count turns of a closed path (circle, rounded_polygon, ellipse); a line path ends by time_s",
        )
    if end.time_s is None:
        file.report(end_line, "end.time_s", "a line path needs time_s: a line leaves any fence")
        return
    direction = np.array([math.cos(path.heading_enu_rad), math.sin(path.heading_enu_rad)])
    foot = path.closest_point_enu_m(np.array(mission.start_enu_m))
    finish = foot + direction * mission.speed_m_s * end.time_s
    radius = mission.limits.fence.radius_m
    if np.hypot(*foot) > radius:
        file.report(
            read.line.line,
            "path.line",
            f"passes {np.hypot(*foot):.4g} m from home at its closest to start, outside the fence ({fence_text})",
        )
    elif np.hypot(*finish) > radius:
        along = float(foot @ direction)
        reach = -along + math.sqrt(along * along - float(foot @ foot) + radius * radius)
        file.report(
            read.end.key_line("time_s") if read.end else 1,
            "end.time_s",
            f"after {end.time_s:g} s at {mission.speed_m_s:g} m/s along the line the vehicle is "
            f"{np.hypot(*finish):.4g} m from home, outside the fence ({fence_text}); "
            f"end by {math.floor(reach / mission.speed_m_s * 10) / 10:g} s",
        )
