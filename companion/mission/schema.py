"""What a mission or obstacle file may hold, as data read by both the loader and the JSON Schema
generator: for each mapping its keys (in the order messages list them) and the rule of each value
(:class:`~companion.mission.yaml_nodes._Number` with its range and unit, ``_Choice``, ``_Bool``,
``_Text``, ``_Section``, or ``_Special`` for the values read by their own code: positions, the
path, the obstacles), the allowed values of each enumeration with what each maps to, and the
ranges shared by the readers (:mod:`.build`, :mod:`.placement`) and the checks (:mod:`.checks`).
The defaults are those of the dataclasses built (:mod:`.model`, :mod:`companion.core.control`,
:mod:`companion.core.field`), read from them here, never written again.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType
from typing import Any

from companion.core.control import HoldGains, ReferenceLimits, SaturationGains, VehicleModel
from companion.core.field import FieldOptions
from companion.mission.model import EndCondition, Fence, Limits, Mission
from companion.mission.simulation import SIMULATION
from companion.mission.yaml_nodes import _REQUIRED, _Bool, _Choice, _Number, _Section, _Special, _Text


def _default_of(cls: type, name: str) -> Any:
    """The default of a dataclass field (its factory's value for a factory)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return _REQUIRED


_DIRECTIONS = {"counter-clockwise": False, "clockwise": True}  # -> CirclePath.clockwise
_SENSES = {"counter-clockwise": 1, "clockwise": -1}  # -> Obstacle.sense
_VARIANTS = {"default": FieldOptions.default, "published": FieldOptions.published}
_ACTIONS = ("hold", "land", "return")
_SATURATORS = (3, 4)
_VORTEX_MAX = 2.0  # at 2 and above the stagnation points leave the wall into the open flow
_ANGLE_MIN_DEG, _ANGLE_MAX_DEG = 5.0, 80.0
_OBSTACLE_RADIUS_MIN_M = 0.1  # the smallest obstacle a mission may hold (a pole)

_LAT = _Number(unit="deg", lo=-90.0, hi=90.0, description="WGS-84 latitude")
_LON = _Number(unit="deg", lo=-180.0, hi=180.0, description="WGS-84 longitude")
_HOME = MappingProxyType(
    {"lat_deg": _LAT, "lon_deg": _LON, "alt_m": _Number(unit="m", default=0.0, description="altitude of home")}
)
_LOCAL = MappingProxyType(
    {"east_m": _Number(unit="m", description="east of home"), "north_m": _Number(unit="m", description="north of home")}
)
_GEODETIC = MappingProxyType({"lat_deg": _LAT, "lon_deg": _LON})
_POSITION = _Special("position", "{east_m, north_m} (metres from home) or {lat_deg, lon_deg} (WGS-84; needs a home)")

_CIRCLE = MappingProxyType({
    "centre": _POSITION,
    "radius_m": _Number(unit="m", lo=0.0, lo_open=True),
    "direction": _Choice(tuple(_DIRECTIONS), "counter-clockwise", "seen from above"),
})
_LINE = MappingProxyType({"point": _POSITION, "heading_deg": _Number(unit="deg, clockwise from north")})
_POSITIONS = _Special("positions", "a list of at least 3 positions, the polygon's vertices in order (either way round)")
_ROUNDED_POLYGON = MappingProxyType({
    "vertices": _POSITIONS,
    "corner_radius_m": _Number(
        unit="m", lo=0.0, lo_open=True, default=None,
        description="the corners' arcs; default and least: the smallest turn at field.speed_m_s, "
                    "speed^2 / (0.5 g tan(limits.angle_max_deg)), to the centimetre above",
    ),
    "direction": _Choice(tuple(_DIRECTIONS), "counter-clockwise", "seen from above"),
})
_ELLIPSE = MappingProxyType({
    "centre": _POSITION,
    "semi_major_m": _Number(unit="m", lo=0.0, lo_open=True),
    "semi_minor_m": _Number(unit="m", lo=0.0, lo_open=True, description="<= semi_major_m"),
    "heading_deg": _Number(unit="deg, clockwise from north", default=0.0, description="of the major axis"),
    "direction": _Choice(tuple(_DIRECTIONS), "counter-clockwise", "seen from above"),
})
_PATH = MappingProxyType({
    "circle": _Section(_CIRCLE, required=("centre", "radius_m"), nullable=False),
    "line": _Section(_LINE, required=("point", "heading_deg"), nullable=False),
    "rounded_polygon": _Section(_ROUNDED_POLYGON, required=("vertices",), nullable=False),
    "ellipse": _Section(_ELLIPSE, required=("centre", "semi_major_m", "semi_minor_m"), nullable=False),
})
_PATH_TEXT = "exactly one of circle / line / rounded_polygon / ellipse"

_FIELD_DEFAULT = FieldOptions.default()
_FIELD = MappingProxyType({
    "gamma_per_m": _Number(unit="1/m", lo=0.0, lo_open=True, default=_default_of(Mission, "gamma_per_m"),
                           description="eq. (36) gamma"),
    "speed_m_s": _Number(unit="m/s", lo=0.0, lo_open=True, default=_default_of(Mission, "speed_m_s"),
                         description="Kv of eq. (37), <= limits.speed_max_m_s"),
    "variant": _Choice(tuple(_VARIANTS), "default", "published: the field exactly as in the paper"),
    "vortex": _Number(
        unit="at 2 or more the stagnation points leave the wall into the open flow",
        lo=0.0, hi=_VORTEX_MAX, hi_open=True, default=_FIELD_DEFAULT.vortex,
        description="default: the variant's",
    ),
    "margin_m": _Number(unit="m", lo=0.0, default=_FIELD_DEFAULT.margin_m, description="default: the variant's"),
    "smooth_blend": _Bool(_FIELD_DEFAULT.smooth_blend, "default: the variant's"),
    "brake_gain_per_s": _Number(unit="1/s", lo=0.0, default=_FIELD_DEFAULT.brake_gain_per_s,
                                description="0 = no braking; default: the variant's"),
    "upstream_vortex": _Number(lo=0.0, default=_FIELD_DEFAULT.upstream_vortex,
                               description="the circulation where the flow meets a wall, 0 = vortex; default: the variant's"),
    "wind_margin_m": _Number(unit="m", lo=0.0, default=_FIELD_DEFAULT.wind_margin_m,
                             description="how much farther off each windward wall the field keeps the vehicle when "
                                         "holding station at engagement takes the whole lean limit (none up to 0.7 of it); "
                                         "0 = none; default: the variant's"),
})


def _unit_of(key: str) -> str:
    for suffix, unit in (("_per_s2", "1/s^2"), ("_per_s", "1/s"), ("_rad_s2", "rad/s^2"), ("_rad_s", "rad/s"), ("_m_s", "m/s")):
        if key.endswith(suffix):
            return unit
    return ""


def _positive(cls: type, keys: tuple[str, ...]) -> MappingProxyType:
    return MappingProxyType({k: _Number(unit=_unit_of(k), lo=0.0, lo_open=True, default=_default_of(cls, k)) for k in keys})


_SATURATION = _positive(SaturationGains, ("k1_per_s", "k2_per_s", "k3_per_s", "k4_per_s",
                                          "b1_rad_s2", "b2_rad_s2", "b3_rad_s2", "b4_rad_s2"))
_HOLD = _positive(HoldGains, ("kp_z_per_s2", "kv_z_per_s", "kp_yaw_per_s2", "kv_yaw_per_s", "climb_rate_max_m_s"))
_REFERENCE = _positive(ReferenceLimits, ("tilt_rate_max_rad_s", "tilt_accel_max_rad_s2"))
_CONTROL = MappingProxyType({
    "saturators": _Choice(_SATURATORS, _default_of(SaturationGains, "saturators")),
    **_SATURATION,
    **_HOLD,
    **_REFERENCE,
    "observer_bandwidth_rad_s": _Number(unit="rad/s (0 = off)", lo=0.0, hi=20.0,
                                        default=_default_of(Mission, "observer_bandwidth_rad_s")),
    "recovery_tilt_share": _Number(unit="of the lean limit's tilt (0 = off)", lo=0.0, hi=1.0,
                                   default=_default_of(Mission, "recovery_tilt_share")),
    "lean_reserve_share": _Number(unit="of the lean limit (0 = off)", lo=0.0, hi=0.9,
                                  default=_default_of(Mission, "lean_reserve_share")),
    "rate_hz": _Number(unit="Hz", lo=5.0, hi=400.0, default=_default_of(Mission, "control_rate_hz")),
})
_VEHICLE = MappingProxyType({
    "mass_kg": _Number(unit="kg", lo=0.0, lo_open=True, default=_default_of(VehicleModel, "mass_kg")),
    "inertia_kg_m2": _Number(unit="kg m^2 (x, y, z)", lo=0.0, lo_open=True, count=3,
                             default=_default_of(VehicleModel, "inertia_kg_m2")),
    "drag_per_s": _Number(unit="1/s", lo=0.0, default=_default_of(VehicleModel, "drag_per_s")),
    "drag_quadratic_per_m": _Number(unit="1/m", lo=0.0, default=_default_of(VehicleModel, "drag_quadratic_per_m")),
})
_FENCE = MappingProxyType({
    "radius_m": _Number(unit="m", lo=0.0, lo_open=True, default=_default_of(Fence, "radius_m"),
                        description="inclusion cylinder around home"),
    "alt_max_m": _Number(unit="m above home", lo=0.0, lo_open=True, default=_default_of(Fence, "alt_max_m")),
})
_LIMITS = MappingProxyType({
    "angle_max_deg": _Number(unit="deg", lo=_ANGLE_MIN_DEG, hi=_ANGLE_MAX_DEG, default=_default_of(Limits, "angle_max_deg"),
                             description="lean limit (ArduCopter ANGLE_MAX)"),
    "speed_max_m_s": _Number(unit="m/s", lo=0.0, lo_open=True, default=_default_of(Limits, "speed_max_m_s")),
    "min_clearance_m": _Number(unit="m", lo=0.0, default=_default_of(Limits, "min_clearance_m"),
                               description="failsafe distance to an obstacle's real wall"),
    "telemetry_timeout_s": _Number(unit="s", lo=0.0, lo_open=True, default=_default_of(Limits, "telemetry_timeout_s")),
    "wind_hold_share_max": _Number(unit="of the lean limit", lo=0.0, lo_open=True,
                                   default=_default_of(Limits, "wind_hold_share_max"),
                                   description="wind check at engagement: the tilt that holds station"),
    "fence": _Section(_FENCE),
})
# An absent end: is EndCondition(); a given one has no defaults for laps and time_s.
_END = MappingProxyType({
    "laps": _Number(unit="laps of the path", lo=0.0, lo_open=True, default=None,
                    description="closed paths only (circle, rounded_polygon, ellipse)"),
    "time_s": _Number(unit="s", lo=0.0, lo_open=True, default=None),
    "action": _Choice(_ACTIONS, _default_of(EndCondition, "action")),
})
_VELOCITY = MappingProxyType({
    "east_m_s": _Number(unit="m/s", description="towards east"),
    "north_m_s": _Number(unit="m/s", description="towards north"),
})
_FOLLOW = MappingProxyType({
    "system_id": _Number(unit="MAVLink system id", lo=1, hi=255, integer=True, default=None,
                         description="its GLOBAL_POSITION_INT (position and velocity)"),
    "icao_address": _Number(unit="24-bit ICAO address", lo=0, hi=0xFFFFFF, integer=True, default=None,
                            description="its ADSB_VEHICLE, relayed by the autopilot"),
})
_OBSTACLE = MappingProxyType({
    "name": _Text("", description="unique when given"),
    "centre": _POSITION,
    "radius_m": _Number(unit="m", lo=_OBSTACLE_RADIUS_MIN_M),
    "sense": _Choice(tuple(_SENSES), None, "default: the way the path's attraction turns round it, or the path's where it barely does"),
    "velocity": _Section(_VELOCITY, required=tuple(_VELOCITY), nullable=False,
                         description="constant, from the moment the follow phase first starts (centre is "
                                     "where it is then); its speed below half field.speed_m_s"),
    "follow": _Section(_FOLLOW, nullable=False,
                       description="another MAVLink system, exactly one of system_id / icao_address: its "
                                   "reports give the centre and velocity (no centre, no velocity here)"),
})
_OBSTACLE_REQUIRED = ("radius_m",)  # and the centre, unless it follows another system
_PLAN = MappingProxyType({"plan": _Text(non_empty=True, description="a QGroundControl .plan file, relative to this file")})
_OBSTACLES = _Special(
    "obstacles", "an obstacle file (relative to this file), an inline list, or {plan: FILE.plan} (QGroundControl)"
)

_TOP = MappingProxyType({
    "name": _Text(None, non_empty=True, description="default: the file name without .yaml"),
    "description": _Text(_default_of(Mission, "description")),
    "home": _Section(_HOME, required=("lat_deg", "lon_deg"), nullable=False,
                     description="WGS-84; required when any position is geodetic"),
    "start": _POSITION,
    "altitude_m": _Number(unit="m above home", lo=0.0, lo_open=True),
    "yaw_deg": _Number(unit="deg, clockwise from north", default=_default_of(Mission, "yaw_deg")),
    "path": _Special("path", _PATH_TEXT),
    "field": _Section(_FIELD),
    "obstacles": _OBSTACLES,
    "control": _Section(_CONTROL),
    "vehicle": _Section(_VEHICLE),
    "limits": _Section(_LIMITS),
    "end": _Section(_END, nullable=False, description="default when absent: {time_s: 60, action: hold}"),
    "simulation": _Section(SIMULATION, nullable=True),
})
_TOP_REQUIRED = ("start", "altitude_m", "path")
_OBSTACLE_FILE = MappingProxyType({
    "description": _Text(""),
    "home": _TOP["home"],
    "obstacles": _OBSTACLES,
})
_OBSTACLE_FILE_REQUIRED = ("obstacles",)

# The key lists, in the order messages list them.
_TOP_KEYS = tuple(_TOP)
_HOME_KEYS = tuple(_HOME)
_LOCAL_KEYS = tuple(_LOCAL)
_GEODETIC_KEYS = tuple(_GEODETIC)
_PATH_KEYS = tuple(_PATH)
_CIRCLE_KEYS = tuple(_CIRCLE)
_LINE_KEYS = tuple(_LINE)
_ROUNDED_POLYGON_KEYS = tuple(_ROUNDED_POLYGON)
_ELLIPSE_KEYS = tuple(_ELLIPSE)
_FIELD_KEYS = tuple(_FIELD)
_OBSTACLE_KEYS = tuple(_OBSTACLE)
_VELOCITY_KEYS = tuple(_VELOCITY)
_FOLLOW_KEYS = tuple(_FOLLOW)
_OBSTACLE_FILE_KEYS = tuple(_OBSTACLE_FILE)
_SATURATION_KEYS = tuple(_SATURATION)
_HOLD_KEYS = tuple(_HOLD)
_REFERENCE_KEYS = tuple(_REFERENCE)
_CONTROL_KEYS = tuple(_CONTROL)
_VEHICLE_KEYS = tuple(_VEHICLE)
_LIMITS_KEYS = tuple(_LIMITS)
_FENCE_KEYS = tuple(_FENCE)
_END_KEYS = tuple(_END)
