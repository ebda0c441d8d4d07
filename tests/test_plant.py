"""The plant: equilibria, signs, rotor dynamics, integration accuracy, ground and wind."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.frames import euler_from_quat, quat_from_euler, rotation_from_quat
from sim.physics.params import QuadParams
from sim.physics.plant import (
    PlantState,
    RotorCommand,
    WrenchCommand,
    acceleration,
    rotor_speeds_for_wrench,
    step,
    wrench_for_rotor_speeds,
)

IRIS = QuadParams()
PAPER = QuadParams.paper()
DT = 0.0025  # s, the 400 Hz loop


def run(params, state, command, seconds, dt=DT, wind=None):
    for _ in range(int(round(seconds / dt))):
        state = step(params, state, command, dt, wind)
    return state


# --- parameters -----------------------------------------------------------------------------


def test_derived_parameters_are_consistent():
    p = IRIS
    assert 4 * p.motor_constant_n_s2 * p.hover_rotor_rad_s**2 == pytest.approx(p.mass_kg * p.gravity_m_s2)
    assert p.max_thrust_n == pytest.approx(4 * 5.84e-06 * 1100.0**2)
    assert p.hover_thrust_norm == pytest.approx(p.weight_n / p.max_thrust_n)
    assert 0.3 < p.hover_thrust_norm < 0.7  # a flyable thrust-to-weight ratio
    assert p.rotor_min_rad_s < p.hover_rotor_rad_s < p.rotor_max_rad_s
    assert PAPER.rotor_drag_coefficient_n_s2_m == 0.0 and PAPER.drag_quadratic_frd_n_s2_m2 == (0.0, 0.0, 0.0)


def test_invalid_parameters_are_rejected():
    with pytest.raises(ValueError, match="mass_kg"):
        QuadParams(mass_kg=0.0)
    with pytest.raises(ValueError, match="rotor_min_rad_s"):
        QuadParams(rotor_min_rad_s=2000.0)


# --- equilibrium and free fall ------------------------------------------------------------


@pytest.mark.parametrize("fidelity", ["rotor", "wrench"])
def test_hover_equilibrium_holds_at_hover_rotor_speed(fidelity):
    p = IRIS
    s0 = PlantState.hovering(p, (1.0, 2.0, -10.0), quat_from_euler(0.0, 0.0, 0.7))
    if fidelity == "rotor":
        cmd = RotorCommand(np.full(4, p.hover_rotor_rad_s))
    else:
        cmd = WrenchCommand(p.weight_n, (0.0, 0.0, 0.0))
    s = run(p, s0, cmd, 5.0)
    np.testing.assert_allclose(s.pos_ned_m, s0.pos_ned_m, atol=1e-9)
    np.testing.assert_allclose(s.vel_ned_m_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.rate_frd_rad_s, 0.0, atol=1e-9)
    np.testing.assert_allclose(s.quat_ned_frd, s0.quat_ned_frd, atol=1e-9)
    assert not s.on_ground


def test_free_fall_accelerates_at_g():
    p = PAPER
    s0 = PlantState(pos_ned_m=(0.0, 0.0, -100.0))
    cmd = WrenchCommand(0.0)
    lin, ang = acceleration(p, s0, cmd)
    np.testing.assert_allclose(lin, (0.0, 0.0, p.gravity_m_s2), atol=1e-12)
    s = run(p, s0, cmd, 2.0)
    assert s.vel_ned_m_s[2] == pytest.approx(2.0 * p.gravity_m_s2, rel=1e-12)
    assert s.pos_ned_m[2] == pytest.approx(-100.0 + 0.5 * p.gravity_m_s2 * 4.0, rel=1e-12)


# --- signs: FRD torques and what the tilt does ------------------------------------------------


def test_roll_torque_rolls_right_wing_down_and_the_vehicle_goes_east():
    p = PAPER
    tau = np.array([0.05, 0.0, 0.0])
    s0 = PlantState.hovering(p, (0.0, 0.0, -50.0))
    cmd = WrenchCommand(p.weight_n, tau)
    _, ang = acceleration(p, s0, cmd)
    np.testing.assert_allclose(ang, tau / np.array(p.inertia_frd_kg_m2), rtol=1e-12)
    s = run(p, s0, cmd, 0.3)
    roll, pitch, _ = euler_from_quat(s.quat_ned_frd)
    assert roll > 0.05 and abs(pitch) < 1e-6  # right wing down
    s = run(p, s, WrenchCommand(p.weight_n), 1.0)  # hold the tilt, torque off
    assert s.vel_ned_m_s[1] > 0.5  # east (+y NED)
    assert abs(s.vel_ned_m_s[0]) < 1e-6


def test_pitch_torque_noses_up_and_the_vehicle_goes_south():
    p = PAPER
    tau = np.array([0.0, 0.05, 0.0])
    s0 = PlantState.hovering(p, (0.0, 0.0, -50.0))
    _, ang = acceleration(p, s0, WrenchCommand(p.weight_n, tau))
    np.testing.assert_allclose(ang, tau / np.array(p.inertia_frd_kg_m2), rtol=1e-12)
    s = run(p, s0, WrenchCommand(p.weight_n, tau), 0.3)
    _, pitch, _ = euler_from_quat(s.quat_ned_frd)
    assert pitch > 0.05  # nose up
    s = run(p, s, WrenchCommand(p.weight_n), 1.0)
    assert s.vel_ned_m_s[0] < -0.5  # north-negative
    assert abs(s.vel_ned_m_s[1]) < 1e-6


def test_yaw_torque_turns_the_nose_right_and_ccw_rotors_yaw_right():
    p = IRIS
    s0 = PlantState.hovering(p, (0.0, 0.0, -50.0))
    s = run(p, s0, WrenchCommand(p.weight_n, (0.0, 0.0, 0.02)), 0.5)
    assert euler_from_quat(s.quat_ned_frd)[2] > 0.0  # clockwise seen from above
    # speeding up the CCW rotors (1, 2) and slowing the CW ones (3, 4): reaction torque +z
    w = p.hover_rotor_rad_s * np.array([1.02, 1.02, 0.98, 0.98])
    assert wrench_for_rotor_speeds(p, w)[1][2] > 0.0
    # a pure yaw torque through the rotors (the back arms are shorter, so the mixer is needed)
    w = rotor_speeds_for_wrench(p, p.weight_n, (0.0, 0.0, 0.02))
    assert w[0] > w[2] and w[1] > w[3]
    s = run(p, PlantState.hovering(p, (0.0, 0.0, -50.0)), RotorCommand(w), 0.5)
    assert s.rate_frd_rad_s[2] > 0.1
    assert np.max(np.abs(s.rate_frd_rad_s[:2])) < 0.01 * s.rate_frd_rad_s[2]  # only the lag transient couples


def test_rotor_geometry_follows_arducopter_quad_x_numbering():
    p = IRIS
    hover = np.full(4, p.hover_rotor_rad_s)
    for motor, (roll_sign, pitch_sign, yaw_sign) in enumerate([(-1, 1, 1), (1, -1, 1), (1, 1, -1), (-1, -1, -1)]):
        w = hover.copy()
        w[motor] *= 1.01  # one motor a little faster
        _, torque = wrench_for_rotor_speeds(p, w)
        # 1 front-right CCW: rolls left, pitches up, yaws right; 2 back-left CCW; 3 front-left CW; 4 back-right CW
        assert np.sign(torque) == pytest.approx([roll_sign, pitch_sign, yaw_sign]), motor + 1


# --- mixer ------------------------------------------------------------------------------------


def test_mixer_round_trip_inside_limits():
    p = IRIS
    rng = np.random.default_rng(1)
    for _ in range(200):
        thrust = rng.uniform(0.6, 1.4) * p.weight_n
        torque = rng.uniform(-1, 1, 3) * np.array([0.5, 0.5, 0.05])
        w = rotor_speeds_for_wrench(p, thrust, torque)
        assert np.all(w >= p.rotor_min_rad_s) and np.all(w <= p.rotor_max_rad_s)
        t2, tau2 = wrench_for_rotor_speeds(p, w)
        assert t2 == pytest.approx(thrust, rel=1e-12)
        np.testing.assert_allclose(tau2, torque, atol=1e-12)


def test_mixer_sacrifices_yaw_first_then_thrust_and_keeps_roll_pitch():
    p = IRIS
    # a yaw demand far beyond authority: roll, pitch and thrust exact, yaw reduced but same sign
    w = rotor_speeds_for_wrench(p, p.weight_n, (0.3, -0.2, 5.0))
    thrust, tau = wrench_for_rotor_speeds(p, w)
    assert thrust == pytest.approx(p.weight_n, rel=1e-12)
    np.testing.assert_allclose(tau[:2], (0.3, -0.2), atol=1e-12)
    assert 0.0 < tau[2] < 5.0
    # full thrust with a roll demand: roll kept, thrust gives way
    w = rotor_speeds_for_wrench(p, p.max_thrust_n, (1.0, 0.0, 0.0))
    thrust, tau = wrench_for_rotor_speeds(p, w)
    assert tau[0] == pytest.approx(1.0, rel=1e-9) and thrust < p.max_thrust_n
    # a roll/pitch demand beyond authority: direction kept, yaw dropped, all speeds inside limits
    w = rotor_speeds_for_wrench(p, p.weight_n, (40.0, 20.0, 0.5))
    thrust, tau = wrench_for_rotor_speeds(p, w)
    assert tau[0] / tau[1] == pytest.approx(2.0, rel=1e-9)
    assert abs(tau[2]) < 1e-9
    for w in [rotor_speeds_for_wrench(p, t, tq) for t, tq in [(0.0, (0, 0, 0)), (1e3, (9, -9, 9)), (-5.0, (0, 0, -1))]]:
        assert np.all(w >= p.rotor_min_rad_s - 1e-9) and np.all(w <= p.rotor_max_rad_s + 1e-9)


# --- rotor dynamics -----------------------------------------------------------------------------


@pytest.mark.parametrize("direction", ["up", "down"])
def test_motor_lag_reaches_63_percent_after_one_time_constant(direction):
    p = IRIS
    w0 = p.hover_rotor_rad_s
    wc = 1000.0 if direction == "up" else 400.0
    tau = p.motor_time_constant_up_s if direction == "up" else p.motor_time_constant_down_s
    s = PlantState.hovering(p, (0.0, 0.0, -100.0))
    dt = tau / 10
    s = run(p, s, RotorCommand(np.full(4, wc)), tau, dt=dt)
    frac = (s.rotor_rad_s - w0) / (wc - w0)
    np.testing.assert_allclose(frac, 1 - np.exp(-1), atol=1e-12)


def test_rotor_speed_limits_clip_commands():
    p = IRIS
    s = PlantState.hovering(p, (0.0, 0.0, -1000.0))
    s_hi = run(p, s, RotorCommand(np.full(4, 5000.0)), 0.5)
    assert np.all(s_hi.rotor_rad_s <= p.rotor_max_rad_s) and np.all(s_hi.rotor_rad_s > 0.999 * p.rotor_max_rad_s)
    s_lo = run(p, s, RotorCommand(np.full(4, -50.0)), 0.5)
    assert np.all(s_lo.rotor_rad_s >= p.rotor_min_rad_s) and np.all(s_lo.rotor_rad_s < 1.01 * p.rotor_min_rad_s)


def test_gyroscopic_term_of_unbalanced_rotors():
    p = IRIS
    # CCW rotors faster: rotor angular momentum h_r = -J_r sum s_i w_i (along z_FRD) is negative
    w = rotor_speeds_for_wrench(p, p.weight_n, (0.0, 0.0, 0.05))
    h_r = -p.rotor_inertia_kg_m2 * float(np.dot(p.rotor_spin_dir, w))
    assert h_r < 0
    q_rate = 1.0  # pitching up at 1 rad/s
    s = PlantState(pos_ned_m=(0, 0, -50), rate_frd_rad_s=(0, q_rate, 0), rotor_rad_s=w)
    _, ang = acceleration(p, s, RotorCommand(w))
    jx, jy, jz = p.inertia_frd_kg_m2
    # J dw/dt = tau - w x (J w + h_r e_z): roll part = -(q (jz r + h_r) - r jy q) / jx with r = 0
    assert ang[0] == pytest.approx(-q_rate * h_r / jx, rel=1e-9)
    assert ang[0] > 0


# --- integration accuracy and invariants ---------------------------------------------------


def test_rk4_error_falls_at_fourth_order():
    p = IRIS
    s0 = PlantState.hovering(p, (0.0, 0.0, -100.0), quat_from_euler(0.1, -0.2, 0.3))
    s0 = PlantState(
        pos_ned_m=s0.pos_ned_m, vel_ned_m_s=(1.0, -2.0, 0.5), quat_ned_frd=s0.quat_ned_frd,
        rate_frd_rad_s=(0.5, -0.4, 0.3), rotor_rad_s=s0.rotor_rad_s,
    )
    cmd = RotorCommand(p.hover_rotor_rad_s * np.array([1.05, 0.97, 1.01, 0.95]))
    t_end = 0.5

    def final(dt):
        s = run(p, s0, cmd, t_end, dt=dt)
        return np.concatenate([s.pos_ned_m, s.vel_ned_m_s, s.quat_ned_frd, s.rate_frd_rad_s])

    ref = final(t_end / 1600)
    errs = [np.max(np.abs(final(t_end / n) - ref)) for n in (25, 50, 100)]
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5) and np.all(orders < 4.6), (errs, orders)


def test_torque_free_spin_keeps_angular_momentum_and_energy():
    p = PAPER
    j = np.array(p.inertia_frd_kg_m2)
    s = PlantState(pos_ned_m=(0, 0, -1e4), quat_ned_frd=quat_from_euler(0.3, 0.2, 0.1), rate_frd_rad_s=(2.0, -1.0, 3.0))

    def momentum(st):
        return rotation_from_quat(st.quat_ned_frd) @ (j * st.rate_frd_rad_s)

    l0, e0 = momentum(s), 0.5 * np.sum(j * s.rate_frd_rad_s**2)
    s = run(p, s, WrenchCommand(0.0), 5.0, dt=0.001)
    np.testing.assert_allclose(momentum(s), l0, rtol=0, atol=1e-9 * np.linalg.norm(l0))
    assert 0.5 * np.sum(j * s.rate_frd_rad_s**2) == pytest.approx(e0, rel=1e-9)
    assert np.linalg.norm(s.quat_ned_frd) == pytest.approx(1.0, abs=1e-15)


# --- ground ----------------------------------------------------------------------------------------


def test_vehicle_rests_on_the_ground_without_sinking():
    p = IRIS
    s = PlantState.at_rest(quat_ned_frd=quat_from_euler(0.0, 0.0, 1.0))
    assert s.on_ground
    for cmd in (RotorCommand(np.zeros(4)), RotorCommand(np.full(4, 0.97 * p.hover_rotor_rad_s))):
        s = run(p, s, cmd, 2.0, wind=(3.0, 0.0, 0.0))
        assert s.on_ground and s.pos_ned_m[2] == 0.0
        np.testing.assert_array_equal(s.vel_ned_m_s, 0.0)
        np.testing.assert_array_equal(s.pos_ned_m[:2], 0.0)  # friction: the wind does not slide it
        assert euler_from_quat(s.quat_ned_frd)[2] == pytest.approx(1.0)  # heading kept


def test_dropped_vehicle_lands_and_stays_level():
    p = IRIS
    s = PlantState(pos_ned_m=(0, 0, -2.0), vel_ned_m_s=(1.0, 0.0, 0.0), quat_ned_frd=quat_from_euler(0.1, 0, 0.5))
    s = run(p, s, RotorCommand(np.zeros(4)), 2.0)
    assert s.on_ground and s.pos_ned_m[2] == 0.0
    roll, pitch, yaw = euler_from_quat(s.quat_ned_frd)
    assert abs(roll) < 1e-12 and abs(pitch) < 1e-12


def test_vehicle_lifts_off_when_thrust_exceeds_weight():
    p = IRIS
    s = PlantState.at_rest()
    s = run(p, s, RotorCommand(np.full(4, 1.1 * p.hover_rotor_rad_s)), 1.0)
    assert not s.on_ground
    assert s.pos_ned_m[2] < -0.3 and s.vel_ned_m_s[2] < 0.0


# --- wind ------------------------------------------------------------------------------------------


def test_wind_pushes_the_vehicle_downwind_through_drag():
    p = IRIS
    wind = np.array([0.0, 5.0, 0.0])  # blowing toward the east
    s0 = PlantState.hovering(p, (0.0, 0.0, -50.0))
    s = run(p, s0, WrenchCommand(p.weight_n), 1.0, wind=wind)
    assert 0.1 < s.vel_ned_m_s[1] < 5.0
    assert abs(s.vel_ned_m_s[0]) < 0.05 * s.vel_ned_m_s[1]
    s_calm = run(p, s0, WrenchCommand(p.weight_n), 1.0)
    np.testing.assert_allclose(s_calm.vel_ned_m_s, 0.0, atol=1e-9)
    # no drag in the paper's model: the wind does nothing
    s_paper = run(PAPER, PlantState.hovering(PAPER, (0, 0, -50)), WrenchCommand(PAPER.weight_n), 1.0, wind=wind)
    np.testing.assert_allclose(s_paper.vel_ned_m_s, 0.0, atol=1e-9)


def test_state_validation_and_immutability():
    with pytest.raises(ValueError, match="pos_ned_m"):
        PlantState(pos_ned_m=(0.0, 0.0))
    s = PlantState()
    with pytest.raises(ValueError):
        s.pos_ned_m[0] = 1.0
    with pytest.raises(TypeError):
        step(IRIS, s, object(), DT)  # type: ignore[arg-type]
    assert s == PlantState() and s != PlantState(pos_ned_m=(1, 0, 0))


def test_trimmed_hover_holds_station_in_a_steady_wind():
    """The trim in a wind: no linear acceleration under its own rotor speeds, tilted into the wind
    (more for more wind), level in calm air and for the drag-free paper airframe; a wind the
    airframe cannot hold against is refused."""
    from sim.physics.plant import RotorCommand, acceleration, trimmed_hover
    sih = QuadParams.px4_sih()
    tilts = []
    for wind in ((0.0, 0.0, 0.0), (0.0, 2.0, 0.0), (3.0, -3.0, 0.0)):
        s = trimmed_hover(sih, (0.0, 0.0, -10.0), 0.4, wind)
        acc, _ = acceleration(sih, s, RotorCommand(s.rotor_rad_s), np.array(wind))
        np.testing.assert_allclose(acc, 0.0, atol=1e-8)
        np.testing.assert_array_equal(s.vel_ned_m_s, 0.0)
        body_z = rotation_from_quat(s.quat_ned_frd)[:, 2]  # FRD z in NED: down when level
        tilts.append(math.degrees(math.acos(body_z[2])))
        if wind[0] or wind[1]:  # the thrust (along -z) leans into the wind (NED: toward where it comes from)
            assert float(-body_z[:2] @ np.array(wind[:2])) < 0.0
    assert tilts[0] < 1e-9 and 0.0 < tilts[1] < tilts[2] < 45.0
    level = trimmed_hover(QuadParams.paper(), (0.0, 0.0, -10.0), 0.0, (5.0, 0.0, 0.0))
    np.testing.assert_allclose(level.quat_ned_frd, (1.0, 0.0, 0.0, 0.0), atol=1e-12)
    with pytest.raises(ValueError, match="no hover trim"):
        trimmed_hover(sih, (0.0, 0.0, -10.0), 0.0, (30.0, 0.0, 0.0))
