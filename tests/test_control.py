"""The nested-saturation law (companion.core.control): bounds and flags of the saturators, the poles of
the unsaturated loop, the torque output against the exact rigid body, the attitude output's rates
and lean limit, thrust normalisation, and the disturbance observer."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from companion.core import frames
from companion.core.control import (
    C_B1,
    C_B2,
    C_B3,
    C_B4,
    G_M_S2,
    ControllerConfig,
    LawState,
    SaturationGains,
    VehicleModel,
    VehicleState,
    attitude_from_tilt,
    control_step,
    limit_tilt_accel,
    nested_saturation,
    pack_config,
    recovery_bounds,
    tilt_and_rate,
)
from companion.core.field import CirclePath, FieldOptions, Obstacle, VelocityField
from conftest import shipped_mission
from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, WrenchCommand, acceleration, step_many

PAPER_QUAD = QuadParams.paper()
DT = 0.02  # s, the missions' 50 Hz control rate
ANGLE_MAX = math.radians(30.0)


def paper_field(options: FieldOptions = FieldOptions.default()) -> VelocityField:
    return shipped_mission("paper_obstacles").velocity_field(options)


PAPER_VEHICLE = VehicleModel(PAPER_QUAD.mass_kg, tuple(PAPER_QUAD.inertia_frd_kg_m2))
UNLIMITED_VEHICLE = dataclasses.replace(PAPER_VEHICLE, angular_accel_max_rad_s2=(1e9, 1e9, 1e9))


def config(output: str = "torque", **changes) -> ControllerConfig:
    base = ControllerConfig(
        field=changes.pop("field", paper_field()),
        altitude_m=10.0,
        heading_enu_rad=0.5 * math.pi,
        angle_max_rad=ANGLE_MAX,
        output=output,
        hover_thrust_norm=PAPER_QUAD.hover_thrust_norm,
        vehicle=PAPER_VEHICLE,
    )
    return dataclasses.replace(base, **changes)


def random_plant_state(rng, max_tilt_deg: float = 25.0, max_rate: float = 1.0) -> PlantState:
    """Somewhere over the paper_obstacles scene, moving, tilted, rotating."""
    pos_enu = np.array([rng.uniform(-5, 55), rng.uniform(-5, 45), rng.uniform(5, 15)])
    vel_enu = rng.normal(size=3) * [2.0, 2.0, 0.5]
    roll, pitch = np.radians(rng.uniform(-1, 1, size=2) * max_tilt_deg / math.sqrt(2))
    quat = frames.quat_from_euler(roll, pitch, rng.uniform(-math.pi, math.pi))
    return PlantState(
        pos_ned_m=frames.ned_from_enu(pos_enu),
        vel_ned_m_s=frames.ned_from_enu(vel_enu),
        quat_ned_frd=quat,
        rate_frd_rad_s=rng.normal(size=3) * max_rate,
        rotor_rad_s=np.full(4, PAPER_QUAD.hover_rotor_rad_s),
    )


def vehicle_state(plant: PlantState) -> VehicleState:
    return VehicleState.from_ned(plant.pos_ned_m, plant.vel_ned_m_s, plant.quat_ned_frd, plant.rate_frd_rad_s)


# --- the saturators ----------------------------------------------------------------------------


def packed(saturators: int, **gains) -> np.ndarray:
    return pack_config(config(gains=SaturationGains(saturators=saturators, **gains)))


@pytest.mark.parametrize("share", [0.0, 0.25, 0.5, 1.0])
def test_recovery_scales_every_bound_by_one_factor_outside_the_published_region(share):
    """Inside the published law's region (speed error up to Kv, tilt-rate error up to 0.3 rad/s,
    tilt error up to 0.1) the bounds are Table 1's; from twice that on they are all multiplied by
    one factor F (so b_i <= b_(i+1) / 2 still holds and the linear law inside them is unchanged)
    that gives the saturated velocity loop the share of the lean limit's tilt asked for,
    F b2 / (k3 k4) = share tan(angle_max) (never below the bounds given); continuous between."""
    gains = SaturationGains(saturators=4)
    cfg = config(gains=gains, recovery_tilt_share=share)
    c = pack_config(cfg)
    kv = cfg.field.speed_m_s
    given = np.array([gains.b1_rad_s2, gains.b2_rad_s2, gains.b3_rad_s2, gains.b4_rad_s2])
    rows = [C_B1, C_B2, C_B3, C_B4]
    np.testing.assert_array_equal(c[rows], given)
    zero = np.zeros(2)

    def bounds(e_v=zero, e_t=zero, e_r=zero, asked=kv):
        return recovery_bounds(c, np.asarray(e_v, float), np.asarray(e_t, float), np.asarray(e_r, float), asked)[rows]

    np.testing.assert_array_equal(bounds(e_v=[0.0, kv], e_t=[0.1, 0.0], e_r=[0.0, 0.3]), given)  # the hover start
    want = max(1.0, share * math.tan(ANGLE_MAX) * gains.k3_per_s * gains.k4_per_s / gains.b2_rad_s2)
    for far in (dict(e_v=[2.0 * kv, 0.0]), dict(e_t=[0.0, -0.2]), dict(e_r=[0.6, 0.0]), dict(e_v=[1e6, 1e6])):
        np.testing.assert_allclose(bounds(**far), want * given, rtol=1e-12)
    if want > 1.0:
        assert want * gains.b2_rad_s2 / (gains.k3_per_s * gains.k4_per_s) == pytest.approx(share * math.tan(ANGLE_MAX))
    scales = [bounds(e_v=[x * kv, 0.0])[1] / given[1] for x in np.linspace(0.0, 3.0, 61)]
    assert np.all(np.diff(scales) >= 0.0) and max(np.diff(scales)) <= (want - 1.0) / 20.0 + 1e-12  # continuous
    # the region's speed error is the speed asked for: slowed beside a wall to 0.45 of the field's
    # speed, 0.8 of it too fast is outside (it is inside where the field asks its full speed)
    np.testing.assert_array_equal(bounds(e_v=[0.8 * kv, 0.0], asked=kv), given)
    np.testing.assert_array_equal(bounds(e_v=[0.45 * kv, 0.0], asked=0.45 * kv), given)
    if want > 1.0:
        assert np.all(bounds(e_v=[0.8 * kv, 0.0], asked=0.45 * kv) > given)
        np.testing.assert_allclose(bounds(e_v=[0.9 * kv, 0.0], asked=0.45 * kv), want * given, rtol=1e-12)
    # where it asks for almost nothing (a hold), the region keeps a quarter of the field's speed
    np.testing.assert_array_equal(bounds(e_v=[0.25 * kv, 0.0], asked=0.0), given)
    np.testing.assert_allclose(bounds(e_v=[0.5 * kv, 0.0], asked=0.0), want * given, rtol=1e-12)
    with pytest.raises(ValueError, match="recovery_tilt_share"):
        config(recovery_tilt_share=1.5)


def random_errors(rng, scale_exp=(-6, 6)):
    """Errors e_x, e_v, e_t, e_r, t''_d, each (2,), of magnitudes from 1e-6 to 1e6."""
    return [rng.normal(size=2) * 10.0 ** rng.uniform(*scale_exp, size=2) for _ in range(5)]


@pytest.mark.parametrize("saturators", [3, 4])
def test_output_stays_within_b4_of_the_feed_forward_and_flags_mark_clipping(saturators):
    gains = SaturationGains(saturators=saturators)
    c = packed(saturators)
    k = [gains.k1_per_s, gains.k2_per_s, gains.k3_per_s, gains.k4_per_s]
    b = [gains.b1_rad_s2, gains.b2_rad_s2, gains.b3_rad_s2, gains.b4_rad_s2]
    g = G_M_S2
    rng = np.random.default_rng(saturators)
    clipped_seen = np.zeros((4, 2), dtype=bool)
    unclipped_seen = np.zeros((4, 2), dtype=bool)
    for _ in range(3000):
        e_x, e_v, e_t, e_r, tdd = random_errors(rng)
        u, z, flags = nested_saturation(c, e_x, e_v, e_t, e_r, tdd)
        assert np.all(np.isfinite(u))
        assert np.all(np.abs(u - tdd) <= b[3] * (1 + 1e-12) + 4 * np.spacing(np.abs(tdd)))
        # the z of eqs. (22) and (19)
        np.testing.assert_allclose(z[1], (k[2] * k[3] / g) * e_v + (k[2] + k[3]) * e_t + e_r, rtol=1e-12, atol=1e-300)
        np.testing.assert_allclose(z[2], k[3] * e_t + e_r, rtol=1e-12)
        np.testing.assert_array_equal(z[3], e_r)
        if saturators == 4:
            z1 = (k[1] * k[2] * k[3] / g) * e_x + ((k[1] * k[2] + k[1] * k[3] + k[2] * k[3]) / g) * e_v + (k[1] + k[2] + k[3]) * e_t + e_r
            np.testing.assert_allclose(z[0], z1, rtol=1e-12)
        else:
            np.testing.assert_array_equal(z[0], 0.0)
        # flags: set exactly where the argument of that saturator exceeded its bound
        inner = np.zeros(2)
        expected = np.zeros((4, 2), dtype=bool)
        for i in range(0 if saturators == 4 else 1, 4):
            arg = k[i] * z[i] + inner
            expected[i] = np.abs(arg) > b[i]
            inner = np.clip(arg, -b[i], b[i])
        np.testing.assert_array_equal(flags > 0.5, expected)
        np.testing.assert_allclose(u, tdd - inner, rtol=1e-15, atol=1e-15 * np.abs(tdd).max())
        clipped_seen |= expected
        unclipped_seen |= ~expected
    rows = slice(0 if saturators == 4 else 1, 4)
    assert clipped_seen[rows].all() and unclipped_seen[rows].all()  # both cases exercised


def test_huge_inputs_saturate_to_exactly_b4():
    c = packed(3)
    u, _, flags = nested_saturation(c, np.zeros(2), np.array([1e300, -1e300]), np.array([1e300, -1e300]),
                                    np.array([1e300, -1e300]), np.zeros(2))
    np.testing.assert_array_equal(u, [-0.8, 0.8])
    assert flags[1:].all()


@pytest.mark.parametrize("saturators", [3, 4])
def test_small_errors_are_the_linear_law(saturators):
    gains = SaturationGains(saturators=saturators)
    c = packed(saturators)
    rng = np.random.default_rng(11)
    for _ in range(200):
        e_x, e_v, e_t, e_r, tdd = (rng.normal(size=2) * 1e-3 for _ in range(5))
        u, z, flags = nested_saturation(c, e_x, e_v, e_t, e_r, tdd)
        assert not flags.any()
        lin = gains.k4_per_s * z[3] + gains.k3_per_s * z[2] + gains.k2_per_s * z[1]
        if saturators == 4:
            lin = lin + gains.k1_per_s * z[0]
        np.testing.assert_allclose(u, tdd - lin, rtol=1e-13, atol=1e-17)


def closed_loop_jacobian(c: np.ndarray, saturators: int, axis: int) -> np.ndarray:
    """The error dynamics of one axis linearised numerically through the real law: with
    v' = g t (the chain), t'' = u and the references' own derivatives cancelling,
    e_x' = e_v, e_v' = g e_t, e_t' = e_r, e_r' = u - t''_d."""
    g = G_M_S2
    n = 4 if saturators == 4 else 3

    def rhs(x):
        e = np.zeros((4, 2))
        e[4 - n :, axis] = x
        u, _, flags = nested_saturation(c, e[0], e[1], e[2], e[3], np.zeros(2))
        assert not flags.any()
        full = np.array([e[1, axis], g * e[2, axis], e[3, axis], u[axis]])
        return full[4 - n :]

    h = 1e-7
    return np.array([(rhs(h * np.eye(n)[j]) - rhs(-h * np.eye(n)[j])) / (2 * h) for j in range(n)]).T


@pytest.mark.parametrize("axis", [0, 1])
def test_unsaturated_poles_three_saturators(axis):
    """Poles at -k2, -k3, -k4 (the position pole at 0 is absent: eq. 21 drops e_x)."""
    gains = dict(k2_per_s=0.7, k3_per_s=1.6, k4_per_s=3.1)
    a = closed_loop_jacobian(packed(3, **gains), 3, axis)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(a).real), [-3.1, -1.6, -0.7], atol=1e-6)
    np.testing.assert_allclose(np.linalg.eigvals(a).imag, 0.0, atol=1e-6)
    # Table 1 gains: a triple pole at -2, i.e. the characteristic polynomial (s + 2)^3
    np.testing.assert_allclose(np.poly(closed_loop_jacobian(packed(3), 3, axis)), [1, 6, 12, 8], rtol=1e-6)


@pytest.mark.parametrize("axis", [0, 1])
def test_unsaturated_poles_four_saturators(axis):
    gains = dict(k1_per_s=0.3, k2_per_s=0.7, k3_per_s=1.6, k4_per_s=3.1, b1_rad_s2=0.05)
    a = closed_loop_jacobian(packed(4, **gains), 4, axis)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(a).real), [-3.1, -1.6, -0.7, -0.3], atol=1e-6)
    np.testing.assert_allclose(np.linalg.eigvals(a).imag, 0.0, atol=1e-6)


# --- the lean limit on the tilt acceleration -----------------------------------------------------


def test_limit_tilt_accel_keeps_the_tangential_part_and_passes_small_commands():
    t_max = math.tan(ANGLE_MAX)
    rng = np.random.default_rng(4)
    for _ in range(500):
        t = rng.normal(size=2) * 0.3
        t_dot = rng.normal(size=2)
        u = rng.normal(size=2) * 10.0 ** rng.uniform(-2, 3)
        lim = limit_tilt_accel(t, t_dot, u, t_max)
        n = t / np.hypot(*t)
        # only the radial (outward) part changes, and only downward
        assert abs((lim - u)[0] * n[1] - (lim - u)[1] * n[0]) < 1e-9 * max(1.0, np.abs(u).max())
        assert (lim - u) @ n <= 1e-12
    t = np.array([0.1, 0.0])
    np.testing.assert_array_equal(limit_tilt_accel(t, np.zeros(2), np.array([0.5, 0.3]), t_max), [0.5, 0.3])


def integrate_limited(u_cmd: np.ndarray, t0=(0.0, 0.0), t_dot0=(0.0, 0.0), seconds=2.0, dt=1e-4) -> float:
    """Largest |t| reached by t'' = limit_tilt_accel(t, t', u_cmd) (exact double integrator)."""
    t_max = math.tan(ANGLE_MAX)
    t, t_dot = np.array(t0, float), np.array(t_dot0, float)
    worst = 0.0
    for _ in range(int(seconds / dt)):
        u = limit_tilt_accel(t, t_dot, u_cmd, t_max)
        t, t_dot = t + t_dot * dt + 0.5 * u * dt * dt, t_dot + u * dt
        worst = max(worst, math.hypot(*t))
    return worst / t_max


def test_limited_tilt_acceleration_never_carries_the_tilt_past_the_lean_limit():
    worst = max(
        integrate_limited(np.array([1e3, 0.0]), t0=(1e-3, 0.0)),
        integrate_limited(np.array([50.0, 50.0]), t0=(1e-3, 1e-3)),
        integrate_limited(np.array([5.0, 0.0]), t0=(1e-3, 0.0)),
    )
    assert worst <= 1.0 + 1e-3


# --- torque output against the rigid body --------------------------------------------------------


def tilt_accel_of_body(plant: PlantState, ang_acc_frd: np.ndarray) -> np.ndarray:
    """t'' of t = b_xy / b_z for the body z axis b (ENU) of a rigid body with body rate w and
    angular acceleration alpha: b' = w x b, b'' = alpha x b + w x (w x b) (world frame)."""
    r = frames.r_enu_flu_from_r_ned_frd(frames.rotation_from_quat(plant.quat_ned_frd))
    w = r @ frames.flu_from_frd(plant.rate_frd_rad_s)
    alpha = r @ frames.flu_from_frd(ang_acc_frd)
    b = r[:, 2]
    b1 = np.cross(w, b)
    b2 = np.cross(alpha, b) + np.cross(w, b1)
    t = b[:2] / b[2]
    t1 = (b1[:2] - t * b1[2]) / b[2]
    return (b2[:2] - 2 * t1 * b1[2] - t * b2[2]) / b[2]


def test_torque_output_gives_the_rigid_body_exactly_the_laws_tilt_acceleration():
    """Through sim.physics.plant's exact dynamics (eqs. 1-6, Coriolis included): the body's tilt
    acceleration is the law's u, its horizontal acceleration is g t (the chain of eqs. 11-12 holds
    exactly at any tilt and heading), its vertical acceleration is the PD law (8), and the yaw
    acceleration about the thrust axis is the PD law (7).  (Without the vehicle's angular-
    acceleration limits, which the next test covers.)"""
    cfg = config("torque", observer_bandwidth_rad_s=0.0, vehicle=UNLIMITED_VEHICLE)
    rng = np.random.default_rng(8)
    hold = cfg.hold
    for _ in range(200):
        plant = random_plant_state(rng)
        state = vehicle_state(plant)
        out, _ = control_step(cfg, LawState.engage(state), state, DT)
        lin_ned, ang_frd = acceleration(PAPER_QUAD, plant, WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m)))
        np.testing.assert_allclose(tilt_accel_of_body(plant, ang_frd), out.tilt_accel_cmd, rtol=1e-9, atol=1e-9)
        lin = frames.enu_from_ned(lin_ned)
        t, _ = tilt_and_rate(state)
        az = -hold.kp_z_per_s2 * (state.pos_enu_m[2] - cfg.altitude_m) - hold.kv_z_per_s * state.vel_enu_m_s[2]
        assert lin[2] == pytest.approx(az, abs=1e-9)
        # thrust along b with vertical part m (g + az): horizontal (g + az) t, g t on the hold altitude
        np.testing.assert_allclose(lin[:2], (G_M_S2 + az) * t, rtol=1e-9, atol=1e-9)
        r = state.r_enu_flu
        w = r @ state.rate_flu_rad_s
        alpha = r @ frames.flu_from_frd(ang_frd)
        heading = math.atan2(r[1, 0], r[0, 0])
        yaw_err = frames.wrap_pi(heading - cfg.heading_enu_rad)
        assert alpha @ r[:, 2] == pytest.approx(-hold.kp_yaw_per_s2 * yaw_err - hold.kv_yaw_per_s * w[2], abs=1e-9)


def test_torque_output_agrees_with_integrating_the_plant():
    """The same through integration: the tilt over six 0.1 ms RK4 steps of the plant, differenced
    twice (5th-order forward stencil), is u."""
    cfg = config("torque", observer_bandwidth_rad_s=0.0, vehicle=UNLIMITED_VEHICLE)
    rng = np.random.default_rng(12)
    h = 1e-4
    weights = np.linalg.solve(np.vander(np.arange(6.0), 6, increasing=True).T, [0, 0, 2, 0, 0, 0])
    for _ in range(20):
        plant = random_plant_state(rng)
        state = vehicle_state(plant)
        out, _ = control_step(cfg, LawState.engage(state), state, DT)
        cmd = WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m))
        tilts = [tilt_and_rate(vehicle_state(step_many(PAPER_QUAD, plant, cmd, h / 10, 10 * k) if k else plant))[0]
                 for k in range(6)]
        np.testing.assert_allclose(weights @ np.array(tilts) / h**2, out.tilt_accel_cmd, rtol=1e-5, atol=1e-5)


def test_torque_output_respects_the_vehicles_angular_acceleration_limits():
    """With the default limits (ArduCopter's ATC_ACCEL_*_MAX of the IRIS+) the body never gets more
    angular acceleration than allowed; below them the tilt acceleration is still exactly u."""
    cfg = config("torque", observer_bandwidth_rad_s=0.0)
    limits = np.array(cfg.vehicle.angular_accel_max_rad_s2)
    rng = np.random.default_rng(13)
    exact = 0
    for _ in range(300):
        plant = random_plant_state(rng, max_rate=2.0)
        state = vehicle_state(plant)
        out, _ = control_step(cfg, LawState.engage(state), state, DT)
        _, ang_frd = acceleration(PAPER_QUAD, plant, WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m)))
        assert np.all(np.abs(ang_frd) <= limits * (1 + 1e-9))
        if np.all(np.abs(ang_frd[:2]) < limits[:2] * (1 - 1e-6)):
            np.testing.assert_allclose(tilt_accel_of_body(plant, ang_frd), out.tilt_accel_cmd, rtol=1e-9, atol=1e-9)
            exact += 1
    assert exact > 200


# --- attitude output ---------------------------------------------------------------------------


def body_rate_from_fd(r_minus: np.ndarray, r_plus: np.ndarray, r0: np.ndarray, h: float) -> np.ndarray:
    skew = r0.T @ (r_plus - r_minus) / (2 * h)
    return np.array([skew[2, 1] - skew[1, 2], skew[0, 2] - skew[2, 0], skew[1, 0] - skew[0, 1]]) / 2


def test_attitude_from_tilt_rates_are_the_rate_of_the_attitude():
    rng = np.random.default_rng(21)
    for _ in range(200):
        tilt = rng.normal(size=2) * 0.3
        tilt_rate = rng.normal(size=2)
        heading = rng.uniform(-math.pi, math.pi)
        r, w = attitude_from_tilt(tilt, tilt_rate, heading)
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(r[:, 2] * (1 / r[2, 2]), [tilt[0], tilt[1], 1.0], atol=1e-12)  # body z along (t, 1)
        assert abs(frames.wrap_pi(math.atan2(r[1, 0], r[0, 0]) - heading)) < 0.5  # nose roughly on the heading
        h = 1e-5
        r_p, _ = attitude_from_tilt(tilt + h * tilt_rate, tilt_rate, heading)
        r_m, _ = attitude_from_tilt(tilt - h * tilt_rate, tilt_rate, heading)
        np.testing.assert_allclose(w, body_rate_from_fd(r_m, r_p, r, h), atol=1e-8)


def test_attitude_from_tilt_level_holds_the_heading_exactly():
    for heading in np.linspace(-3, 3, 13):
        r, w = attitude_from_tilt(np.zeros(2), np.zeros(2), heading)
        np.testing.assert_allclose(r, [[math.cos(heading), -math.sin(heading), 0], [math.sin(heading), math.cos(heading), 0], [0, 0, 1]],
                                   atol=1e-15)
        np.testing.assert_array_equal(w, 0.0)


def test_attitude_setpoint_rates_match_the_rate_of_the_commanded_attitude_over_ticks():
    """Ticks of the attitude output at a fixed measured state: the body-rate feed-forward sent at
    each tick is the rate of change of the attitude setpoints sent around it."""
    cfg = config("attitude", observer_bandwidth_rad_s=0.0)
    rng = np.random.default_rng(3)
    for _ in range(10):
        plant = random_plant_state(rng, max_tilt_deg=10.0, max_rate=0.2)
        state = vehicle_state(plant)
        law = LawState.engage(state)
        quats, rates = [], []
        for _ in range(40):
            out, law = control_step(cfg, law, state, DT)
            quats.append(out.quat_ned_frd)
            rates.append(out.rate_frd_rad_s)
        for k in range(5, 39):
            r = [frames.rotation_from_quat(quats[i]) for i in (k - 1, k, k + 1)]
            fd = body_rate_from_fd(r[0], r[2], r[1], DT)
            # central difference of a reference model integrated exactly: error (u_k+1 - u_k) dt / 4
            np.testing.assert_allclose(rates[k], fd, atol=5e-3)


def absurd_configs():
    path = CirclePath((0.0, 0.0), 3.0)
    obstacles = (Obstacle((6.0, 0.0), 1.5), Obstacle((0.0, 8.0), 2.0))
    fields = [
        VelocityField(path, obstacles, gamma_per_m=5.0, speed_m_s=30.0, options=FieldOptions.published()),
        VelocityField(path, obstacles, gamma_per_m=0.4, speed_m_s=2.0, options=FieldOptions.default()),
    ]
    return [config(out, field=f, altitude_m=5.0, observer_bandwidth_rad_s=obs)
            for out in ("attitude", "torque") for f in fields for obs in (0.0, 3.0)]


def absurd_state(rng) -> PlantState:
    """Anywhere (circle centre, obstacle centres and stagnation points included), any velocity up
    to 50 m/s, any attitude (inverted included), spinning."""
    choice = rng.integers(4)
    if choice == 0:
        pos = np.array([0.0, 0.0])  # the circle's centre
    elif choice == 1:
        pos = np.array([6.0, 0.0]) + rng.normal(size=2) * 1e-3  # an obstacle's centre
    elif choice == 2:
        pos = np.array([6.0 - 1.5, 0.0])  # on the wall, head-on
    else:
        pos = rng.uniform(-20, 20, size=2)
    quat = rng.normal(size=4)
    return PlantState(
        pos_ned_m=frames.ned_from_enu([pos[0], pos[1], rng.uniform(-50, 100)]),
        vel_ned_m_s=rng.normal(size=3) * 10.0 ** rng.uniform(-2, 1.7),
        quat_ned_frd=quat / np.linalg.norm(quat),
        rate_frd_rad_s=rng.normal(size=3) * 10.0 ** rng.uniform(-2, 1),
    )


def test_commands_are_finite_within_the_lean_limit_and_thrust_range_for_absurd_states():
    """Whatever the state and reference: finite commands, thrust_norm in [0, 1], and the attitude
    setpoint never tilted past ANGLE_MAX, over several ticks of the law's own state."""
    rng = np.random.default_rng(77)
    for cfg in absurd_configs():
        for _ in range(60):
            plant = absurd_state(rng)
            state = vehicle_state(plant)
            law = LawState.engage(state)
            for _ in range(5):
                out, law = control_step(cfg, law, state, DT)
                assert 0.0 <= out.thrust_norm <= 1.0
                assert np.all(np.isfinite(out.quat_ned_frd)) and np.all(np.isfinite(out.rate_frd_rad_s))
                assert math.isfinite(out.climb_rate_m_s) and abs(out.climb_rate_m_s) <= cfg.hold.climb_rate_max_m_s
                assert np.all(np.isfinite(out.tilt_accel_cmd))
                if cfg.output == "attitude":
                    tilt = frames.tilt_rad(frames.rotation_from_quat(out.quat_ned_frd))
                    assert tilt <= cfg.angle_max_rad + 1e-9
                else:
                    assert math.isfinite(out.thrust_n) and np.all(np.isfinite(out.torque_flu_n_m))
                state = vehicle_state(plant)


@pytest.mark.parametrize("output", ["attitude", "torque"])
@pytest.mark.parametrize("hover", [0.3, 0.5, 0.62])
def test_at_rest_on_the_hover_point_thrust_is_the_hover_thrust(output, hover):
    cfg = config(output, hover_thrust_norm=hover)
    pos_enu = np.array([12.0, 7.0, cfg.altitude_m])
    plant = PlantState(pos_ned_m=frames.ned_from_enu(pos_enu), quat_ned_frd=frames.quat_from_euler(0.0, 0.0, 0.0),
                       rotor_rad_s=np.full(4, PAPER_QUAD.hover_rotor_rad_s))
    state = vehicle_state(plant)
    out, _ = control_step(cfg, LawState.engage(state), state, DT)
    assert out.thrust_norm == pytest.approx(hover, rel=1e-12)
    assert out.climb_rate_m_s == 0.0
    if output == "torque":
        assert out.thrust_n == pytest.approx(PAPER_QUAD.mass_kg * G_M_S2, rel=1e-12)


def test_setpoint_frames_agree_with_the_guidance_frames():
    """The attitude output's quaternion (FRD->NED) is the reference model's attitude (FLU->ENU)
    re-expressed, and its FRD rates the FLU rates with y and z negated."""
    cfg = config("attitude", observer_bandwidth_rad_s=0.0)
    rng = np.random.default_rng(5)
    for _ in range(30):
        state = vehicle_state(random_plant_state(rng))
        law = LawState.engage(state)
        out, new = control_step(cfg, law, state, DT)
        r_enu_flu, w_flu = attitude_from_tilt(new.tilt_cmd, new.tilt_rate_ref_per_s, cfg.heading_enu_rad)
        np.testing.assert_allclose(frames.rotation_from_quat(out.quat_ned_frd), frames.r_ned_frd_from_r_enu_flu(r_enu_flu), atol=1e-12)
        np.testing.assert_allclose(out.rate_frd_rad_s, frames.frd_from_flu(w_flu), atol=1e-12)


# --- the disturbance observer ------------------------------------------------------------------


def hold_with_wrong_mass(bandwidth: float, seconds: float = 12.0) -> tuple[float, np.ndarray]:
    """The torque output on the paper plant that is 10 % heavier than the law believes, hovering
    at the start of paper_circle: (final altitude error m, final vertical disturbance estimate)."""
    heavy = QuadParams.paper(mass_kg=1.65)
    cfg = config("torque", field=shipped_mission("paper_circle").velocity_field(), observer_bandwidth_rad_s=bandwidth)
    plant = PlantState.hovering(heavy, frames.ned_from_enu([0.0, 0.0, cfg.altitude_m]), frames.quat_from_euler(0, 0, 0))
    law = LawState.engage(vehicle_state(plant))
    out = None
    for _ in range(int(seconds / DT)):
        state = vehicle_state(plant)
        out, law = control_step(cfg, law, state, DT)
        plant = step_many(heavy, plant, WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m)), DT / 8, 8)
    return float(frames.enu_from_ned(plant.pos_ned_m)[2] - cfg.altitude_m), out.disturbance_enu_m_s2


def test_without_the_observer_a_wrong_mass_leaves_the_pd_laws_steady_altitude_error():
    # the PD law (8) settles where kp e_z makes up the missing thrust:
    # (1.5/1.65) (g - kp e_z) = g, e_z = -g (1.65/1.5 - 1) / kp = -0.245 m
    err_plain, _ = hold_with_wrong_mass(0.0)
    assert err_plain == pytest.approx(-G_M_S2 * (1.65 / 1.5 - 1) / 4.0, rel=0.02)


def test_disturbance_observer_removes_the_steady_altitude_error_of_a_wrong_mass():
    err_obs, dist = hold_with_wrong_mass(3.0)
    # what the observer should estimate: the acceleration the law's thrust model misses, -0.1 g
    assert dist[2] == pytest.approx(-0.1 * G_M_S2, rel=0.02)
    assert abs(err_obs) < 0.005


# --- setpoints a vehicle can follow -----------------------------------------------------------------


def random_field(rng) -> VelocityField:
    """A circle and up to four non-overlapping obstacles anywhere within 20 m, any speed and gamma,
    the published or the default field."""
    path = CirclePath(tuple(rng.uniform(-10.0, 10.0, size=2)), rng.uniform(2.0, 10.0), clockwise=bool(rng.integers(2)))
    obstacles: list[Obstacle] = []
    for _ in range(int(rng.integers(0, 5))):
        centre, radius = rng.uniform(-20.0, 20.0, size=2), rng.uniform(0.5, 3.0)
        if all(np.hypot(*(centre - o.centre_enu_m)) > radius + o.radius_m + 1.5 for o in obstacles):
            obstacles.append(Obstacle(tuple(centre), radius))
    options = FieldOptions.published() if rng.integers(2) else FieldOptions.default()
    return VelocityField(path, tuple(obstacles), gamma_per_m=rng.uniform(0.1, 2.0), speed_m_s=rng.uniform(0.5, 5.0),
                         options=options)


def hard_position(rng, f: VelocityField) -> np.ndarray:
    """The circle's centre, an obstacle's centre, a point on or next to a wall (its stagnation
    points included), the upstream stagnation point of an obstacle alone in the attractive field,
    or anywhere."""
    choice = rng.integers(5) if f.obstacles else rng.choice([0, 4])
    if choice == 0:
        return np.array(f.path.centre_enu_m) + rng.normal(size=2) * 10.0 ** rng.uniform(-12, -1)
    if choice == 4:
        return rng.uniform(-25.0, 25.0, size=2)
    o = f.obstacles[rng.integers(len(f.obstacles))]
    centre, radius = np.array(o.centre_enu_m), o.radius_m + f.options.margin_m
    if choice == 1:
        return centre + rng.normal(size=2) * 1e-6
    if choice == 2:
        angle = rng.uniform(-math.pi, math.pi)
        return centre + (radius + rng.normal() * 10.0 ** rng.uniform(-9, -1)) * np.array([math.cos(angle), math.sin(angle)])
    incoming = VelocityField(f.path, (), f.gamma_per_m, f.speed_m_s, f.options).unit_at(centre)
    return centre - radius * incoming + rng.normal(size=2) * 10.0 ** rng.uniform(-12, -3)


def random_flight_state(rng, f: VelocityField, max_tilt_deg: float) -> VehicleState:
    pos = hard_position(rng, f)
    roll, pitch = np.radians(rng.uniform(-1, 1, size=2) * max_tilt_deg / math.sqrt(2))
    plant = PlantState(
        pos_ned_m=frames.ned_from_enu([pos[0], pos[1], rng.uniform(2.0, 20.0)]),
        vel_ned_m_s=rng.normal(size=3) * 10.0 ** rng.uniform(-2, 0.7),
        quat_ned_frd=frames.quat_from_euler(roll, pitch, rng.uniform(-math.pi, math.pi)),
        rate_frd_rad_s=rng.normal(size=3) * 10.0 ** rng.uniform(-2, 0.5),
    )
    return vehicle_state(plant)


def body_rotation(q_from: np.ndarray, q_to: np.ndarray) -> np.ndarray:
    """Rotation vector (FRD body of q_from, rad) taking attitude q_from to q_to."""
    r = frames.rotation_from_quat(q_from).T @ frames.rotation_from_quat(q_to)
    angle = math.acos(min(1.0, max(-1.0, (np.trace(r) - 1.0) / 2.0)))
    axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    n = np.linalg.norm(axis)
    return np.zeros(3) if n < 1e-15 else axis / n * angle


def test_attitude_setpoints_are_continuous_and_within_the_rate_and_lean_limits_for_random_states():
    """Over random scenes (circle and obstacles anywhere, published or default field, any speed)
    and random rate and lean limits, ticks of the attitude output for states drawn anew at every
    tick (at the circle's centre, an obstacle's centre, on walls and stagnation points, anywhere;
    any velocity, attitude within the lean limit, body rate): the setpoint stays within the lean
    limit, its body-rate feed-forward within the rate limits, and from one tick to the next it
    turns by no more than the rate limits allow in a tick, axis by axis."""
    rng = np.random.default_rng(2024)
    worst_rate, worst_step = 0.0, 0.0
    for _ in range(150):
        f = random_field(rng)
        limits = tuple(None if rng.random() < 0.2 else rng.uniform(0.3, 6.0) for _ in range(3))
        angle_max = math.radians(rng.uniform(10.0, 45.0))
        cfg = config("attitude", field=f, angle_max_rad=angle_max, rate_max_frd_rad_s=limits,
                     observer_bandwidth_rad_s=float(rng.choice([0.0, 3.0])),
                     vehicle=dataclasses.replace(PAPER_VEHICLE, drag_per_s=float(rng.choice([0.0, 0.37]))))
        rate_max = np.array(cfg.rate_max_frd_rad_s)
        state = random_flight_state(rng, f, math.degrees(angle_max))
        law = LawState.engage(state)
        previous = None
        for _ in range(8):
            out, law = control_step(cfg, law, state, DT)
            assert np.all(np.isfinite(out.quat_ned_frd)) and np.all(np.isfinite(out.rate_frd_rad_s))
            assert frames.tilt_rad(frames.rotation_from_quat(out.quat_ned_frd)) <= angle_max + 1e-9
            assert np.all(np.abs(out.rate_frd_rad_s) <= rate_max * (1.0 + 1e-9))
            worst_rate = max(worst_rate, float(np.max(np.abs(out.rate_frd_rad_s) / rate_max)))
            if previous is not None:
                step = np.abs(body_rotation(previous, out.quat_ned_frd))
                assert np.all(step <= rate_max * DT * 1.02 + 1e-9), (step, rate_max * DT)
                worst_step = max(worst_step, float(np.max(step / (rate_max * DT))))
            previous = out.quat_ned_frd
            state = random_flight_state(rng, f, math.degrees(angle_max))
    assert worst_rate > 0.9 and worst_step > 0.9  # the limits were reached: the draw is hard enough


def test_engaged_holding_station_in_wind_the_law_takes_the_tilt_for_a_disturbance():
    """A vehicle held against a wind (the trim of sim.physics.plant.trimmed_hover: 4 m/s on SIH's
    airframe, about 22 deg) is engaged: with the observer on, the disturbance estimate is what
    holds that tilt unaccelerated, the law's corrected tilt starts at 0 and the first command at
    the measured tilt; without a config (or with the observer off: the law as published) the
    estimate is 0 and the corrected tilt is the measured one."""
    from sim.physics.plant import trimmed_hover
    quad = QuadParams.px4_sih()
    plant = trimmed_hover(quad, frames.ned_from_enu([0.0, 0.0, 10.0]), 0.0, (0.0, -4.0, 0.0))
    state = vehicle_state(plant)
    t, _ = tilt_and_rate(state)
    assert math.degrees(math.atan(math.hypot(*t))) > 15.0
    cfg = config("attitude", observer_bandwidth_rad_s=2.0,
                 vehicle=dataclasses.replace(config().vehicle, drag_per_s=1.0))
    held = LawState.engage(state, cfg)
    np.testing.assert_allclose(held.disturbance_enu_m_s2[:2], -G_M_S2 * t, atol=1e-12)
    np.testing.assert_allclose(held.tilt_ref, 0.0, atol=1e-15)
    np.testing.assert_allclose(held.tilt_cmd, t, atol=1e-15)
    _, after = control_step(cfg, held, state, DT)
    assert np.hypot(*(after.tilt_cmd - t)) < 0.02  # the command carries on from the hold
    calm = LawState.engage(state)
    np.testing.assert_array_equal(calm.disturbance_enu_m_s2, 0.0)
    np.testing.assert_array_equal(calm.tilt_ref, t)
    published = LawState.engage(state, dataclasses.replace(cfg, observer_bandwidth_rad_s=0.0))
    np.testing.assert_array_equal(published.disturbance_enu_m_s2, 0.0)


def test_the_wind_margin_at_engagement_points_upwind_and_grows_from_0_7_of_the_lean_limit():
    """windward_margin_enu_m on SIH's airframe holding station in winds of 0-7 m/s toward the west:
    none while holding takes at most 0.7 of the lean limit's tilt; beyond, it points upwind (east)
    and is wind_margin_m times (share - 0.7) / 0.3, capped at wind_margin_m; engaged_config gives
    the field that margin (the same config where there is none), a field without wind_margin_m
    none; and in flight the hold counts the drag of the vehicle's own velocity (t + drag(v)/g)."""
    from companion.core.control import WIND_MARGIN_FROM, engaged_config, hold_tilt, windward_margin_enu_m
    from sim.physics.plant import trimmed_hover
    quad = QuadParams.px4_sih()
    cfg = config("attitude", observer_bandwidth_rad_s=2.0, vehicle=dataclasses.replace(config().vehicle, drag_per_s=1.0))
    assert cfg.field.options.wind_margin_m == 1.0 and WIND_MARGIN_FROM == 0.7
    seen = []
    for wind in (0.0, 2.0, 3.0, 4.0, 4.5, 5.0, 5.6, 7.0):
        state = vehicle_state(trimmed_hover(quad, frames.ned_from_enu([0.0, 0.0, 10.0]), 0.0, (0.0, -wind, 0.0)))
        t, _ = tilt_and_rate(state)
        share = math.hypot(*t) / math.tan(ANGLE_MAX)
        w = windward_margin_enu_m(state, cfg)
        expected = min(1.0, max(0.0, (share - 0.7) / 0.3))
        assert math.hypot(*w) == pytest.approx(expected, abs=1e-12), wind
        engaged = engaged_config(cfg, state)
        if expected == 0.0:
            assert w == (0.0, 0.0) and engaged is cfg
            continue
        assert w[0] > 0.0 and abs(w[1]) < 1e-6 * w[0]  # upwind: east, the way the vehicle leans
        assert engaged.field.windward_m == w and engaged.field.obstacles == cfg.field.obstacles
        plain = dataclasses.replace(cfg, field=paper_field(dataclasses.replace(FieldOptions.default(), wind_margin_m=0.0)))
        assert windward_margin_enu_m(state, plain) == (0.0, 0.0)
        seen.append(expected)
    assert seen[0] < 0.5 and seen[-1] == 1.0  # the ramp and its cap were both reached
    level = vehicle_state(trimmed_hover(quad, frames.ned_from_enu([0.0, 0.0, 10.0]), 0.0))
    moving = dataclasses.replace(level, vel_enu_m_s=np.array([3.0, 0.0, 0.0]))
    np.testing.assert_allclose(hold_tilt(moving, cfg), [-3.0 * (1.0 + cfg.vehicle.drag_quadratic_per_m * 3.0) / G_M_S2, 0.0],
                               atol=1e-9)


# --- speed in a wind: the lean allocation and the speed governor -------------------------------


def test_a_command_beyond_the_lean_limit_keeps_its_part_across_the_flow_and_gives_up_the_forward_part():
    """allocate_lean: the identity inside the lean limit and never beyond it; a command that pushes
    forward along the desired velocity keeps its cross-flow part exactly (up to the limit) and
    loses forward tilt only; a braking one is scaled back whole (parallel to itself); continuous."""
    from companion.core.control import allocate_lean
    rng = np.random.default_rng(31)
    t_max = math.tan(ANGLE_MAX)
    kept_cross = braked = 0
    for _ in range(4000):
        t = rng.normal(size=2) * t_max * rng.uniform(0.2, 2.0)
        along = rng.normal(size=2) * rng.choice([0.0, 1e-3, 2.0], p=[0.05, 0.05, 0.9])
        out = allocate_lean(t, t_max, along)
        r = math.hypot(*t)
        assert math.hypot(*out) <= t_max * (1.0 + 1e-12)
        if r <= t_max:
            np.testing.assert_array_equal(out, t)
            continue
        assert math.hypot(*out) == pytest.approx(t_max, rel=1e-12)
        speed = math.hypot(*along)
        if speed < 1e-6:
            np.testing.assert_allclose(out, t * t_max / r, rtol=1e-12)
            continue
        n = along / speed
        fwd, fwd_out = t @ n, out @ n
        cross, cross_out = t - fwd * n, out - fwd_out * n
        if fwd > 0.0:
            assert -1e-12 <= fwd_out < fwd
            if math.hypot(*cross) <= t_max:
                np.testing.assert_allclose(cross_out, cross, atol=1e-12)
                kept_cross += 1
            else:
                np.testing.assert_allclose(out, cross * t_max / math.hypot(*cross), atol=1e-12)
        else:
            np.testing.assert_allclose(out, t * t_max / r, rtol=1e-12)
            braked += 1
        nudge = rng.normal(size=2) * 1e-7
        assert math.hypot(*(allocate_lean(t + nudge, t_max, along) - out)) < 1e-5  # continuous
    assert kept_cross > 300 and braked > 300  # both branches were exercised


def governed_flight(reserve: float, seconds: float = 8.0):
    """The paper's model (torque output, exact: the body is the law's double integrator) engaged at
    rest on paper_obstacles' start with a 5 deg lean limit: accelerating to the field's 2 m/s the
    law asks for about half the limit's tilt, pushing forward (its recovery bounds)."""
    m = shipped_mission("paper_obstacles")
    cfg = config("torque", observer_bandwidth_rad_s=0.0, angle_max_rad=math.radians(5.0),
                 lean_reserve_share=reserve)
    plant = PlantState(pos_ned_m=frames.ned_from_enu([*m.start_enu_m, 10.0]), quat_ned_frd=frames.quat_from_euler(0.0, 0.0, 0.0),
                       rotor_rad_s=np.full(4, PAPER_QUAD.hover_rotor_rad_s))
    law = LawState.engage(vehicle_state(plant))
    outs = []
    for _ in range(int(seconds / DT)):
        state = vehicle_state(plant)
        out, law = control_step(cfg, law, state, DT)
        outs.append(out)
        plant = step_many(PAPER_QUAD, plant, WrenchCommand(out.thrust_n, frames.frd_from_flu(out.torque_flu_n_m)), DT / 8, 8)
    return outs


def test_the_speed_governor_slows_a_vehicle_at_the_lean_limit_and_its_desired_velocity_derivatives_are_exact():
    """With the lean limit taken up pushing forward, the speed share falls (not below its 0.6
    floor) and returns toward 1; the desired velocity is Kv s W, and its three derivatives (the
    field's with the share's, by Leibniz) agree with central differences of the desired velocity
    over the flown ticks.  Without the s' terms the first derivative would be off by Kv |W| s',
    over 0.15 m/s^2 here, some 30 times the tolerance."""
    outs = governed_flight(reserve=0.8)  # reaching into the top 80 %: the paper's model has no wind
    share = np.array([o.speed_share for o in outs])
    assert share.min() < 0.85 and share.min() >= 0.6 - 1e-9 and share[-1] > share.min() + 0.05
    kv = 2.0
    for o in outs:
        np.testing.assert_allclose(o.desired_derivs_enu[0], kv * o.speed_share * o.sample.unit_derivs[0], atol=1e-12)
    d = np.array([o.desired_derivs_enu for o in outs])  # (ticks, 4, 2)
    s_rate = np.abs(np.diff(share)) / DT
    assert s_rate.max() > 0.1  # the share moves (1/s): the s' terms matter
    for k, tol in ((1, 0.02), (2, 0.05), (3, 0.1)):
        fd = (d[2:, k - 1] - d[:-2, k - 1]) / (2 * DT)
        mid = d[1:-1, k]
        err = np.abs(fd - mid)
        scale = np.abs(mid).max()
        assert err.max() < tol * max(scale, 1e-3) + 1e-3, (k, err.max(), scale)
    without_s = kv * np.array([o.speed_share * o.sample.unit_derivs[1] for o in outs])
    assert np.abs(d[:, 1] - without_s).max() > 0.15  # what the s' W term adds


def test_without_a_lean_reserve_the_speed_share_stays_1_as_published():
    share = [o.speed_share for o in governed_flight(reserve=0.0, seconds=4.0)]
    assert share == [1.0] * len(share)
