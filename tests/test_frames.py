"""Frames (companion.core.frames): every conversion against its inverse on random inputs, and against
an independent statement of what it means (a named direction, a rotation's action on a vector)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core import frames
from companion.core.frames import GeodeticPoint



@pytest.fixture
def rng():
    return np.random.default_rng(2020)


def random_quat(rng) -> np.ndarray:
    q = rng.normal(size=4)
    return q / np.linalg.norm(q)


def same_rotation(q1, q2, atol=1e-12) -> bool:
    """Quaternions q and -q are the same rotation."""
    return abs(abs(float(np.dot(q1, q2))) - 1.0) < atol


# --- vectors ---------------------------------------------------------------------------------


def test_enu_ned_round_trip_and_meaning(rng):
    v = rng.normal(size=(100, 3))
    np.testing.assert_array_equal(frames.enu_from_ned(frames.ned_from_enu(v)), v)
    np.testing.assert_array_equal(frames.ned_from_enu(frames.enu_from_ned(v)), v)
    # east 1, north 2, up 3 is north 2, east 1, down -3
    np.testing.assert_array_equal(frames.ned_from_enu([1.0, 2.0, 3.0]), [2.0, 1.0, -3.0])


def test_flu_frd_round_trip_and_meaning(rng):
    v = rng.normal(size=(100, 3))
    np.testing.assert_array_equal(frames.flu_from_frd(frames.frd_from_flu(v)), v)
    np.testing.assert_array_equal(frames.frd_from_flu([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])  # left is -right, up is -down


# --- quaternions, matrices, Euler angles ---------------------------------------------------------


def test_quaternion_matrix_round_trip(rng):
    for _ in range(500):
        q = random_quat(rng)
        r = frames.rotation_from_quat(q)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-14)
        q2 = frames.quat_from_rotation(r)
        assert q2[0] >= 0.0
        assert same_rotation(q, q2)
        np.testing.assert_allclose(frames.rotation_from_quat(q2), r, atol=1e-14)


def test_quaternion_from_rotation_near_every_branch():
    """Shepperd's method has four branches (trace, or the largest diagonal element): rotations of
    180 deg about each axis and near them exercise each one."""
    for axis in np.eye(3):
        for angle in (math.pi, math.pi - 1e-9, math.pi - 1e-3, 2.0, 1e-9, 0.0):
            q = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
            r = frames.rotation_from_quat(q)
            assert same_rotation(q, frames.quat_from_rotation(r), atol=1e-12)


def test_quaternion_is_normalised_first(rng):
    q = random_quat(rng)
    np.testing.assert_allclose(frames.rotation_from_quat(3.7 * q), frames.rotation_from_quat(q), atol=1e-15)


def test_euler_conventions_are_mavlinks():
    """Z-Y-X; roll right wing down, pitch nose up, yaw clockwise from north (all in FRD -> NED)."""
    r = frames.rotation_from_quat(frames.quat_from_euler(0.0, 0.0, math.radians(90)))
    np.testing.assert_allclose(r @ [1, 0, 0], [0, 1, 0], atol=1e-15)  # nose east
    r = frames.rotation_from_quat(frames.quat_from_euler(0.0, math.radians(30), 0.0))
    assert (r @ [1, 0, 0])[2] < 0  # nose up: its NED down component is negative
    r = frames.rotation_from_quat(frames.quat_from_euler(math.radians(30), 0.0, 0.0))
    assert (r @ [0, 1, 0])[2] > 0  # right wing down
    roll, pitch, yaw = 0.3, -0.2, 2.5
    rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0], [-math.sin(pitch), 0, math.cos(pitch)]])
    rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)], [0, math.sin(roll), math.cos(roll)]])
    np.testing.assert_allclose(frames.rotation_from_quat(frames.quat_from_euler(roll, pitch, yaw)), rz @ ry @ rx, atol=1e-15)


def test_euler_quaternion_round_trip(rng):
    for _ in range(500):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        pitch = rng.uniform(-math.pi / 2 + 1e-3, math.pi / 2 - 1e-3)
        q = frames.quat_from_euler(roll, pitch, yaw)
        assert q[0] >= 0.0 and np.linalg.norm(q) == pytest.approx(1.0, abs=1e-15)
        back = frames.euler_from_quat(q)
        np.testing.assert_allclose(back, (roll, pitch, yaw), atol=1e-9)
        assert same_rotation(frames.quat_from_euler(*back), q)


@pytest.mark.parametrize("pitch", [math.pi / 2 - 1e-7, -math.pi / 2 + 1e-7, math.pi / 2 - 1e-5, -math.pi / 2 + 1e-4])
def test_euler_near_gimbal_lock_still_describes_the_same_attitude(pitch):
    """Near pitch +-90 deg roll and yaw are ill-conditioned one by one; the angles read back must
    still make the same rotation (to the precision arcsin allows there)."""
    rng = np.random.default_rng(17)
    for _ in range(50):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        q = frames.quat_from_euler(roll, pitch, yaw)
        back = frames.euler_from_quat(q)
        assert all(math.isfinite(a) for a in back)
        assert abs(back[1]) <= math.pi / 2
        np.testing.assert_allclose(frames.rotation_from_quat(frames.quat_from_euler(*back)), frames.rotation_from_quat(q), atol=1e-6)


@pytest.mark.parametrize("pitch", [math.pi / 2, -math.pi / 2])
def test_euler_exactly_at_gimbal_lock_still_describes_the_same_attitude(pitch):
    rng = np.random.default_rng(18)
    for _ in range(50):
        roll, yaw = rng.uniform(-math.pi, math.pi, size=2)
        q = frames.quat_from_euler(roll, pitch, yaw)
        back = frames.euler_from_quat(q)
        np.testing.assert_allclose(frames.rotation_from_quat(frames.quat_from_euler(*back)), frames.rotation_from_quat(q), atol=1e-6)


def test_tilt_of_euler_angles(rng):
    for _ in range(100):
        roll, pitch = rng.uniform(-1.2, 1.2, size=2)
        r = frames.rotation_from_quat(frames.quat_from_euler(roll, pitch, rng.uniform(-3, 3)))
        assert frames.tilt_rad(r) == pytest.approx(math.acos(math.cos(roll) * math.cos(pitch)), abs=1e-7)


# --- attitude re-expression ------------------------------------------------------------------------


def test_attitude_matrix_re_expression_round_trip_and_action(rng):
    """r_enu_flu acts on FLU vectors as r_ned_frd acts on the same vectors in FRD."""
    for _ in range(200):
        r_ned_frd = frames.rotation_from_quat(random_quat(rng))
        r_enu_flu = frames.r_enu_flu_from_r_ned_frd(r_ned_frd)
        np.testing.assert_allclose(frames.r_ned_frd_from_r_enu_flu(r_enu_flu), r_ned_frd, atol=0)
        assert np.linalg.det(r_enu_flu) == pytest.approx(1.0, abs=1e-13)
        v_flu = rng.normal(size=3)
        np.testing.assert_allclose(r_enu_flu @ v_flu, frames.enu_from_ned(r_ned_frd @ frames.frd_from_flu(v_flu)), atol=1e-14)


def test_level_attitude_at_yaw_is_the_enu_heading():
    for yaw in np.linspace(-math.pi, math.pi, 17):
        r_enu_flu = frames.r_enu_flu_from_r_ned_frd(frames.rotation_from_quat(frames.quat_from_euler(0.0, 0.0, yaw)))
        nose = r_enu_flu @ [1.0, 0.0, 0.0]
        assert abs(frames.wrap_pi(math.atan2(nose[1], nose[0]) - frames.heading_enu_from_yaw_ned(yaw))) < 1e-12
        np.testing.assert_allclose(r_enu_flu[:, 2], [0, 0, 1], atol=1e-15)  # FLU up is ENU up


# --- heading and yaw ------------------------------------------------------------------------------


def test_heading_yaw_conversions(rng):
    assert frames.heading_enu_from_yaw_ned(0.0) == pytest.approx(math.pi / 2)  # north
    assert frames.heading_enu_from_yaw_ned(math.pi / 2) == pytest.approx(0.0)  # east
    assert frames.yaw_ned_from_heading_enu(math.pi) == pytest.approx(-math.pi / 2)  # west
    for a in rng.uniform(-10, 10, size=200):
        h = frames.heading_enu_from_yaw_ned(a)
        assert -math.pi <= h < math.pi
        assert frames.wrap_pi(frames.yaw_ned_from_heading_enu(h) - a) == pytest.approx(0.0, abs=1e-12)


def test_wrap_pi(rng):
    assert frames.wrap_pi(math.pi) == pytest.approx(-math.pi)
    assert frames.wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    for a in rng.uniform(-100, 100, size=200):
        w = frames.wrap_pi(a)
        assert -math.pi <= w < math.pi
        assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-12) and math.cos(w) == pytest.approx(math.cos(a), abs=1e-12)


# --- geodetic --------------------------------------------------------------------------------------

HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)  # the paper's site, Cinvestav Zacatenco


def test_geodetic_ned_round_trip(rng):
    for _ in range(200):
        ned = rng.uniform(-5000, 5000, size=3) * [1, 1, 0.02]
        p = frames.geodetic_from_ned(ned, HOME)
        np.testing.assert_allclose(frames.ned_from_geodetic(p, HOME), ned, atol=1e-6)


@pytest.mark.parametrize("lat_deg", [0.0, 19.5105, 52.0, -45.0, 80.0])
def test_geodetic_distances_are_right_to_the_metre_over_kilometres(lat_deg):
    """Independent of pymap3d: on WGS-84 a small step north is the meridian radius times the
    latitude change, east the prime-vertical radius times cos(lat) times the longitude change;
    over 5 km the ellipsoid drops below the tangent plane by d^2 / 2R (about 2 m)."""
    a, f = 6378137.0, 1 / 298.257223563
    e2 = f * (2 - f)
    phi = math.radians(lat_deg)
    m_radius = a * (1 - e2) / (1 - e2 * math.sin(phi) ** 2) ** 1.5
    n_radius = a / math.sqrt(1 - e2 * math.sin(phi) ** 2)
    h = 100.0  # m above the ellipsoid: the arcs are at radius R + h
    home = GeodeticPoint(lat_deg, 10.0, h)
    d = 5000.0
    north = frames.ned_from_geodetic(GeodeticPoint(lat_deg + math.degrees(d / (m_radius + h)), 10.0, h), home)
    assert north[0] == pytest.approx(d, abs=1.0) and abs(north[1]) < 1e-6
    assert north[2] == pytest.approx(d * d / (2 * m_radius), abs=0.1)
    east = frames.ned_from_geodetic(GeodeticPoint(lat_deg, 10.0 + math.degrees(d / ((n_radius + h) * math.cos(phi))), h), home)
    assert east[1] == pytest.approx(d, abs=1.0)
    # a parallel curves poleward of the tangent plane's east axis by d^2 tan(lat) / 2N
    assert east[0] == pytest.approx(d * d * math.tan(phi) / (2 * n_radius), abs=0.1)
    up = frames.ned_from_geodetic(GeodeticPoint(lat_deg, 10.0, h + 30.0), home)
    np.testing.assert_allclose(up, [0.0, 0.0, -30.0], atol=1e-6)
