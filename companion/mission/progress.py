"""Progress along the path: laps flown and whether the follow phase's end condition is met.

Pure functions of the mission and the measured positions, shared by ``simulate`` and ``fly``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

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
    new_time = progress.follow_time_s + dt_s
    if not path.closed:
        return replace(progress, follow_time_s=new_time)
    p = (float(pos_enu_m[0]), float(pos_enu_m[1]))
    arc = path.ccw_arc_length_m(p)
    if progress.last_arc_m is None:
        reached = abs(path.signed_distance_m(p)) < _ON_PATH_M
        return Progress(laps=progress.laps, follow_time_s=new_time, last_arc_m=arc if reached else None)
    length = path.length_m()
    swept = (arc - progress.last_arc_m + 0.5 * length) % length - 0.5 * length
    laps = progress.laps + path.direction * swept / length
    return Progress(laps=laps, follow_time_s=new_time, last_arc_m=arc)


def end_reached(end: EndCondition, progress: Progress, duration_s: float | None = None) -> bool:
    """Whether the follow phase is over: laps or time reached (whichever comes first), or the
    `duration_s` override (which replaces the mission's time and laps)."""
    if duration_s is not None:
        return progress.follow_time_s >= duration_s - 1e-9
    if end.time_s is not None and progress.follow_time_s >= end.time_s - 1e-9:
        return True
    return end.laps is not None and progress.laps >= end.laps

