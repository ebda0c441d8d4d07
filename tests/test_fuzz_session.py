"""Fuzzing the companion's sans-I/O MAVLink session (:meth:`MavlinkSession.receive`) and the pure
path its samples take to a setpoint: random bytes, damaged frames, and valid telemetry of every
type the session reads with random fields (NaN positions, quaternions of any norm, enums out of
range, time_boot_ms jumping anywhere), sent by the autopilot it has found.

What the control loop relies on: nothing raises; damaged frames are counted and give nothing; no
event it reads carries a non-finite number (samples, home, parameters) and every sample's
attitude is a unit quaternion; and each sample, taken through the same pure steps as
``companion fly`` (preflight's fit to the vehicle, the mission frame, the failsafe predicates, one
control tick, the thrust field), either trips a failsafe or gives a finite setpoint."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from hypothesis import event as note_event, given, strategies as st
from pymavlink.dialects.v20 import all as mavlink

from companion.app.flight import MAX_GAP_S, MAX_STEP_S
from companion.app.phases import check_position
from companion.app.preflight import Preflight, fit_vehicle, mission_state, parameter_names, thrust_setpoint
from companion.core.control import LawState, control_step
from companion.mavlink.session import HomePosition, MavlinkSession, ParamValue, Sample, VehicleStatus
from companion.mission import load_mission
from fuzz_support import FLOAT32, bit_flipped, messages, pack, truncated

READ = ("HEARTBEAT", "LOCAL_POSITION_NED", "ATTITUDE_QUATERNION", "CURRENT_MODE", "COMMAND_ACK", "PARAM_VALUE",
        "STATUSTEXT", "HOME_POSITION", "GPS_RAW_INT", "EXTENDED_SYS_STATE", "SYS_STATUS")
PARAMS = tuple(sorted({n for fw in ("ardupilot", "px4") for n in parameter_names(fw)}))
MISSION = load_mission(Path(__file__).resolve().parent.parent / "missions" / "paper_obstacles.yaml")

_unit_quat = st.tuples(*[st.floats(-1, 1)] * 4).filter(lambda q: sum(x * x for x in q) > 0.01).map(
    lambda q: [x / math.sqrt(sum(y * y for y in q)) for x in q])
_near = st.one_of(st.floats(-50, 50), FLOAT32)  # positions and velocities: near home, or anything
_time = st.one_of(st.integers(0, 10_000), st.integers(0, 2**32 - 1))
_FIXED = {
    "LOCAL_POSITION_NED": dict(time_boot_ms=_time, x=_near, y=_near, z=st.one_of(st.floats(-20, 0), FLOAT32),
                               vx=_near, vy=_near, vz=_near),
    "ATTITUDE_QUATERNION": dict(time_boot_ms=_time, q1=st.floats(-1, 1), q2=st.floats(-1, 1), q3=st.floats(-1, 1),
                                q4=st.floats(-1, 1)),
    "PARAM_VALUE": dict(param_id=st.one_of(st.sampled_from(PARAMS).map(str.encode), st.binary(max_size=16))),
    "HEARTBEAT": dict(autopilot=st.sampled_from((mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4, 0, 8,
                                                 255))),
}


def _message_class(name: str):
    return getattr(mavlink, f"MAVLink_{name.lower()}_message")


telemetry = st.one_of([messages(_message_class(n), **_FIXED.get(n, {})) for n in READ])


@st.composite
def unit_attitudes(draw):
    """ATTITUDE_QUATERNION with a unit quaternion (so samples are made) and random rates and time."""
    q = draw(_unit_quat)
    return _message_class("ATTITUDE_QUATERNION")(draw(_time), *q, draw(FLOAT32), draw(FLOAT32), draw(FLOAT32))


def found(firmware: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA) -> tuple[MavlinkSession, mavlink.MAVLink]:
    """A session that has found its autopilot (system 1, component 1), and that autopilot's encoder."""
    session = MavlinkSession()
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    session.receive(pack(vehicle, vehicle.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, firmware, 209, 4, 4)))
    assert session.target_system == 1
    return session, vehicle


def assert_usable(event) -> None:
    """An event the app reads carries finite numbers only, and a sample a unit quaternion."""
    if isinstance(event, Sample):
        for name in ("pos_ned_m", "vel_ned_m_s", "quat_ned_frd", "rate_frd_rad_s"):
            assert np.all(np.isfinite(getattr(event, name))), f"sample {name} = {getattr(event, name)}"
        assert abs(np.linalg.norm(event.quat_ned_frd) - 1.0) <= 0.01
    elif isinstance(event, HomePosition):
        assert all(math.isfinite(v) for v in (event.lat_deg, event.lon_deg, event.alt_m, *event.pos_ned_m)), event
        assert abs(event.lat_deg) <= 90 and abs(event.lon_deg) <= 180, event
    elif isinstance(event, ParamValue):
        assert math.isfinite(event.value), event


# --- bytes and damaged frames ---------------------------------------------------------------------------------


@given(chunks=st.lists(st.binary(min_size=1, max_size=400), min_size=1, max_size=8))
def test_random_bytes_give_no_usable_event_and_never_raise(chunks):
    session, _ = found()
    for chunk in chunks:
        for event in session.receive(chunk, received_s=1.0):
            assert_usable(event)
    assert session.target_system == 1  # random bytes did not pose as another autopilot


@given(msg=telemetry, damage=st.sampled_from(("truncated", "bit flipped")), data=st.data())
def test_a_damaged_datagram_is_counted_and_costs_only_itself(msg, damage, data):
    session, vehicle = found()
    frame = pack(vehicle, msg)
    damaged = data.draw(truncated(frame) if damage == "truncated" else bit_flipped(frame))
    seen, bad, ignored = dict(session.seen), session.counters.bad_packets, session.counters.ignored
    events = session.receive(damaged, received_s=1.0, datagram=True)
    assert events == []
    # nothing read as a message the session knows (a flipped id may name one nobody knows: its
    # CRC cannot be checked, and it is passed over as any unknown message is)
    assert all(k.startswith("UNKNOWN") for k in session.seen if session.seen[k] != seen.get(k)), session.seen
    assert session.counters.bad_packets > bad or session.counters.ignored > ignored, f"a {damage} datagram left no count"
    # the next datagram is read whole: a damaged length byte does not swallow it
    after = session.receive(pack(vehicle, vehicle.heartbeat_encode(mavlink.MAV_TYPE_QUADROTOR, 3, 209, 4, 4)),
                            received_s=1.0, datagram=True)
    assert [type(e).__name__ for e in after] == ["Heartbeat"]


# --- valid telemetry with random values, through to a setpoint -------------------------------------------------


def follow(session: MavlinkSession, vehicle: mavlink.MAVLink, stream: list) -> None:
    """Feed ``stream`` to ``session``; take its events as ``companion fly`` does: the status
    (parameters, home) fitted to the mission once the stream is read, then each sample through
    the failsafe predicates, a control tick and the thrust field."""
    status = VehicleStatus()
    samples = []
    for msg, received_s in stream:
        for event in session.receive(pack(vehicle, msg), received_s=received_s):
            assert_usable(event)
            status.apply(event)
            if isinstance(event, Sample):
                samples.append(event)
    pre = Preflight(firmware=session.firmware if session.firmware in ("ardupilot", "px4") else "ardupilot")
    fit_vehicle(pre, status.params, MISSION, status.home)  # its problems would stop the flight; here: carry on
    config = MISSION.controller_config(output="attitude", hover_thrust_norm=pre.hover_thrust_norm,
                                       tilt_compensated_thrust=not pre.autopilot_boosts,
                                       rate_max_frd_rad_s=pre.rate_max_frd_rad_s)
    law, last_ms, ticks = None, None, 0
    period = 1.0 / MISSION.control_rate_hz
    lim = MISSION.limits
    for s in samples:
        state = mission_state(pre, s)
        if law is None:
            law = LawState.engage(state)
        dt = period if last_ms is None else (s.time_boot_ms - last_ms) / 1000.0
        if dt <= 0:
            continue
        if dt > MAX_GAP_S:
            law, dt = LawState.engage(state), period
        dt = min(dt, MAX_STEP_S)
        last_ms = s.time_boot_ms
        speed = float(np.hypot(*state.vel_enu_m_s[:2]))
        clearances = [(o.name, o.clearance_m(state.pos_enu_m)) for o in MISSION.obstacles]
        if check_position(state.pos_enu_m, speed, lim.fence.radius_m, lim.fence.alt_max_m, lim.speed_max_m_s,
                          clearances, lim.min_clearance_m) is not None:
            continue  # a failsafe: no setpoint
        out, law = control_step(config, law, state, dt)
        ticks += 1
        setpoint = (*out.quat_ned_frd, *out.rate_frd_rad_s, thrust_setpoint(pre, out))
        assert all(math.isfinite(v) for v in setpoint), f"non-finite setpoint {setpoint} from {s}"
        assert 0.0 <= setpoint[-1] <= 1.0, f"thrust {setpoint[-1]} outside SET_ATTITUDE_TARGET's 0..1"
    note_event(f"control ticks: {min(ticks, 5)}{'+' if ticks >= 5 else ''}")


@given(stream=st.lists(st.tuples(st.one_of(telemetry, unit_attitudes()), st.floats(0, 100)), min_size=1, max_size=30),
       firmware=st.sampled_from((mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4)))
def test_random_telemetry_gives_usable_events_and_finite_setpoints(stream, firmware):
    session, vehicle = found(firmware)
    follow(session, vehicle, stream)


@st.composite
def paired_streams(draw):
    """What a real autopilot's streams look like, with random values: the vehicle's parameters
    and home, then LOCAL_POSITION_NED and ATTITUDE_QUATERNION at the same instants, time_boot_ms
    stepping by a period, repeating, going back or jumping anywhere."""
    vehicle_params = draw(st.dictionaries(st.sampled_from(PARAMS), st.one_of(st.sampled_from((0.0, 8.0, 250.0)), FLOAT32),
                                          max_size=6))
    stream = [(_message_class("PARAM_VALUE")(n.encode(), v, 9, len(PARAMS), 0), 0.0) for n, v in vehicle_params.items()]
    if draw(st.booleans()):
        stream.append((draw(messages(_message_class("HOME_POSITION"), x=_near, y=_near, z=_near,
                                     latitude=st.integers(-900_000_000, 900_000_000),
                                     longitude=st.integers(-1_800_000_000, 1_800_000_000))), 0.0))
    t = draw(st.integers(0, 2**31))
    for _ in range(draw(st.integers(1, 25))):
        t = max(0, min(2**32 - 1, t + draw(st.sampled_from((20, 20, 20, 10, 0, -20, 1000, 2**20, 2**31)))))
        # mostly a vehicle near home (so the law runs), sometimes any value in any field
        pos = draw(st.lists(_near if draw(st.booleans()) else st.floats(-20, 20), min_size=6, max_size=6)
                   if draw(st.integers(0, 3)) == 0 else
                   st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-15, 0), *[st.floats(-3, 3)] * 3))
        q = draw(_unit_quat)
        rates = draw(st.lists(st.one_of(st.floats(-5, 5), FLOAT32), min_size=3, max_size=3))
        stream.append((_message_class("LOCAL_POSITION_NED")(t, *pos), t / 1000.0))
        stream.append((_message_class("ATTITUDE_QUATERNION")(t, *q, *rates), t / 1000.0))
    return stream


@given(stream=paired_streams(), firmware=st.sampled_from((mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink.MAV_AUTOPILOT_PX4)))
def test_paired_telemetry_with_random_values_gives_finite_setpoints(stream, firmware):
    session, vehicle = found(firmware)
    follow(session, vehicle, stream)
