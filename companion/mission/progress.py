"""Progress along the path: laps flown and whether the follow phase's end condition is met.

Pure functions of the mission and the measured positions, shared by ``simulate`` and ``fly``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from companion.core.field import CirclePath
from companion.mission import EndCondition

_ON_PATH_M = 0.5


@dataclass(frozen=True)
class Progress:
    """Laps flown on the path and the time spent following, seconds.  Laps are the angle swept
    round the circle's centre in the path's direction of travel, counted from the moment the
    vehicle first comes within 0.5 m of the path: a detour round an obstacle on the path counts
    as the stretch of path it replaces."""

    laps: float = 0.0
    follow_time_s: float = 0.0
    last_angle_rad: float | None = None


def advance(progress: Progress, path, pos_enu_m, dt_s: float) -> Progress:
    """Progress after one tick at `pos_enu_m` (ENU metres).  Laps are counted on circles only."""
    new_time = progress.follow_time_s + dt_s
    if not isinstance(path, CirclePath):
        return replace(progress, follow_time_s=new_time)
    dx = float(pos_enu_m[0]) - path.centre_enu_m[0]
    dy = float(pos_enu_m[1]) - path.centre_enu_m[1]
    angle = math.atan2(dy, dx)
    if progress.last_angle_rad is None:
        reached = abs(math.hypot(dx, dy) - path.radius_m) < _ON_PATH_M
        return Progress(laps=progress.laps, follow_time_s=new_time, last_angle_rad=angle if reached else None)
    swept = (angle - progress.last_angle_rad + math.pi) % (2 * math.pi) - math.pi
    laps = progress.laps + path.direction * swept / (2 * math.pi)
    return Progress(laps=laps, follow_time_s=new_time, last_angle_rad=angle)


def end_reached(end: EndCondition, progress: Progress, duration_s: float | None = None) -> bool:
    """Whether the follow phase is over: laps or time reached (whichever comes first), or the
    `duration_s` override (which replaces the mission's time and laps)."""
    if duration_s is not None:
        return progress.follow_time_s >= duration_s - 1e-9
    if end.time_s is not None and progress.follow_time_s >= end.time_s - 1e-9:
        return True
    return end.laps is not None and progress.laps >= end.laps

