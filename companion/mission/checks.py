"""The whole-mission checks: those that relate the parts of a built mission to each other.

:func:`_check_mission` takes a :class:`~companion.mission.model.Mission` whose every field is
valid, the mappings its parts were read from (:class:`_Read`, for lines) and its obstacles with
where they were written; it reports each problem (start, path and obstacles against keep-outs,
overlapping obstacles, speed, lean limit, fence) at the item a user would change, naming the other
item's file and line in the message, and returns nothing.  :func:`_check_overlaps` alone serves an
obstacle file loaded without a mission.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from companion.core.control import G_M_S2
from companion.core.field import CirclePath, LinePath, Obstacle
from companion.mission.model import Mission
from companion.mission.placement import _Placed
from companion.mission.schema import _ANGLE_MAX_DEG
from companion.mission.yaml_nodes import _File, _Map


_CENTRE_TOLERANCE_M = 1e-3
_LEAN_SHARE = 0.5  # of g tan(angle_max) a steady turn may use


@dataclass
class _Read:
    """The mappings the parts of a mission were read from, for the whole-mission checks' lines."""

    top: _Map
    circle: _Map | None = None
    line: _Map | None = None
    field_map: _Map | None = None
    end: _Map | None = None


def _check_overlaps(placed: Sequence[_Placed], margin_m: float) -> None:
    for j, b in enumerate(placed):
        for a in placed[:j]:
            oa, ob = a.obstacle, b.obstacle
            distance = math.dist(oa.centre_enu_m, ob.centre_enu_m)
            reach = oa.radius_m + ob.radius_m + 2.0 * margin_m
            if distance < reach:
                with_margin = f" + 2 x field.margin_m {margin_m:g}" if margin_m > 0 else ""
                b.file.report(
                    b.line,
                    b.field,
                    f"overlaps {a.label}: centres {distance:.3g} m apart, closer than the radii "
                    f"{oa.radius_m:g} + {ob.radius_m:g}{with_margin} = {reach:.3g} m; the field is "
                    "undefined between overlapping obstacles: move them apart or merge them into one",
                )


def _check_mission(mission: Mission, read: _Read, placed: Sequence[_Placed], file: _File) -> None:
    """The checks that relate parts of a mission (listed in :mod:`companion.mission`)."""
    margin = mission.field_options.margin_m
    keep = max(margin, mission.limits.min_clearance_m)
    keep_source = "field.margin_m" if margin >= mission.limits.min_clearance_m else "limits.min_clearance_m"

    def keep_text(o: Obstacle) -> str:
        return f"radius {o.radius_m:g} m + {keep_source} {keep:g} m" if keep > 0 else f"radius {o.radius_m:g} m"
    start = mission.start_enu_m
    path = mission.path
    circle = path if isinstance(path, CirclePath) else None

    # start
    for p in placed:
        o = p.obstacle
        distance = math.dist(start, o.centre_enu_m)
        if distance < o.radius_m + keep:
            file.report(
                read.top.key_line("start"),
                "start",
                f"is inside {p.label}: {distance:.3g} m from its centre, less than its {keep_text(o)} = "
                f"{o.radius_m + keep:.3g} m; start outside every obstacle",
            )
    if circle is not None and math.dist(start, circle.centre_enu_m) < _CENTRE_TOLERANCE_M:
        file.report(
            read.top.key_line("start"),
            "start",
            "is at the circle's centre, where the direction to the circle is undefined; "
            "start anywhere else (off the centre by more than 1 mm)",
        )

    # path against obstacles
    for p in placed:
        o = p.obstacle
        if circle is not None:
            distance = abs(math.dist(o.centre_enu_m, circle.centre_enu_m) - circle.radius_m)
            path_text = f"the circle path ({file.name}:{read.circle.line})" if read.circle else "the circle path"
        else:
            distance = abs(path.signed_distance_m(o.centre_enu_m))
            path_text = f"the line path ({file.name}:{read.line.line})" if read.line else "the line path"
        if distance < o.radius_m + keep:
            p.file.report(
                p.line,
                p.field,
                f"{path_text} passes {distance:.3g} m from this obstacle's centre, inside its "
                f"{keep_text(o)} = {o.radius_m + keep:.3g} m: the path must stay clear of every "
                "obstacle; move or shrink the obstacle, or move the path",
            )

    _check_overlaps(placed, margin)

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

    def lean_advice(radius: float, what: str) -> str:
        speed_ok = math.sqrt(a_max * radius)
        angle_ok = math.degrees(math.atan(speed * speed / radius / (_LEAN_SHARE * G_M_S2)))
        options = [
            f"lower field.speed_m_s to <= {math.floor(speed_ok * 100) / 100:g} m/s",
            f"make {what} >= {math.ceil(speed * speed / a_max * 100) / 100:g} m",
        ]
        if angle_ok <= _ANGLE_MAX_DEG:
            options.append(f"raise limits.angle_max_deg to >= {math.ceil(angle_ok * 10) / 10:g} deg")
        return ", ".join(options[:-1]) + " or " + options[-1]

    if circle is not None and speed * speed / circle.radius_m > a_max:
        need = speed * speed / circle.radius_m
        line = read.circle.key_line("radius_m") if read.circle else 1
        file.report(
            line,
            "path.circle.radius_m",
            f"too tight for the lean limit at this speed: Kv^2/R = {speed:g}^2/{circle.radius_m:g} = "
            f"{need:.3g} m/s^2, but {formula}; {lean_advice(circle.radius_m, 'radius_m')}",
        )
    for p in placed:
        radius = p.obstacle.radius_m + margin
        if speed * speed / radius > a_max:
            what = "radius_m + field.margin_m" if margin > 0 else "radius_m"
            p.file.report(
                p.radius_line,
                f"{p.field}.radius_m",
                f"too tight to fly around at this speed: Kv^2/R = {speed:g}^2/{radius:g} = "
                f"{speed * speed / radius:.3g} m/s^2 with R = {what}, but {formula}; {lean_advice(radius, what)}",
            )

    # fence
    fence = mission.limits.fence
    fence_text = f"limits.fence.radius_m = {fence.radius_m:g} m"
    if math.hypot(*start) > fence.radius_m:
        file.report(
            read.top.key_line("start"),
            "start",
            f"is {math.hypot(*start):.4g} m from home, outside the fence ({fence_text})",
        )
    if circle is not None:
        reach = math.hypot(*circle.centre_enu_m) + circle.radius_m
        if reach > fence.radius_m:
            file.report(
                read.circle.line if read.circle else 1,
                "path.circle",
                f"reaches {reach:.4g} m from home, outside the fence ({fence_text}); move the circle "
                "closer to home, shrink it, or enlarge the fence",
            )
    elif isinstance(path, LinePath) and read.line is not None:
        _check_line(mission, path, read, file, fence_text)
    for p in placed:
        o = p.obstacle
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
            "laps count turns of a circle; a line path ends by time_s",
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
