"""The emulated attitude controller (ArduCopter's, and its PX4 parameters) flying the plant in closed
loop at 400 Hz.  The replay against the recorded SITL responses is in test_calibration.py."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.frames import euler_from_quat, quat_from_euler, rotation_from_quat, tilt_rad
from sim.autopilot.attitude import AttitudeControllerParams, AttitudeControllerState, AttitudeTarget, attitude_control_step
from sim.autopilot.attitude import fly as fly_cycles
from sim.physics.params import QuadParams
from sim.physics.plant import PlantState, acceleration, step, wrench_for_rotor_speeds

IRIS = QuadParams()
PAPER = QuadParams.paper()
ATC = AttitudeControllerParams()
DT = 0.0025  # ArduCopter's 400 Hz fast loop


def fly(quad, state, target_at, seconds, params=ATC, ctrl=None):
    """Close the loop; target_at(t) gives the setpoint.  Returns (times, states, ctrl states, last cmd)."""
    ctrl = AttitudeControllerState() if ctrl is None else ctrl
    times, states, ctrls, cmd = [], [], [], None
    for k in range(int(round(seconds / DT))):
        t = k * DT
        cmd, ctrl = attitude_control_step(params, quad, ctrl, state, target_at(t), DT)
        state = step(quad, state, cmd, DT)
        times.append(t + DT)
        states.append(state)
        ctrls.append(ctrl)
    return np.array(times), states, ctrls, cmd


def step_response(quad, angle_rad=math.radians(10.0), seconds=2.0):
    """Roll step from level hover: (rise time 10-90 %, overshoot fraction, 2 % settling time, final)."""
    s0 = PlantState.hovering(quad, (0.0, 0.0, -100.0))
    target = AttitudeTarget(quat_from_euler(angle_rad, 0.0, 0.0), None, quad.hover_thrust_norm)
    t, states, _, _ = fly(quad, s0, lambda _t: target, seconds)
    roll = np.array([euler_from_quat(s.quat_ned_frd)[0] for s in states])
    rise = t[np.argmax(roll >= 0.9 * angle_rad)] - t[np.argmax(roll >= 0.1 * angle_rad)]
    overshoot = roll.max() / angle_rad - 1.0
    outside = np.nonzero(np.abs(roll - angle_rad) > 0.02 * angle_rad)[0]
    settle = t[outside[-1] + 1] if outside.size and outside[-1] + 1 < t.size else (0.0 if not outside.size else np.inf)
    return rise, overshoot, settle, roll[-1], states


def test_roll_step_of_10_degrees_rises_and_settles_like_arducopter():
    rise, overshoot, settle, final, states = step_response(PAPER)
    # ArduCopter 4.5.6 SITL: 0 -> 10 deg roll rises 10-90 % in 0.288 s, overshoots 0.1 %, within
    # 5 % after 0.43 s (the shaped target, ATC_INPUT_TC 0.15 s, followed closely by the rate loop)
    assert 0.26 < rise < 0.31, rise  # 0.285 s
    assert overshoot < 0.02, overshoot  # 0.5 %
    assert settle < 0.6, settle  # 2 % band: 0.48 s
    assert final == pytest.approx(math.radians(10.0), abs=math.radians(0.1))
    # pure roll: no pitch or yaw excursion
    assert max(abs(euler_from_quat(s.quat_ned_frd)[1]) for s in states) < 1e-6
    # with the IRIS drag the drift east slowly tips the vehicle back (rotor drag above the centre of
    # mass); the rate integrator holds it within half a degree
    rise_i, overshoot_i, _, final_i, _ = step_response(IRIS)
    assert abs(rise_i - rise) < 0.02 and overshoot_i < 0.10
    assert final_i == pytest.approx(math.radians(10.0), abs=math.radians(0.5))


def test_rates_only_mode_follows_a_body_rate():
    quad = IRIS
    s0 = PlantState.hovering(quad, (0.0, 0.0, -100.0))
    yaw_rate = math.radians(30.0)
    target = AttitudeTarget(None, (0.0, 0.0, yaw_rate), quad.hover_thrust_norm)
    t, states, _, _ = fly(quad, s0, lambda _t: target, 4.0)
    r = np.array([s.rate_frd_rad_s[2] for s in states])
    # the yaw rate loop is ArduCopter's slow one (ATC_RAT_YAW_P 0.3, error filter): 2.5 % off at 2 s
    assert np.all(np.abs(r[t > 3.0] - yaw_rate) < 0.02 * yaw_rate)
    assert np.all(np.abs(r[t > 2.0] - yaw_rate) < 0.05 * yaw_rate)
    assert max(tilt_rad(rotation_from_quat(s.quat_ned_frd)) for s in states) < math.radians(0.5)
    # a roll rate for half a second, then zero: the vehicle ends up banked by about rate * time
    roll_rate = math.radians(40.0)
    t, states, _, _ = fly(
        quad, s0, lambda tt: AttitudeTarget(None, (roll_rate if tt < 0.5 else 0.0, 0.0, 0.0), quad.hover_thrust_norm), 1.5
    )
    p = np.array([s.rate_frd_rad_s[0] for s in states])
    # ArduCopter keeps integrating the rate into an attitude target, so the rate overshoots a little
    # while the body catches up with the angle it lagged by
    assert np.max(np.abs(p[(t > 0.15) & (t < 0.5)] - roll_rate)) < 0.25 * roll_rate
    roll_end = euler_from_quat(states[-1].quat_ned_frd)[0]
    assert roll_end == pytest.approx(roll_rate * 0.5, abs=math.radians(1.5))


def test_attitude_setpoints_are_not_lean_limited_as_on_the_real_autopilots():
    """ArduCopter 4.5 GUIDED and PX4 OFFBOARD fly a SET_ATTITUDE_TARGET's tilt as sent (the
    sender keeps the lean limit): a 45 deg request is flown at 45 deg with ANGLE_MAX 30."""
    quad = IRIS
    s0 = PlantState.hovering(quad, (0.0, 0.0, -200.0))
    target = AttitudeTarget(quat_from_euler(math.radians(45.0), 0.0, 0.0), None, quad.hover_thrust_norm)
    _, states, ctrls, _ = fly(quad, s0, lambda _t: target, 1.5)
    assert tilt_rad(rotation_from_quat(ctrls[-1].quat_target_ned_frd)) == pytest.approx(math.radians(45.0), abs=1e-3)
    assert tilt_rad(rotation_from_quat(states[-1].quat_ned_frd)) == pytest.approx(math.radians(45.0), abs=math.radians(1.5))


def test_lean_limit_clips_a_45_degree_request_to_30_keeping_heading():
    quad = IRIS
    yaw = math.radians(20.0)
    s0 = PlantState.hovering(quad, (0.0, 0.0, -200.0), quat_from_euler(0.0, 0.0, yaw))
    target = AttitudeTarget(quat_from_euler(math.radians(45.0), 0.0, yaw), None, quad.hover_thrust_norm)
    t, states, ctrls, _ = fly(quad, s0, lambda _t: target, 3.0, params=ATC.replace(setpoint_tilt_limited=True))
    # the controller's own target never leans past ANGLE_MAX
    target_tilts = np.array([tilt_rad(rotation_from_quat(c.quat_target_ned_frd)) for c in ctrls])
    assert target_tilts.max() < math.radians(30.0) + 1e-9
    assert target_tilts[-1] == pytest.approx(math.radians(30.0), abs=1e-6)
    # the vehicle overshoots it briefly (rate-loop lag) and then holds it; the drag of the growing
    # sideways speed tips it back by about a degree
    tilts = np.array([tilt_rad(rotation_from_quat(s.quat_ned_frd)) for s in states])
    assert tilts.max() < math.radians(33.0)
    assert tilts[-1] == pytest.approx(math.radians(30.0), abs=math.radians(1.5))
    roll, pitch, yaw_end = euler_from_quat(states[-1].quat_ned_frd)
    assert yaw_end == pytest.approx(yaw, abs=math.radians(0.5))
    assert roll > 0 and abs(pitch) < math.radians(0.5)  # still a roll to the right


def test_full_thrust_norm_gives_max_thrust():
    quad = IRIS
    s = PlantState.hovering(quad, (0.0, 0.0, -100.0))
    target = AttitudeTarget(np.array([1.0, 0.0, 0.0, 0.0]), None, 1.0)
    _, states, _, cmd = fly(quad, s, lambda _t: target, 0.2)
    np.testing.assert_allclose(cmd.rotor_rad_s, quad.rotor_max_rad_s, rtol=1e-9)
    settled = PlantState(
        pos_ned_m=(0, 0, -100), quat_ned_frd=states[-1].quat_ned_frd, rotor_rad_s=cmd.rotor_rad_s
    )
    lin, _ = acceleration(quad, settled, cmd)
    assert -lin[2] == pytest.approx(quad.max_thrust_n / quad.mass_kg - quad.gravity_m_s2, rel=1e-6)


def test_hover_thrust_norm_holds_altitude_when_level():
    quad = IRIS
    s0 = PlantState.hovering(quad, (3.0, -4.0, -20.0), quat_from_euler(0.0, 0.0, -1.0))
    target = AttitudeTarget(quat_from_euler(0.0, 0.0, -1.0), None, quad.hover_thrust_norm)
    _, states, _, _ = fly(quad, s0, lambda _t: target, 10.0)
    assert abs(states[-1].pos_ned_m[2] - (-20.0)) < 1e-3
    np.testing.assert_allclose(states[-1].pos_ned_m, s0.pos_ned_m, atol=1e-3)


def test_rate_feed_forward_reduces_tracking_lag():
    quad = PAPER
    s0 = PlantState.hovering(quad, (0.0, 0.0, -100.0))
    rate = 0.5  # rad/s yaw ramp

    def target(ff):
        return lambda t: AttitudeTarget(quat_from_euler(0.0, 0.0, rate * t), (0.0, 0.0, rate) if ff else None, quad.hover_thrust_norm)

    def lag(ff):
        t, states, _, _ = fly(quad, s0, target(ff), 3.0)
        yaw = euler_from_quat(states[-1].quat_ned_frd)[2]
        return abs(rate * t[-1] - yaw)

    assert lag(True) < 0.25 * lag(False)


def test_take_off_from_the_ground_and_integrators_stay_clear_on_it():
    quad = IRIS
    s = PlantState.at_rest(quat_ned_frd=quat_from_euler(0.0, 0.0, 0.3))
    # on the ground at low thrust with an attitude it cannot reach: integrators stay zero
    tilted = AttitudeTarget(quat_from_euler(0.2, 0.0, 0.3), None, 0.1)
    _, states, ctrls, _ = fly(quad, s, lambda _t: tilted, 1.0)
    ctrl = ctrls[-1]
    assert states[-1].on_ground
    np.testing.assert_array_equal(ctrl.integrator_frd_rad_s2, 0.0)
    level_climb = AttitudeTarget(quat_from_euler(0.0, 0.0, 0.3), None, 0.7)
    _, states, _, _ = fly(quad, states[-1], lambda _t: level_climb, 1.0, ctrl=ctrl)
    assert not states[-1].on_ground and states[-1].pos_ned_m[2] < -1.0
    assert tilt_rad(rotation_from_quat(states[-1].quat_ned_frd)) < math.radians(1.0)


def test_commands_stay_inside_rotor_limits_for_violent_requests():
    quad = IRIS
    s = PlantState.hovering(quad, (0.0, 0.0, -300.0))
    rng = np.random.default_rng(3)
    ctrl = AttitudeControllerState()
    for k in range(800):
        if k % 40 == 0:
            e = rng.uniform(-1, 1, 3) * np.array([1.0, 1.0, 3.0])
            tgt = AttitudeTarget(quat_from_euler(*e), rng.uniform(-3, 3, 3), rng.uniform(0.2, 1.0))
        cmd, ctrl = attitude_control_step(ATC, quad, ctrl, s, tgt, DT)
        assert np.all(cmd.rotor_rad_s >= quad.rotor_min_rad_s - 1e-9)
        assert np.all(cmd.rotor_rad_s <= quad.rotor_max_rad_s + 1e-9)
        s = step(quad, s, cmd, DT)
    assert np.all(np.abs(ctrl.integrator_frd_rad_s2) <= np.array(ATC.rate_imax_rad_s2) + 1e-12)


def test_target_validation():
    with pytest.raises(ValueError, match="thrust_norm"):
        AttitudeTarget(None, None, 1.5)
    with pytest.raises(ValueError, match="quat_ned_frd"):
        AttitudeTarget((0.0, 0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="angle_max_rad"):
        AttitudeControllerParams(angle_max_rad=2.0)


def test_legacy_parameters_are_the_faster_overshooting_emulation():
    """The uncalibrated emulation stays selectable: it rises faster and overshoots 7 %, where
    ArduCopter SITL overshoots 0.1 %."""
    s0 = PlantState.hovering(PAPER, (0.0, 0.0, -100.0))
    target = AttitudeTarget(quat_from_euler(math.radians(10.0), 0.0, 0.0), None, PAPER.hover_thrust_norm)
    roll = {}
    for name in ("ardupilot", "legacy"):
        _, states, _, _ = fly(PAPER, s0, lambda _t: target, 1.5, params=AttitudeControllerParams.for_autopilot(name))
        roll[name] = np.array([euler_from_quat(s.quat_ned_frd)[0] for s in states])
    assert roll["legacy"].max() > math.radians(10.5)
    assert roll["ardupilot"].max() < math.radians(10.2)
    with pytest.raises(ValueError, match="autopilot"):
        AttitudeControllerParams.for_autopilot("betaflight")


SIH = QuadParams.px4_sih()


def _roll_steps(params, seconds=0.6, rates=None, quad=SIH):
    """A 10 deg roll step sent as 50 Hz messages (sim.attitude.fly, one message per 20 ms) after
    level ones (the first message takes effect at once, a later one after the input delay)."""
    state = PlantState.hovering(quad, (0.0, 0.0, -100.0))
    level = AttitudeTarget(np.array([1.0, 0.0, 0.0, 0.0]), rates, quad.hover_thrust_norm)
    state, ctrl = fly_cycles(params, quad, AttitudeControllerState(), state, level, DT, 8)
    target = AttitudeTarget(quat_from_euler(math.radians(10.0), 0.0, 0.0), rates, quad.hover_thrust_norm)
    roll = []
    for _ in range(int(round(seconds / 0.02))):
        for k in range(8):  # sample every 2.5 ms; the message arrives at the first
            state, ctrl = fly_cycles(params, quad, ctrl, state, target, DT, 1, new_message=k == 0)
            roll.append(euler_from_quat(state.quat_ned_frd)[0])
    return np.array(roll)


def test_input_delay_shifts_the_response_in_time():
    """A setpoint takes effect input_delay_s after it arrives: from a level hover the response is
    the undelayed one shifted by the delay (here 3 ticks; thrust at hover, so nothing else moves)."""
    base = AttitudeControllerParams.px4(thrust_scale=1.0)
    now = _roll_steps(base.replace(input_delay_s=0.0))
    late = _roll_steps(base.replace(input_delay_s=3 * DT))
    np.testing.assert_allclose(late[3:], now[:-3], atol=1e-9)
    assert np.all(np.abs(late[:3]) < 1e-9)


def test_px4_body_rates_replace_the_rate_setpoint_after_each_message():
    """PX4 with type_mask 0: zero body rates sent with an attitude step hold the rate setpoint at
    zero for 5 ms after each 50 Hz message, so the step is slower and overshoots less (recorded:
    rise 0.21 s and 3 % against 0.17 s and 10 %); ArduCopter takes them as feed-forward only."""
    px4 = AttitudeControllerParams.px4()

    def rise_and_overshoot(roll):
        t = np.arange(1, len(roll) + 1) * DT
        a = math.radians(10.0)
        return t[np.argmax(roll >= 0.9 * a)] - t[np.argmax(roll >= 0.1 * a)], roll.max() / a - 1.0

    rise7, over7 = rise_and_overshoot(_roll_steps(px4))
    rise0, over0 = rise_and_overshoot(_roll_steps(px4, rates=(0.0, 0.0, 0.0)))
    assert rise0 > rise7 + 0.02 and over0 < over7 - 0.03
    assert 0.14 < rise7 < 0.19 and 0.07 < over7 < 0.15  # 0.16 s, 11 %
    # without the replacement the zero rates change nothing (no roll/pitch feed-forward on PX4)
    quiet = px4.replace(rate_replace_s=0.0)
    np.testing.assert_allclose(_roll_steps(quiet, rates=(0.0, 0.0, 0.0)), _roll_steps(quiet), atol=1e-12)
    ac = AttitudeControllerParams()
    np.testing.assert_allclose(_roll_steps(ac, rates=(0.0, 0.0, 0.0), quad=PAPER), _roll_steps(ac, quad=PAPER), atol=1e-12)


def test_thrust_scale_and_angle_boost():
    """The plant gets thrust_scale * thrust_norm of its maximum thrust, divided by cos(tilt) with
    angle_boost (ArduCopter's hover at 0.350 with MOT_THST_HOVER 0.39: scale 1.113)."""
    quad = PAPER
    tilt = math.radians(20.0)
    q = quat_from_euler(tilt, 0.0, 0.0)
    s = PlantState.hovering(quad, (0.0, 0.0, -100.0), q)
    for params, expected in (
        (AttitudeControllerParams(), 0.4),
        (AttitudeControllerParams.arducopter(), 0.4 * 0.39 / 0.3504 / math.cos(tilt)),
        (AttitudeControllerParams.px4(), 0.4 * 0.50 / 0.4898),
    ):
        cmd, _ = attitude_control_step(params, quad, AttitudeControllerState(), s, AttitudeTarget(q, None, 0.4), DT)
        thrust, _ = wrench_for_rotor_speeds(quad, cmd.rotor_rad_s)
        assert thrust == pytest.approx(expected * quad.max_thrust_n, rel=1e-6)
