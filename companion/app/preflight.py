"""Preflight: what ``companion fly`` reads of the vehicle and how it decides whether the vehicle
fits the mission (pure: parameters, the mission and the vehicle's home in, problems out).

:func:`parameter_names` lists the parameters read per firmware; :func:`fit_vehicle` fills a
:class:`Preflight` (thrust semantics, hover thrust, rate limits, the frame offset from the
vehicle's home to the mission's) and returns each problem as a sentence that says what to change.
What the vehicle must *send* before a flight (heartbeat, attitude, position, fix, home, pre-arm)
is waited for by :class:`companion.app.flight.Flight`.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field, replace

import numpy as np

from companion.core import frames
from companion.core.control import ControlOutput, VehicleState
from companion.mavlink.session import HomePosition, Sample
from companion.mission import Mission

log = logging.getLogger("companion.fly")

# body-rate limit parameters (deg/s; 0 = none), roll, pitch, yaw
RATE_PARAMS = {"ardupilot": ("ATC_RATE_R_MAX", "ATC_RATE_P_MAX", "ATC_RATE_Y_MAX"),
               "px4": ("MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX")}
_PARAMS = {
    "ardupilot": ("GUID_OPTIONS", "ANGLE_MAX", "MOT_THST_HOVER", "ATC_ANGLE_BOOST", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN",
                  "FENCE_ENABLE", "FENCE_RADIUS", "FENCE_ALT_MAX"),
    "px4": ("MPC_THR_HOVER", "MPC_TILTMAX_AIR", "COM_OF_LOSS_T"),
}


class PreflightError(RuntimeError):
    """The vehicle does not fit the mission; the message says what and how to fix it."""


@dataclass
class Preflight:
    """What preflight learned: thrust semantics, hover thrust, the frame offset."""

    firmware: str = "other"
    thrust_mode: str = "thrust"  # "thrust" (normalised) or "climb" (ArduCopter climb-rate demand)
    autopilot_boosts: bool = False  # ArduCopter's angle boost divides the thrust by cos(tilt)
    hover_thrust_norm: float = 0.5
    climb_up_m_s: float = 2.5
    climb_down_m_s: float = 1.5
    home_offset_enu_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    home_local_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    params: dict = field(default_factory=dict)
    rate_max_frd_rad_s: tuple = (None, None, None)  # the vehicle's body-rate limits, None where none


def parameter_names(firmware: str) -> list[str]:
    """The parameters preflight reads on ``firmware`` ("ardupilot" or "px4")."""
    return list(_PARAMS[firmware]) + list(RATE_PARAMS[firmware])


def fit_vehicle(pre: Preflight, params: dict, mission: Mission, home: HomePosition | None) -> list[str]:
    """Fill ``pre`` from the vehicle's parameters (``{name: value or None}``) and home, and return
    what does not fit ``mission`` (empty: it fits)."""
    problems: list[str] = []
    pre.rate_max_frd_rad_s = tuple(
        math.radians(v) if v is not None and math.isfinite(v) and v > 0 else None
        for v in (params.get(n) for n in RATE_PARAMS[pre.firmware]))
    lim = mission.limits
    if pre.firmware == "ardupilot":
        guid = params.get("GUID_OPTIONS")
        angle = params.get("ANGLE_MAX")
        hover = params.get("MOT_THST_HOVER")
        if guid is not None and not math.isfinite(guid):
            problems.append(f"GUID_OPTIONS is {guid}: not a bitmask")
        elif guid is not None and int(guid) & 8:
            pre.thrust_mode = "thrust"
            if hover is None or not 0.05 <= hover <= 0.95:
                problems.append(f"MOT_THST_HOVER is {hover}: the thrust law needs the hover thrust (0.05..0.95)")
            else:
                pre.hover_thrust_norm = float(hover)
        else:
            pre.thrust_mode = "climb"
            up, dn = params.get("WPNAV_SPEED_UP"), params.get("WPNAV_SPEED_DN")
            pre.climb_up_m_s = (up or 250.0) / 100.0
            pre.climb_down_m_s = (dn or 150.0) / 100.0
            for name, speed in (("WPNAV_SPEED_UP", pre.climb_up_m_s), ("WPNAV_SPEED_DN", pre.climb_down_m_s)):
                if not (math.isfinite(speed) and speed >= 0.1):
                    problems.append(f"{name} is {speed * 100:g} cm/s: the climb-rate thrust is scaled by it "
                                    "(10 cm/s or more; ArduCopter's range is 10..1000)")
            log.warning("GUID_OPTIONS bit 3 (8) is not set: ArduCopter reads thrust as a climb rate, so the "
                        "altitude is held by ArduCopter, not by the paper's thrust law (8); set GUID_OPTIONS "
                        "to 8 to fly the law as published")
        if angle is not None and angle / 100.0 + 1e-6 < lim.angle_max_deg:
            problems.append(f"ANGLE_MAX is {angle / 100:g} deg but the mission's limits.angle_max_deg is "
                            f"{lim.angle_max_deg:g}: lower the mission's limit or raise ANGLE_MAX")
        if params.get("FENCE_ENABLE") and params.get("FENCE_RADIUS"):
            if lim.fence.radius_m > params["FENCE_RADIUS"] + 1e-6:
                problems.append(f"the mission fence ({lim.fence.radius_m:g} m) is larger than the vehicle's "
                                f"FENCE_RADIUS ({params['FENCE_RADIUS']:g} m): shrink limits.fence.radius_m")
            if params.get("FENCE_ALT_MAX") and mission.altitude_m >= params["FENCE_ALT_MAX"]:
                problems.append(f"the mission altitude {mission.altitude_m:g} m is at or above FENCE_ALT_MAX "
                                f"{params['FENCE_ALT_MAX']:g} m")
    else:
        hover = params.get("MPC_THR_HOVER")
        if hover is None or not 0.05 <= hover <= 0.95:
            problems.append(f"MPC_THR_HOVER is {hover}: the thrust law needs the hover thrust (0.05..0.95)")
        else:
            pre.hover_thrust_norm = float(hover)
        tilt = params.get("MPC_TILTMAX_AIR")
        if tilt is not None and tilt + 1e-6 < lim.angle_max_deg:
            problems.append(f"MPC_TILTMAX_AIR is {tilt:g} deg, below the mission's limits.angle_max_deg "
                            f"{lim.angle_max_deg:g}")
    if home is not None:
        pre.home_local_ned_m = np.array(home.pos_ned_m, dtype=float)
        if mission.home is not None:
            vehicle_home = frames.GeodeticPoint(home.lat_deg, home.lon_deg, home.alt_m)
            offset_ned = frames.ned_from_geodetic(vehicle_home, mission.home)
            pre.home_offset_enu_m = frames.enu_from_ned(offset_ned)
            distance = frames.geodesic_distance_m(vehicle_home, mission.home)
            if distance > lim.fence.radius_m:
                problems.append(f"the vehicle's home is {distance:.0f} m from the mission's home, outside the "
                                f"mission fence ({lim.fence.radius_m:g} m): wrong mission or wrong site?")
    # ArduCopter divides SET_ATTITUDE_TARGET's thrust by the tilt's cosine itself unless
    # ATC_ANGLE_BOOST is 0 (its default is 1); PX4 does not
    pre.autopilot_boosts = pre.firmware == "ardupilot" and params.get("ATC_ANGLE_BOOST", 1.0) not in (0, 0.0)
    return problems


def placement_problems(mission: Mission, pos_enu_m, time_s: float | None = None, fence: bool = True) -> list[str]:
    """Why ``mission`` cannot be engaged (or changed to, in flight) with the vehicle at
    ``pos_enu_m`` (ENU metres from home) at ``time_s`` (the field's clock; None: moving obstacles
    at their t0): inside an obstacle's field margin, or (with ``fence``) outside the fence.
    Empty: it can.  Preflight leaves the fence out: PX4 sets home again when it arms, so a
    position relative to the home it reported before arming can be far off (165.9 m seen on PX4
    SITL, on the ground at home); in flight the fence failsafe checks every sample."""
    margin = mission.field_options.margin_m
    problems = []
    for o in mission.obstacles:
        c = o.clearance_m(pos_enu_m, time_s)
        if c < margin:
            problems.append(f"the vehicle is {c:.2f} m from obstacle {o.name or o.centre_enu_m}'s wall, inside "
                            f"the field margin {margin:g} m: move it out before engaging")
    distance_m = float(np.hypot(pos_enu_m[0], pos_enu_m[1]))
    if fence and distance_m > mission.limits.fence.radius_m:
        problems.append(f"the vehicle is {distance_m:.1f} m from home, outside the fence radius "
                        f"{mission.limits.fence.radius_m:g} m")
    return problems


def traffic_enu(pre: Preflight, home: HomePosition, lat_deg: float, lon_deg: float,
                vel_north_m_s: float, vel_east_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Another vehicle's reported position and velocity in the mission's frame (ENU metres from the
    mission's home, m/s), through the vehicle's home as :func:`mission_state` takes the samples."""
    vehicle_home = frames.GeodeticPoint(home.lat_deg, home.lon_deg, home.alt_m)
    ned = frames.ned_from_geodetic(frames.GeodeticPoint(lat_deg, lon_deg, home.alt_m), vehicle_home)
    pos = frames.enu_from_ned(ned) + pre.home_offset_enu_m
    vel = frames.enu_from_ned(np.array([vel_north_m_s, vel_east_m_s, 0.0]))
    return pos[:2], vel[:2]


def mission_state(pre: Preflight, s: Sample) -> VehicleState:
    """A sample of the vehicle (NED from its EKF origin) in the mission's frame: ENU from the
    mission's home, through the vehicle's home learned at preflight."""
    rel_ned = s.pos_ned_m - pre.home_local_ned_m
    state = VehicleState.from_ned(rel_ned, s.vel_ned_m_s, s.quat_ned_frd, s.rate_frd_rad_s)
    return replace(state, pos_enu_m=state.pos_enu_m + pre.home_offset_enu_m)


def thrust_setpoint(pre: Preflight, out: ControlOutput) -> float:
    """SET_ATTITUDE_TARGET's thrust field for a control tick's output: the normalised thrust, or
    (ArduCopter without GUID_OPTIONS bit 3) the climb rate as 0..1, 0.5 holding the altitude and
    0 / 1 WPNAV_SPEED_DN down / WPNAV_SPEED_UP up, clamped to 0..1."""
    if pre.thrust_mode == "thrust":
        return out.thrust_norm
    climb = out.climb_rate_m_s
    level = 0.5 + 0.5 * (climb / pre.climb_up_m_s if climb >= 0 else climb / pre.climb_down_m_s)
    return min(max(level, 0.0), 1.0)  # a climb faster than the autopilot's limit asks for its limit (NaN stays)
