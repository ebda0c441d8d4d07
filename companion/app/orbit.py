"""MAV_CMD_DO_ORBIT from a ground station: the circle to fly, or why not (pure: no I/O).

The command (MAVLink common.xml, as PX4's ``FlightTaskOrbit`` / ``Navigator`` read it):

=====  ====================================================================================
param  meaning (NaN in COMMAND_LONG, INT32_MAX in COMMAND_INT's x/y: the default)
=====  ====================================================================================
1      radius, m: positive clockwise, negative counter-clockwise (seen from above);
       NaN: the present circle's radius and sense when orbiting or following a circle
2      tangential speed, m/s; NaN: the present speed (the field's Kv)
3      yaw behaviour: the companion holds the mission's heading (``yaw_deg``) whatever is asked
4      how far to orbit, radians; 0 or NaN: forever (until the pilot, or another command)
5, 6   centre latitude / longitude (degrees in COMMAND_LONG, degE7 in COMMAND_INT with a global
       frame); NaN / INT32_MAX: the present orbit's centre when orbiting, else the vehicle's
       position (PX4's rule)
7      altitude (MSL; COMMAND_INT: by its frame, MAV_FRAME_GLOBAL(_INT) MSL or
       MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT) above home); NaN: keep the present altitude
=====  ====================================================================================

Refused (MAV_RESULT_DENIED, with the reason in the log and a STATUSTEXT to the ground station):
a speed above ``limits.speed_max_m_s`` or a radius too tight for the lean limit at that speed
(Kv^2/R > 0.5 g tan(limits.angle_max_deg), the loader's rule): nothing is clamped, the ground
station asked for a circle the vehicle would not fly as asked; a circle reaching outside the fence, an
altitude at or above its ceiling or at or below the ground; the vehicle inside an obstacle's field
margin (:func:`companion.app.preflight.placement_problems`).  A COMMAND_INT in another frame is
MAV_RESULT_UNSUPPORTED.  The orbit is the mission with a :class:`CirclePath` in place of its path
(the field, its three derivatives and the law are those of every circle mission), the commanded
speed as Kv, the altitude, and an end: param 4's angle as laps then the mission's end action, or
none (orbit until the pilot or another DO_ORBIT).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.core.control import G_M_S2
from companion.core.field import CirclePath
from companion.core.frames import GeodeticPoint, enu_from_ned, ned_from_geodetic
from companion.mission import Mission
from companion.mission.model import TURN_LEAN_SHARE, EndCondition

INT32_MAX = 2**31 - 1
_MSL_FRAMES = {mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT}
_RELATIVE_FRAMES = {mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}


@dataclass(frozen=True)
class OrbitDecision:
    """``result`` a MAV_RESULT; with ACCEPTED the mission to fly, else None; ``text`` what was decided."""

    result: int
    mission: Mission | None
    text: str


def _given(v: float) -> bool:
    return math.isfinite(v)


def orbit_mission(mission: Mission, params: tuple[float, ...], frame: int | None, pos_enu_m, alt_home_m: float,
                  origin: GeodeticPoint | None, orbiting: bool) -> OrbitDecision:
    """The decision on a DO_ORBIT (``params`` as received, ``frame`` None for COMMAND_LONG) with the
    vehicle at ``pos_enu_m`` (ENU from the mission's home), ``mission`` what is flown now,
    ``origin`` the mission frame's geodetic origin (its home; None: positions cannot be given),
    ``alt_home_m`` that origin's altitude MSL and ``orbiting`` whether an orbit is being flown."""
    from companion.app.preflight import placement_problems

    def denied(why: str) -> OrbitDecision:
        return OrbitDecision(mavlink.MAV_RESULT_DENIED, None, f"DO_ORBIT refused: {why}")

    if frame is not None and frame not in _MSL_FRAMES | _RELATIVE_FRAMES:
        return OrbitDecision(mavlink.MAV_RESULT_UNSUPPORTED, None,
                             f"DO_ORBIT refused: COMMAND_INT frame {frame}; give MAV_FRAME_GLOBAL(_INT) or "
                             "MAV_FRAME_GLOBAL_RELATIVE_ALT(_INT)")
    radius_p, speed_p, _yaw, angle_p, x, y, z = (float(p) for p in params)
    present = mission.path if isinstance(mission.path, CirclePath) else None
    if _given(radius_p) and radius_p != 0.0:
        radius, clockwise = abs(radius_p), radius_p > 0
    elif present is not None:
        radius, clockwise = present.radius_m, present.clockwise
    else:
        return denied("no radius (param 1) and no circle flown to take it from")
    speed = speed_p if _given(speed_p) else mission.speed_m_s
    if speed <= 0:
        return denied(f"speed {speed:g} m/s (param 2): give a speed > 0")
    if frame is None:
        unset = not (_given(x) and _given(y))
        lat, lon = x, y
    else:
        unset = not (_given(x) and _given(y)) or int(x) == INT32_MAX or int(y) == INT32_MAX
        lat, lon = x * 1e-7, y * 1e-7
    if unset:
        centre = present.centre_enu_m if (orbiting and present is not None) else (float(pos_enu_m[0]), float(pos_enu_m[1]))
    else:
        if origin is None:
            return denied("no home known to place the centre by latitude and longitude")
        if not (abs(lat) <= 90 and abs(lon) <= 180):
            return denied(f"centre {lat:g}, {lon:g} is no latitude, longitude")
        e, n, _ = enu_from_ned(ned_from_geodetic(GeodeticPoint(lat, lon, origin.alt_m), origin))
        centre = (float(e), float(n))
    if _given(z):
        altitude = z if frame in _RELATIVE_FRAMES else z - alt_home_m
    else:
        altitude = mission.altitude_m
    lim = mission.limits
    if speed > lim.speed_max_m_s:
        return denied(f"speed {speed:g} m/s is above limits.speed_max_m_s {lim.speed_max_m_s:g} m/s")
    a_max = TURN_LEAN_SHARE * G_M_S2 * math.tan(math.radians(lim.angle_max_deg))
    if speed * speed / radius > a_max:
        return denied(f"radius {radius:g} m too tight for the lean limit at {speed:g} m/s: v^2/R = "
                      f"{speed * speed / radius:.3g} m/s^2 > {a_max:.3g} (0.5 g tan {lim.angle_max_deg:g} deg); "
                      f"radius >= {math.ceil(speed * speed / a_max * 100) / 100:g} m or speed <= "
                      f"{math.floor(math.sqrt(a_max * radius) * 100) / 100:g} m/s")
    reach = math.hypot(*centre) + radius
    if reach > lim.fence.radius_m:
        return denied(f"the circle reaches {reach:.1f} m from home, outside the fence radius {lim.fence.radius_m:g} m")
    if not 0 < altitude < lim.fence.alt_max_m:
        return denied(f"altitude {altitude:.1f} m above home is not between the ground and the fence ceiling "
                      f"{lim.fence.alt_max_m:g} m")
    if _given(angle_p) and angle_p > 0:
        end = EndCondition(laps=angle_p / (2 * math.pi), time_s=None, action=mission.end.action)
        until = f"{end.laps:.3g} laps, then {end.action}"
    else:
        end = EndCondition(laps=None, time_s=None, action=mission.end.action)
        until = "until the pilot or another command"
    orbit = dataclasses.replace(mission, path=CirclePath(centre, radius, clockwise=clockwise), speed_m_s=speed,
                                altitude_m=float(altitude), end=end).changed_in_flight(mission)
    problems = placement_problems(orbit, np.asarray(pos_enu_m, dtype=float))
    if problems:
        return denied("; ".join(problems))
    return OrbitDecision(mavlink.MAV_RESULT_ACCEPTED, orbit,
                         f"DO_ORBIT accepted: centre E {centre[0]:.1f} N {centre[1]:.1f}, radius {radius:g} m "
                         f"{'clockwise' if clockwise else 'counter-clockwise'}, {speed:g} m/s, altitude "
                         f"{altitude:.1f} m, {until}")
