"""The emulated autopilot's flight logic, in memory (no MAVLink): setpoint semantics, timeouts,
take-off, landing, RTL, fences, the PX4 OFFBOARD rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from companion.core.frames import GeodeticPoint, euler_from_quat, quat_from_euler
from sim.autopilot.fence import FenceCircle, FenceZones
from sim.physics.params import QuadParams
from sim.autopilot.personality import ARDUPILOT, PX4, Behaviour
from flowpilot.statemachine import IllegalTransition
from sim.autopilot.vehicle import (
    PHASES, AttitudeSetpoint, LandedState, Phase, PhaseEvent, PvaSetpoint, Result, StatusText, Vehicle,
)

HOME = GeodeticPoint(19.5105, -99.1290, 2240.0)
IRIS = QuadParams()
TICKS_S = 400


def make(personality=ARDUPILOT, **params) -> Vehicle:
    table = personality.default_params().updated(params)
    return Vehicle(personality, personality.settings(table, IRIS), HOME, gps_fix_delay_s=1.0)


def run(v: Vehicle, seconds: float) -> None:
    v.advance(int(round(seconds * 100)) * 4)


def hover_guided(v: Vehicle, alt: float = 10.0) -> None:
    run(v, 1.5)
    assert v.set_mode(ARDUPILOT.mode_by_name("GUIDED")).accepted
    assert v.arm().accepted
    assert v.takeoff(alt).accepted
    run(v, 15.0)
    assert abs(-v.plant.pos_ned_m[2] - alt) < 0.1


def texts(v: Vehicle) -> list[str]:
    return [e.text for e in v.drain_events() if isinstance(e, StatusText)]


def test_phase_table_names_the_illegal_move():
    with pytest.raises(IllegalTransition, match="TOUCH_DOWN.*DISARMED"):
        PHASES.next(Phase.DISARMED, PhaseEvent.TOUCH_DOWN)
    assert PHASES.next(Phase.LANDED, PhaseEvent.TAKE_OFF) is Phase.FLYING


def test_position_modes_wait_for_the_gps_fix_and_arming_says_why():
    v = make()
    out = v.set_mode(ARDUPILOT.mode_by_name("GUIDED"))
    assert out.result is Result.FAILED and out.text == "Mode change to GUIDED failed: requires position"
    land = v.set_mode(ARDUPILOT.mode_by_name("LAND"))
    assert land.accepted
    refused = v.arm()
    assert refused.result is Result.FAILED and refused.text == "PreArm: Mode not armable"
    assert v.set_mode(ARDUPILOT.mode_by_name("LOITER")).result is Result.FAILED
    run(v, 1.1)
    assert v.set_mode(ARDUPILOT.mode_by_name("LOITER")).accepted
    assert v.arm().accepted and v.armed


def test_armed_without_a_request_the_vehicle_stays_on_the_ground_then_disarms_itself():
    v = make()
    hover_free = 9.5
    run(v, 1.5)
    v.set_mode(ARDUPILOT.mode_by_name("GUIDED"))
    assert v.arm().accepted
    run(v, hover_free)
    assert v.armed and np.allclose(v.plant.pos_ned_m, 0.0)
    run(v, 1.0)  # DISARM_DELAY 10 s
    assert not v.armed and "Disarming motors" in texts(v)


def test_guided_takeoff_climbs_at_wpnav_speed_up_and_holds():
    v = make()
    run(v, 1.5)
    v.set_mode(ARDUPILOT.mode_by_name("GUIDED"))
    v.arm()
    assert v.takeoff(10.0).accepted
    climbs = []
    for _ in range(150):
        run(v, 0.1)
        climbs.append(-v.plant.vel_ned_m_s[2])
    assert max(climbs) == pytest.approx(2.5, abs=0.25)  # WPNAV_SPEED_UP 250 cm/s
    assert -v.plant.pos_ned_m[2] == pytest.approx(10.0, abs=0.1)
    assert np.hypot(*v.plant.pos_ned_m[:2]) < 0.05
    assert v.landed_state is LandedState.IN_AIR


@pytest.mark.parametrize("roll_deg, pitch_deg, axis, sign", [(0.0, 5.0, 0, -1.0), (5.0, 0.0, 1, +1.0)])
def test_fixed_5_degree_setpoint_moves_the_vehicle_the_way_the_plant_says(roll_deg, pitch_deg, axis, sign):
    """+pitch (nose up) at yaw 0 accelerates south (-north); +roll (right wing down) east.  The
    horizontal acceleration is g tan(5 deg) less the rotor drag (QuadParams.linear_drag_per_s)."""
    v = make()
    hover_guided(v)
    p0 = v.plant.pos_ned_m.copy()
    q = quat_from_euler(math.radians(roll_deg), math.radians(pitch_deg), 0.0)
    seconds = 3.0
    for _ in range(int(seconds * 20)):  # a 20 Hz stream, thrust 0.5 = hold altitude
        v.attitude_target(AttitudeSetpoint(tuple(q), None, 0.5))
        run(v, 0.05)
    s = v.plant
    roll, pitch, _ = euler_from_quat(s.quat_ned_frd)
    assert math.degrees(roll) == pytest.approx(roll_deg, abs=0.3)
    assert math.degrees(pitch) == pytest.approx(pitch_deg, abs=0.3)
    moved = s.pos_ned_m - p0
    other = 1 - axis
    assert sign * moved[axis] > 2.0 and abs(moved[other]) < 0.1 * abs(moved[axis])
    # magnitude: first-order drag model, from the ~0.35 s the attitude takes to get there
    a = IRIS.gravity_m_s2 * math.tan(math.radians(5.0))
    k = IRIS.linear_drag_per_s
    t = seconds - 0.2
    v_model = a / k * (1.0 - math.exp(-k * t))
    assert sign * s.vel_ned_m_s[axis] == pytest.approx(v_model, rel=0.12)
    assert abs(s.pos_ned_m[2] - p0[2]) < 0.15  # altitude held by the climb-rate controller


def test_climb_rate_semantics_without_guid_options():
    v = make()
    hover_guided(v)
    level = tuple(quat_from_euler(0.0, 0.0, 0.0))
    rates = {}
    for thrust in (0.5, 0.75, 0.25, 1.0, 0.0):
        for _ in range(90):
            v.attitude_target(AttitudeSetpoint(level, None, thrust))
            run(v, 0.05)
        rates[thrust] = -v.plant.vel_ned_m_s[2]
    assert rates[0.5] == pytest.approx(0.0, abs=0.05)
    assert rates[0.75] == pytest.approx(0.5 * 2.5, abs=0.1)  # half of WPNAV_SPEED_UP
    assert rates[0.25] == pytest.approx(-0.5 * 1.5, abs=0.1)  # half of WPNAV_SPEED_DN
    assert rates[1.0] == pytest.approx(2.5, abs=0.15)
    assert rates[0.0] == pytest.approx(-1.5, abs=0.15)


def test_thrust_semantics_with_guid_options_8():
    """GUID_OPTIONS bit 3: thrust is the throttle, with the acceleration the airframe gives
    (thrust_norm = throttle * hover_norm / true hover throttle).  As on ArduCopter SITL, the
    throttle that hovers is 0.3504 / 0.39 of MOT_THST_HOVER's default: the parameter's own value
    climbs at about 0.11 g."""
    v = make(GUID_OPTIONS=8)
    hover_guided(v)
    param = v.settings.vertical.hover_throttle
    assert v.settings.vertical.true_hover_throttle == pytest.approx(param * 0.3504 / 0.39)
    hover = v.settings.vertical.true_hover_throttle
    level = tuple(quat_from_euler(0.0, 0.0, 0.0))

    def accel_with(throttle: float) -> float:
        v0 = -v.plant.vel_ned_m_s[2]
        for _ in range(10):
            v.attitude_target(AttitudeSetpoint(level, None, throttle))
            run(v, 0.05)
        return (-v.plant.vel_ned_m_s[2] - v0) / 0.5

    assert accel_with(hover) == pytest.approx(0.0, abs=0.1)
    assert accel_with(param) == pytest.approx(IRIS.gravity_m_s2 * (0.39 / 0.3504 - 1.0), abs=0.15)
    expected = (0.8 * IRIS.hover_thrust_norm * IRIS.max_thrust_n - IRIS.weight_n) / IRIS.mass_kg
    assert accel_with(0.8 * hover) == pytest.approx(expected, rel=0.15)  # about -2 m/s^2
    assert accel_with(1.15 * hover) > 1.0


def test_guid_timeout_levels_out_and_holds_the_altitude():
    v = make(GUID_OPTIONS=8)
    hover_guided(v)
    hover = v.settings.vertical.hover_throttle
    v.attitude_target(AttitudeSetpoint(tuple(quat_from_euler(math.radians(10.0), 0.0, 0.0)), None, 0.9 * hover))
    run(v, 2.9)
    roll, _, _ = euler_from_quat(v.plant.quat_ned_frd)
    assert math.degrees(roll) == pytest.approx(10.0, abs=0.5)  # still flying the setpoint
    run(v, 3.5)
    roll, pitch, _ = euler_from_quat(v.plant.quat_ned_frd)
    assert abs(math.degrees(roll)) < 0.5 and abs(math.degrees(pitch)) < 0.5
    # zero climb rate (the climb-rate controller is back): the descent stops and the altitude holds
    alt = -v.plant.pos_ned_m[2]
    run(v, 3.0)
    assert abs(-v.plant.pos_ned_m[2] - alt) < 0.15 and abs(v.plant.vel_ned_m_s[2]) < 0.05


def test_land_descends_at_land_speed_and_disarms_on_the_ground():
    v = make()
    hover_guided(v, 12.0)
    assert v.set_mode(ARDUPILOT.mode_by_name("LAND")).accepted
    run(v, 2.0)
    assert v.landed_state is LandedState.LANDING
    assert -v.plant.vel_ned_m_s[2] == pytest.approx(-1.5, abs=0.2)  # above LAND_ALT_LOW: WPNAV_SPEED_DN
    run(v, 4.0)
    assert -v.plant.vel_ned_m_s[2] == pytest.approx(-0.5, abs=0.05)  # LAND_SPEED
    run(v, 25.0)
    assert not v.armed and v.landed_state is LandedState.ON_GROUND
    assert np.hypot(*v.plant.pos_ned_m[:2]) < 0.2


def test_rtl_climbs_returns_and_lands_home():
    v = make(RTL_LOIT_TIME=1000)
    hover_guided(v, 8.0)
    v.pva_target(PvaSetpoint(pos_ned_m=(30.0, -20.0, -8.0)))
    run(v, 15.0)
    assert np.allclose(v.plant.pos_ned_m[:2], (30.0, -20.0), atol=0.5)
    assert v.set_mode(ARDUPILOT.mode_by_name("RTL")).accepted
    max_alt = 0.0
    for _ in range(600):
        run(v, 0.1)
        max_alt = max(max_alt, -v.plant.pos_ned_m[2])
        if not v.armed:
            break
    assert max_alt == pytest.approx(15.0, abs=0.5)  # RTL_ALT 1500 cm
    assert not v.armed and np.hypot(*v.plant.pos_ned_m[:2]) < 1.0


def test_fence_breach_reports_and_returns():
    v = make(FENCE_ENABLE=1, FENCE_ACTION=1, RTL_LOIT_TIME=0)
    v.set_fence_zones(FenceZones(circles=(FenceCircle(0.0, 0.0, 15.0, True),)))
    hover_guided(v, 8.0)
    texts(v)
    v.pva_target(PvaSetpoint(vel_ned_m_s=(3.0, 0.0, 0.0)))
    for _ in range(100):
        run(v, 0.1)
        v.pva_target(PvaSetpoint(vel_ned_m_s=(3.0, 0.0, 0.0)))
        if v.mode.behaviour is Behaviour.RTL:
            break
    assert v.mode.name == "RTL"
    assert any(t.startswith("Fence Breached") for t in texts(v))
    tm = v.telemetry()
    assert tm.fence_breaches and tm.fence_breach_count == 1
    assert 15.0 <= v.plant.pos_ned_m[0] < 20.0


def test_px4_offboard_needs_a_stream_and_fails_safe_when_it_stops():
    v = make(PX4)
    run(v, 1.5)
    offboard = PX4.mode_by_name("OFFBOARD")
    assert v.set_mode(offboard).result is Result.DENIED
    assert v.arm().accepted
    assert v.takeoff(5.0).accepted and v.mode.name == "AUTO.TAKEOFF"
    run(v, 8.0)
    assert v.mode.name == "AUTO.LOITER"  # take-off complete
    level = tuple(quat_from_euler(0.0, 0.0, 0.0))
    v.attitude_target(AttitudeSetpoint(level, None, 0.5))
    assert v.set_mode(offboard).result is Result.DENIED  # one setpoint is not a stream
    run(v, 0.3)
    v.attitude_target(AttitudeSetpoint(level, None, 0.5))
    assert v.set_mode(offboard).accepted
    for _ in range(40):  # 0.4898 hovers, as on PX4 SIH (MPC_THR_HOVER reads 0.50)
        v.attitude_target(AttitudeSetpoint(level, None, 0.4898))
        run(v, 0.05)
    assert v.mode is offboard and abs(v.plant.vel_ned_m_s[2]) < 0.05
    vz0 = v.plant.vel_ned_m_s[2]
    for _ in range(10):  # MPC_THR_HOVER itself climbs at 0.02 g
        v.attitude_target(AttitudeSetpoint(level, None, 0.5))
        run(v, 0.05)
    assert -(v.plant.vel_ned_m_s[2] - vz0) / 0.5 == pytest.approx(9.80665 * (0.5 / 0.4898 - 1.0), abs=0.08)
    run(v, 0.9)
    assert v.mode is offboard
    run(v, 0.3)  # COM_OF_LOSS_T 1 s after the last setpoint
    assert v.mode.name == "POSCTL"  # COM_OBL_RC_ACT 0
    assert "Failsafe activated: no offboard signal" in texts(v)


def test_steady_steps_run_as_one_compiled_call_give_the_same_flight_bit_for_bit():
    flights = []
    for merge in (True, False):
        v = make()
        v.merge_steady_steps = merge
        hover_guided(v, 6.0)
        for k in range(200):
            q = quat_from_euler(math.radians(4.0 * math.sin(0.05 * k)), math.radians(-3.0), 0.0)
            v.attitude_target(AttitudeSetpoint(tuple(q), (0.01, 0.0, 0.0), 0.55 if k < 100 else 0.45))
            v.advance(8 if k % 3 else 16)
        run(v, 4.0)  # past GUID_TIMEOUT: level, zero climb
        flights.append(v.plant.packed.copy())
    assert np.array_equal(flights[0], flights[1])


def test_loiter_holds_position_and_alt_hold_holds_altitude_in_a_steady_wind():
    from sim.physics.environment import Wind

    table = ARDUPILOT.default_params()
    v = Vehicle(ARDUPILOT, ARDUPILOT.settings(table, IRIS), HOME, gps_fix_delay_s=1.0,
                wind=Wind(steady_ned_m_s=(0.0, 4.0, 0.0)))
    hover_guided(v, 10.0)
    assert v.set_mode(ARDUPILOT.mode_by_name("LOITER")).accepted
    run(v, 5.0)
    p0 = v.plant.pos_ned_m.copy()
    run(v, 10.0)
    assert np.abs(v.plant.pos_ned_m - p0).max() < 0.3  # the wind is fought off
    roll, _, _ = euler_from_quat(v.plant.quat_ned_frd)
    # leaning into the wind, which blows toward the east: left wing down, about atan(drag / g)
    k = IRIS.linear_drag_per_s * 4.0 + IRIS.quadratic_drag_per_m * 16.0
    assert math.degrees(roll) == pytest.approx(-math.degrees(math.atan(k / IRIS.gravity_m_s2)), abs=1.0)
    assert v.set_mode(ARDUPILOT.mode_by_name("ALT_HOLD")).accepted
    run(v, 10.0)
    s = v.plant
    assert s.pos_ned_m[1] - p0[1] > 5.0  # level: drifts east with the wind, as a pilot expects
    assert abs(s.pos_ned_m[2] - p0[2]) < 0.3  # but holds the altitude


def test_battery_drains_in_flight_and_a_terminated_vehicle_falls_to_the_ground_not_through_it():
    v = make()
    run(v, 1.5)
    full = v.telemetry().battery
    hover_guided(v, 10.0)
    run(v, 60.0)
    b = v.telemetry().battery
    assert b.consumed_mah > 150.0 and b.remaining_percent < full.remaining_percent - 3.0
    assert 14.0 < b.current_a < 20.0 and b.voltage_v < full.voltage_v  # ~16 A at hover
    assert v.terminate().accepted and not v.armed
    run(v, 3.0)
    s = v.plant
    assert s.on_ground and s.pos_ned_m[2] == 0.0 and np.allclose(s.vel_ned_m_s, 0.0)
    assert v.landed_state is LandedState.ON_GROUND


def test_user_takeoff_in_loiter_and_rc_override_sticks_fly_it():
    from sim.autopilot.vehicle import PilotSticks

    v = make()
    run(v, 1.5)
    assert v.set_mode(ARDUPILOT.mode_by_name("LOITER")).accepted and v.arm().accepted
    run(v, 2.0)
    assert v.plant.on_ground  # the virtual pilot keeps the throttle low: nothing happens
    assert v.takeoff(6.0).accepted  # MAV_CMD_NAV_TAKEOFF works in LOITER too (PILOT_SPEED_UP)
    run(v, 8.0)
    assert -v.plant.pos_ned_m[2] == pytest.approx(6.0, abs=0.15) and v.mode.name == "LOITER"
    p0 = v.plant.pos_ned_m.copy()
    for _ in range(30):  # pitch stick forward (PWM < 1500 on channel 2 reads as nose down)
        v.pilot_sticks(PilotSticks(pitch=-0.3))
        run(v, 0.1)
    assert v.plant.pos_ned_m[0] - p0[0] > 3.0 and abs(v.plant.pos_ned_m[1] - p0[1]) < 0.3
    run(v, 6.0)  # sticks released (the override times out after 3 s): brakes and holds
    assert np.hypot(*v.plant.vel_ned_m_s[:2]) < 0.1
    for _ in range(35):  # throttle stick up: climbs at up to PILOT_SPEED_UP
        v.pilot_sticks(PilotSticks(throttle=1.0))
        run(v, 0.1)
    assert -v.plant.vel_ned_m_s[2] == pytest.approx(2.5, abs=0.3)
