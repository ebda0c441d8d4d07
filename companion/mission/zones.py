"""Fence zones (latitude/longitude circles and polygons, inclusion or exclusion) to a mission's
obstacles and fence: the one conversion behind a QGroundControl ``.plan``'s geofence
(:mod:`companion.mission.qgc_plan`) and the autopilot's own fence (MAV_MISSION_TYPE_FENCE,
downloaded by :mod:`companion.mavlink.mission_protocol`).

Rules (the mission's fence is a circle about home, ``limits.fence.radius_m``; obstacles are circles):

* an exclusion circle is an obstacle of that radius (at least ``_OBSTACLE_RADIUS_MIN_M``: a
  smaller one is refused, it cannot be flown round as a field obstacle);
* an exclusion polygon is approximated by the one circle covering it (centred at the middle of its
  vertices' extent, through the farthest vertex), noted with how much larger it is;
* an inclusion circle gives the largest circle about home inside it (its radius minus its centre's
  distance from home, noted when off home); home outside it is refused;
* an inclusion polygon gives the largest circle about home inside it: the distance from home to
  its nearest edge, noted; home outside it is refused;
* several inclusion zones give the smallest such radius (the vehicle must stay inside all).

Positions go through the caller's ``enu(zone, index, lat_deg, lon_deg)`` (the project's one
geodetic conversion, :mod:`companion.mission.placement`); refusals through ``report(zone,
message)``, so a .plan names the file, line and JSON item and a fence download names the item.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from companion.core.field import Obstacle
from companion.mission.schema import _OBSTACLE_RADIUS_MIN_M

_FENCE_CENTRE_TOLERANCE_M = 0.01  # an inclusion circle this close to home is taken as centred on it


@dataclass(frozen=True)
class Zone:
    """One fence zone as written: a circle (``vertices_deg`` its centre, ``radius_m``) or a
    polygon (``vertices_deg`` in order, ``radius_m`` None); ``where`` names it in notes and as
    the obstacle's name (``geoFence.circles[2]``, ``fence item 3``)."""

    inclusion: bool
    vertices_deg: tuple[tuple[float, float], ...]
    radius_m: float | None
    where: str

    @property
    def is_circle(self) -> bool:
        return self.radius_m is not None


@dataclass(frozen=True)
class ZoneContents:
    """What zones give a mission: obstacles (each with its zone), the fence radius about home with
    the zone that set it (None: no inclusion zone), and the notes of what was approximated."""

    obstacles: tuple[tuple[Obstacle, Zone], ...]
    fence: tuple[float, Zone] | None
    notes: tuple[str, ...]


def _inside(point: tuple[float, float], xy: np.ndarray) -> bool:
    """Ray casting: whether ``point`` lies inside the polygon ``xy`` (N x 2)."""
    x, y = point
    inside = False
    for (x1, y1), (x2, y2) in zip(xy, np.roll(xy, -1, axis=0)):
        if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
            inside = not inside
    return inside


def _distance_to_edges(point: tuple[float, float], xy: np.ndarray) -> float:
    p = np.asarray(point, dtype=float)
    best = math.inf
    for a, b in zip(xy, np.roll(xy, -1, axis=0)):
        ab = b - a
        t = 0.0 if not ab.any() else float(np.clip(np.dot(p - a, ab) / np.dot(ab, ab), 0.0, 1.0))
        best = min(best, float(np.hypot(*(a + t * ab - p))))
    return best


def zones_to_mission(
    zones: Sequence[Zone],
    enu: Callable[[Zone, int, float, float], tuple[float, float] | None],
    report: Callable[[Zone, str], None],
    name: str,
) -> ZoneContents:
    """The obstacles (ENU metres from home), fence and notes of ``zones`` (see the module
    docstring); a zone that cannot be flown is reported and left out.  ``name`` prefixes the notes
    (the file, or "autopilot fence")."""
    notes: list[str] = []
    obstacles: list[tuple[Obstacle, Zone]] = []
    fence: tuple[float, Zone] | None = None
    for zone in zones:
        points = [enu(zone, i, lat, lon) for i, (lat, lon) in enumerate(zone.vertices_deg)]
        if None in points:
            continue
        if zone.is_circle:
            centre, radius = points[0], float(zone.radius_m)
            if not zone.inclusion:
                if radius < _OBSTACLE_RADIUS_MIN_M:
                    report(zone, f"an exclusion circle of radius {radius:g} m is smaller than the smallest obstacle "
                                 f"a mission may hold ({_OBSTACLE_RADIUS_MIN_M:g} m)")
                    continue
                obstacles.append((Obstacle(centre, radius, name=zone.where), zone))
                continue
            offset = math.hypot(*centre)
            about_home = radius - offset
            if about_home <= 0.0:
                report(zone, f"home lies outside this inclusion circle (its centre is {offset:.1f} m from home, its "
                             f"radius {radius:g} m): the mission's fence is a circle around home")
                continue
            if offset > _FENCE_CENTRE_TOLERANCE_M:
                notes.append(f"{name}: {zone.where}: inclusion circle centred {offset:.2f} m from home: the fence is "
                             f"the circle around home inside it, radius {about_home:.2f} m")
        else:
            xy = np.array(points, dtype=float)
            if len(xy) < 3:
                report(zone, f"a polygon needs 3 or more vertices, got {len(xy)}")
                continue
            if not zone.inclusion:
                centre = (xy.min(axis=0) + xy.max(axis=0)) / 2.0
                radius = max(float(np.max(np.hypot(*(xy - centre).T))), _OBSTACLE_RADIUS_MIN_M)
                area = 0.5 * abs(float(np.dot(xy[:, 0], np.roll(xy[:, 1], 1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], 1))))
                notes.append(f"{name}: {zone.where}: exclusion polygon of {len(xy)} vertices approximated by the "
                             f"circle covering it, radius {radius:.2f} m about ({centre[0]:.2f}, {centre[1]:.2f}) m ENU "
                             f"({math.pi * radius**2:.0f} m^2 for the polygon's {area:.0f} m^2)")
                obstacles.append((Obstacle((float(centre[0]), float(centre[1])), radius, name=zone.where), zone))
                continue
            if not _inside((0.0, 0.0), xy):
                report(zone, "home lies outside this inclusion polygon: the mission's fence is a circle around home "
                             "inside it")
                continue
            about_home = _distance_to_edges((0.0, 0.0), xy)
            notes.append(f"{name}: {zone.where}: inclusion polygon of {len(xy)} vertices: the fence is the circle "
                         f"around home inside it, radius {about_home:.2f} m (the distance from home to its nearest edge)")
        if fence is None or about_home < fence[0]:
            fence = (about_home, zone)
    return ZoneContents(tuple(obstacles), fence, tuple(notes))
