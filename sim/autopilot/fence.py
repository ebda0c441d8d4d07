"""Geofences: the zones a ground station uploads (MAV_MISSION_TYPE_FENCE) and the breach check.

Zones are kept as uploaded, in local NED metres relative to home (the protocol converts the
items' latitude/longitude with :func:`companion.core.frames.ned_from_geodetic`):

* :class:`FenceCircle`  MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004): centre and
  radius (param1, m).
* :class:`FencePolygon` consecutive MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) /
  _EXCLUSION (5002) items, param1 = vertex count of the polygon; at least 3 vertices.
* the return point (MAV_CMD_NAV_FENCE_RETURN_POINT, 5000) is stored and not used.

Breach rules (ArduPilot AC_Fence; ``types`` is FENCE_TYPE's bitmask):

* bit 1 (max altitude): altitude above home > alt_max_m
* bit 2 (circle): horizontal distance from home > radius_m
* bit 4 (polygon, i.e. the uploaded zones): outside every inclusion zone (when there is at least
  one), or inside any exclusion zone
* bit 8 (min altitude): altitude above home < alt_min_m (only once the vehicle has flown above it)

:func:`breaches` is pure: position in, the set of breached kinds out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

FENCE_TYPE_ALT_MAX, FENCE_TYPE_CIRCLE, FENCE_TYPE_POLYGON, FENCE_TYPE_ALT_MIN = 1, 2, 4, 8

CMD_RETURN_POINT, CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION = 5000, 5001, 5002
CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION = 5003, 5004
FENCE_COMMANDS = frozenset({CMD_RETURN_POINT, CMD_POLY_INCLUSION, CMD_POLY_EXCLUSION, CMD_CIRCLE_INCLUSION, CMD_CIRCLE_EXCLUSION})


class Breach(Enum):
    """Kinds of breach (FENCE_STATUS.breach_type: MAXALT 2, MINALT 1, BOUNDARY 3)."""

    ALT_MAX = "max altitude"
    ALT_MIN = "min altitude"
    CIRCLE = "circle"
    ZONE = "polygon"


@dataclass(frozen=True)
class FenceCircle:
    """A circular zone: centre NED (north, east) m from home, radius m."""

    center_n_m: float
    center_e_m: float
    radius_m: float
    inclusion: bool

    def contains(self, n: float, e: float) -> bool:
        return math.hypot(n - self.center_n_m, e - self.center_e_m) <= self.radius_m


@dataclass(frozen=True)
class FencePolygon:
    """A polygonal zone: vertices NED (north, east) m from home, in order."""

    vertices_ne_m: tuple[tuple[float, float], ...]
    inclusion: bool

    def __post_init__(self) -> None:
        if len(self.vertices_ne_m) < 3:
            raise ValueError(f"a fence polygon needs at least 3 vertices, got {len(self.vertices_ne_m)}")

    def contains(self, n: float, e: float) -> bool:
        """Even-odd ray test in the (east, north) plane."""
        inside = False
        v = self.vertices_ne_m
        j = len(v) - 1
        for i in range(len(v)):
            ni, ei = v[i]
            nj, ej = v[j]
            if (ni > n) != (nj > n):
                e_cross = ei + (n - ni) * (ej - ei) / (nj - ni)
                if e < e_cross:
                    inside = not inside
            j = i
        return inside


@dataclass(frozen=True)
class FenceZones:
    """The uploaded zones, and the raw items they came from (for download)."""

    circles: tuple[FenceCircle, ...] = ()
    polygons: tuple[FencePolygon, ...] = ()
    return_point_ne_m: tuple[float, float] | None = None
    items: tuple = field(default=(), compare=False)  # the MISSION_ITEM_INT fields as uploaded

    @property
    def inclusions(self) -> tuple:
        return tuple(z for z in (*self.circles, *self.polygons) if z.inclusion)

    @property
    def exclusions(self) -> tuple:
        return tuple(z for z in (*self.circles, *self.polygons) if not z.inclusion)


@dataclass(frozen=True)
class FenceConfig:
    """Fence parameters (ArduPilot FENCE_*): enabled, FENCE_TYPE bitmask, FENCE_ACTION,
    FENCE_ALT_MAX / FENCE_ALT_MIN (m above home), FENCE_RADIUS (m), FENCE_MARGIN (m)."""

    enabled: bool = False
    types: int = FENCE_TYPE_ALT_MAX | FENCE_TYPE_CIRCLE | FENCE_TYPE_POLYGON
    action: int = 1
    alt_max_m: float = 100.0
    alt_min_m: float = -10.0
    radius_m: float = 300.0
    margin_m: float = 2.0


def breaches(config: FenceConfig, zones: FenceZones, pos_n_m: float, pos_e_m: float, alt_m: float,
             alt_min_armed: bool = False) -> frozenset[Breach]:
    """The fence kinds breached at a position (NED north/east m from home, altitude m above
    home); empty when the fence is disabled.  ``alt_min_armed``: the vehicle has been above the
    minimum altitude since take-off (the min-altitude fence only applies after that)."""
    if not config.enabled:
        return frozenset()
    out = set()
    t = config.types
    if t & FENCE_TYPE_ALT_MAX and alt_m > config.alt_max_m:
        out.add(Breach.ALT_MAX)
    if t & FENCE_TYPE_ALT_MIN and alt_min_armed and alt_m < config.alt_min_m:
        out.add(Breach.ALT_MIN)
    if t & FENCE_TYPE_CIRCLE and config.radius_m > 0.0 and math.hypot(pos_n_m, pos_e_m) > config.radius_m:
        out.add(Breach.CIRCLE)
    if t & FENCE_TYPE_POLYGON:
        inc = zones.inclusions
        if inc and not any(z.contains(pos_n_m, pos_e_m) for z in inc):
            out.add(Breach.ZONE)
        elif any(z.contains(pos_n_m, pos_e_m) for z in zones.exclusions):
            out.add(Breach.ZONE)
    return frozenset(out)
