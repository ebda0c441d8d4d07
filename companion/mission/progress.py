"""Progress along the path: laps flown and whether the follow phase's end condition is met.

Pure functions of the mission and the measured positions, shared by ``simulate`` and ``fly``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from companion.mission import EndCondition

_ON_PATH_M = 0.5


@dataclass(frozen=True)
class Progress:
    """Laps flown on the path and the time spent following, seconds.  Laps are the arc length of
    the path's closest point swept in the path's direction of travel, over the path's length
    (for a circle: the angle swept round its centre), counted from the moment the vehicle first
    comes within 0.5 m of the path: a detour round an obstacle on the path counts as the stretch
    of path it replaces.  One tick sweeps the shorter way round (a closest point jumping across a
    corner's medial axis moves a little, never half a lap)."""

    laps: float = 0.0
    follow_time_s: float = 0.0
    last_arc_m: float | None = None


def advance(progress: Progress, path, pos_enu_m, dt_s: float) -> Progress:
    """Progress after one tick at `pos_enu_m` (ENU metres).  Laps are counted on closed paths
    (circle, rounded polygon, ellipse) by their ``ccw_arc_length_m``; a line has none."""
    return track(progress, path, [pos_enu_m[:2]], dt_s)[0]


def track(progress: Progress, path, points_enu_m, dt_s: float, end: EndCondition | None = None,
          duration_s: float | None = None) -> tuple[Progress, int]:
    """Progress after each of ``points_enu_m`` (N, 2; one a tick of ``dt_s``) in turn, by
    :func:`advance`'s rule, stopping at the first after which ``end`` (with ``duration_s``, as in
    :func:`end_reached`) is met: (the progress there, its index), or (the progress after them
    all, -1).  The arc lengths and distances to the path are computed for all the points at once."""
    points = np.asarray(points_enu_m, dtype=float).reshape(-1, 2)
    laps, time_s, last = progress.laps, progress.follow_time_s, progress.last_arc_m
    closed = path.closed and len(points) > 0
    if closed:
        arcs = path.ccw_arc_lengths_m(points)
        near = np.abs(path.signed_distances_m(points)) < _ON_PATH_M if last is None else None
        length, direction = path.length_m(), path.direction
    for i in range(len(points)):
        time_s += dt_s
        if closed:
            arc = float(arcs[i])
            if last is None:
                if near[i]:
                    last = arc
            else:
                swept = (arc - last + 0.5 * length) % length - 0.5 * length
                laps = laps + direction * swept / length
                last = arc
        if end is not None and _ended(end, laps, time_s, duration_s):
            return Progress(laps, time_s, last), i
    return Progress(laps, time_s, last), -1


def end_reached(end: EndCondition, progress: Progress, duration_s: float | None = None) -> bool:
    """Whether the follow phase is over: laps or time reached (whichever comes first), or the
    `duration_s` override (which replaces the mission's time and laps)."""
    return _ended(end, progress.laps, progress.follow_time_s, duration_s)


def _ended(end: EndCondition, laps: float, follow_time_s: float, duration_s: float | None) -> bool:
    if duration_s is not None:
        return follow_time_s >= duration_s - 1e-9
    if end.time_s is not None and follow_time_s >= end.time_s - 1e-9:
        return True
    return end.laps is not None and laps >= end.laps
