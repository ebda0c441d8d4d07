"""What the field does with a mission's obstacle layout, in words (``companion check`` prints it).

:func:`describe_layout` lists, for a :class:`~companion.mission.model.Mission`, how its field
adapts (merging, braking), the bodies it flies round
(:attr:`companion.core.field.VelocityField.bodies`) and the obstacles each stands for, the
obstacles tighter than a steady turn at the mission's speed allows (``Kv^2 / R`` above ``a``, the
lateral acceleration a steady turn may use, :attr:`Mission.turn_accel_m_s2`: the default field
slows round them, the published field does not adapt), and the bodies that lie on the path (the
vehicle leaves the path round them and rejoins it).  Obstacles are named as in the file:
``obstacles[i] 'name'``."""

from __future__ import annotations

import math

import numpy as np

from companion.core.field import CRAWL_FLIP_S, Body, Obstacle
from companion.mission.model import TURN_LEAN_SHARE, Mission


_SAMPLE_SPACING_M = 0.05  # along the path, for the checks that it can be reached
_MIN_SAMPLES = 720
_MAX_SAMPLES = 200_000


def _path_samples_enu_m(mission: Mission) -> np.ndarray | None:
    """Points along what is flown of the path, ``_SAMPLE_SPACING_M`` apart (no more than
    ``_MAX_SAMPLES`` of them, farther apart on a path longer than 10 km), as an array
    (N, 2): the whole of a closed path (circle, rounded polygon, ellipse), or the stretch of line from the foot of the start flown in
    ``end.time_s`` (None when a line has no time to end by; that is reported elsewhere)."""
    path = mission.path

    def count_for(length_m: float) -> int:
        # bounded before it is rounded: a radius or a stretch of 10,000 km would ask for billions
        # of points (and one near the float range for an infinite number)
        return int(max(_MIN_SAMPLES, min(_MAX_SAMPLES, math.ceil(min(length_m / _SAMPLE_SPACING_M, _MAX_SAMPLES)))))

    if path.closed:
        return path.points_enu_m(count_for(path.length_m()))
    if mission.end.time_s is None:
        return None
    direction = np.array([math.cos(path.heading_enu_rad), math.sin(path.heading_enu_rad)])
    point = np.array(path.point_enu_m, dtype=float)
    foot = point + float((np.array(mission.start_enu_m) - point) @ direction) * direction
    length = mission.speed_m_s * mission.end.time_s
    count = count_for(length + _SAMPLE_SPACING_M)
    return foot + np.linspace(0.0, length, count)[:, None] * direction


def _label(index: int, obstacle: Obstacle) -> str:
    return f"obstacles[{index}]" + (f" '{obstacle.name}'" if obstacle.name else "")


def _members(mission: Mission, body: Body) -> str:
    labels = [_label(i, mission.obstacles[i]) for i in body.members]
    return labels[0] if len(labels) == 1 else ", ".join(labels[:-1]) + " and " + labels[-1]


def _path_distance_m(path, point: tuple[float, float]) -> float:
    """Distance from a point to the path (the whole line, or the closed path)."""
    return abs(path.signed_distance_m(point))


def _g(value: float) -> str:
    return f"{value:.3g}"


def _at(point: tuple[float, float]) -> str:
    """A position to the centimetre, as (east, north)."""
    return "(" + ", ".join(_cm(v) for v in point) + ")"


def _cm(value: float) -> str:
    text = f"{value:.2f}".rstrip("0").rstrip(".")
    return "0" if text in ("-0", "") else text


def describe_layout(mission: Mission) -> list[str]:
    """One line per fact about the layout (see the module docstring); no line ends in a newline."""
    field = mission.velocity_field()
    options = field.options
    speed = mission.speed_m_s
    accel = mission.turn_accel_m_s2
    margin = options.margin_m
    angle = mission.limits.angle_max_deg
    lean = (
        f"a = {TURN_LEAN_SHARE:g} g tan(limits.angle_max_deg {angle:g} deg) = {_g(accel)} m/s^2, "
        "the lateral acceleration a steady turn may use"
    )
    lines: list[str] = []
    adapts = options.brake_gain_per_s > 0.0
    merges = options.merge_gap_m is not None
    if adapts or merges:
        lines.append(
            "field: adapted to the layout: "
            + (
                f"obstacles whose field discs overlap or leave a gap under {_g(options.merge_gap_m)} m are flown "
                "round as one body; "
                if merges
                else ""
            )
            + (
                f"the speed slows where the obstacles bend the field faster than the law can follow "
                f"(field.brake_gain_per_s = {_g(options.brake_gain_per_s)} 1/s)"
                if adapts
                else "no braking"
            )
        )
    else:
        lines.append("field: the published variant, not adapted to the layout (no merging, no braking)")
    if not mission.obstacles:
        lines.append("obstacles: none")
        return lines

    for number, body in enumerate(field.bodies, start=1):
        centre = _at(body.centre_enu_m)
        if body.merged:
            line = (
                f"body {number}: {_members(mission, body)}, flown round as one: their field discs overlap or "
                f"leave gaps under {_g(options.merge_gap_m)} m, so the field goes round the group, the convex "
                f"hull of their field discs (within {_g(body.radius_m)} m of {centre})"
            )
        else:
            line = f"body {number}: {_members(mission, body)}, field radius {_g(body.radius_m)} m centred {centre}"
        if options.circulates:
            line += "; the field turns round it " + ("counter-clockwise" if body.sense > 0 else "clockwise")
            if any(mission.obstacles[i].sense == 0 and field.obstacles[i].sense != 0 for i in body.members):
                line += (" (for the route from the start: the other way, the ideal route crawls round it for "
                         f"{_g(CRAWL_FLIP_S)} s or more longer)")
        lines.append(line)

    for i, o in enumerate(mission.obstacles):
        own = o.radius_m + margin
        own_text = f"{o.radius_m:g} + field.margin_m {margin:g} = {_g(own)} m" if margin > 0 else f"{o.radius_m:g} m"
        need = speed * speed / own
        if need <= accel:
            continue
        tight = (
            f"{_label(i, o)}: field radius {own_text}, tighter than a turn at {speed:g} m/s allows "
            f"(Kv^2/R = {_g(need)} m/s^2 > a = {_g(accel)} m/s^2, {lean}); "
        )
        if adapts:
            lines.append(tight + f"the speed slows round it, to about sqrt(a R) = {_g(math.sqrt(accel * own))} m/s")
        else:
            lines.append(tight + "the published field does not adapt, so the turn round it may ask for more than the lean limit")

    on_path = []
    samples = _path_samples_enu_m(mission)
    for number, body in enumerate(field.bodies, start=1):
        distance = _path_distance_m(mission.path, body.centre_enu_m)
        if body.merged and samples is not None and bool(np.any(body.clearances_m(samples) < 0.0)):
            on_path.append(
                f"on the path: body {number} ({_members(mission, body)}): the path crosses its hull; the "
                "vehicle leaves the path round it and rejoins it"
            )
        elif not body.merged and distance < body.radius_m:
            on_path.append(
                f"on the path: body {number} ({_members(mission, body)}): the path passes {_g(distance)} m from "
                f"its centre, inside its field radius {_g(body.radius_m)} m; the vehicle leaves the path round "
                "it and rejoins it"
            )
    lines.extend(on_path or ["on the path: nothing (the path is clear of every body's field disc)"])
    return lines
