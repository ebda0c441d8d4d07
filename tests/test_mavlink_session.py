"""The companion's sans-I/O MAVLink session, its connection URLs, phase table and failsafes.

A second pymavlink MAVLink object plays the vehicle (and a ground station) in memory."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from companion.link import Endpoint, LinkError, parse_url
from companion.mavlink_session import CommandAck, Heartbeat, MavlinkSession, Sample
from companion.phases import PHASES, Ev, Failsafe, IllegalTransition, Phase, check_position


def peer(system: int = 1, component: int = 1) -> mavlink.MAVLink:
    m = mavlink.MAVLink(None, srcSystem=system, srcComponent=component)
    return m


def packed(m: mavlink.MAVLink, msg) -> bytes:
    data = bytes(msg.pack(m))
    m.seq = (m.seq + 1) % 256
    return data


def heartbeat(m, autopilot=mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, mav_type=mavlink.MAV_TYPE_QUADROTOR, custom_mode=4, armed=True):
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    return packed(m, m.heartbeat_encode(mav_type, autopilot, base, custom_mode, mavlink.MAV_STATE_ACTIVE))


def position(m, t_ms, x=1.0, y=2.0, z=-10.0, vx=0.5, vy=0.0, vz=0.0):
    return packed(m, m.local_position_ned_encode(t_ms, x, y, z, vx, vy, vz))


def attitude(m, t_ms, q=(1.0, 0.0, 0.0, 0.0), rates=(0.01, 0.02, 0.03)):
    return packed(m, m.attitude_quaternion_encode(t_ms, *q, *rates))


# --- URLs -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "url, expected",
    [
        ("udpin:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14551", Endpoint("udpin", "127.0.0.1", 14551)),
        ("udpout:192.168.1.5:14550", Endpoint("udpout", "192.168.1.5", 14550)),
        ("tcp:127.0.0.1:5760", Endpoint("tcp", "127.0.0.1", 5760)),
        ("tcpin:0.0.0.0:5762", Endpoint("tcpin", "0.0.0.0", 5762)),
        ("/dev/ttyAMA0,921600", Endpoint("serial", device="/dev/ttyAMA0", baud=921600)),
        ("/dev/ttyUSB0", Endpoint("serial", device="/dev/ttyUSB0", baud=57600)),
        ("serial:/dev/ttyS1:115200", Endpoint("serial", device="/dev/ttyS1", baud=115200)),
    ],
)
def test_connection_urls_as_mavproxy_users_write_them(url, expected):
    assert parse_url(url) == expected


@pytest.mark.parametrize("url", ["udpin:14550", "tcp:localhost", "udpin:0.0.0.0:99999", "http://x:80", "14550"])
def test_bad_connection_urls_say_what_is_allowed(url):
    with pytest.raises(LinkError) as e:
        parse_url(url)
    assert url in str(e.value)
    assert "udpin:HOST:PORT" in str(e.value) or "HOST:PORT" in str(e.value)


# --- the session ----------------------------------------------------------------------------------


def test_autopilot_found_by_heartbeat_ignoring_ground_stations_and_other_systems():
    s = MavlinkSession()
    gcs = peer(255, 190)
    assert s.receive(heartbeat(gcs, mavlink.MAV_AUTOPILOT_INVALID, mavlink.MAV_TYPE_GCS)) == []
    vehicle = peer(7, 1)
    events = s.receive(heartbeat(vehicle))
    assert s.target_system == 7 and s.firmware == "ardupilot"
    assert events == [Heartbeat("ardupilot", "GUIDED", True, mavlink.MAV_STATE_ACTIVE, 4, events[0].base_mode)]
    other = peer(8, 1)
    assert s.receive(heartbeat(other, custom_mode=5)) == []
    camera = peer(7, 100)
    assert s.receive(position(camera, 10)) == []
    assert s.counters.ignored == 3
    # the companion takes the vehicle's system id, as a companion on the same vehicle does
    hb = mavlink.MAVLink(None).parse_buffer(s.encode_heartbeat())[0]
    assert (hb.get_srcSystem(), hb.get_srcComponent()) == (7, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
    assert hb.type == mavlink.MAV_TYPE_ONBOARD_CONTROLLER


def test_px4_modes_are_named():
    s = MavlinkSession()
    v = peer()
    offboard = (6 << 16)
    hb = s.receive(heartbeat(v, mavlink.MAV_AUTOPILOT_PX4, custom_mode=offboard))[0]
    assert s.firmware == "px4" and hb.mode == "OFFBOARD"


def test_one_sample_per_instant_from_position_and_attitude():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    assert s.receive(position(v, 1000)) == []
    events = s.receive(attitude(v, 1000))
    assert len(events) == 1 and isinstance(events[0], Sample)
    sample = events[0]
    np.testing.assert_allclose(sample.pos_ned_m, [1, 2, -10])
    np.testing.assert_allclose(sample.vel_ned_m_s, [0.5, 0, 0])
    np.testing.assert_allclose(sample.rate_frd_rad_s, [0.01, 0.02, 0.03], rtol=1e-6)
    # the same instant again (a duplicate) is not a new sample; the next instant is
    assert s.receive(position(v, 1000)) == []
    assert s.receive(attitude(v, 1020)) == []  # attitude first this time
    assert len(s.receive(position(v, 1020))) == 1
    # messages 100 ms apart do not pair
    assert s.receive(position(v, 1200)) == []
    assert s.receive(attitude(v, 1100)) == []
    # nor 10 ms apart (a 100 Hz stream's neighbours)
    assert s.receive(attitude(v, 1210)) == []
    assert s.counters.samples == 2


def test_bad_packets_are_dropped_and_counted():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    good = position(v, 100)
    corrupt = bytearray(position(v, 120))
    corrupt[12] ^= 0xFF  # payload byte: the CRC no longer matches
    s.receive(bytes(corrupt))
    s.receive(b"\x00\x01garbage\xfd\x09")
    s.receive(good[:7])  # truncated
    s.receive(good[7:])
    assert s.counters.bad_packets >= 2
    # the parser resynchronises: good packets after the damage are read
    events = s.receive(position(v, 140) + attitude(v, 140))
    assert [e.time_boot_ms for e in events if isinstance(e, Sample)] == [140]


def test_non_unit_or_non_finite_telemetry_is_not_a_sample():
    s = MavlinkSession()
    v = peer()
    s.receive(heartbeat(v))
    s.receive(position(v, 100))
    assert s.receive(attitude(v, 100, q=(0.5, 0.0, 0.0, 0.0))) == []
    assert s.receive(position(v, 120, x=float("nan"))) == []
    assert s.counters.bad_packets == 2


def test_setpoint_and_commands_encode_what_the_autopilot_reads():
    s = MavlinkSession()
    v = peer(3, 1)
    s.receive(heartbeat(v))
    decoder = mavlink.MAVLink(None)
    sp = decoder.parse_buffer(s.encode_attitude_target(1234, (0.9, 0.1, 0.2, 0.3), (0.1, -0.2, 0.3), 0.55))[0]
    assert sp.get_type() == "SET_ATTITUDE_TARGET"
    assert (sp.target_system, sp.target_component, sp.type_mask) == (3, 1, 0)
    assert sp.time_boot_ms == 1234 and sp.thrust == pytest.approx(0.55)
    assert sp.body_pitch_rate == pytest.approx(-0.2)
    mode = decoder.parse_buffer(s.encode_set_mode("LOITER"))[0]
    assert mode.command == mavlink.MAV_CMD_DO_SET_MODE and mode.param2 == 5
    interval = decoder.parse_buffer(s.encode_message_interval(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 50.0))[0]
    assert interval.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    assert (interval.param1, interval.param2) == (32, pytest.approx(20000.0))
    ack = s.receive(packed(v, v.command_ack_encode(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED)))[0]
    assert ack == CommandAck(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_RESULT_ACCEPTED) and ack.accepted


# --- phases and failsafes -------------------------------------------------------------------------


def test_phase_table_flies_a_mission_and_refuses_illegal_moves():
    phase = Phase.CONNECTING
    for ev in (Ev.CONNECTED, Ev.PREFLIGHT_OK, Ev.PILOT_ENGAGED, Ev.MODE_LOST, Ev.HANDED_BACK, Ev.END_REACHED, Ev.END_DONE):
        phase = PHASES.next(phase, ev)
    assert phase is Phase.DONE
    with pytest.raises(IllegalTransition) as e:
        PHASES.next(Phase.WAITING, Ev.END_REACHED)
    assert "WAITING" in str(e.value) and "END_REACHED" in str(e.value)
    # a stood-down companion never engages by itself: only the pilot's hand-back does
    assert not PHASES.allows(Phase.STOOD_DOWN, Ev.PILOT_ENGAGED)
    assert not PHASES.allows(Phase.STOOD_DOWN, Ev.AUTO_TAKEOFF)


def test_failsafe_predicates():
    ok = dict(fence_radius_m=100, fence_alt_max_m=50, speed_max_m_s=3, clearances_m=[("A", 1.0)], min_clearance_m=0.2)
    assert check_position((10, 10, 10), 2.0, **ok) is None
    assert "fence" in check_position((90, 50, 10), 2.0, **ok).reason
    assert "ceiling" in check_position((0, 0, 51), 2.0, **ok).reason
    assert "speed" in check_position((0, 0, 10), 3.5, **ok).reason
    near = check_position((0, 0, 10), 2.0, **{**ok, "clearances_m": [("A", 0.1)]})
    assert "obstacle 'A'" in near.reason and near.hand_to == "hold"
    lost = check_position((math.nan, 0, 10), 2.0, **ok)
    assert lost == Failsafe("position estimate is not finite", hand_to="land")
