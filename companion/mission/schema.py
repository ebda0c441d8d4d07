"""What a mission or obstacle file may hold: the keys of each mapping, in the order messages list
them, the allowed values of each enumeration with what each maps to, and the ranges shared by the
readers (:mod:`.build`) and the checks (:mod:`.checks`).  Data only; the defaults are those of the
dataclasses built (:mod:`.model`, :mod:`companion.core.control`, :mod:`companion.core.field`).
"""

from __future__ import annotations

from companion.core.field import FieldOptions


_TOP_KEYS = (
    "name",
    "description",
    "home",
    "start",
    "altitude_m",
    "yaw_deg",
    "path",
    "field",
    "obstacles",
    "control",
    "vehicle",
    "limits",
    "end",
    "simulation",
)
_HOME_KEYS = ("lat_deg", "lon_deg", "alt_m")
_LOCAL_KEYS = ("east_m", "north_m")
_GEODETIC_KEYS = ("lat_deg", "lon_deg")
_PATH_KEYS = ("circle", "line")
_CIRCLE_KEYS = ("centre", "radius_m", "direction")
_LINE_KEYS = ("point", "heading_deg")
_FIELD_KEYS = ("gamma_per_m", "speed_m_s", "variant", "vortex", "margin_m", "smooth_blend", "brake_gain_per_s", "upstream_vortex")
_OBSTACLE_KEYS = ("name", "centre", "radius_m", "sense")
_OBSTACLE_FILE_KEYS = ("description", "home", "obstacles")
_SATURATION_KEYS = (
    "k1_per_s",
    "k2_per_s",
    "k3_per_s",
    "k4_per_s",
    "b1_rad_s2",
    "b2_rad_s2",
    "b3_rad_s2",
    "b4_rad_s2",
)
_HOLD_KEYS = ("kp_z_per_s2", "kv_z_per_s", "kp_yaw_per_s2", "kv_yaw_per_s", "climb_rate_max_m_s")
_REFERENCE_KEYS = ("tilt_rate_max_rad_s", "tilt_accel_max_rad_s2")
_CONTROL_KEYS = ("saturators", *_SATURATION_KEYS, *_HOLD_KEYS, *_REFERENCE_KEYS, "observer_bandwidth_rad_s", "recovery_tilt_share", "rate_hz")
_VEHICLE_KEYS = ("mass_kg", "inertia_kg_m2", "drag_per_s", "drag_quadratic_per_m")
_LIMITS_KEYS = ("angle_max_deg", "speed_max_m_s", "min_clearance_m", "telemetry_timeout_s", "fence")
_FENCE_KEYS = ("radius_m", "alt_max_m")
_END_KEYS = ("laps", "time_s", "action")

_DIRECTIONS = {"counter-clockwise": False, "clockwise": True}  # -> CirclePath.clockwise
_SENSES = {"counter-clockwise": 1, "clockwise": -1}  # -> Obstacle.sense
_VARIANTS = {"default": FieldOptions.default, "published": FieldOptions.published}
_ACTIONS = ("hold", "land", "return")
_SATURATORS = (3, 4)
_VORTEX_MAX = 2.0  # at 2 and above the stagnation points leave the wall into the open flow
_ANGLE_MIN_DEG, _ANGLE_MAX_DEG = 5.0, 80.0
