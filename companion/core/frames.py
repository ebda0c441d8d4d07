"""Frames and conversions: the one place where frames change.

Frames used in flowpilot
------------------------
``enu``  local level frame of the guidance core and of the paper: x east, y north, z up, metres,
         origin at the home point.  The paper's x-y-z-up inertial frame is this frame, so a
         counter-clockwise circle in the paper is counter-clockwise seen from above.
``ned``  local level frame of MAVLink and of the simulator: x north, y east, z down.
``flu``  body frame of the guidance core: x forward, y left, z up.
``frd``  body frame of MAVLink and of the simulator: x forward, y right, z down.

Attitude is a rotation matrix ``r_a_b`` (it maps a vector in frame b to frame a:
``v_a = r_a_b @ v_b``) or a MAVLink quaternion ``quat_ned_frd`` ordered (w, x, y, z), Hamilton
convention, rotating FRD body vectors into NED.  Euler angles are MAVLink's: roll, pitch, yaw in
radians, Z-Y-X order, positive roll is right wing down, positive pitch is nose up, positive yaw is
clockwise seen from above (east of north).

Each conversion exists once here and is tested by a round trip.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numba
import numpy as np
import pymap3d

# v_ned = _NED_ENU @ v_enu and v_enu = _NED_ENU @ v_ned (the swap is its own inverse).
_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])


def ned_from_enu(v_enu: np.ndarray) -> np.ndarray:
    """A vector (or an array of vectors, last axis of size 3) from ENU to NED."""
    v = np.asarray(v_enu, dtype=float)
    return v @ _NED_ENU.T


def enu_from_ned(v_ned: np.ndarray) -> np.ndarray:
    """A vector (or an array of vectors, last axis of size 3) from NED to ENU."""
    v = np.asarray(v_ned, dtype=float)
    return v @ _NED_ENU.T


def frd_from_flu(v_flu: np.ndarray) -> np.ndarray:
    """A body vector (or array of them) from FLU to FRD: y and z change sign."""
    return np.asarray(v_flu, dtype=float) * np.array([1.0, -1.0, -1.0])


def flu_from_frd(v_frd: np.ndarray) -> np.ndarray:
    """A body vector (or array of them) from FRD to FLU: y and z change sign."""
    return np.asarray(v_frd, dtype=float) * np.array([1.0, -1.0, -1.0])


@numba.njit(cache=True)
def swap_attitude_frames_kernel(r: np.ndarray) -> np.ndarray:
    """Compiled core of both attitude re-expressions: ``P r D`` with P the ENU<->NED swap and D
    the FLU<->FRD sign change (each its own inverse, so one function serves both directions)."""
    out = np.empty((3, 3))
    for j in range(3):
        sign = 1.0 if j == 0 else -1.0
        out[0, j] = r[1, j] * sign
        out[1, j] = r[0, j] * sign
        out[2, j] = -r[2, j] * sign
    return out


def r_enu_flu_from_r_ned_frd(r_ned_frd: np.ndarray) -> np.ndarray:
    """Attitude matrix FRD->NED re-expressed as FLU->ENU."""
    return swap_attitude_frames_kernel(np.ascontiguousarray(r_ned_frd, dtype=np.float64))


def r_ned_frd_from_r_enu_flu(r_enu_flu: np.ndarray) -> np.ndarray:
    """Attitude matrix FLU->ENU re-expressed as FRD->NED."""
    return swap_attitude_frames_kernel(np.ascontiguousarray(r_enu_flu, dtype=np.float64))


def heading_enu_from_yaw_ned(yaw_ned_rad: float) -> float:
    """MAVLink yaw (clockwise from north) to the ENU heading (counter-clockwise from east)."""
    return wrap_pi(0.5 * np.pi - yaw_ned_rad)


def yaw_ned_from_heading_enu(heading_enu_rad: float) -> float:
    """ENU heading (counter-clockwise from east) to MAVLink yaw (clockwise from north)."""
    return wrap_pi(0.5 * np.pi - heading_enu_rad)


def wrap_pi(angle_rad: float) -> float:
    """An angle wrapped to [-pi, pi)."""
    return float((angle_rad + np.pi) % (2.0 * np.pi) - np.pi)


# --- quaternions and Euler angles (MAVLink order w, x, y, z) ---------------------------------


@numba.njit(cache=True)
def rotation_from_quat_kernel(quat_wxyz: np.ndarray) -> np.ndarray:
    """Compiled core of :func:`rotation_from_quat`, callable from other compiled kernels."""
    n = np.sqrt(quat_wxyz[0] ** 2 + quat_wxyz[1] ** 2 + quat_wxyz[2] ** 2 + quat_wxyz[3] ** 2)
    w, x, y, z = quat_wxyz[0] / n, quat_wxyz[1] / n, quat_wxyz[2] / n, quat_wxyz[3] / n
    r = np.empty((3, 3))
    r[0, 0] = 1 - 2 * (y * y + z * z)
    r[0, 1] = 2 * (x * y - w * z)
    r[0, 2] = 2 * (x * z + w * y)
    r[1, 0] = 2 * (x * y + w * z)
    r[1, 1] = 1 - 2 * (x * x + z * z)
    r[1, 2] = 2 * (y * z - w * x)
    r[2, 0] = 2 * (x * z - w * y)
    r[2, 1] = 2 * (y * z + w * x)
    r[2, 2] = 1 - 2 * (x * x + y * y)
    return r


@numba.njit(cache=True)
def quat_from_rotation_kernel(m: np.ndarray) -> np.ndarray:
    """Compiled core of :func:`quat_from_rotation` (Shepperd's method), w >= 0."""
    q = np.empty(4)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(1.0 + tr)
        q[0], q[1], q[2], q[3] = 0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q[0], q[1], q[2], q[3] = (m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q[0], q[1], q[2], q[3] = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q[0], q[1], q[2], q[3] = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q /= np.sqrt(q[0] ** 2 + q[1] ** 2 + q[2] ** 2 + q[3] ** 2)
    if q[0] < 0.0:
        q = -q
    return q


def rotation_from_quat(quat_wxyz: np.ndarray) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (w, x, y, z); the quaternion is normalised first."""
    return rotation_from_quat_kernel(np.asarray(quat_wxyz, dtype=np.float64))


def quat_from_rotation(r: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z), w >= 0, of a 3x3 rotation matrix."""
    return quat_from_rotation_kernel(np.ascontiguousarray(r, dtype=np.float64))


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Quaternion (w, x, y, z) FRD->NED from MAVLink Euler angles (Z-Y-X), w >= 0."""
    cr, sr = np.cos(0.5 * roll_rad), np.sin(0.5 * roll_rad)
    cp, sp = np.cos(0.5 * pitch_rad), np.sin(0.5 * pitch_rad)
    cy, sy = np.cos(0.5 * yaw_rad), np.sin(0.5 * yaw_rad)
    q = np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )
    return q if q[0] >= 0.0 else -q


def euler_from_quat(quat_wxyz: np.ndarray) -> tuple[float, float, float]:
    """MAVLink Euler angles (roll, pitch, yaw) in radians of a quaternion FRD->NED.

    At gimbal lock (pitch within 1e-9 of +-90 deg) roll and yaw are one rotation: roll is taken as 0
    and yaw carries all of it."""
    w, x, y, z = np.asarray(quat_wxyz, dtype=float) / np.linalg.norm(quat_wxyz)
    sin_pitch = 2.0 * (w * y - z * x)
    if abs(sin_pitch) >= 1.0 - 1e-12:
        pitch = math.copysign(0.5 * math.pi, sin_pitch)
        # with roll = 0, q = (cos(y/2) cos(p/2), -sin(y/2) sin(p/2), cos(y/2) sin(p/2), sin(y/2) cos(p/2))
        yaw = 2.0 * math.atan2(z - math.copysign(1.0, sin_pitch) * x, w + math.copysign(1.0, sin_pitch) * y)
        return 0.0, pitch, wrap_pi(yaw)
    roll = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = np.arcsin(sin_pitch)
    yaw = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return float(roll), float(pitch), float(yaw)


def tilt_rad(r_ned_frd: np.ndarray) -> float:
    """Angle between the body z axis and the vertical, radians (0 when level)."""
    return float(np.arccos(np.clip(np.asarray(r_ned_frd)[2, 2], -1.0, 1.0)))


# --- geodetic ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class GeodeticPoint:
    """WGS-84 position: latitude and longitude in degrees, altitude in metres above the ellipsoid
    (MAVLink GLOBAL_POSITION_INT's ``alt`` is above mean sea level; the few metres of difference
    cancel because every conversion is relative to a home point given in the same datum)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


def ned_from_geodetic(point: GeodeticPoint, home: GeodeticPoint) -> np.ndarray:
    """Local NED position (metres) of a geodetic point relative to home, exact on WGS-84."""
    n, e, d = pymap3d.geodetic2ned(point.lat_deg, point.lon_deg, point.alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    return np.array([float(n), float(e), float(d)])


def geodetic_from_ned(pos_ned_m: np.ndarray, home: GeodeticPoint) -> GeodeticPoint:
    """Geodetic point of a local NED position (metres) relative to home, exact on WGS-84."""
    lat, lon, alt = pymap3d.ned2geodetic(
        float(pos_ned_m[0]), float(pos_ned_m[1]), float(pos_ned_m[2]), home.lat_deg, home.lon_deg, home.alt_m
    )
    return GeodeticPoint(float(lat), float(lon), float(alt))


def geodesic_distance_m(a: GeodeticPoint, b: GeodeticPoint) -> float:
    """Distance along the WGS-84 ellipsoid's surface between two points, metres (Vincenty's inverse
    formula, pymap3d's ``vincenty.vdist``; altitudes ignored).  Unlike the horizontal part of
    :func:`ned_from_geodetic`, a straight chord in the home's tangent plane, it is right at any range."""
    from pymap3d import vincenty

    if a.lat_deg == b.lat_deg and a.lon_deg == b.lon_deg:
        return 0.0
    distance_m, _ = vincenty.vdist(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)[:2]
    return float(distance_m)
